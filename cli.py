"""Command-line interface: ``fimp`` (or ``python cli.py`` from a set-up checkout).

The only place that parses arguments, prints and chooses exit codes: 0 success / all checks
pass, 1 a check failed, 2 bad input or a run that could not complete, 130 / 143 interrupted by
SIGINT / SIGTERM (the output folder is left as it was). Every command is a call of the library
(:mod:`fuzzimp`) followed by printing; nothing here computes or writes. A command that writes a
folder claims it first (:func:`fuzzimp.reports.rundir.claim_run_folder`), so a bad ``--out``
or a second writer is refused before any computation.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence

EXIT_OK, EXIT_CHECK_FAILED, EXIT_BAD_INPUT = 0, 1, 2
SETUP_HINT = ("run `make test` (or `make signoff`) once in the checkout: it creates .venv and installs "
              "fuzzimp with its dependencies; then use .venv/bin/fimp")


def load_spec(path: str | None, overrides: Sequence[str]):
    """``--spec`` and ``--set``: :func:`fuzzimp.specs.load_spec`."""
    from pathlib import Path

    from fuzzimp.specs import load_spec as load

    return load(None if path is None else Path(path), overrides)  # --spec names a file, never TOML text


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
    spec = load_spec(args.spec, overrides)
    from fuzzimp.executor import check_local_workers

    check_local_workers(spec.compute.scheduler)  # local:N beyond this machine's cap, before any work
    return spec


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


def _cmd_model(args: argparse.Namespace) -> int:
    from fuzzimp.design.model.plant import transfer_functions

    model = transfer_functions(load_spec(args.spec, args.overrides))

    def coeffs(tf):
        return {"num": [float(c) for c in tf.num[0][0]], "den": [float(c) for c in tf.den[0][0]]}

    print(json.dumps({
        "speed_tf": coeffs(model.speed_tf),
        "position_tf": coeffs(model.position_tf),
        "input": "PWM command U_c [command units]",
        "speed_output": "motor-side speed ω_n [rad/s]",
        "position_output": "output position θ [rad]",
    }, indent=2))
    return EXIT_OK


def _claim(out: str):
    from fuzzimp.reports.rundir import claim_run_folder

    return claim_run_folder(out)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from fuzzimp.design.simulation.metrics import force_metrics
    from fuzzimp.design.simulation.simulate import simulate
    from fuzzimp.reports.simulation import write_simulation

    spec = load_spec(args.spec, args.overrides)
    with _claim(args.out):
        response = simulate(spec)
        metrics = force_metrics(response)
        write_simulation(args.out, spec, response, metrics)
    m = metrics
    print(f"{spec.scenario.kind}, K_e = {m.env_stiffness:g} N m/rad, T_d = {m.target_torque:g} N m")
    for label, value, unit in (
        ("contact at", m.contact_time, "s"), ("peak torque", m.peak_torque, "N m"),
        ("impact peak", m.impact_peak, "N m"), ("overshoot", m.overshoot_pct, "%"),
        ("settling time", m.settling_time, "s"), ("steady-state error", m.steady_state_error, "N m"),
        ("final torque", m.final_torque, "N m"), ("IAE", m.iae, "N m s"),
    ):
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


def _read_design_record(design_path: str) -> dict:
    """A design.json (or design.infeasible.json, or a folder holding design.json), validated."""
    from fuzzimp.reports.signoff import design_source

    return design_source(design_path)[1]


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
    from fuzzimp.design.optimisation.optimise import optimise, quick_design_problem
    from fuzzimp.reports.signoff import write_design_run
    from fuzzimp.verify.run import certify_design

    spec = _spec_of(args)
    spec = quick_design_problem(spec) if args.quick else spec
    warm = _read_design_record(args.warm_start)["parameters"] if args.warm_start else None
    if args.pareto is not None:
        return _design_fronts(args, spec, warm)
    if args.pareto_points is not None:
        from fuzzimp.errors import SpecError

        raise SpecError("--pareto-points", args.pareto_points, "only with --pareto GOAL_A,GOAL_B")
    with _claim(args.out):
        result = certify_design(optimise(spec, progress=_progress, warm_start=warm))
        path = write_design_run(args.out, result, spec)
    _print_design(result)
    if not result.feasible:
        print(f"INFEASIBLE: violated {', '.join(result.violated)}; wrote {path} (not a design.json)")
        return EXIT_CHECK_FAILED
    print(f"wrote {path}")
    return EXIT_OK


def _design_fronts(args: argparse.Namespace, spec, warm) -> int:
    """``fimp design --pareto A,B``: the fronts of the spec's law (and, for a fuzzy law, of fixed
    damping on the same axis), written with their report; exit 0 when every front has a feasible point."""
    from fuzzimp.design.optimisation.pareto import (
        check_points, fixed_counterpart, parse_goal_pair, seed_from_fixed, trace_front)
    from fuzzimp.reports.pareto import point_folder, write_pareto_run
    from fuzzimp.verify.run import certify_design

    objective, constrained = parse_goal_pair(args.pareto)
    points = check_points(5 if args.pareto_points is None else args.pareto_points)
    problems = [spec] + ([fixed_counterpart(spec)] if spec.fuzzy.enabled else [])
    fronts = []
    with _claim(args.out):
        for problem in problems:
            fronts.append(trace_front(problem, objective, constrained, points, progress=_progress,
                                      finish=certify_design, warm_start=warm if problem is spec else None))
        if len(fronts) == 2:  # the fuzzy front never left above the fixed one where a re-solve can help
            fronts[0] = seed_from_fixed(fronts[0], fronts[1], progress=_progress, finish=certify_design)
        path = write_pareto_run(args.out, fronts, spec)
    for front in fronts:
        print(f"{front.law} damping: least worst {objective} against worst {constrained}"
              + (f" ({front.note})" if front.note else ""))
        print(f"  {'point':>5} {'role':<9} {'eps':>10} {'worst ' + objective:>20} {'worst ' + constrained:>24}  result")
        for k, p in enumerate(front.points):
            flags = "".join((", dominated" if p.dominated else "", ", re-solved" if p.repaired else ""))
            print(f"  {k:>5} {p.role:<9} {p.epsilon:>10.4g} {p.objective_value:>20.6g} {p.constrained_value:>24.6g}  "
                  + ("feasible" if p.feasible else "infeasible") + flags
                  + (f"  -> {point_folder(front.law, k)}" if p.design is not None else ""))
    print(f"wrote {path}, front.csv, points/, report.html and report.pdf")
    return EXIT_OK if all(any(p.feasible for p in f.points) for f in fronts) else EXIT_CHECK_FAILED


def _cmd_verify(args: argparse.Namespace) -> int:
    from fuzzimp.reports.signoff import write_verification
    from fuzzimp.verify import verify

    from fuzzimp.reports.signoff import design_source

    if args.reproduce:
        return _reproduce(args)
    key = _signing_key(args)  # a bad key is refused before any work
    spec = _spec_of(args)
    source = design_source(args.design) if args.design else None  # read once: verified and carried
    record = source[1] if source else None
    with _claim(args.out):
        run = verify(spec, progress=_progress, design=record)
        write_verification(args.out, run, design=source, sign=key)
    _print_verdict(run.verdict)
    print(f"wrote {args.out}/verdict.json, junit.xml, traces.npz" + (", design.json" if record else "")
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
    from pathlib import Path

    from fuzzimp.reports.rundir import refuse_links

    if os.path.isdir(args.reproduce):
        refuse_links(Path(args.reproduce), args.reproduce)  # never read through a link
    if args.scheduler:
        from fuzzimp.executor import check_local_workers

        check_local_workers(args.scheduler)
    return EXIT_OK if _reproduced(args.reproduce, args.scheduler or "") else EXIT_CHECK_FAILED


def _reproduced(run_dir: str, scheduler: str = "") -> bool:
    """Recompute ``run_dir``'s verification (fimp verify --reproduce) and print each difference."""
    from fuzzimp.reports.reproduce import reproduce

    result = reproduce(run_dir, progress=_progress, scheduler=scheduler)
    for line in result.differences:
        print(f"  DIFFERS {line}")
    if result.differences:
        print(f"NOT REPRODUCED: {len(result.differences)} difference(s) between {run_dir}/verdict.json and "
              "its recomputation")
    else:
        print(f"REPRODUCED: {result.checks} checks recomputed from {run_dir}'s own spec and design, every pass, "
              "value, witness and evidence as recorded (timings aside)")
    return result.reproduced


def _cmd_report(args: argparse.Namespace) -> int:
    from fuzzimp.errors import RunFolderError
    from fuzzimp.reports.report import render_report

    if not os.path.isdir(args.run_dir):
        raise RunFolderError(f"--run {args.run_dir}: not a folder; expected a run folder written by `fimp verify`")
    if os.path.isfile(os.path.join(args.run_dir, "identify.json")):
        raise RunFolderError(f"--run {args.run_dir}: an identification (fimp identify) has no report; its "
                             "identify.json, identified.toml and fit.png or contact.png are the result "
                             "(docs/identify.md)")
    trusted = _trusted_keys(args)
    from fuzzimp.reports.signature import check_signature

    signature = check_signature(args.run_dir, trusted).after_report()
    html, pdf = render_report(args.run_dir, trusted=trusted, signature=signature)
    print(signature.line())
    print(f"wrote {html} and {pdf}")
    return EXIT_OK if signature.meets(trusted is not None) else EXIT_CHECK_FAILED


def _cmd_certificate_check(args: argparse.Namespace) -> int:
    from fuzzimp.certificate import check_run
    from fuzzimp.errors import RunFolderError

    if not os.path.isdir(args.run_dir):
        raise RunFolderError(f"{args.run_dir}: not a folder; expected a run folder written by `fimp verify`")
    from pathlib import Path

    from fuzzimp.certificate import Finding
    from fuzzimp.reports.rundir import evidence_problems, refuse_links
    from fuzzimp.reports.signature import check_signature

    trusted = _trusted_keys(args)
    refuse_links(Path(args.run_dir), args.run_dir)  # never read through a link
    folder_problems = evidence_problems(args.run_dir)  # the whole folder against its manifest, as report reads it
    signature = check_signature(args.run_dir, trusted)
    try:
        findings = check_run(args.run_dir)
    except ValueError as exc:
        raise RunFolderError(str(exc)) from None
    findings = [Finding("manifest.json", False, problem) for problem in folder_problems] + findings
    for finding in findings:
        print(finding.line())
    print(signature.line())
    failed = [f for f in findings if not f.ok]
    if failed:
        print(f"CERTIFICATE CHECK FAILED: {len(failed)} of {len(findings)} claims do not hold")
        return EXIT_CHECK_FAILED
    if not signature.meets(trusted is not None):
        print(f"NOT TRUSTED: the claims hold, but the record's signature does not meet the trust asked for "
              f"({signature.state})")
        return EXIT_CHECK_FAILED
    ranged = any(f.where.startswith("cell ") for f in findings)
    print(f"CERTIFICATE RE-VERIFIED: {len(findings)} claims hold (numpy only; "
          + ("the stiffness points and every cell of the range certificate's box)" if ranged else
             "the recorded points, not the intervals between them)"))
    return EXIT_OK


def _signing_key(args: argparse.Namespace):
    """``--sign KEYFILE`` read and checked (None without it)."""
    if not getattr(args, "sign", None):
        return None
    from fuzzimp.reports.signature import load_signing_key

    return load_signing_key(args.sign)


def _trusted_keys(args: argparse.Namespace):
    """``--trust`` files read into {fingerprint: key} (None: no trust asked)."""
    if not getattr(args, "trust", None):
        return None
    from fuzzimp.reports.signature import load_trusted_keys

    return load_trusted_keys(args.trust)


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
    from fuzzimp.reports.signoff import OPTIMISE, signoff

    key = _signing_key(args)  # a bad key is refused before any work
    spec = _spec_of(args)
    source = None if args.no_design else (args.design or OPTIMISE)
    result = signoff(spec, args.out, design=source, quick=args.quick, progress=_progress, sign=key)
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
    reproduced = True
    if args.reproduce:
        print("final step: the verification recomputed from the folder's own spec and design")
        reproduced = _reproduced(args.out)
    return EXIT_OK if result.passed and reproduced else EXIT_CHECK_FAILED


def _read_fis_file(path: str):
    from pathlib import Path

    from fuzzimp.design.fuzzy import read_fis

    return read_fis(Path(path))


def _variables_text(variables) -> str:
    return ", ".join(f"{v.name} [{v.range[0]:g}, {v.range[1]:g}]" for v in variables)


def _cmd_fis_export(args: argparse.Namespace) -> int:
    from fuzzimp.design.model.damping import physical_fis
    from fuzzimp.reports.exports import write_fis_file

    fis = physical_fis(load_spec(args.spec, args.overrides).fuzzy)
    path = write_fis_file(args.output, fis)
    print(f"wrote {path}: inputs {_variables_text(fis.inputs)} (force error E [N m], its change EC [N m/s]) "
          f"-> output {_variables_text(fis.outputs)} (damping adjustment [N m s/rad])")
    return EXIT_OK


def _cmd_fis_eval(args: argparse.Namespace) -> int:
    import numpy as np

    from fuzzimp.design.fuzzy import evaluate
    from fuzzimp.design.csv_input import read_named_columns

    fis = _read_fis_file(args.fis)
    names = [v.name for v in fis.inputs]
    x = read_named_columns(args.csv, names, header=not args.no_header)
    for k, v in enumerate(fis.inputs):  # as evalfis: warn, then use the values as they are
        outside = int(np.sum((x[:, k] < v.range[0]) | (x[:, k] > v.range[1])))
        if outside:
            print(f"warning: {outside} of {len(x)} rows have {v.name} outside its range "
                  f"[{v.range[0]:g}, {v.range[1]:g}]; evaluated as given (evalfis does the same)", file=sys.stderr)
    y = evaluate(fis, x, mode=args.mode) if len(x) else np.zeros((0, len(fis.outputs)))
    lines = [",".join(v.name for v in fis.outputs)] + [",".join(repr(float(v)) for v in row) for row in y]
    if args.out:
        from fuzzimp.reports.exports import write_text_file

        write_text_file(args.out, "\n".join(lines) + "\n")
        print(f"wrote {args.out}: {len(y)} rows of {', '.join(v.name for v in fis.outputs)}", file=sys.stderr)
    else:
        for line in lines:
            print(line)
    return EXIT_OK


def _cmd_fis_show(args: argparse.Namespace) -> int:
    from fuzzimp.reports.fis_plots import plot_memberships, plot_surface, summary_text
    from fuzzimp.reports.rundir import run_transaction

    fis = _read_fis_file(args.fis)
    print(summary_text(fis))
    if args.out:
        with run_transaction(args.out, command="fis show") as stage:
            plot_memberships(stage, fis)
            plot_surface(stage, fis)
        print(f"wrote {args.out}/memberships.png" + (", surface.png" if len(fis.inputs) == 2 else ""))
    return EXIT_OK


def _cmd_identify(args: argparse.Namespace) -> int:
    import numpy as np

    from fuzzimp.design.identify import identify_contact, identify_motor, read_log
    from fuzzimp.reports.identify import write_identification
    from fuzzimp.reports.rundir import run_transaction

    spec = load_spec(args.spec, args.overrides)
    log = read_log(args.data, spec, kind=args.kind.replace("-", "_"))
    with _claim(args.out):
        _progress(f"{log.kind.replace('_', '-')} log, {len(log.time)} rows: fitting")
        try:
            fit = identify_motor(log, spec, _progress) if log.kind == "free_space" else identify_contact(log, spec)
        except np.linalg.LinAlgError as exc:  # values near overflow (1e300): the regressions cannot be solved
            from fuzzimp.errors import SpecError

            raise SpecError("--data", args.data, "a log whose values a least-squares fit can take (measured "
                            "signals in their units, far from overflow)", f"the fit failed: {exc}") from None
        with run_transaction(args.out, command="identify") as stage:
            files = write_identification(stage, fit, log, spec, args.spec or "specs/default.toml (embedded)")
    _print_identification(fit)
    print(f"wrote {args.out}/" + ", ".join(files))
    if not getattr(fit, "model_fits", True):
        print("MODEL DOES NOT FIT: " + ", ".join(f"{s}'s residual carries the command ({r:.3g} standard "
                                                 "deviations)" for s, r in fit.misfits.items())
              + "; no parameter is reported as identified (docs/identify.md)", file=sys.stderr)
        return EXIT_CHECK_FAILED
    return EXIT_OK


def _print_identification(fit) -> None:
    if hasattr(fit, "estimates"):
        for e in fit.estimates:
            text = (f"{e.value:12.6g} ± {e.standard_error:.3g} {e.unit}" if e.identified
                    else f"{e.value:12.6g} {e.unit}  NOT identified: {e.reason}")
            print(f"  {e.name:<24} {text}")
        for d in fit.directions:
            print(f"  unidentified ({d.kind}): {d.text()}")
        print("  residual RMS: " + ", ".join(f"{s} {v:.3g}" for s, v in fit.residual_rms.items()))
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
    from fuzzimp.design.codegen import generate_controller
    from fuzzimp.design.optimisation.space import apply_design
    from fuzzimp.reports.exports import write_controller

    spec = load_spec(args.spec, args.overrides)
    if args.design:  # only a design the optimiser declared feasible goes to the robot
        from fuzzimp.reports.design_file import read_design

        spec = apply_design(spec, read_design(args.design, require_feasible=True)["parameters"])
    gen = generate_controller(spec)
    write_controller(args.out, gen)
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
    p = sub.add_parser("certificate", help="re-check a verdict's Lyapunov certificate with numpy alone")
    cert_sub = p.add_subparsers(dest="certificate_command", required=True, metavar="ACTION")
    q = cert_sub.add_parser("check", help="re-verify every inequality of verdict.json's LMI certificates (points and range cells) "
                                          "(exit 0 all hold, 1 one fails, 2 unreadable)")
    q.add_argument("run_dir", metavar="RUN_DIR", help="run folder holding verdict.json (fimp verify or signoff)")
    _add_trust_arg(q)
    q.set_defaults(run=_cmd_certificate_check)


def _add_verify_parser(sub) -> None:
    p = sub.add_parser("verify", help="verify the spec's controller: eq. 22, exact stability, sweeps, LMI, "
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
    p = sub.add_parser("keygen", help="write a new Ed25519 signing key (KEYFILE, private) and KEYFILE.pub "
                                      "for --sign and --trust")
    p.add_argument("keyfile", metavar="KEYFILE", help="where the private key goes (never overwritten)")
    p.add_argument("--comment", help="the comment on the public key line (default: fimp user@host date)")
    p.set_defaults(run=_cmd_keygen)


def _add_design_parser(sub) -> None:
    p = sub.add_parser("design", help="optimise the [design] variables against [goals] over the stiffness range")
    _add_spec_args(p)
    p.add_argument("--out", default="runs/design", metavar="DIR", help="output folder (default: runs/design)")
    p.add_argument("--quick", action="store_true", help="one round, one start, at most 3 stiffness samples")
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


def _add_identify_parser(sub) -> None:
    p = sub.add_parser("identify", help="estimate motor parameters (free-space log) or K_e (contact log) from a CSV; "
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fimp", description="Design, verify and sign off fuzzy impedance controllers for robot-arm axes.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("model", help="print the plant transfer functions (JSON)")
    _add_spec_args(p)
    p.set_defaults(run=_cmd_model)

    p = sub.add_parser("simulate", help="simulate the spec's scenario; write timeseries, metrics, plots")
    _add_spec_args(p)
    p.add_argument("--out", default="runs/simulate", metavar="DIR", help="output folder (default: runs/simulate)")
    _add_limit_arg(p)
    p.set_defaults(run=_cmd_simulate)

    _add_verify_parser(sub)
    _add_design_parser(sub)

    p = sub.add_parser("fis", help="MATLAB .fis files: export the spec's FIS, evaluate a file, show one")
    fis_sub = p.add_subparsers(dest="fis_command", required=True, metavar="ACTION")
    q = fis_sub.add_parser("export", help="write the spec's damping FIS (physical units) as a .fis file")
    _add_spec_args(q)
    q.add_argument("output", metavar="OUT.fis")
    q.set_defaults(run=_cmd_fis_export)
    q = fis_sub.add_parser("eval", help="evaluate a .fis file on the rows of a CSV (header = input names)",
                           description=FIS_EVAL_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("fis", metavar="FILE.fis")
    q.add_argument("--csv", required=True, metavar="IN.csv", help="input rows; the header names the FIS inputs")
    q.add_argument("--no-header", action="store_true", help="the CSV has no header: columns in the FIS's input order")
    q.add_argument("--mode", choices=("matlab", "exact"), default="matlab",
                   help="matlab (default): evalfis, 101-point output grid; exact: converged centroid")
    q.add_argument("--out", metavar="OUT.csv", help="write the results here instead of stdout")
    q.set_defaults(run=_cmd_fis_eval)
    q = fis_sub.add_parser("show", help="summary of a .fis file; with --out, membership and surface plots")
    q.add_argument("fis", metavar="FILE.fis")
    q.add_argument("--out", metavar="DIR", help="write memberships.png and surface.png here")
    q.set_defaults(run=_cmd_fis_show)

    _add_identify_parser(sub)
    p = sub.add_parser("export", help="generate the C99 controller (fimp_controller.h/.c + CasADi core)")
    _add_spec_args(p)
    p.add_argument("--design", metavar="FILE", help="export this design.json's parameters (a feasible design only)")
    p.add_argument("--out", default="runs/c", metavar="DIR", help="output folder (default: runs/c)")
    p.set_defaults(run=_cmd_export)

    p = sub.add_parser("report", help="render report.html and report.pdf of a run folder (never recomputes)")
    p.add_argument("--run", dest="run_dir", required=True, metavar="DIR",
                   help="run folder holding verdict.json and traces.npz")
    _add_trust_arg(p)
    p.set_defaults(run=_cmd_report)

    _add_certificate_parser(sub)
    _add_keygen_parser(sub)
    p = sub.add_parser("signoff", help="the main job: design, verify and write the sign-off report")
    _add_spec_args(p)
    p.add_argument("--out", default="runs/signoff", metavar="DIR", help="output folder (default: runs/signoff)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--design", metavar="FILE", help="sign off this design.json (or a folder holding one) "
                                                        "instead of optimising")
    group.add_argument("--no-design", action="store_true",
                       help="skip the design stage: verify the spec's own parameters")
    p.add_argument("--quick", action="store_true", help="quick design stage (as design --quick)")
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
    try:
        with interrupts.installed():
            return _run(args)
    except KeyboardInterrupt as exc:
        return _interrupted(exc)
    except SystemError as exc:  # an interrupt inside a C extension's call comes back as this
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
    except (SpecError, FisFormatError, RunFolderError, CostLimitError) as exc:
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
