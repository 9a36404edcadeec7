"""Command-line interface: ``fimp`` (or ``python cli.py``).

The only place that parses arguments, reads spec files, prints and chooses exit codes:
0 success / all checks pass, 1 a check failed, 2 bad input or a run that could not complete.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

EXIT_OK, EXIT_CHECK_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _default_spec_text() -> str:
    return resources.files("specs").joinpath("default.toml").read_text()


def load_spec(path: str | None, overrides: Sequence[str]):
    """Read a spec file (or the embedded default), apply ``--set`` overrides, validate."""
    from design.errors import SpecError
    from design.spec import apply_overrides, spec_from_mapping

    if path is None:
        text, name = _default_spec_text(), "specs/default.toml (embedded)"
    else:
        try:
            text, name = Path(path).read_text(), path
        except OSError as exc:
            raise SpecError("--spec", path, "a readable TOML file", exc.strerror or str(exc)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError("--spec", name, "valid TOML", str(exc)) from None
    return spec_from_mapping(apply_overrides(data, overrides))


def _add_spec_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spec", metavar="FILE", help="TOML spec (default: the embedded specs/default.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override one spec value, TOML syntax (repeatable)")


def _cmd_model(args: argparse.Namespace) -> int:
    from design.plant import transfer_functions

    spec = load_spec(args.spec, args.overrides)
    model = transfer_functions(spec)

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


def _cmd_simulate(args: argparse.Namespace) -> int:
    from design.metrics import force_metrics
    from design.simulate import simulate
    from design.spec import spec_hash, spec_to_mapping
    from reports.rundir import staged_run_dir
    from reports.simulation import plot_response, write_metrics, write_timeseries

    spec = load_spec(args.spec, args.overrides)
    response = simulate(spec)
    metrics = force_metrics(response)
    with staged_run_dir(args.out) as stage:
        write_timeseries(stage / "timeseries.csv", response, spec.transmission.screw_lead)
        write_metrics(stage / "metrics.json", metrics, {"spec_hash": spec_hash(spec), "spec": spec_to_mapping(spec)})
        plot_response(stage, response)
    m = metrics
    print(f"{spec.scenario.kind}, K_e = {m.env_stiffness:g} N m/rad, T_d = {m.target_torque:g} N m")
    for label, value, unit in (
        ("contact at", m.contact_time, "s"), ("peak torque", m.peak_torque, "N m"),
        ("impact peak", m.impact_peak, "N m"), ("overshoot", m.overshoot_pct, "%"),
        ("settling time", m.settling_time, "s"), ("steady-state error", m.steady_state_error, "N m"),
        ("IAE", m.iae, "N m s"),
    ):
        print(f"  {label:<20} {value:12.6g} {unit}")
    print(f"wrote {args.out}/timeseries.csv, metrics.json, position.png, speed.png, torque.png")
    return EXIT_OK


def _progress(text: str) -> None:
    print(f"  ... {text}", file=sys.stderr, flush=True)


def _print_verdict(verdict) -> None:
    print(f"{'check':<28} {'result':<6} {'value':>12} {'':2} {'limit':>10} {'unit':<12} worst case")
    for c in verdict.ordered():
        print(f"{c.name:<28} {'PASS' if c.passed else 'FAIL':<6} {c.value_text:>12} {c.comparison:2} "
              f"{c.limit:>10.6g} {c.unit:<12} {c.worst_case}")
    for c in verdict.ordered():
        if not c.passed:
            print(f"  FAIL {c.name}: {c.reason}")
    print("VERDICT:", "PASS" if verdict.passed else "FAIL")


def _git_commit() -> str:
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def _package_versions() -> dict[str, str]:
    from importlib import metadata

    versions = {}
    for name in ("casadi", "cvxpy", "clarabel", "control", "numpy", "scipy", "matplotlib"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def _run_verification(spec, design: dict | None = None):
    from reports.verdict_files import write_junit, write_traces, write_verdict
    from verify import verify

    run = verify(spec, progress=_progress, design=design)
    extra = {"git_commit": _git_commit(), "packages": _package_versions(), "python": sys.version.split()[0]}
    return run, extra, (write_verdict, write_junit, write_traces)


def _read_design_record(design_path: str) -> dict:
    """A design.json (or design.infeasible.json) record, schema-validated by read_design."""
    from reports.design_file import read_design

    return read_design(design_path, require_feasible=False)


def _with_record(spec, record: dict | None):
    """The spec with a design record's parameters applied."""
    if record is None:
        return spec
    from design.problem import apply_design

    return apply_design(spec, record["parameters"])


def _design_and_postcheck(spec, warm=None):
    """optimise() plus the verification's linear checks the NLP does not constrain: the exact
    sampled-loop stability (decay rate) and the inner-loop gain and phase margins. A design
    either rejects is reported infeasible, with the failed check named in ``violated``."""
    import dataclasses

    from design.optimise import optimise
    from verify.checks import check_eq22, check_exact_stability, check_inner_margins, stiffness_grid

    result = optimise(spec, progress=_progress, warm_start=warm)
    grid = stiffness_grid(result.spec)
    spectral, _ = check_exact_stability(result.spec, grid, check_eq22(result.spec, grid))
    margins, _ = check_inner_margins(result.spec)
    failed = (["exact_stability"] if not spectral.passed else []) + [c.name for c in margins if not c.passed]
    if failed:
        result = dataclasses.replace(result, feasible=False, violated=tuple(result.violated) + tuple(failed))
    return result, [spectral, *margins]


def _print_design(result, spec, postchecks) -> None:
    """Closing table: achieved worst case vs goal, with the spec's own parameters beside it."""
    from design.objective import evaluate_scenarios

    seed = {r.scenario.label: r for r in evaluate_scenarios(spec, result.samples)}
    print(f"{'goal':<22} {'worst achieved':>15} {'limit':>10} {'margin':>8} {'seed params':>12}")
    for goal in result.worst_case.goals:
        seed_worst = max(seed[label].goal(goal.goal).value for label in seed)
        print(f"{goal.goal:<22} {max(r.goal(goal.goal).value for r in result.goals):>15.6g} "
              f"{goal.limit:>10.6g} {min(r.goal(goal.goal).margin for r in result.goals):>8.3f} {seed_worst:>12.6g}")
    for name, value in result.parameters.items():
        print(f"  {name:<24} {value:.6g}")
    st = result.stats
    post = ", ".join(f"{c.name} {'passed' if c.passed else 'FAILED'}" for c in postchecks)
    print(f"solver {st.solver}: {st.status}, {st.iterations} iterations, {st.rounds} round(s), "
          f"{st.wall_time:.1f} s; post-checks: {post}")


def _quick(spec, quick: bool):
    """``--quick``: one worst-case round, one start, at most 3 stiffness samples."""
    if not quick:
        return spec
    import dataclasses

    return dataclasses.replace(spec, design=dataclasses.replace(
        spec.design, max_rounds=1, multistart=1, stiffness_samples=min(3, spec.design.stiffness_samples)))


def _cmd_design(args: argparse.Namespace) -> int:
    from reports.design_file import write_design

    spec = _quick(load_spec(args.spec, args.overrides), args.quick)
    warm = _read_design_record(args.warm_start)["parameters"] if args.warm_start else None
    result, postchecks = _design_and_postcheck(spec, warm)
    path = write_design(args.out, result, spec)
    _print_design(result, spec, postchecks)
    if not result.feasible:
        print(f"INFEASIBLE: violated {', '.join(result.violated)}; wrote {path} (not a design.json)")
        return EXIT_CHECK_FAILED
    print(f"wrote {path}")
    return EXIT_OK


def _cmd_verify(args: argparse.Namespace) -> int:
    from reports.rundir import staged_run_dir

    record = _read_design_record(args.design) if args.design else None
    spec = _with_record(load_spec(args.spec, args.overrides), record)
    run, extra, writers = _run_verification(spec, record)
    write_verdict, write_junit, write_traces = writers
    # An earlier run's FIS record or report in this folder would not match this verdict.
    with staged_run_dir(args.out, replaces=("fuzzy.json", "report.html", "report.pdf")) as stage:
        write_verdict(stage, run, extra)
        write_junit(stage, run)
        write_traces(stage, run)
    _print_verdict(run.verdict)
    print(f"wrote {args.out}/verdict.json, junit.xml, traces.npz")
    return EXIT_OK if run.verdict.passed else EXIT_CHECK_FAILED


def _cmd_report(args: argparse.Namespace) -> int:
    from design.errors import RunFolderError
    from reports.report import render_report

    run = Path(args.run_dir)
    if not run.is_dir():
        raise RunFolderError(f"--run {args.run_dir}: not a folder; expected a run folder written by `fimp verify`")
    html, pdf = render_report(run)
    print(f"wrote {html} and {pdf}")
    return EXIT_OK


SIGNOFF_FILES = ("design.json", "design.infeasible.json", "verdict.json", "junit.xml", "traces.npz",
                 "fuzzy.json", "report.html", "report.pdf")


def _cmd_signoff(args: argparse.Namespace) -> int:
    import shutil

    from reports.design_file import write_design
    from reports.report import render_report
    from reports.rundir import staged_run_dir

    spec = load_spec(args.spec, args.overrides)
    stages = 2 if args.no_design else 3
    with staged_run_dir(args.out, replaces=SIGNOFF_FILES) as stage:
        record = None
        if args.no_design:
            pass
        elif args.design:
            _progress(f"stage 1/3: design from {args.design} (no optimisation)")
            record = _read_design_record(args.design)
            name = "design.json" if record["feasible"] else "design.infeasible.json"
            shutil.copyfile(args.design, stage / name)
        else:
            _progress("stage 1/3: design optimisation")
            problem = _quick(spec, args.quick)
            result, postchecks = _design_and_postcheck(problem)
            path = write_design(stage, result, problem)
            _print_design(result, spec, postchecks)
            record = _read_design_record(path)
            if not result.feasible:
                print(f"design INFEASIBLE (violated {', '.join(result.violated)}): verifying it anyway "
                      "for the report; it cannot be signed off")
        _progress(f"stage {stages - 1}/{stages}: verification")
        run, extra, (write_verdict, write_junit, write_traces) = _run_verification(_with_record(spec, record), record)
        _progress(f"stage {stages}/{stages}: sign-off report (HTML, PDF)")
        write_verdict(stage, run, extra)
        write_junit(stage, run)
        write_traces(stage, run)
        render_report(stage)
    _print_verdict(run.verdict)
    banner = "SIGNED OFF" if run.verdict.passed else "NOT SIGNED OFF"
    print(f"{banner}: {args.out}/report.html, report.pdf, verdict.json, junit.xml"
          + ("" if record is None else ", design" + ("" if record["feasible"] else ".infeasible") + ".json"))
    return EXIT_OK if run.verdict.passed else EXIT_CHECK_FAILED


def _read_fis_file(path: str):
    from design.errors import FisFormatError
    from design.fuzzy import parse_fis

    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise FisFormatError(f"cannot read the file: {getattr(exc, 'strerror', None) or exc}", path=path) from None
    return parse_fis(text, path=path)


def _cmd_fis_export(args: argparse.Namespace) -> int:
    from design.damping import physical_fis
    from design.fuzzy import write_fis

    spec = load_spec(args.spec, args.overrides)
    text = write_fis(physical_fis(spec.fuzzy))
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.partial")
    tmp.write_text(text)
    tmp.replace(out)
    print(f"wrote {out} (E [N m], EC [N m/s] -> damping adjustment [N m s/rad])")
    return EXIT_OK


def _read_csv(path: str, expected: list[str]):
    import csv

    import numpy as np

    from design.errors import SpecError

    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise SpecError("--csv", path, "a readable CSV file", exc.strerror or str(exc)) from None
    if not rows:
        raise SpecError("--csv", path, f"a header row with the FIS inputs {expected}")
    header = [h.strip() for h in rows[0]]
    if len(header) != len(expected):
        raise SpecError("--csv header", header, f"{len(expected)} columns, one per FIS input in order: {expected}")
    data = []
    for k, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            values = [float(v) for v in row]
        except ValueError:
            raise SpecError(f"--csv line {k}", row, "numbers") from None
        if len(values) != len(expected) or not all(np.isfinite(values)):
            raise SpecError(f"--csv line {k}", row, f"{len(expected)} finite numbers")
        data.append(values)
    return np.array(data, dtype=float).reshape(-1, len(expected))


def _cmd_fis_eval(args: argparse.Namespace) -> int:
    from design.fuzzy import evaluate

    fis = _read_fis_file(args.fis)
    x = _read_csv(args.csv, [v.name for v in fis.inputs])
    y = evaluate(fis, x, mode=args.mode) if len(x) else x[:, :0]
    print(",".join(v.name for v in fis.outputs))
    for row in y:
        print(",".join(repr(float(v)) for v in row))
    return EXIT_OK


def _cmd_fis_show(args: argparse.Namespace) -> int:
    from reports.fis_plots import plot_memberships, plot_surface, summary_text
    from reports.rundir import staged_run_dir

    fis = _read_fis_file(args.fis)
    print(summary_text(fis))
    if args.out:
        with staged_run_dir(args.out) as stage:
            plot_memberships(stage, fis)
            plot_surface(stage, fis)
        print(f"wrote {args.out}/memberships.png" + (", surface.png" if len(fis.inputs) == 2 else ""))
    return EXIT_OK


def _cmd_export(args: argparse.Namespace) -> int:
    from design.codegen import generate_controller
    from reports.rundir import staged_run_dir

    spec = load_spec(args.spec, args.overrides)
    if args.design:  # only a design the optimiser declared feasible goes to the robot
        from reports.design_file import read_design

        spec = _with_record(spec, read_design(args.design, require_feasible=True))
    gen = generate_controller(spec)
    with staged_run_dir(args.out) as stage:
        for name, text in gen.files.items():
            (stage / name).write_text(text)
    source = f"design {args.design}" if args.design else "the spec's own parameters"
    print(f"wrote {', '.join(gen.files)} to {args.out} ({source}; damping law {gen.law}, "
          f"T_s = {gen.sample_time:g} s, spec hash {gen.spec_hash[:12]})")
    print(f"build: cc -std=c99 -O2 -c {args.out}/fimp_core.c {args.out}/fimp_controller.c; link with -lm")
    return EXIT_OK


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
    p.set_defaults(run=_cmd_simulate)

    p = sub.add_parser("verify", help="verify the spec's controller: eq. 22, exact stability, sweeps, LMI, "
                                      "Monte Carlo, margins; write verdict.json and junit.xml")
    _add_spec_args(p)
    p.add_argument("--out", default="runs/verify", metavar="DIR", help="output folder (default: runs/verify)")
    p.add_argument("--design", metavar="FILE", help="verify the parameters of a design.json instead of the spec's")
    p.set_defaults(run=_cmd_verify)

    p = sub.add_parser("design", help="optimise the [design] variables against [goals] over the stiffness range")
    _add_spec_args(p)
    p.add_argument("--out", default="runs/design", metavar="DIR", help="output folder (default: runs/design)")
    p.add_argument("--quick", action="store_true", help="one round, one start, at most 3 stiffness samples")
    p.add_argument("--warm-start", metavar="FILE", help="start from an earlier design.json")
    p.set_defaults(run=_cmd_design)

    p = sub.add_parser("fis", help="MATLAB .fis files: export the spec's FIS, evaluate a file, show one")
    fis_sub = p.add_subparsers(dest="fis_command", required=True, metavar="ACTION")
    q = fis_sub.add_parser("export", help="write the spec's damping FIS (physical units) as a .fis file")
    _add_spec_args(q)
    q.add_argument("output", metavar="OUT.fis")
    q.set_defaults(run=_cmd_fis_export)
    q = fis_sub.add_parser("eval", help="evaluate a .fis file on the rows of a CSV (header = input names)")
    q.add_argument("fis", metavar="FILE.fis")
    q.add_argument("--csv", required=True, metavar="IN.csv")
    q.add_argument("--mode", choices=("matlab", "exact"), default="matlab",
                   help="matlab: evalfis (101-point output grid); exact: converged centroid")
    q.set_defaults(run=_cmd_fis_eval)
    q = fis_sub.add_parser("show", help="summary of a .fis file; with --out, membership and surface plots")
    q.add_argument("fis", metavar="FILE.fis")
    q.add_argument("--out", metavar="DIR")
    q.set_defaults(run=_cmd_fis_show)

    p = sub.add_parser("export", help="generate the C99 controller (fimp_controller.h/.c + CasADi core)")
    _add_spec_args(p)
    p.add_argument("--design", metavar="FILE", help="export this design.json's parameters (a feasible design only)")
    p.add_argument("--out", default="runs/c", metavar="DIR", help="output folder (default: runs/c)")
    p.set_defaults(run=_cmd_export)

    p = sub.add_parser("report", help="render report.html and report.pdf of a run folder (never recomputes)")
    p.add_argument("--run", dest="run_dir", required=True, metavar="DIR",
                   help="run folder holding verdict.json and traces.npz")
    p.set_defaults(run=_cmd_report)

    p = sub.add_parser("signoff", help="the main job: design, verify and write the sign-off report")
    _add_spec_args(p)
    p.add_argument("--out", default="runs/signoff", metavar="DIR", help="output folder (default: runs/signoff)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--design", metavar="FILE", help="sign off this design.json instead of optimising")
    group.add_argument("--no-design", action="store_true",
                       help="skip the design stage: verify the spec's own parameters")
    p.add_argument("--quick", action="store_true", help="quick design stage (as design --quick)")
    p.set_defaults(run=_cmd_signoff)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code instead of exiting (tests call it in-process)."""
    from design.errors import FisFormatError, RunFolderError, SolverFailure, SpecError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed its message
        return EXIT_OK if exc.code == 0 else EXIT_BAD_INPUT
    try:
        return args.run(args)
    except (SpecError, FisFormatError, RunFolderError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SolverFailure as exc:
        print(f"error: run could not complete: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
