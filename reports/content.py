"""Build the report :class:`~reports.document.Document` from a run folder's files.

Order: verdict banner with the failing checks and the checks table; traceability
(goal -> checks -> worst case -> margin, then the stability checks); design parameters;
model equations; plots; fuzzy controller; provenance. Pass/fail always comes from
``verdict.json``; the only derived numbers are presentation margins
(:func:`reports.formatting.signed_margin`) and the selection of a worst Monte Carlo draw.
"""

from __future__ import annotations

import json
from importlib import metadata
from typing import Any

import numpy as np

from fuzzimp.design.requirements import requirement
from fuzzimp.verify.verdict import MARGINAL_FRACTION
from fuzzimp.reports.design_section import fuzzy_section, optimisation_section, parameters_section
from fuzzimp.reports.identify_section import identification_section
from fuzzimp.reports.document import (
    FAIL, PASS, WARN, BulletList, Cell, Document, Equation, Figure, Paragraph, Section, Table,
)
from fuzzimp.reports.formatting import (
    NO_VALUE, NOT_COMPUTABLE, as_float, format_margin, format_margin_percent, format_number, format_quantity,
    format_value, signed_margin,
)
from fuzzimp.reports.plots import (
    Plot, plot_bode, plot_force_responses, plot_goal_sweeps, plot_lmi, plot_monte_carlo, plot_pole_map,
    plot_stability,
)
from fuzzimp.reports.run_inputs import CheckRecord, RunInputs
from fuzzimp.reports.rundir import UNRECORDED
from fuzzimp.reports.signature import SignatureStatus

__all__ = ["build_document", "SIGNED_OFF", "NOT_SIGNED_OFF", "NOT_TRUSTED", "KNOWN_CHECKS", "EQUATIONS", "WEIGHT_SUFFIX"]

SIGNED_OFF, NOT_SIGNED_OFF, NOT_TRUSTED = "SIGNED OFF", "NOT SIGNED OFF", "NOT TRUSTED"
KNOWN_CHECKS = ("eq22_stability_bound", "exact_spectral_radius", "stiffness_margin", "lmi_common_lyapunov",
                "lmi_range_certificate", "monte_carlo", "inner_gain_margin", "inner_phase_margin")
_RENDERERS = ("matplotlib", "fpdf2")
# spec.goals also holds the optimiser's objective weights ("iae_weight", ...): not requirements to trace.
WEIGHT_SUFFIX = "_weight"

EQUATIONS = (
    Equation("(14, 16) corrected", "θ(s)", "=", "n K_T C_PWM U_c(s) − n² (R + L s) T(s)",
             "s [ n (J s + B)(L s + R) + K_T K_em ]",
             "T = T_L + T_g + T_f (contact, gravity, friction). The seed's eqs. (14) and (16) multiply the "
             "back-emf term K_T K_em into the denominator instead of adding it, and flip the signs of the load "
             "torques; the toolkit's plant (design/model/plant.py) uses this corrected form."),
    Equation("(20)", "Z(s)", "=", "M_t s² + B_t s + K_t",
             note="Target impedance; the admittance 1/Z(s) turns the force error T_L − T_d into the position "
                  "correction Δθ that is added to the reference."),
    Equation("(21)", "T_L", "=", "K_e (θ − θ_e)",
             note="Environment as a spring of stiffness K_e at the surface θ_e (unilateral: zero out of contact)."),
    Equation("(22)", "ξ = B_t / (2 √(K_t M_t))", "≥", "½ (√(1 + 2 K_e/K_t) − 1)",
             note="Seed's stability condition of the robot-environment interaction, with k = K_e/K_t."),
    Equation("(22), equivalent", "B_t", "≥", "√M_t (√(K_t + 2 K_e) − √K_t)",
             note="Eq. (22) multiplied by 2√(K_t M_t): stays finite as K_t → 0; the eq22_stability_bound check "
                  "reports the smallest B_t/B_required over the stiffness grid."),
    Equation("exact", "ρ(A(K_e))", "≤", "exp(−σ_min T_s)",
             note="Spectral radius of the linearised sampled closed loop (plant, PID, admittance, ZOH, delay, "
                  "filter) from the simulation graph; LMI: one P > 0 with A_iᵀ P A_i − ρ² P < 0 at every "
                  "vertex."),
)


def _json(value: Any) -> str:
    return json.dumps(value, allow_nan=False)


def _num_cell(check: CheckRecord, field: str, value: float | None, unit: str = "") -> Cell:
    text = format_quantity(value, unit) if unit else format_number(value)
    if field == "value" and check.lower_bound:
        text = "≥ " + text  # a search limit, not a measured value
    return Cell(text, data=(("check", check.name), ("field", field), ("json", _json(value))))


def _result_cell(check: CheckRecord) -> Cell:
    if check.passed and check.marginal:  # near its limit: a pass a small change can undo
        return Cell("PASS (marginal)", WARN, (("check", check.name), ("field", "passed"), ("json", _json(True))))
    return Cell("PASS" if check.passed else "FAIL", PASS if check.passed else FAIL,
                (("check", check.name), ("field", "passed"), ("json", _json(check.passed))))


def _reason(check: CheckRecord) -> str:
    if check.reason:
        return check.reason
    return (f"value {format_number(check.value)} is not {check.comparison} limit {format_number(check.limit)} "
            f"{check.unit}").strip()


def _ordered(run: RunInputs) -> list[CheckRecord]:
    return sorted(run.checks, key=lambda c: c.passed)  # stable: failing first, file order within


def _verdict_section(run: RunInputs) -> Section:
    """Failing checks with their reasons, and every check's value against its limit."""
    failing = [c for c in run.checks if not c.passed]
    blocks: list[Any] = []
    if failing:
        blocks.append(Paragraph(f"{len(failing)} of {len(run.checks)} checks fail:", FAIL))
        blocks.append(BulletList(tuple((c.name, _reason(c)) for c in failing)))
    else:
        blocks.append(Paragraph(f"All {len(run.checks)} checks pass.", PASS))
    marginal = [c for c in run.checks if c.passed and c.marginal]
    if marginal:
        blocks.append(Paragraph(f"{len(marginal)} pass within {MARGINAL_FRACTION:.0%} of their limit (marginal: a small change of the "
                                "axis or the search can undo them): " + ", ".join(c.name for c in marginal) + ".",
                                WARN))
    rows = tuple((_result_cell(c), Cell(c.name), _num_cell(c, "value", c.value), Cell(c.comparison),
                  _num_cell(c, "limit", c.limit), Cell(c.unit), Cell(c.worst_case or NO_VALUE))
                 for c in _ordered(run))
    blocks.append(Table("checks", ("result", "check", "value", "", "limit", "unit", "worst case"), rows,
                        (1.9, 3.3, 2.0, 0.5, 1.4, 1.4, 2.5),
                        tuple(PASS if c.passed else FAIL for c in _ordered(run))))
    blocks.append(BulletList(tuple((c.name, c.title) for c in _ordered(run))))
    return Section("verdict", "Verdict and checks", tuple(blocks))


def _goal_names(run: RunInputs) -> tuple[list[str], dict[str, Any]]:
    """Requirement goals (spec.goals and sweep checks) and the optimiser's objective weights."""
    goals = run.spec.get("goals")
    goals = goals if isinstance(goals, dict) else {}
    names = [k for k in goals if not k.endswith(WEIGHT_SUFFIX)]
    weights = {k: v for k, v in goals.items() if k.endswith(WEIGHT_SUFFIX)}
    for check in run.checks:
        if check.name.startswith("sweep_"):
            goal = check.evidence.get("goal")
            goal = goal if isinstance(goal, str) else check.name.removeprefix("sweep_")
            if goal not in names:
                names.append(goal)
    return names, weights


def _margin_cells(check: CheckRecord, value: float | None, limit: float | None, unit: str) -> tuple[Cell, Cell]:
    margin = signed_margin(value, limit, check.comparison)
    status = "" if margin is None else (PASS if margin >= 0 else FAIL)
    data = (("check", check.name), ("field", "margin"))
    return (Cell(format_margin(value, limit, check.comparison, unit), status, data),
            Cell(format_margin_percent(value, limit, check.comparison), status))


def _worst_draw(values: Any, comparison: str) -> tuple[float | None, int]:
    data = np.array(values, dtype=float) if isinstance(values, list) else np.array([])
    if data.size == 0:
        return None, 0
    if not np.all(np.isfinite(data)):
        return None, int(data.size)  # a non-computable draw is the worst one
    return float(data.max() if comparison in ("<=", "<", "") else data.min()), int(data.size)


def _requirement_summary(check: CheckRecord) -> str:
    """The requirement's short name (design/requirements.py); a check this version does not know
    (a newer verdict) shows its own title."""
    try:
        return requirement(check.name).summary
    except KeyError:
        return check.title


def _check_row(label: str, check: CheckRecord) -> tuple[Cell, ...]:
    return (Cell(label), Cell(check.name), _result_cell(check),
            _num_cell(check, "value", check.value, check.unit), _num_cell(check, "limit", check.limit),
            *_margin_cells(check, check.value, check.limit, check.unit), Cell(check.worst_case or NO_VALUE))


def _monte_carlo_row(monte: CheckRecord, goal: str, sweep: CheckRecord | None) -> tuple[tuple[Cell, ...], str]:
    rates = monte.evidence.get("pass_rates", {})
    rate = as_float(rates.get(goal)) if isinstance(rates, dict) else None
    values = monte.evidence.get("values", {})
    worst, count = _worst_draw(values.get(goal) if isinstance(values, dict) else None,
                               sweep.comparison if sweep is not None else "<=")
    where = f"worst draw {format_quantity(worst, sweep.unit if sweep else '')} ({count} draws)" if count else NO_VALUE
    # The monte_carlo check fails when any goal's rate falls short; this row shows this goal's share.
    margin = signed_margin(rate, monte.limit, monte.comparison)
    status = "" if margin is None else (PASS if margin >= 0 else FAIL)
    result = Cell({PASS: "meets", FAIL: "short", "": NO_VALUE}[status], status)
    row = (Cell(f"goals.{goal}: pass rate {monte.comparison} {format_number(monte.limit)}"),
           Cell(monte.name), result,
           Cell(format_number(rate), data=(("check", monte.name), ("field", f"pass_rate.{goal}"),
                                           ("json", _json(rate)))),
           _num_cell(monte, "limit", monte.limit), *_margin_cells(monte, rate, monte.limit, ""), Cell(where))
    return row, status


def _traceability_section(run: RunInputs) -> Section:
    """Every goal -> the checks that test it -> measured worst case -> margin; then stability checks."""
    columns = ("requirement", "check", "result", "measured worst case", "limit", "margin", "margin / |limit|",
               "where")
    widths = (2.7, 2.7, 0.95, 2.0, 1.0, 1.8, 1.4, 1.9)
    rows, status = [], []
    goals_spec = run.spec.get("goals") if isinstance(run.spec.get("goals"), dict) else {}
    monte = run.check("monte_carlo")
    notes: list[Any] = []
    goals, weights = _goal_names(run)
    for goal in goals:
        sweep = run.check(f"sweep_{goal}")
        spec_limit = as_float(goals_spec.get(goal))
        if sweep is None:
            rows.append((Cell(f"goals.{goal} = {format_number(spec_limit)}"), Cell("no sweep check in verdict"),
                         Cell("NOT TRACED", FAIL), *(Cell(NO_VALUE) for _ in range(5))))
            status.append(FAIL)
        else:
            if spec_limit is not None and sweep.limit is not None and spec_limit != sweep.limit:
                notes.append(Paragraph(f"goals.{goal} = {format_number(spec_limit)} in provenance.spec but "
                                       f"{sweep.name} used limit {format_number(sweep.limit)}.", WARN))
            rows.append(_check_row(f"goals.{goal} {sweep.comparison} {format_quantity(sweep.limit, sweep.unit)}",
                                   sweep))
            status.append(PASS if sweep.passed else FAIL)
        if monte is not None:
            row, row_status = _monte_carlo_row(monte, goal, sweep)
            rows.append(row)
            status.append(row_status)
        search = run.check(f"search_{goal}")
        if search is not None:
            rows.append(_check_row(_requirement_summary(search), search))
            status.append(PASS if search.passed else FAIL)
    for check in run.checks:
        if not (check.name.startswith(("sweep_", "search_")) or check.name == "monte_carlo"):
            rows.append(_check_row(_requirement_summary(check), check))
            status.append(PASS if check.passed else FAIL)
    intro = Paragraph("Each goal of spec.goals is tested by a nonlinear sweep over the stiffness grid "
                      "(sweep_<goal>), by the Monte Carlo pass rate (monte_carlo) and by a gradient search for its "
                      "worst case over the stiffness range and the tolerance box (search_<goal>: a violation "
                      "found is a counterexample, a pass means none was found); the remaining rows are the "
                      "stability and robustness checks. Margin = limit − value for upper bounds and value − limit "
                      "for lower bounds (positive = inside the limit). PASS/FAIL is the verdict file's own; a "
                      "Monte Carlo row says whether that goal's pass rate meets the required rate (the monte_carlo "
                      "check fails if any goal falls short).")
    if weights:
        notes.append(Paragraph("Objective weights of the design optimisation (not requirements): " + ", ".join(
            f"{k} = {format_value(v)}" for k, v in weights.items()) + "."))
    return Section("traceability", "Traceability: requirements → checks → margins",
                   (intro, Table("traceability", columns, tuple(rows), widths, tuple(status)), *notes))


def _model_section() -> Section:
    """The model equations used, with the correction of the seed's eqs. (14)/(16)."""
    return Section("model", "Model equations", EQUATIONS)


def _figure_or_note(plot: Plot | None, what: str) -> Any:
    if plot is None:
        return Paragraph(f"{what}: not available (verdict.json or traces.npz holds no evidence for it).", WARN)
    return Figure(plot)


def _lmi_blocks(run: RunInputs) -> list[Any]:
    lmi = run.check("lmi_common_lyapunov")
    if lmi is None:
        return [Paragraph("No lmi_common_lyapunov check in verdict.json.", WARN)]
    ev = lmi.evidence
    feasible = lmi.passed
    rate = lmi.value
    points = ev.get("points") or []
    joint = ev.get("joint") or {}
    dampings = ev.get("vertex_damping")
    dampings = dampings if isinstance(dampings, list) else []  # evidence is read tolerantly (a hand edit)
    fixed = len(dampings) <= 1
    if feasible and fixed:
        summary = (f"At each of the {len(points)} stiffness points a quadratic Lyapunov function of the loop with "
                   f"its fixed damping B_t was found and re-checked with numpy eigenvalues: V(x) = xᵀPx contracts "
                   f"by at least ρ = {format_number(rate)} per sample at those stiffnesses. (With fixed damping this "
                   "certifies one damping; a fuzzy law is certified over its whole range [B_min, B_max].)")
    elif feasible:
        summary = (f"At each of the {len(points)} stiffness points a quadratic Lyapunov function common to every "
                   f"damping vertex ({len(dampings)} dampings in [{format_number(min(dampings))}, "
                   f"{format_number(max(dampings))}]) was found and re-checked with numpy eigenvalues: V(x) = xᵀPx "
                   f"contracts by at least ρ = {format_number(rate)} per sample, so the loop is stable for any "
                   "variation of B(k) among those dampings at those stiffnesses.")
    else:
        reason = str(lmi.reason or ev.get("reason") or "no reason recorded")
        summary = f"Not certified: {reason}"
        if "only sufficient" not in reason:
            summary += " A CQLF is only sufficient: this is not a proof of instability."
    if joint:
        summary += (" Joint certificate (stiffness also switching every sample): "
                    + ("found." if joint.get("feasible") else "not found — a stronger property than a contact "
                       "task needs; reported for information."))
    stats = (("certified at every point", lmi.passed), ("worst certified decay rate ρ", rate),
             ("worst stiffness [N m/rad]", ev.get("worst_stiffness")), ("solver", ev.get("solver")),
             ("status", ev.get("status")), ("solve time [s]", ev.get("solve_time")),
             ("bisection steps", ev.get("bisection_steps")), ("min eig P", ev.get("min_eig_P")),
             ("max eig decrease", ev.get("max_eig_decrease")), ("required margin", ev.get("margin")),
             ("vertices", len(ev["spectral_radii"]) if isinstance(ev.get("spectral_radii"), list) else None),
             ("states", ev.get("states")))
    table = Table("lmi_stats", ("quantity", "value"),
                  tuple((Cell(k), Cell(format_value(v) if v is not None else NOT_COMPUTABLE)) for k, v in stats),
                  (2.0, 6.0))
    return [Paragraph(summary, PASS if feasible else FAIL), table, _figure_or_note(plot_lmi(run), "LMI vertices"),
            *_range_blocks(run)]


def _rate_text(value: Any) -> str:
    rate = as_float(value)
    return f"{rate:.9g}" if rate is not None else NOT_COMPUTABLE


def _share_text(value: Any) -> str:
    share = as_float(value)
    return f"{100.0 * share:.4g} %" if share is not None else NOT_COMPUTABLE


def _range_blocks(run: RunInputs) -> list[Any]:
    """The range certificate: what it proved, over how many cells, or where it stopped."""
    check = run.check("lmi_range_certificate")
    if check is None:
        return [Paragraph("No lmi_range_certificate check in verdict.json: stability between the LMI's stiffness "
                          "points is not proved.", WARN)]
    ev = check.evidence
    cells = ev.get("cells") if isinstance(ev.get("cells"), list) else []
    failed = ev.get("failed_cells") if isinstance(ev.get("failed_cells"), list) else []

    def numbers(key: str) -> list[float]:  # read tolerantly: a hand-edited entry shows as "-"
        raw = ev.get(key)
        values = [as_float(v) for v in raw] if isinstance(raw, list) else []
        return [v for v in values if v is not None]

    span, dampings = numbers("stiffness_range"), numbers("dampings")
    low, high = (span[0], span[-1]) if span else (None, None)
    box = ev.get("plant_box") if isinstance(ev.get("plant_box"), dict) else {}
    factors = ", ".join(f"{name} x [{format_number(as_float(r[0]))}, {format_number(as_float(r[1]))}]"
                        for name, r in box.items() if isinstance(r, list) and len(r) == 2)
    if check.passed:
        summary = (f"Proved for the whole stiffness range [{format_number(low)}, {format_number(high)}] N m/rad"
                   + (f", every plant of the tolerance box ({factors})" if factors else " for the nominal plant "
                      "(the tolerance box is sampled and searched, not proved: verify.box_certificate = false or "
                      "no tolerances)")
                   + (f" and every damping B(k) in [{format_number(min(dampings))}, {format_number(max(dampings))}], "
                      "switching arbitrarily from sample to sample" if len(dampings) > 1 else " with the fixed damping")
                   + f": {len(cells)} cells, each with one quadratic Lyapunov function that falls for every matrix "
                     f"the loop can have in it, by the required decay (rho = {_rate_text(ev.get('rate'))} per sample) "
                     f"on {_share_text(ev.get('decay_share'))} of the box (A is an exact polynomial there, of degrees {format_value(ev.get('degree'))} "
                     "in K_e and each factor, enclosed by its Bernstein control points). Every inequality can be "
                     "re-checked from verdict.json with `fimp certificate check`.")
    else:
        summary = f"Not proved over the whole box: {check.reason or 'no reason recorded'}"
    counter = ev.get("counterexample") or {}
    stats = (("required rate (rho per sample)", as_float(ev.get("rate"))),
             ("share of the box proved at that rate", as_float(ev.get("decay_share"))), ("certified cells", len(cells)),
             ("cells not certified", len(failed)),
             ("uncertified share of the box", check.value), ("degrees (K_e, factors)", ev.get("degree")),
             ("SDP solves", ev.get("solves")), ("damping segment residual", ev.get("damping_segment_residual")),
             ("wall time [s]", ev.get("wall_time")))
    rows = [(Cell(k), Cell(format_value(v) if v is not None else NOT_COMPUTABLE)) for k, v in stats]
    if counter:
        rows += [(Cell("counterexample K_e [N m/rad]"), Cell(format_value(counter.get("env_stiffness")))),
                 (Cell("counterexample damping [N m s/rad]"), Cell(format_value(counter.get("damping")))),
                 (Cell("counterexample spectral radius"), Cell(format_value(counter.get("spectral_radius"))))]
        plant = counter.get("plant_scale")
        if isinstance(plant, dict) and plant:
            rows.append((Cell("counterexample plant"), Cell(", ".join(
                f"{name} x {format_value(v)}" for name, v in plant.items()))))
    else:
        rows.append((Cell("counterexample"), Cell("none found")))
    table = Table("lmi_range_stats", ("quantity", "value"), tuple(rows), (3.0, 5.0))
    return [Paragraph(summary, PASS if check.passed else FAIL), table]


def _stability_summary(run: RunInputs) -> list[Any]:
    items = []
    exact = run.check("exact_spectral_radius")
    if exact is not None:
        grid = exact.evidence.get("env_stiffness")
        grid = grid if isinstance(grid, list) else []  # read tolerantly: a hand-edited entry counts nothing
        for key, meaning in (("eq22_optimistic", "eq. 22 says stable but the exact loop is not"),
                             ("eq22_conservative", "eq. 22 says unstable but the exact loop is stable")):
            points = exact.evidence.get(key)
            if isinstance(points, list):
                items.append((key, f"{len(points)} of {len(grid)} grid points ({meaning})"))
        if exact.evidence.get("eq22_required") is False:  # design.stability = "exact"
            relied = exact.evidence.get("eq22_conservative")
            ratio = exact.evidence.get("eq22_min_ratio")
            items.append(("eq. 22", "not required (design.stability = \"exact\": the exact loop, the stiffness "
                          "margin and the LMI certificate decide stability); lowest B_low/B_required "
                          + (format_value(ratio) if isinstance(ratio, (int, float)) else NOT_COMPUTABLE)
                          + (f"; the design relies on eq. 22 being conservative at {len(relied)} of {len(grid)} "
                             "grid points" if isinstance(relied, list) and relied else "")))
    margin = run.check("stiffness_margin")
    if margin is not None:
        first = margin.evidence.get("first_unstable")
        items.append(("stiffness_margin", f"stability proved up to k_e,max = {format_quantity(margin.value, margin.unit)}"
                      + (f"; first unstable K_e found: {format_quantity(first, margin.unit)}"
                         if isinstance(first, (int, float)) else
                         "; no instability found above it by the scan (sampled, not proved)")))
    return [BulletList(tuple(items))] if items else []


def _plots_section(run: RunInputs) -> Section:
    """Responses, stability, pole map, Bode, Monte Carlo and LMI figures as sub-sections."""
    subsections = (
        Section("responses", "Force responses",
                (_figure_or_note(plot_force_responses(run), "Force responses"),
                 _figure_or_note(plot_goal_sweeps(run), "Goal sweeps"))),
        Section("stability", "Stability over the stiffness range",
                (_figure_or_note(plot_stability(run), "Stability curves"), *_stability_summary(run),
                 _figure_or_note(plot_pole_map(run), "Pole map"))),
        Section("inner_loop", "Inner position loop", (_figure_or_note(plot_bode(run), "Bode diagram"),)),
        Section("monte_carlo_plots", "Monte Carlo", (_figure_or_note(plot_monte_carlo(run), "Monte Carlo"),)),
        Section("lmi", "LMI certificate", tuple(_lmi_blocks(run))),
    )
    return Section("plots", "Plots", subsections)


def _other_checks_section(run: RunInputs) -> Section | None:
    unknown = [c for c in run.checks if c.name not in KNOWN_CHECKS and not c.name.startswith(("sweep_", "search_"))]
    if not unknown:
        return None
    blocks: list[Any] = [Paragraph("Checks this report has no dedicated view for; their scalar evidence:")]
    for check in unknown:
        scalars = tuple((k, format_value(v)) for k, v in check.evidence.items()
                        if v is None or isinstance(v, (bool, int, float, str)))
        blocks.append(Paragraph(f"{check.name}: {check.title}"))
        blocks.append(BulletList(scalars or (("", "no scalar evidence"),)))
    return Section("other_checks", "Other checks", tuple(blocks))


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def _provenance_section(run: RunInputs, signature: SignatureStatus | None = None) -> Section:
    """Tool, commit, spec hash, packages, date, timings and solver statistics."""
    prov = run.provenance
    rows: list[tuple[str, str]] = [(k, format_value(prov.get(k, NO_VALUE))) for k in
                                   ("tool", "tool_version", "git_commit", "spec_hash", "date", "python",
                                    "grid_points")]
    rows.append(("verdict.json sha256", run.verdict_sha256))
    rows.append(("run manifest", _manifest_text(run.manifest)))
    if signature is not None:
        rows.append(("signature", signature.line()))
    packages = prov.get("packages")
    if isinstance(packages, dict):
        rows += [(f"package {name}", format_value(version)) for name, version in packages.items()]
    timings = prov.get("timings_s")
    if isinstance(timings, dict):
        rows += [(f"time: {stage}", format_quantity(as_float(t), "s")) for stage, t in timings.items()]
        total = sum(v for v in (as_float(t) for t in timings.values()) if v is not None)
        rows.append(("time: total of stages", format_quantity(total, "s")))
    lmi = run.check("lmi_common_lyapunov")
    if lmi is not None:
        ev = lmi.evidence
        rows.append(("LMI solver", (f"{ev.get('solver', NO_VALUE)}, status {ev.get('status', NO_VALUE)}, "
                                    f"{format_value(ev.get('bisection_steps', NO_VALUE))} bisection steps, "
                                    f"solve {format_quantity(as_float(ev.get('solve_time')), 's')}")))
    monte = run.check("monte_carlo")
    if monte is not None:
        rows.append(("Monte Carlo", (f"{format_value(monte.evidence.get('samples', NO_VALUE))} draws, seed "
                                     f"{format_value(monte.evidence.get('seed', NO_VALUE))}")))
    known = {"tool", "tool_version", "git_commit", "spec_hash", "date", "python", "grid_points", "packages",
             "timings_s", "spec"}
    rows += [(k, format_value(v)) for k, v in prov.items() if k not in known]
    if run.design is not None:
        for key in ("solver_stats", "stats", "solver", "status", "objective", "created", "tool_version"):
            if key in run.design:
                rows.append((f"design.json {key}", format_value(run.design[key])))
    rows += [(f"rendered with {name}", _version(name)) for name in _RENDERERS]
    table = Table("provenance", ("item", "value"), tuple((Cell(k), Cell(v)) for k, v in rows), (2.4, 7.6))
    return Section("provenance", "Provenance", (table,))


def _manifest_text(manifest: dict[str, Any] | None) -> str:
    if manifest is None:
        return ("none: this folder's files were not checked against a record of the run that wrote them "
                "(written before run manifests, or manifest.json was removed)")
    files = {name: entry for name, entry in manifest["files"].items() if not name.startswith("report.")}
    unrecorded = sorted(n for n, e in files.items() if isinstance(e, dict) and e.get("carried_from") == UNRECORDED)
    recorded = sorted(set(files) - set(unrecorded))
    text = (f"{manifest.get('schema')}, written by `fimp {manifest.get('command', NO_VALUE)}` at "
            f"{manifest.get('written', NO_VALUE)}: {', '.join(recorded) or 'no files'} match their recorded SHA-256")
    if unrecorded:
        text += f"; {', '.join(unrecorded)} were found in the folder, not written by a recorded run (unchecked)"
    return text


def build_document(run: RunInputs, signature: SignatureStatus | None = None, trust_asked: bool = False) -> Document:
    """The complete report for the run folder read into ``run``.

    Parameters
    ----------
    run : RunInputs
        Validated files of the run folder (:func:`reports.run_inputs.read_run_folder`).
    signature : SignatureStatus, optional
        The folder's signature as found (:func:`reports.signature.check_signature`), a line
        under the banner. One that does not hold, or trust asked and not met, turns the banner
        into NOT TRUSTED whatever the checks say.
    trust_asked : bool
        The reader gave trusted keys (``--trust``).

    Returns
    -------
    Document
        Banner, sections and figures; rendered by :mod:`reports.html` and :mod:`reports.pdf`.
    """
    failing = [c.name for c in run.checks if not c.passed]
    detail = f"{len(run.checks) - len(failing)} of {len(run.checks)} checks pass"
    if failing:
        detail += " — failing: " + ", ".join(failing)
    spec_hash = str(run.provenance.get("spec_hash", NO_VALUE))
    subtitle = (f"spec {spec_hash[:12]} · verified "
                f"{run.provenance.get('date', NO_VALUE)} · {run.provenance.get('tool', 'fuzzimp')} "
                f"{run.provenance.get('tool_version', '')}").strip()
    optimisation = optimisation_section(run)
    identification = identification_section(run)
    sections = [_verdict_section(run), _traceability_section(run), *([identification] if identification else []),
                parameters_section(run),
                *([optimisation] if optimisation is not None else []), _model_section(),
                _plots_section(run), fuzzy_section(run)]
    other = _other_checks_section(run)
    if other is not None:
        sections.append(other)
    sections.append(_provenance_section(run, signature))
    verdict_text = SIGNED_OFF if run.passed else NOT_SIGNED_OFF
    trusted = signature is None or signature.meets(trust_asked)
    if not trusted:
        detail = f"the record cannot be trusted, whatever it says: recorded {verdict_text}, {detail}"
        verdict_text = NOT_TRUSTED
    return Document(title="Sign-off report: fuzzy impedance controller", subtitle=subtitle,
                    signed_off=run.passed, verdict_text=verdict_text, verdict_detail=detail,
                    sections=tuple(sections), signature="" if signature is None else signature.line(),
                    trusted=trusted)
