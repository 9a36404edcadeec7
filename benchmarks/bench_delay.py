"""What delay each shipped design and example tolerates, and what designing with the real delay buys.

For each shipped design (specs/*.design.json on its spec) and each example axis (its own
parameters):

1. the delay margin as ``fimp verify`` computes it (``delay_margin``: every command delay from 0
   up, at the verification's grid and fixed damping ends, nominal plant; sampled), and the first
   unstable delay with its witness;
2. the proof: the range certificate over the whole stiffness range and, where the spec's
   ``verify.box_certificate`` says so (all but the direct-drive example, whose box has an
   unstable corner), the tolerance box, at every delay from 0 to min(largest sampled, 10) (10 is
   the loop's longest line), in order, each in a child process stopped after ``--cap`` seconds,
   until a delay is not proved or ``--budget`` seconds are spent on the axis (the proof's cost
   grows with the line: a state per sample): the largest delay with every delay up to it proved
   is the table's "proved" column, and where it stopped, and why, is recorded (each proof's
   cells, solves and time are);
3. designing with the delay (``--design-only``, or last in a run without ``--axes`` and
   ``--no-design``): the default spec designed with ``controller.delay_samples = 3`` against the
   shipped default design (made without delay), both verified with 3 samples.

Run: ``.venv/bin/python benchmarks/bench_delay.py --no-design`` -> ``benchmarks/results/delay.json``
(about 25 minutes on a quiet 2-core machine; ``--quick`` proves only the own delay, 3 and the
largest), and ``--design-only`` -> ``benchmarks/results/delay_design.json`` (about 3 minutes).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.optimisation.space import apply_design  # noqa: E402
from fuzzimp.design.requirements import damping_extremes, stiffness_grid  # noqa: E402
from fuzzimp.design.spec_sections import DELAY_SCAN_SAMPLES, MAX_DELAY_SAMPLES  # noqa: E402
from fuzzimp.design.model.linear import delay_tolerance  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402
from fuzzimp.verify.stability_checks import check_range_certificate  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "delay.json"
FIMP = [sys.executable, "-m", "fuzzimp.cli"]
SHIPPED = (("default.toml", "default.design.json"), ("fuzzy.toml", "fuzzy.design.json"),
           ("fuzzy_widths.toml", "fuzzy_widths.design.json"))
EXAMPLES = ("harmonic_drive.toml", "direct_drive.toml")


def _with_delay(spec, d: int):
    """The spec with ``d`` samples of command delay; its own ``verify.box_certificate`` (the direct-drive
    example's box has an unstable corner: it proves the nominal plant, as its verification does)."""
    return dataclasses.replace(spec, controller=dataclasses.replace(spec.controller, delay_samples=d))


def _proof(spec, d: int, cap: float) -> dict:
    """The range certificate with ``d`` samples of delay, in a child process stopped after ``cap``
    seconds (a proof near the loop's limits can refine for much longer): its result, or that it
    did not finish."""
    import multiprocessing

    def run(queue):
        check = check_range_certificate(_with_delay(spec, d))
        e = check.evidence
        queue.put({"passed": check.passed, "uncertified_share": check.value, "cells": len(e.get("cells", [])),
                   "solves": e.get("solves"), "worst_case": check.worst_case})

    t0 = time.perf_counter()
    queue = multiprocessing.get_context("fork").Queue()
    child = multiprocessing.get_context("fork").Process(target=run, args=(queue,))
    child.start()
    child.join(cap)
    if child.is_alive():
        child.kill()
        child.join()
        return {"delay": d, "passed": None, "finished": False, "seconds": time.perf_counter() - t0,
                "worst_case": f"not finished in {cap:g} s"}
    return {"delay": d, "finished": True, "seconds": time.perf_counter() - t0, **queue.get()}


def _axis(label: str, spec, quick: bool, budget: float, cap: float) -> dict:
    grid = stiffness_grid(spec, spec.verify.grid_points)
    largest, first = delay_tolerance(spec, grid, [float(b) for b in damping_extremes(spec)], DELAY_SCAN_SAMPLES)
    top = min(largest, MAX_DELAY_SAMPLES)
    delays = sorted({spec.controller.delay_samples, min(3, top), top}) if quick else list(range(top + 1))
    proofs, proved, spent, stopped = [], -1, 0.0, None
    for d in delays:
        if spent > budget:  # the proof's cost grows with the delay line (a state per sample): stop, and say so
            stopped = d
            break
        proofs.append(_proof(spec, d, cap))
        spent += proofs[-1]["seconds"]
        print(f"{label}: delay {d}: range certificate "
              f"{ {True: 'PASS', False: 'FAIL', None: 'NOT FINISHED'}[proofs[-1]['passed']]} "
              f"({proofs[-1].get('cells', '-')} cells, {proofs[-1]['seconds']:.1f} s)", flush=True)
        if not proofs[-1]["passed"]:
            break  # a delay not proved: the ones after it are not "every delay up to" any more
    if not quick:
        for p in proofs:
            if not p["passed"]:
                break
            proved = p["delay"]
    return {"axis": label, "own_delay": spec.controller.delay_samples, "sample_time": spec.controller.sample_time,
            "over_the_box": spec.verify.box_certificate,
            "largest_sampled": largest, "first_unstable": first, "scanned_up_to": DELAY_SCAN_SAMPLES,
            "proofs": proofs, "largest_proved_every_delay": None if quick else proved,
            "proof_stopped_for_time_at": stopped, "budget_seconds": budget, "cap_seconds": cap}


def _verify(folder: Path, *arguments: str) -> dict:
    subprocess.run([*FIMP, "verify", *arguments, "--out", str(folder)], cwd=ROOT, capture_output=True,
                   text=True)
    verdict = json.loads((folder / "verdict.json").read_text())
    return {"passed": verdict["passed"], "failed": [c["name"] for c in verdict["checks"] if not c["passed"]],
            "checks": {c["name"]: c["value"] for c in verdict["checks"]}}


def _design_with_delay(tmp: Path) -> dict:
    t0 = time.perf_counter()
    # three samples of delay need more IPOPT iterations than the default 300 (round 2 takes about 820)
    proc = subprocess.run([*FIMP, "design", "--set", "controller.delay_samples=3", "--set", "design.max_iterations=1500",
                           "--out", str(tmp / "d3")],
                          cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    out = {"design_exit": proc.returncode, "design_seconds": seconds}
    if (tmp / "d3" / "design.json").exists():
        out["designed_with_delay"] = _verify(tmp / "v-d3", "--design", str(tmp / "d3" / "design.json"),
                                             "--set", "controller.delay_samples=3")
        out["parameters"] = json.loads((tmp / "d3" / "design.json").read_text())["parameters"]
    out["designed_without_delay"] = _verify(tmp / "v-d0", "--design", str(ROOT / "specs" / "default.design.json"),
                                            "--set", "controller.delay_samples=3")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="prove the own delay, 3 and the largest only")
    parser.add_argument("--design-only", action="store_true",
                        help="only the design made with the delay against the one made without (delay_design.json)")
    parser.add_argument("--axes", default="", help="only the axes whose label contains this text")
    parser.add_argument("--out", type=Path, default=RESULTS, help=f"the results file ({RESULTS.name})")
    parser.add_argument("--no-design", action="store_true", help="leave out the design with the delay")
    parser.add_argument("--cap", type=float, default=300.0, help="seconds one proof may take (300)")
    parser.add_argument("--budget", type=float, default=240.0,
                        help="seconds of proofs per axis: no further delay is tried once they are spent (240)")
    args = parser.parse_args()
    if args.design_only:
        with tempfile.TemporaryDirectory() as tmp:
            designed = _design_with_delay(Path(tmp))
        out = RESULTS.with_name("delay_design.json")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"command": "python benchmarks/bench_delay.py --design-only",
                                   "design_with_delay_3": designed}, indent=1, default=float))
        print(f"wrote {out}")
        return
    axes = []
    for toml, design in SHIPPED:
        spec = apply_design(load_spec(ROOT / "specs" / toml),
                            json.loads((ROOT / "specs" / design).read_text())["parameters"])
        if args.axes in design:
            axes.append(_axis(design, spec, args.quick, args.budget, args.cap))
    for toml in EXAMPLES:
        if args.axes not in f"examples/{toml}":
            continue
        axes.append(_axis(f"examples/{toml} (its own parameters)", load_spec(ROOT / "specs" / "examples" / toml),
                          args.quick, args.budget, args.cap))
    designed = None
    if not args.axes and not args.no_design:
        with tempfile.TemporaryDirectory() as tmp:
            designed = _design_with_delay(Path(tmp))
    result = {"command": " ".join(["python benchmarks/bench_delay.py", *sys.argv[1:]]), "budget_seconds": args.budget,
              "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
              "axes": axes, "design_with_delay_3": designed}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, default=float))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
