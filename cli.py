"""Command-line interface: ``fimp`` (or ``python cli.py`` from a set-up checkout).

The only place that parses arguments, prints and chooses exit codes (:data:`EXIT_CODES`). Every
command is one call of the application layer (:mod:`fuzzimp.app`, the same functions as
``fuzzimp.<command>``) followed by printing; nothing here computes or writes a file. A command
that writes a folder has it claimed by that call before any computation, so a bad ``--out`` or a
second writer is refused at once. Library errors name the library's arguments (``spec``,
``overrides``, ``log``); :func:`_flagged` names the flags instead.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence

EXIT_OK, EXIT_CHECK_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_CODES = """\
exit codes:
  0    success: every check passed, the claims hold, the file was written
  1    a check failed (verify, signoff, design infeasible, certificate check, identify: model does not fit,
       commission: a stage stopped)
  2    bad input or a run that could not complete (the message names the field, the value and what is allowed)
  130  interrupted by SIGINT (Ctrl-C); 143 by SIGTERM: the output folder is left exactly as it was
"""
SETUP_HINT = ("run `make test` (or `make signoff`) once in the checkout: it creates .venv and installs "
              "fuzzimp with its dependencies; then use .venv/bin/fimp")

# The library's argument names in its errors, and the flags that give them here.
_FLAGS = {"spec": "--spec", "overrides": "--set", "limits": "--limit", "log": "--data", "goals": "--pareto",
          "points": "--pareto-points", "csv": "--csv", "design": "--design", "scheduler": "--scheduler",
          "sign": "--sign", "trust": "--trust", "keyfile": "KEYFILE", "out": "--out", "warm_start": "--warm-start",
          "run_dir": "RUN_DIR", "draft": "--draft", "free_space": "--free-space", "contact": "--contact",
          "rounds": "--rounds"}


def _flagged(exc) -> str:
    """A library SpecError's message with its argument named by the flag that gave it."""
    from fuzzimp.errors import SpecError

    head, sep, rest = str(exc.field).partition(" ")
    if head not in _FLAGS:
        return str(exc)
    return str(SpecError(_FLAGS[head] + sep + rest, exc.value, exc.allowed, exc.hint))


def load_spec(path: str | None, overrides: Sequence[str]):
    """``--spec`` and ``--set``: :func:`fuzzimp.specs.load_spec`."""
    from fuzzimp.specs import load_spec as load

    return load(path, overrides)  # --spec names a file, never TOML text


def _add_spec_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spec", metavar="FILE", help="TOML spec (default: the embedded specs/default.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override one spec value, TOML syntax (repeatable)")


def _add_scheduler_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run the sweeps, Monte Carlo, worst-case search climbs and the design's screening "
                             "and starts on this dask.distributed "
                             "scheduler (tcp://host:8786), or on local:N worker processes started for the command; "
                             "default: compute.scheduler, else $DASK_SCHEDULER_ADDRESS, else in this process")


def _spec_of(args: argparse.Namespace):
    """The command's spec: --spec and --set, and --scheduler as compute.scheduler."""
    overrides = list(args.overrides)
    if getattr(args, "scheduler", None):
        overrides.append(f"compute.scheduler={json.dumps(args.scheduler)}")
    return load_spec(args.spec, overrides)


def _add_limit_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--limit", dest="limits", action="append", default=[], metavar="KEY=VALUE",
                        help="raise (or lower) a cost limit of this run: substeps (RK4 substeps per sample, "
                             "default 1000), work (sample-substeps rolled out, default 2e9), memory_gib "
                             "(any one allocation sized by the input: a batch's traces, the reference signal, a "
                             "log's rows, the Monte Carlo draws, a FIS table; default 4); repeatable. Limits never "
                             "change results")


_STARTED = [0.0]  # time.monotonic() when main() began: progress lines show the elapsed time


def _progress(text: str) -> None:
    import time

    elapsed = time.monotonic() - _STARTED[0] if _STARTED[0] else 0.0
    print(f"  ... [{elapsed:6.1f} s] {text}", file=sys.stderr, flush=True)


HUMAN_DIGITS = 10  # significant digits a printed number keeps (files keep full precision)


def _for_humans(value):
    """Numbers rounded to :data:`HUMAN_DIGITS` significant digits (0.060000000000000005 -> 0.06)."""
    if isinstance(value, float) and math.isfinite(value):
        return float(f"{value:.{HUMAN_DIGITS}g}")
    if isinstance(value, dict):
        return {k: _for_humans(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_for_humans(v) for v in value]
    return value


def _cmd_model(args: argparse.Namespace) -> int:
    from fuzzimp.app import model

    print(json.dumps(_for_humans(model(load_spec(args.spec, args.overrides))), indent=2, ensure_ascii=False))
    return EXIT_OK


def _cmd_simulate(args: argparse.Namespace) -> int:
    from fuzzimp.app import simulate

    run = simulate(load_spec(args.spec, args.overrides), out=args.out, progress=_progress)
    m = run.metrics
    print(f"{run.spec.scenario.kind}, K_e = {m.env_stiffness:g} N m/rad, T_d = {m.target_torque:g} N m")
    for label, value, unit in run.metric_rows():
        print(f"  {label:<20} {value:12.6g} {unit}")
    horizon = (f"whole press ({m.tail_status} future, bound from t = {m.certified_time:.4g} s)"
               if m.tail_status in ("exact", "linearised") else m.tail_status or f"undefined: {m.tail_reason}")
    print(f"  goals over: {horizon}")
    print(f"wrote {args.out}/timeseries.csv, metrics.json, position.png, speed.png, torque.png")
    return EXIT_OK


def _print_verdict(verdict) -> None:
    print(f"{'check':<28} {'result':<6} {'value':>12} {'':2} {'limit':>10} {'unit':<12} worst case")
    for c in verdict.ordered():
        print(f"{c.name:<28} {'PASS' if c.passed else 'FAIL':<6} {c.value_text:>12} {c.comparison:2} "
              f"{c.limit:>10.6g} {c.unit:<12} {c.worst_case}")
    for c in verdict.ordered():
        if not c.passed:
            print(f"  FAIL {c.name}: {c.reason}")
    print("VERDICT:", "PASS" if verdict.passed else "FAIL")


def _print_design(result) -> None:
    """Closing table: the achieved worst case over the sample set against the goal, with the
    margin 1 − value/limit and the spec's own parameters on the same samples beside it."""
    print(f"{'goal':<20} {'worst (samples)':>15} {'limit':>10} {'margin':>8} {'spec params':>12}")
    for goal in result.worst_case.goals:
        seed_worst = max(r.goal(goal.goal).value for r in result.baseline)
        print(f"{goal.goal:<20} {max(r.goal(goal.goal).value for r in result.goals):>15.6g} "
              f"{goal.limit:>10.6g} {min(r.goal(goal.goal).margin for r in result.goals):>8.3f} {seed_worst:>12.6g}")
    print("  (margin = 1 − worst/limit: > 0 met with that fraction to spare; spec params: the spec's own "
          "parameters on the same samples)")
    for name, value in result.parameters.items():
        print(f"  {name:<24} {value:.6g}")
    st = result.stats
    post = ", ".join(f"{c.name} {'passed' if c.passed else 'FAILED'}" for c in result.postchecks)
    print(f"solver {st.solver}: {st.status}, {st.iterations} iterations in {st.multistart_runs} solve(s), "
          f"{st.rounds} round(s), {st.wall_time:.1f} s; post-checks: {post}")


def _cmd_design(args: argparse.Namespace) -> int:
    from fuzzimp.app import design

    spec = _spec_of(args)
    if args.pareto is not None:
        return _design_fronts(args, spec)
    if args.pareto_points is not None:
        from fuzzimp.errors import SpecError

        raise SpecError("--pareto-points", args.pareto_points, "only with --pareto GOAL_A,GOAL_B")
    result = design(spec, out=args.out, draft=args.draft, warm_start=args.warm_start, progress=_progress)
    _print_design(result)
    name = "design.json" if result.feasible else "design.infeasible.json"
    if not result.feasible:
        print(f"INFEASIBLE: violated {', '.join(result.violated)}; wrote {args.out}/{name} (not a design.json)")
        return EXIT_CHECK_FAILED
    print(f"wrote {args.out}/{name}")
    return EXIT_OK


def _design_fronts(args: argparse.Namespace, spec) -> int:
    """``fimp design --pareto A,B``: the fronts of the spec's law (and, for a fuzzy law, of fixed
    damping on the same axis), written with their report; exit 0 when every front has a feasible point."""
    from fuzzimp.app import pareto
    from fuzzimp.reports.pareto import point_folder

    study = pareto(spec, args.pareto, points=5 if args.pareto_points is None else args.pareto_points,
                   out=args.out, draft=args.draft, warm_start=args.warm_start, progress=_progress)
    objective, constrained = study.objective, study.constrained
    for front in study.fronts:
        print(f"{front.law} damping: least worst {objective} against worst {constrained}"
              + (f" ({front.note})" if front.note else ""))
        print(f"  {'point':>5} {'role':<9} {'eps':>10} {'worst ' + objective:>20} {'worst ' + constrained:>24}  result")
        for k, p in enumerate(front.points):
            flags = "".join((", dominated" if p.dominated else "", ", re-solved" if p.repaired else ""))
            print(f"  {k:>5} {p.role:<9} {p.epsilon:>10.4g} {p.objective_value:>20.6g} {p.constrained_value:>24.6g}  "
                  + ("feasible" if p.feasible else "infeasible") + flags
                  + (f"  -> {point_folder(front.law, k)}" if p.design is not None else ""))
    print(f"wrote {args.out}/pareto.json, front.csv, points/, report.html and report.pdf")
    return EXIT_OK if study.feasible else EXIT_CHECK_FAILED


def _cmd_verify(args: argparse.Namespace) -> int:
    from fuzzimp.app import verify

    if args.reproduce:
        return _reproduce(args)
    key = _signing_key(args)  # a bad key is refused before any work
    run = verify(_spec_of(args), args.design, out=args.out, sign=key, progress=_progress)
    _print_verdict(run.verdict)
    carried = ""
    if args.design:  # the record is kept under the name that says what it is
        feasible = run.verdict.check("design_feasible").evidence["feasible"]
        carried = ", design.json" if feasible else ", design.infeasible.json"
    print(f"wrote {args.out}/verdict.json, junit.xml, traces.npz{carried}"
          + ("" if key is None else f", signature.json (key {key.fingerprint})"))
    return EXIT_OK if run.verdict.passed else EXIT_CHECK_FAILED


def _reproduce(args: argparse.Namespace) -> int:
    from fuzzimp.errors import SpecError

    given = [flag for flag, on in (("--spec", args.spec), ("--set", args.overrides), ("--design", args.design),
                                   ("--sign", args.sign))
             if on]
    if given:
        raise SpecError("--reproduce", args.reproduce, f"alone: the folder's own spec and design are verified "
                        f"again (drop {', '.join(given)})")
    return EXIT_OK if _reproduced(args.reproduce, args.scheduler or "") else EXIT_CHECK_FAILED


def _print_reproduction(run_dir: str, result) -> None:
    for line in result.differences:
        print(f"  DIFFERS {line}")
    if result.differences:
        print(f"NOT REPRODUCED: {len(result.differences)} difference(s) between {run_dir}/verdict.json and "
              "its recomputation")
    else:
        print(f"REPRODUCED: {result.checks} checks recomputed from {run_dir}'s own spec and design, every pass, "
              "value, witness and evidence as recorded (timings aside)"
              + ("; its identification re-derived from its own logs and start spec, as identify.json and "
                 "identified.toml record it" if getattr(result, "identification", False) else ""))


def _reproduced(run_dir: str, scheduler: str = "") -> bool:
    """Recompute ``run_dir``'s verification (fimp verify --reproduce) and print each difference."""
    from fuzzimp.app import reproduce

    result = reproduce(run_dir, scheduler=scheduler, progress=_progress)
    _print_reproduction(run_dir, result)
    return result.reproduced


def _cmd_report(args: argparse.Namespace) -> int:
    from fuzzimp.app import report

    result = report(args.run_dir, trust=args.trust or None)
    print(result.signature.line())
    print(f"wrote {result.html} and {result.pdf}")
    return EXIT_OK if result.passed else EXIT_CHECK_FAILED


def _cmd_certificate_check(args: argparse.Namespace) -> int:
    from fuzzimp.app import check_certificate

    result = check_certificate(args.run_dir, trust=args.trust or None)
    for finding in result.findings:
        print(finding.line())
    print(result.signature.line())
    if result.failed:
        print(f"CERTIFICATE CHECK FAILED: {len(result.failed)} of {len(result.findings)} claims do not hold")
        return EXIT_CHECK_FAILED
    if not result.trusted:
        print(f"NOT TRUSTED: the claims hold, but the record's signature does not meet the trust asked for "
              f"({result.signature.state})")
        return EXIT_CHECK_FAILED
    print(f"CERTIFICATE RE-VERIFIED: {len(result.findings)} claims hold (numpy only; "
          + ("the stiffness points and every cell of the range certificate's box)" if result.ranged else
             "the recorded points, not the intervals between them)"))
    return EXIT_OK


def _signing_key(args: argparse.Namespace):
    """``--sign KEYFILE`` read and checked (None without it)."""
    if not getattr(args, "sign", None):
        return None
    from fuzzimp.reports.signature import load_signing_key

    return load_signing_key(args.sign)


def _cmd_keygen(args: argparse.Namespace) -> int:
    from fuzzimp.reports.signature import generate_key

    key = generate_key(args.keyfile, args.comment)
    print(f"wrote {args.keyfile} (the private key: keep it private; mode 0600) and {args.keyfile}.pub "
          f"(give it to whoever checks your sign-offs: --trust {args.keyfile}.pub)")
    print(f"fingerprint {key.fingerprint}")
    return EXIT_OK


def _add_sign_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sign", metavar="KEYFILE", help="sign the folder: signature.json, an Ed25519 signature "
                        "(key from fimp keygen or ssh-keygen -t ed25519) over the manifest, which hashes every file")


def _add_trust_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trust", action="append", default=[], metavar="PUBKEY",
                        help="a public key file (KEYFILE.pub, or a keys file of such lines) whose signatures are "
                             "trusted (repeatable): exit 1 unless the folder is signed by one and every signed "
                             "file holds")


def _cmd_signoff(args: argparse.Namespace) -> int:
    from fuzzimp.app import OPTIMISE, signoff

    key = _signing_key(args)  # a bad key is refused before any work
    source = None if args.no_design else (args.design or OPTIMISE)
    result = signoff(_spec_of(args), args.out, design=source, draft=args.draft, sign=key, reproduce=args.reproduce,
                     progress=_progress)
    if result.design is not None:
        _print_design(result.design)
        if not result.design.feasible:
            print(f"design INFEASIBLE (violated {', '.join(result.design.violated)}): verified anyway "
                  "for the report; it cannot be signed off")
    _print_verdict(result.run.verdict)
    banner = "SIGNED OFF" if result.passed else "NOT SIGNED OFF"
    record = result.record
    print(f"{banner}: {args.out}/report.html, report.pdf, verdict.json, junit.xml"
          + ("" if record is None else ", design" + ("" if record["feasible"] else ".infeasible") + ".json")
          + ("" if key is None else f", signature.json (key {key.fingerprint})"))
    if result.reproduction is not None:
        print("final step: the verification recomputed from the folder's own spec and design")
        _print_reproduction(args.out, result.reproduction)
    return EXIT_OK if result.passed else EXIT_CHECK_FAILED


def _variables_text(variables) -> str:
    return ", ".join(f"{v.name} [{v.range[0]:g}, {v.range[1]:g}]" for v in variables)


def _cmd_fis_export(args: argparse.Namespace) -> int:
    from fuzzimp.app import fis_export

    fis = fis_export(load_spec(args.spec, args.overrides), args.output)
    print(f"wrote {args.output}: inputs {_variables_text(fis.inputs)} (force error E [N m], its change EC [N m/s]) "
          f"-> output {_variables_text(fis.outputs)} (damping adjustment [N m s/rad])")
    return EXIT_OK


def _cmd_fis_eval(args: argparse.Namespace) -> int:
    from fuzzimp.app import fis_eval

    result = fis_eval(args.fis, args.csv, mode=args.mode, header=not args.no_header, out=args.out)
    rows = len(result.outputs)
    for v in result.fis.inputs:  # as evalfis: warn, then use the values as they are
        if v.name in result.outside:
            print(f"warning: {result.outside[v.name]} of {rows} rows have {v.name} outside its range "
                  f"[{v.range[0]:g}, {v.range[1]:g}]; evaluated as given (evalfis does the same)", file=sys.stderr)
    if args.out:
        print(f"wrote {args.out}: {rows} rows of {', '.join(v.name for v in result.fis.outputs)}", file=sys.stderr)
    else:
        for line in result.csv_lines():
            print(line)
    return EXIT_OK


def _cmd_fis_show(args: argparse.Namespace) -> int:
    from fuzzimp.app import fis_show

    view = fis_show(args.fis, args.out)
    print(view.text)
    if args.out:
        print(f"wrote {args.out}/" + ", ".join(view.files))
    return EXIT_OK


def _cmd_identify(args: argparse.Namespace) -> int:
    from fuzzimp.app import identify

    result = identify(args.data, args.spec, overrides=args.overrides, kind=args.kind, out=args.out,
                      progress=_progress)
    _print_identification(result.fit)
    print(f"wrote {args.out}/" + ", ".join(result.files))
    if not result.model_fits:
        print("MODEL DOES NOT FIT: " + ", ".join(f"{s}'s residual carries the command ({r:.3g} standard "
                                                 "deviations)" for s, r in result.fit.misfits.items())
              + "; no parameter is reported as identified (docs/identify.md)", file=sys.stderr)
        return EXIT_CHECK_FAILED
    return EXIT_OK


def _cmd_commission(args: argparse.Namespace) -> int:
    from fuzzimp.app.commissioning import commission

    key = _signing_key(args)  # a bad key is refused before any work
    result = commission(args.free_space, args.contact, args.spec, out=args.out, overrides=args.overrides,
                        rounds=args.rounds, sign=key, progress=_progress)
    for stage in result.stages:
        print(f"  {stage['name']:<17} {stage['status']:<8} " + ", ".join(stage["files"])
              + (f"\n    {stage['reason']}" if stage["reason"] else ""))
    if result.signoff is not None:
        _print_verdict(result.signoff.verdict)
    if result.passed:
        print(f"SIGNED OFF, controller exported: {args.out}/report.html, report.pdf, identify.json, identified.toml, "
              f"design.json, verdict.json, controller/, commission.json"
              + ("" if key is None else f", signature.json (key {key.fingerprint})"))
        return EXIT_OK
    stop = result.stopped
    print(f"NOT SIGNED OFF: stopped at {stop['name']}: {stop['reason']} ({args.out}/commission.json)", file=sys.stderr)
    return EXIT_CHECK_FAILED


def _print_identification(fit) -> None:
    if hasattr(fit, "estimates"):
        for e in fit.estimates:
            text = (f"{e.value:12.6g} ± {e.standard_error:.3g} {e.unit}" if e.identified
                    else f"{e.value:12.6g} {e.unit}  NOT identified: {e.reason}")
            print(f"  {e.name:<24} {text}")
        for d in fit.directions:
            print(f"  unidentified ({d.kind}): {d.text()}")
        print("  residual RMS: " + ", ".join(f"{s} {v:.3g}" for s, v in fit.residual_rms.items()))
        if fit.friction_test:
            print(f"  Coulomb friction tested: {fit.friction_test.get('reason', '')}")
        if fit.delay_test:
            print(f"  command delay estimated: {fit.delay_test['reason']}; {fit.delay_test['controller_note']}")
        for flag in fit.flags:
            print(f"  FLAGGED: {flag}")
        box = fit.box
        if box is not None and box.built:
            print(f"  [uncertainty] from the fit at {box.sigma:g} standard errors: " + ", ".join(
                f"{r.field} ±{100 * r.tolerance:.3g} %" + ("" if r.source == "estimate" else " (the spec's)")
                for r in box.rows))
        elif box is not None:
            print(f"  [uncertainty] NOT from the fit (the input spec's kept): {box.refused}")
        return
    lo, hi = fit.stiffness_interval
    print(f"  K_e = {fit.stiffness:.6g} N m/rad, {100 * fit.confidence:g} % interval [{lo:.6g}, {hi:.6g}], "
          f"{len(fit.presses)} press(es)")
    if fit.damping is not None:
        print(f"  D_e = {fit.damping:.4g} N m s/rad, interval [{fit.damping_interval[0]:.4g}, "
              f"{fit.damping_interval[1]:.4g}]; environment.damping: {fit.damping_note}")
    else:
        print(f"  D_e not fitted; environment.damping: {fit.damping_note}")
    for k, p in enumerate(fit.presses, start=1):
        print(f"    press {k} (t = {p.start_time:.4g}-{p.end_time:.4g} s, {p.samples} rows): K_e = {p.stiffness:.6g} "
              f"[{p.stiffness_interval[0]:.6g}, {p.stiffness_interval[1]:.6g}]"
              + ("" if p.usable else " (interval reaches 0: not used for the range)"))
    if fit.dropped:
        first = fit.dropped[0]
        print(f"    {len(fit.dropped)} contact(s) too short to fit, not used (the first: {first[1]} rows at t = "
              f"{first[0]:.4g} s; identify.json lists them)")
    if fit.excluded[0]:
        print(f"    {fit.excluded[0]} rows with torque above the threshold are not past the surface (first: line "
              f"{fit.excluded[1]}): not used")
    if not fit.consistent:
        print("  the presses differ beyond their intervals: the surface is not one stiffness")
    print(f"  suggested stiffness_range = [{fit.suggested_range[0]:.6g}, {fit.suggested_range[1]:.6g}]")


def _cmd_export(args: argparse.Namespace) -> int:
    from fuzzimp.app import export

    gen = export(load_spec(args.spec, args.overrides), design=args.design, out=args.out)
    source = f"design {args.design}" if args.design else "the spec's own parameters"
    print(f"wrote {', '.join(gen.files)} to {args.out} ({source}; damping law {gen.law}, "
          f"T_s = {gen.sample_time:g} s, spec hash {gen.spec_hash[:12]})")
    print(f"build: cc -std=c99 -O2 -c {args.out}/fimp_core.c {args.out}/fimp_controller.c; link with -lm")
    return EXIT_OK


FIS_EVAL_HELP = """\
Evaluate a .fis file on the rows of a CSV file, as MATLAB's evalfis.

The CSV's first row names the FIS inputs (each once, any order: for a file written by
`fimp fis export`, force_error and change_of_error); every further row holds one number per
input. --no-header takes headerless rows in the FIS's input order instead. Inputs outside a
variable's range are evaluated as given, with a warning on stderr counting them (as evalfis).
The result is CSV with a header of the output names, on stdout or in --out FILE.
"""


def _add_certificate_parser(sub) -> None:
    p = _command(sub, "certificate", help="re-check a verdict's Lyapunov certificate with numpy alone")
    cert_sub = p.add_subparsers(dest="certificate_command", required=True, metavar="ACTION")
    q = _command(cert_sub, "check", help="re-verify every inequality of verdict.json's LMI certificates (points and range cells) "
                                          "(exit 0 all hold, 1 one fails, 2 unreadable)")
    q.add_argument("run_dir", metavar="RUN_DIR", help="run folder holding verdict.json (fimp verify or signoff)")
    _add_trust_arg(q)
    q.set_defaults(run=_cmd_certificate_check)


def _add_verify_parser(sub) -> None:
    p = _command(sub, "verify", help="verify the spec's controller: eq. 22, exact stability, sweeps, LMI, "
                                      "Monte Carlo, margins; write verdict.json and junit.xml")
    _add_spec_args(p)
    p.add_argument("--out", default="runs/verify", metavar="DIR", help="output folder (default: runs/verify)")
    p.add_argument("--design", metavar="FILE", help="verify the parameters of a design.json (or a folder holding "
                                                     "one) instead of the spec's")
    p.add_argument("--reproduce", metavar="RUN_DIR",
                   help="recompute RUN_DIR's verification from its own spec and design and compare every check "
                        "(pass, value, witness, evidence; timings aside): exit 0 if identical, 1 naming each "
                        "difference; writes nothing")
    _add_sign_arg(p)
    _add_limit_arg(p)
    _add_scheduler_arg(p)
    p.set_defaults(run=_cmd_verify)


def _add_keygen_parser(sub) -> None:
    p = _command(sub, "keygen", help="write a new Ed25519 signing key (KEYFILE, private) and KEYFILE.pub "
                                      "for --sign and --trust")
    p.add_argument("keyfile", metavar="KEYFILE", help="where the private key goes (never overwritten)")
    p.add_argument("--comment", help="the comment on the public key line (default: fimp user@host date)")
    p.set_defaults(run=_cmd_keygen)


def _add_design_parser(sub) -> None:
    p = _command(sub, "design", help="optimise the [design] variables against [goals] over the stiffness range")
    _add_spec_args(p)
    p.add_argument("--out", default="runs/design", metavar="DIR", help="output folder (default: runs/design)")
    p.add_argument("--draft", action="store_true", help="a draft design for a first look at a new spec: one "
                   "worst-case round, one start, at most 3 stiffness samples (not expected to sign off)")
    p.add_argument("--warm-start", metavar="FILE", help="start from an earlier design.json")
    p.add_argument("--pareto", metavar="GOAL_A,GOAL_B",
                   help="trace the trade-off front instead of one design: least worst GOAL_A with worst GOAL_B "
                        "at most ε, ε from GOAL_B's value at least GOAL_A down to its least (each point a full "
                        "design; a fuzzy spec also gets the fixed-damping front); writes pareto.json, front.csv, "
                        "points/<law>-<k>/design.json and the report")
    p.add_argument("--pareto-points", type=int, metavar="N", help="designs per front, anchors included (default 5)")
    _add_limit_arg(p)
    _add_scheduler_arg(p)
    p.set_defaults(run=_cmd_design)


def _add_commission_parser(sub) -> None:
    p = _command(sub, "commission", help="from the machine's two logs to a signed-off controller: identify the motor "
                                          "and the surface, design, verify over the identified box, report, export C "
                                          "(one folder; docs/identify.md)")
    _add_spec_args(p)
    p.add_argument("--free-space", required=True, metavar="LOG.csv", help="the free-space log (time, command and "
                                                                           "position/speed/current)")
    p.add_argument("--contact", required=True, metavar="LOG.csv", help="the contact log (time, torque, position; "
                                                                        "optionally surface, speed)")
    p.add_argument("--rounds", type=int, default=8, metavar="N",
                   help="the design's budget of worst-case rounds (default 8; it stops as soon as nothing is violated)")
    p.add_argument("--out", default="runs/commission", metavar="DIR", help="output folder (default: runs/commission)")
    _add_sign_arg(p)
    _add_limit_arg(p)
    p.set_defaults(run=_cmd_commission)


def _add_identify_parser(sub) -> None:
    p = _command(sub, "identify", help="estimate motor parameters (free-space log) or K_e (contact log) from a CSV; "
                                        "write identify.json, identified.toml and a plot")
    _add_spec_args(p)
    p.add_argument("--data", required=True, metavar="LOG.csv",
                   help="the log: time, command and position/speed/current (free space), or time, torque, position "
                        "and optionally surface, speed (contact); header names, any order")
    p.add_argument("--kind", choices=("auto", "free-space", "contact"), default="auto",
                   help="what the log is: auto (default) = contact when it has a torque column, else free space")
    p.add_argument("--out", default="runs/identify", metavar="DIR", help="output folder (default: runs/identify)")
    _add_limit_arg(p)
    p.set_defaults(run=_cmd_identify)


DESCRIPTION = """\
Design, verify and sign off fuzzy impedance controllers for robot-arm axes.

The main job is `fimp signoff --out DIR`: design the controller, verify it over the stiffness
range and the plant's tolerance box, and write the sign-off report. Every command is also a
library function (import fuzzimp; fuzzimp.signoff, fuzzimp.verify, ...) doing exactly the same.
`fimp COMMAND --help` describes one command. Documentation: README.md and docs/ in the checkout.
"""


def _command(sub, name: str, *, help: str, description: str | None = None) -> argparse.ArgumentParser:
    """A subcommand whose --help gives its description and the exit codes."""
    return sub.add_parser(name, help=help, description=description or help[0].upper() + help[1:] + ".",
                          epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)


class _Version(argparse.Action):
    """``--version``: the installed package's version (imported only when asked)."""

    def __init__(self, option_strings, dest, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, help="print fimp's version and exit")

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        try:
            from fuzzimp.version import __version__
        except ModuleNotFoundError as exc:
            parser.exit(EXIT_BAD_INPUT, f"error: {exc.name} is not installed: {SETUP_HINT}\n")
        print(f"fimp {__version__} (fuzzimp)")  # stdout, as argparse's own version action
        parser.exit(EXIT_OK)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fimp", description=DESCRIPTION, epilog=EXIT_CODES,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _command(sub, "model", help="print the plant transfer functions (JSON)")
    _add_spec_args(p)
    p.set_defaults(run=_cmd_model)

    p = _command(sub, "simulate", help="simulate the spec's scenario; write timeseries, metrics, plots")
    _add_spec_args(p)
    p.add_argument("--out", default="runs/simulate", metavar="DIR", help="output folder (default: runs/simulate)")
    _add_limit_arg(p)
    p.set_defaults(run=_cmd_simulate)

    _add_verify_parser(sub)
    _add_design_parser(sub)

    p = _command(sub, "fis", help="MATLAB .fis files: export the spec's FIS, evaluate a file, show one")
    fis_sub = p.add_subparsers(dest="fis_command", required=True, metavar="ACTION")
    q = _command(fis_sub, "export", help="write the spec's damping FIS (physical units) as a .fis file")
    _add_spec_args(q)
    q.add_argument("output", metavar="OUT.fis")
    q.set_defaults(run=_cmd_fis_export)
    q = _command(fis_sub, "eval", help="evaluate a .fis file on the rows of a CSV (header = input names)",
                           description=FIS_EVAL_HELP)
    q.add_argument("fis", metavar="FILE.fis")
    q.add_argument("--csv", required=True, metavar="IN.csv", help="input rows; the header names the FIS inputs")
    q.add_argument("--no-header", action="store_true", help="the CSV has no header: columns in the FIS's input order")
    q.add_argument("--mode", choices=("matlab", "exact"), default="matlab",
                   help="matlab (default): evalfis, 101-point output grid; exact: converged centroid")
    q.add_argument("--out", metavar="OUT.csv", help="write the results here instead of stdout")
    q.set_defaults(run=_cmd_fis_eval)
    q = _command(fis_sub, "show", help="summary of a .fis file; with --out, membership and surface plots")
    q.add_argument("fis", metavar="FILE.fis")
    q.add_argument("--out", metavar="DIR", help="write memberships.png and surface.png here")
    q.set_defaults(run=_cmd_fis_show)

    _add_identify_parser(sub)
    _add_commission_parser(sub)
    p = _command(sub, "export", help="generate the C99 controller (fimp_controller.h/.c + CasADi core)")
    _add_spec_args(p)
    p.add_argument("--design", metavar="FILE", help="export this design.json's parameters (a feasible design only)")
    p.add_argument("--out", default="runs/c", metavar="DIR", help="output folder (default: runs/c)")
    p.set_defaults(run=_cmd_export)

    p = _command(sub, "report", help="render report.html and report.pdf of a run folder (never recomputes)")
    p.add_argument("--run", dest="run_dir", required=True, metavar="DIR",
                   help="run folder holding verdict.json and traces.npz")
    _add_trust_arg(p)
    p.set_defaults(run=_cmd_report)

    _add_certificate_parser(sub)
    _add_keygen_parser(sub)
    p = _command(sub, "signoff", help="the main job: design, verify and write the sign-off report")
    _add_spec_args(p)
    p.add_argument("--out", default="runs/signoff", metavar="DIR", help="output folder (default: runs/signoff)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--design", metavar="FILE", help="sign off this design.json (or a folder holding one) "
                                                        "instead of optimising")
    group.add_argument("--no-design", action="store_true",
                       help="skip the design stage: verify the spec's own parameters")
    p.add_argument("--draft", action="store_true", help="a draft design stage (as design --draft): verified and "
                   "reported like any design, signed off only if it meets every goal (the default's does not)")
    p.add_argument("--reproduce", action="store_true",
                   help="a final step: recompute the written verification from the folder's own spec and design "
                        "(as verify --reproduce); a difference makes the exit 1")
    _add_sign_arg(p)
    _add_limit_arg(p)
    _add_scheduler_arg(p)
    p.set_defaults(run=_cmd_signoff)
    return parser


def _quiet_broken_pipe() -> int:
    """The reader of stdout went away (``| head``): stop quietly, as a well-behaved filter does."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python would otherwise complain again at exit
    except OSError:
        pass
    return EXIT_OK


def _interrupted(exc: KeyboardInterrupt) -> int:
    """Ctrl-C or SIGTERM: say what the output folder holds; exit 128 + the signal number."""
    import signal

    signum = getattr(exc, "signum", signal.SIGINT)
    notes = getattr(exc, "__notes__", None) or ["no run folder was changed"]
    print(f"interrupted ({signal.Signals(signum).name}): " + "; ".join(notes), file=sys.stderr)
    return 128 + signum


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code instead of exiting (tests call it in-process)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed its message
        return EXIT_OK if exc.code == 0 else EXIT_BAD_INPUT
    import time

    _STARTED[0] = time.monotonic()
    try:
        from fuzzimp import interrupts
    except ModuleNotFoundError as exc:
        print(f"error: {exc.name} is not installed: {SETUP_HINT}", file=sys.stderr)
        return EXIT_BAD_INPUT
    with interrupts.installed():
        try:
            return _run(args)
        except KeyboardInterrupt as exc:
            return _interrupted(exc)
        except Exception as exc:  # an interrupt inside a C extension's call may come back as another error
            interrupt = interrupts.interrupt_of(exc)
            if interrupt is None:
                raise
            return _interrupted(interrupt)


def _run(args: argparse.Namespace) -> int:
    try:
        from fuzzimp.errors import ClusterFailure, CostLimitError, FisFormatError, RunFolderError, SolverFailure, SpecError
    except ModuleNotFoundError as exc:
        print(f"error: {exc.name} is not installed: {SETUP_HINT}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        from fuzzimp.limits import applied, limits_from_options

        with applied(limits_from_options(getattr(args, "limits", []))):
            try:
                return args.run(args)
            finally:
                if "fuzzimp.executor" in sys.modules:  # a cluster client was opened: close it
                    sys.modules["fuzzimp.executor"].close_all()
    except BrokenPipeError:
        return _quiet_broken_pipe()
    except ModuleNotFoundError as exc:
        print(f"error: {exc.name} is not installed: {SETUP_HINT}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SpecError as exc:
        print(f"error: {_flagged(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (FisFormatError, RunFolderError, CostLimitError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (SolverFailure, ClusterFailure) as exc:
        print(f"error: run could not complete: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
