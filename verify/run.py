"""``verify(spec) -> VerificationRun``: every check of the verification, with provenance."""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fuzzimp.version import __version__ as TOOL_VERSION
from fuzzimp.design.display import describe, shorten, table_html
from fuzzimp.design.model.damping import fuzzy_record
from fuzzimp.design.model.loop import OUTPUT_NAMES, loop_structure
from fuzzimp.design.optimisation.optimise import Design, PostCheck
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.requirements import GOALS, eq22_required, stiffness_grid
from fuzzimp.design.spec import Spec, spec_hash, spec_to_mapping
from fuzzimp.verify.checks import (
    MONTE_CARLO_CHUNK,
    charge_draws,
    check_design_record,
    check_eq22,
    check_exact_stability,
    check_inner_margins,
    check_lmi,
    check_monte_carlo,
    check_range_certificate,
    check_response_sweep,
    check_worst_case_search,
    search_corners,
)
from fuzzimp.verify.audit import audit_verdict
from fuzzimp.design.optimisation.adversarial import MAX_ROLLOUTS
from fuzzimp.verify.verdict import Verdict
from fuzzimp.limits import charge, require_samples, spent
from fuzzimp.executor import Background, executor_for
from fuzzimp.design.simulation.native import batch_threads

__all__ = ["VerificationRun", "certify_design", "verify", "TOOL_VERSION"]



@dataclass(frozen=True, slots=True, repr=False)
class VerificationRun:
    """A verdict plus the time responses behind the sweep checks (for the report's plots).

    Its repr is the verdict's summary and what the traces hold; its notebook table adds the
    verdict's check table.
    """

    verdict: Verdict
    traces: dict[str, Any] = field(default_factory=dict)
    fuzzy: dict[str, Any] | None = None  # design.model.damping.fuzzy_record of the verified spec

    def summary(self) -> tuple[tuple[str, str], ...]:
        """(label, text) pairs: the verdict's summary, each trace by shape, the fuzzy record, how to plot."""
        failing = ", ".join(c.name for c in self.verdict.checks if not c.passed)
        traces = tuple((f"traces[{name!r}]", describe(value)) for name, value in self.traces.items())
        return (("verdict", self.verdict.summary() + (f" ({shorten(failing, 300)})" if failing else "")),
                *traces, ("fuzzy record", "none" if self.fuzzy is None else describe(self.fuzzy)),
                ("plot", "fuzzimp.reports.notebook.plot_sweep(run), plot_worst_cases(run)"))

    def __repr__(self) -> str:
        return "VerificationRun(" + ";\n  ".join(f"{label}: {text}" for label, text in self.summary()) + ")"

    def _repr_html_(self) -> str:
        return table_html(self.summary(), caption="VerificationRun") + self.verdict._repr_html_()


def _forecast(spec: Spec, grid) -> float:
    """The sweeps' and Monte Carlo's rollouts, checked against the run's limits before any stage."""
    # the worst-case search: its rollouts with sensitivities, then every start and end point judged
    search = len(GOALS) * spec.verify.search_starts * (MAX_ROLLOUTS + 2)
    if spec.verify.search_starts:  # its starts: the box's vertices across the range, simulated once
        search += len(search_corners(spec))
    runs = grid.size * (2 if spec.fuzzy.enabled else 1) + spec.verify.monte_carlo_samples + search
    substeps = loop_structure(spec, max_env_stiffness=float(max(grid.max(), spec.environment.stiffness))).substeps
    samples = require_samples(spec.scenario.duration, spec.controller.sample_time)
    charge_draws(spec.verify.monte_carlo_samples)
    largest = max(grid.size, min(spec.verify.monte_carlo_samples, MONTE_CARLO_CHUNK))  # the Monte Carlo in chunks
    charge(runs=largest, total_runs=runs, samples=samples, substeps=substeps, outputs=len(OUTPUT_NAMES), spend=False)
    return float(runs) * samples * substeps


def _remaining(plan: float, before: float, started: float) -> str:
    """" (40 % of the planned rollouts done, about 12 s left)", from the rate so far; "" before any."""
    done = spent() - before
    if not 0 < done < plan:
        return ""
    left = (time.perf_counter() - started) * (plan - done) / done
    return f" ({done / plan:.0%} of the planned rollouts done, about {left:.0f} s left)"


def verify(spec: Spec, *, progress=None, design: dict | None = None) -> VerificationRun:
    """Run every check on the spec's controller (with a design record's parameters applied).

    Parameters
    ----------
    spec : Spec
        The axis, controller, goals and verification settings.
    progress : callable, optional
        Receives a short text before each stage (the CLI prints it; verify itself never prints).
    design : dict, optional
        A ``design.json`` record (:func:`fuzzimp.reports.design_file.read_design`): its
        parameters are applied to ``spec`` first, and the ``design_feasible`` check is added,
        which fails for a design the optimiser reported infeasible or that is not this spec's.

    Returns
    -------
    VerificationRun
        ``.verdict`` (every check, ``.passed``), ``.traces`` for the report's plots, ``.fuzzy``.

    Raises
    ------
    CostLimitError
        Before any stage, when the sweeps and Monte Carlo would exceed the run's limits of work,
        memory or substeps (:mod:`fuzzimp.limits`).

    Examples
    --------
    >>> from fuzzimp.specs import load_spec
    >>> spec = load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2"])
    >>> verdict = verify(spec).verdict
    >>> verdict.passed, [c.name for c in verdict.checks if not c.passed]  # the seed's parameters
    (False, ['eq22_stability_bound', 'sweep_max_overshoot_pct', 'sweep_peak_torque', 'monte_carlo', 'search_max_overshoot_pct', 'search_peak_torque'])
    """
    if design is not None:
        spec = apply_design(spec, design["parameters"])
    say = progress or (lambda _text: None)
    timings: dict[str, float] = {}
    grid = stiffness_grid(spec, spec.verify.grid_points)
    plan, before, started = _forecast(spec, grid), spent(), time.perf_counter()

    def timed(name, fn, *args):
        say(name + _remaining(plan, before, started))
        t0 = time.perf_counter()
        out = fn(*args)
        timings[name] = time.perf_counter() - t0
        return out

    eq22 = timed("eq. 22 bound", check_eq22, spec, grid)
    exact = timed("exact sampled-loop stability", check_exact_stability, spec, grid, eq22)
    sweep, traces = timed("nonlinear response sweep", check_response_sweep, spec, grid, say)
    # The range certificate (one core): in a second process while the LMI, Monte Carlo, search and
    # inner-loop margins run here, when the command may use more than one core (and not beside a
    # Dask client's threads: a fork copies their locks mid-use). The certificate is the longer
    # of the two paths, so the margins (python-control, on the whole stiffness grid) run here.
    range_started = time.perf_counter()
    beside = batch_threads(spec.compute.threads) > 1 and not executor_for(spec.compute).remote
    with tempfile.TemporaryDirectory(prefix="fimp-progress-") as folder:
        relay = _Relay(Path(folder) / "progress", say)  # the range certificate's progress, from either process
        with Background(_second_process_checks, spec, relay, fork=beside) as second:
            lmi = timed("LMI certificate", check_lmi, spec)
            monte = timed("Monte Carlo", check_monte_carlo, spec, say)
            search = timed("worst-case search", check_worst_case_search, spec, sweep, monte, say)
            margins, margin_data = timed("inner-loop margins", check_inner_margins, spec)
            say("LMI over the whole stiffness range" + _remaining(plan, before, started))
            cells = second.result(relay.poll, WAIT_POLL)
    _remember_range_check(spec, cells)
    # overlapping the four before
    timings["LMI over the whole stiffness range"] = time.perf_counter() - range_started
    # eq. 22 as a check, or (design.stability = "exact") as information in the exact check's evidence
    checks = ((eq22,) if eq22_required(spec) else ()) + (*exact, *sweep, lmi, cells, monte, *search, *margins)
    if design is not None:
        checks = (check_design_record(spec, design), *checks)
    provenance = {
        "tool": "fuzzimp", "tool_version": TOOL_VERSION, "spec_hash": spec_hash(spec),
        "spec": spec_to_mapping(spec), "design_verified": design is not None,
        "grid_points": int(grid.size), "timings_s": timings,
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    verdict = Verdict(checks=checks, provenance=provenance)
    problems = audit_verdict(verdict.to_dict())
    if problems:  # the checks and the requirements table disagree: a bug, never a verdict
        raise RuntimeError("verification produced an inconsistent verdict: " + "; ".join(problems))
    traces = {**traces, "grid": grid, "margins": margin_data}
    fuzzy = timed("fuzzy controller record", fuzzy_record, spec.fuzzy) if spec.fuzzy.enabled else None
    return VerificationRun(verdict, traces, fuzzy)


# The range certificates this process has made, by what they depend on (the loop, its ranges
# and box: verify.range_certificate.certificate_key), so a second verify of the same loop with
# another grid, Monte Carlo or scenario does not repeat it; filled in this process (the second
# process's answer is brought back), a few kept.
_RANGE_CHECKS: dict[str, Any] = {}
_RANGE_CHECKS_KEPT = 8


def _second_process_checks(spec: Spec, progress=None):
    """The check the second process runs: the range certificate (remembered for the same spec)."""
    from fuzzimp.verify.range_certificate import certificate_key

    return _RANGE_CHECKS.get(certificate_key(spec)) or check_range_certificate(spec, progress)


WAIT_POLL = 1.0  # seconds between looks at the second process's progress while waiting for it


class _Relay:
    """The range certificate's progress texts, from the second process to this one's ``say``.

    In the forked process (what it was made in is another process) a text is written to a small
    file, which :meth:`poll` (this process, waiting for the result) reads and says when it is new;
    where the checks run here (one core, no fork) the text is said at once. Only the file's path
    and this process's id travel to the child (``say`` may be a closure of the CLI)."""

    def __init__(self, path: Path, say) -> None:
        self.path, self.say, self.pid, self.last = path, say, os.getpid(), ""

    def __getstate__(self) -> dict:
        return {"path": self.path, "pid": self.pid}

    def __setstate__(self, state: dict) -> None:
        self.path, self.pid, self.say, self.last = state["path"], state["pid"], None, ""

    def __call__(self, text: str) -> None:
        if os.getpid() == self.pid and self.say is not None:
            self.say(text)
            return
        part = self.path.with_suffix(".part")
        try:  # (a progress text that cannot be written is not said; it never stops the certificate)
            part.write_text(text, encoding="utf-8")
            os.replace(part, self.path)  # read whole or not at all
        except OSError:
            pass

    def poll(self) -> None:
        try:
            text = self.path.read_text(encoding="utf-8")
        except OSError:
            return
        if text and text != self.last:
            self.last = text
            self.say(text)


def _remember_range_check(spec: Spec, check) -> None:
    from fuzzimp.verify.range_certificate import certificate_key

    _RANGE_CHECKS[certificate_key(spec)] = check
    while len(_RANGE_CHECKS) > _RANGE_CHECKS_KEPT:
        del _RANGE_CHECKS[next(iter(_RANGE_CHECKS))]


def certify_design(design: Design) -> Design:
    """The design with the LMI certificates among its post-checks when ``design.stability =
    "exact"``: eq. (22) no longer stands behind its stability, the NLP's decay rows hold on the
    stiffness grid at frozen dampings, and the certificates cover each stiffness's whole damping
    range (a fuzzy law switching B every sample) at the LMI's points and over the whole stiffness
    range (``lmi_range_certificate``). A failing certificate makes the design infeasible, named in
    ``violated``. Other designs come back unchanged (their verification checks them)."""
    if eq22_required(design.spec):
        return design
    from fuzzimp.verify.range_certificate import certificate_key

    cells = _RANGE_CHECKS.get(certificate_key(design.spec)) or check_range_certificate(design.spec)
    _remember_range_check(design.spec, cells)  # the verification of this design (signoff's next stage) reuses it
    for check in (check_lmi(design.spec), cells):
        # a stiffness without a certificate fails the post-check whatever the others' values
        post = PostCheck(check.name, check.value if check.passed else math.inf, check.limit, check.comparison,
                         check.worst_case if check.passed else check.reason)
        design = dataclasses.replace(design, postchecks=(*design.postchecks, post),
                                     feasible=design.feasible and post.passed,
                                     violated=design.violated + (() if post.passed else (check.name,)))
    return design
