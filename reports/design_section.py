"""Report sections about the design: parameters beside the seed defaults, how the optimiser
found them, and the fuzzy controller.

``design.json`` is the record :mod:`fuzzimp.reports.design_file` writes and validates (schema
``fuzzimp.design/2``): its ``"parameters"`` are flat design-variable names
(``"impedance.damping"``). The membership functions and the rule table come from ``fuzzy.json``,
which the verification writes for a fuzzy law. Without ``design.json`` the parameters are those
of the verified spec (``provenance.spec``). The seed values the parameters are compared with are
the embedded default spec's (the seed's axis and impedance), read from it, not copied here.
"""

from __future__ import annotations

from typing import Any

from fuzzimp.design.requirements import goal
from fuzzimp.reports.document import FAIL, PASS, WARN, BulletList, Cell, Figure, Paragraph, Section, Table
from fuzzimp.reports.formatting import NO_VALUE, as_float, format_value
from fuzzimp.reports.plots import plot_fuzzy_surface, plot_membership_functions
from fuzzimp.reports.run_inputs import DESIGN_FILE, FUZZY_FILE, RunInputs

__all__ = ["SEED_DEFAULTS", "PARAMETER_INFO", "design_parameters", "parameters_section", "fuzzy_section",
           "optimisation_section"]

_SEED_KEYS = ("motor.inertia", "motor.damping", "motor.emf_constant", "motor.torque_constant", "motor.resistance",
              "motor.inductance", "impedance.mass", "impedance.damping", "impedance.stiffness")


def _seed_defaults() -> dict[str, float]:
    """The seed's motor and target impedance: the embedded default spec's values (specs/default.toml)."""
    from fuzzimp.design.spec import spec_to_mapping
    from fuzzimp.specs import load_spec

    mapping = spec_to_mapping(load_spec(None))
    return {key: float(mapping[key.partition(".")[0]][key.partition(".")[2]]) for key in _SEED_KEYS}


#: The seed paper's simulation values (motor and target impedance); K is both K_T and K_em.
SEED_DEFAULTS: dict[str, float] = _seed_defaults()

#: Parameters shown from the spec, with their symbol and unit, in this order.
PARAMETER_INFO: dict[str, tuple[str, str]] = {
    "motor.inertia": ("J", "kg m²"), "motor.damping": ("b", "N m s/rad"),
    "motor.emf_constant": ("K_em", "V s/rad"), "motor.torque_constant": ("K_T", "N m/A"),
    "motor.resistance": ("R", "Ω"), "motor.inductance": ("L", "H"),
    "impedance.mass": ("M_t", "kg m²"), "impedance.damping": ("B_t", "N m s/rad"),
    "impedance.stiffness": ("K_t", "N m/rad"),
    "transmission.speed_ratio": ("n", "–"), "transmission.pwm_gain": ("C_PWM", "V/unit"),
    "pid.kp": ("K_p", "unit/rad"), "pid.ki": ("K_i", "unit/(rad s)"), "pid.kd": ("K_d", "unit s/rad"),
    "pid.derivative_filter": ("T_f", "s"), "pid.output_limit": ("U_max", "unit"),
    "controller.sample_time": ("T_s", "s"), "controller.delay_samples": ("", "samples"),
    "controller.force_delay_samples": ("", "samples"), "controller.force_filter_cutoff": ("f_c", "Hz"),
    "controller.force_filter_order": ("", ""),
    "environment.stiffness_range": ("K_e", "N m/rad"),
    "fuzzy.enabled": ("", ""), "fuzzy.damping_min": ("B_min", "N m s/rad"),
    "fuzzy.damping_max": ("B_max", "N m s/rad"),
}

_REL_TOL = 1e-12  # a design value equal to the verified spec value up to rounding


def design_parameters(design: dict[str, Any] | None) -> dict[str, Any]:
    """``design.json``'s ``"parameters"``: design-variable name -> value, as written (empty without one).

    The record was validated by :func:`fuzzimp.reports.design_file.validate_design` when the run
    folder was read: a non-empty mapping of names to finite numbers.
    """
    params = design.get("parameters") if isinstance(design, dict) else None
    return dict(params) if isinstance(params, dict) else {}


def _eq22_role(run: RunInputs) -> str:
    """How the design treated eq. (22): say so when it was not its stability constraint."""
    section = run.spec.get("design")
    stability = section.get("stability") if isinstance(section, dict) else None
    if stability == "exact":
        return ("; information only: designed with design.stability = \"exact\", every mode of the sampled loop "
                "decaying at verify.min_decay_rate on the stiffness grid")
    if stability == "none":
        return "; not constrained: design.stability = \"none\""
    return ""


def _spec_value(spec: dict[str, Any], key: str) -> Any:
    section, _, name = key.partition(".")
    part = spec.get(section)
    return part.get(name, NO_VALUE) if isinstance(part, dict) else NO_VALUE


def _versus_seed(value: Any, key: str) -> Cell:
    seed, number = SEED_DEFAULTS.get(key), as_float(value)
    if seed is None or number is None:
        return Cell(NO_VALUE)
    if abs(number - seed) <= _REL_TOL * abs(seed):
        return Cell("= seed")
    return Cell(f"{100.0 * (number - seed) / seed:+.3g} %", WARN)


def _differs(a: Any, b: Any) -> bool:
    x, y = as_float(a), as_float(b)
    if x is not None and y is not None:
        return abs(x - y) > _REL_TOL * max(abs(x), abs(y))
    return a != b


def _name_cells(key: str) -> list[Cell]:
    symbol, unit = PARAMETER_INFO.get(key, ("", ""))
    return [Cell(key), Cell(symbol), Cell(unit)]


def parameters_section(run: RunInputs) -> Section:
    """Design parameters (design.json, else the verified spec) beside the seed defaults.

    Parameters
    ----------
    run : RunInputs
        Validated files of the run folder.

    Returns
    -------
    Section
        Notes (design/spec mismatches are flagged) and the parameter table.
    """
    spec, design = run.spec, design_parameters(run.design)
    blocks: list[Any] = []
    fuzzy_on = bool((spec.get("fuzzy") or {}).get("enabled")) if spec else False

    def shown(key: str) -> bool:  # fuzzy-only parameters mean nothing with the law off
        return fuzzy_on or not key.startswith("fuzzy.") or key == "fuzzy.enabled"

    if run.design is None:
        blocks.append(Paragraph(f"No {DESIGN_FILE} in the run folder: the parameters are those of the verified "
                                "spec (verdict.json provenance.spec)."))
        keys = [k for k in PARAMETER_INFO if _spec_value(spec, k) is not NO_VALUE and shown(k)] if spec else []
        rows = [tuple(_name_cells(k) + [Cell(format_value(_spec_value(spec, k)), data=(("param", k),)),
                                        Cell(format_value(SEED_DEFAULTS.get(k, NO_VALUE))), _versus_seed(
                                            _spec_value(spec, k), k)]) for k in keys]
        columns = ("parameter", "symbol", "unit", "verified spec", "seed default", "vs seed")
        widths = (3.2, 1.2, 1.8, 2.2, 1.6, 1.4)
        if not spec:
            blocks.append(Paragraph("verdict.json records no spec (provenance.spec): parameters unknown.", FAIL))
    else:
        if not design:
            blocks.append(Paragraph(f"{DESIGN_FILE} is present but holds no 'parameters' mapping; showing the "
                                    "verified spec beside the seed defaults.", WARN))
            design = {k: _spec_value(spec, k) for k in PARAMETER_INFO if _spec_value(spec, k) is not NO_VALUE}
        else:
            blocks.append(Paragraph(f"Parameters from {DESIGN_FILE}, beside the spec that verdict.json verified "
                                    "and the seed defaults."))
        mismatched = [k for k, v in design.items()
                      if _spec_value(spec, k) is not NO_VALUE and _differs(v, _spec_value(spec, k))]
        if mismatched:
            blocks.append(Paragraph(
                f"{DESIGN_FILE} differs from the verified spec in {', '.join(mismatched)}: the verdict applies "
                "to the verified spec values, not to these design values. Re-run `fimp verify` on the design.",
                FAIL))
        # Design keys first, then the usual spec parameters the design leaves alone ("—": the spec applies).
        keys = list(design) + [k for k in PARAMETER_INFO
                               if k not in design and _spec_value(spec, k) is not NO_VALUE and shown(k)]
        rows = [tuple(_name_cells(k) + [
            Cell(format_value(design[k]), FAIL if k in mismatched else "", (("param", k),)) if k in design
            else Cell(NO_VALUE),
            Cell(format_value(_spec_value(spec, k))), Cell(format_value(SEED_DEFAULTS.get(k, NO_VALUE))),
            _versus_seed(design.get(k, _spec_value(spec, k)), k)]) for k in keys]
        columns = ("parameter", "symbol", "unit", "design", "verified spec", "seed default", "vs seed")
        widths = (3.0, 1.1, 1.7, 1.8, 1.8, 1.5, 1.3)
        blocks.append(Paragraph(f"design = value in {DESIGN_FILE}; — = not set there (the verified spec value "
                                "applies); vs seed compares the value in force with the seed default."))
    blocks.append(Table("parameters", columns, tuple(rows), widths))
    blocks.append(Paragraph("Seed defaults: motor J = 0.01 kg m², b = 0.1 N m s/rad, K = K_T = K_em = 0.01, "
                            "R = 1 Ω, L = 0.5 H; target impedance M_t = 0.01, B_t = 0.1, K_t = 0.01."))
    return Section("parameters", "Design parameters", tuple(blocks))


def _term_names(variable: Any) -> list[str]:
    terms = variable.get("terms") if isinstance(variable, dict) else None
    return [str(t.get("name", "?")) for t in terms if isinstance(t, dict)] if isinstance(terms, list) else []


def _rule_table(fis: dict[str, Any]) -> Table | None:
    table = fis.get("rule_table")
    if not (isinstance(table, list) and table and all(isinstance(r, list) for r in table)):
        return None
    inputs = [v for v in fis.get("inputs", []) if isinstance(v, dict)] if isinstance(fis.get("inputs"), list) else []
    width = max(len(r) for r in table)
    rows_names = _term_names(inputs[0]) if inputs else []
    cols_names = _term_names(inputs[1]) if len(inputs) > 1 else []
    if len(rows_names) != len(table):
        rows_names = [str(i + 1) for i in range(len(table))]
    if len(cols_names) != width:
        cols_names = [str(j + 1) for j in range(width)]
    corner = "/".join(str(v.get("name", "")) for v in inputs[:2]) or "row/col"
    rows = tuple(tuple([Cell(rows_names[i])] + [Cell(format_value(c)) for c in row] +
                       [Cell("")] * (width - len(row))) for i, row in enumerate(table))
    return Table("rule_table", (corner, *cols_names), rows, (1.6,) + (1.0,) * width)


def fuzzy_section(run: RunInputs) -> Section:
    """Membership functions, surface and rule table from fuzzy.json, or a note that damping is fixed.

    Parameters
    ----------
    run : RunInputs
        Validated files of the run folder.

    Returns
    -------
    Section
        Figures and the rule table when the verification recorded the FIS, else one paragraph.
    """
    fis = run.fuzzy if isinstance(run.fuzzy, dict) else None
    fuzzy = run.spec.get("fuzzy") if isinstance(run.spec.get("fuzzy"), dict) else {}
    damping = run.spec.get("impedance", {}).get("damping") if isinstance(run.spec.get("impedance"), dict) else None
    if fis is None:
        if fuzzy.get("enabled"):
            text = (f"The verified spec enables fuzzy damping (B in [{format_value(fuzzy.get('damping_min'))}, "
                    f"{format_value(fuzzy.get('damping_max'))}] N m s/rad), but the run folder holds no "
                    f"{FUZZY_FILE}, so its membership functions are not drawn. The spec's [fuzzy] settings:")
            items = tuple((key, format_value(value)) for key, value in fuzzy.items())
            return Section("fuzzy", "Fuzzy controller", (Paragraph(text, WARN), BulletList(items)))
        text = f"The design uses fixed damping B_t = {format_value(damping)} N m s/rad (fuzzy.enabled = false)."
        return Section("fuzzy", "Fuzzy controller", (Paragraph(text),))
    intro = (f"Fuzzy damping controller of the verified spec, in physical units, as recorded in {FUZZY_FILE} "
             f"by the verification: B(k) = B_t + ΔB(E, EC) within [{format_value(fuzzy.get('damping_min'))}, "
             f"{format_value(fuzzy.get('damping_max'))}] N m s/rad; operators {fuzzy.get('operators', NO_VALUE)}, "
             f"controller {fuzzy.get('controller', NO_VALUE)}.")
    blocks: list[Any] = [Paragraph(intro)]
    variables = [v for key in ("inputs", "outputs") if isinstance(fis.get(key), list) for v in fis[key]]
    plot, notes = plot_membership_functions(variables)
    if plot is not None:
        blocks.append(Figure(plot))
    surface = plot_fuzzy_surface(fis)
    if surface is not None:
        blocks.append(Figure(surface))
    table = _rule_table(fis)
    if table is not None:
        blocks.append(Paragraph("Rule table (consequent term per input-1 row and input-2 column):"))
        blocks.append(table)
    if notes:
        blocks.append(BulletList(tuple(("", n) for n in notes)))
    if plot is None and table is None:
        blocks.append(Paragraph(f"{FUZZY_FILE} holds no drawable membership functions or rule table.", WARN))
    return Section("fuzzy", "Fuzzy controller", tuple(blocks))


def _goal_header(name: str) -> str:
    """The column header of a design.json goal: its record's (design.requirements.Goal.header);
    a name no goal of this version has is shown as it is, marked, not passed off as a goal."""
    try:
        return goal(name).header
    except KeyError:
        return f"{name} (unknown goal)"


def _short(label: Any) -> str:
    """A scenario label for display (design.optimisation.space.Scenario.label already names J×, b×, …)."""
    return str(label if label else "—")


def _goal_cell(entry: Any) -> Cell:
    """``value / limit`` of a design.json goal entry, coloured by its margin."""
    if not isinstance(entry, dict):
        return Cell(NO_VALUE)
    value, limit, margin = (as_float(entry.get(k)) for k in ("value", "limit", "margin"))
    status = "" if margin is None else (PASS if margin >= 0 else FAIL)
    text = f"{format_value(entry.get('value'))} / {format_value(entry.get('limit'))}"
    return Cell(text, status, data=(("value", repr(value)), ("limit", repr(limit))))


def optimisation_section(run: RunInputs) -> Section | None:
    """How the design was found: solver status, the worst-case rounds, the goals per sample.

    Read from ``design.json`` (schema ``fuzzimp.design/2``) only; ``None`` without one.
    """
    design = run.design
    if not isinstance(design, dict) or not isinstance(design.get("solver"), dict):
        return None
    st = design["solver"]
    blocks: list[Any] = [Paragraph(
        f"Found by {st.get('solver', NO_VALUE)} ({st.get('hessian', NO_VALUE)} Hessian): status "
        f"{st.get('status', NO_VALUE)}, {format_value(st.get('iterations'))} iterations over "
        f"{format_value(st.get('rounds'))} worst-case round(s) and {format_value(st.get('multistart_runs'))} "
        f"solve(s), {format_value(st.get('simulations'))} closed-loop simulations, "
        f"{format_value(as_float(st.get('wall_time')))} s; horizon {format_value(st.get('horizon'))} s. "
        f"Objective {format_value(design.get('objective'))} (weighted goal value / limit, worst sample); "
        f"eq. (22) ratio {format_value(design.get('eq22_ratio'))} (>= 1 meets it{_eq22_role(run)}). "
        "Every goal below was "
        "re-simulated with the target operators after the solve; the worst-case search covered the "
        "stiffness grid, seeded plant draws and every vertex of the tolerance box.",
        PASS if design.get("feasible") else FAIL)]
    rounds = st.get("round_log")
    rounds = [r for r in rounds if isinstance(r, dict)] if isinstance(rounds, list) else []  # read tolerantly
    if rounds:
        rows = tuple((Cell(format_value(r.get("round"))), Cell(format_value(r.get("scenarios"))),
                      Cell(str(r.get("status", NO_VALUE))), Cell(format_value(r.get("iterations"))),
                      Cell(f"{r.get('worst_goal', NO_VALUE)} at {_short(r.get('worst_case_label'))}"),
                      Cell(format_value(r.get("worst_ratio")),
                           PASS if (as_float(r.get("worst_ratio")) or 0.0) <= 1.0 else FAIL),
                      Cell(_short(r.get("added")))) for r in rounds if isinstance(r, dict))
        blocks.append(Table("design-rounds", ("round", "samples", "IPOPT status", "iterations",
                                              "worst case found", "value / limit", "added to samples"),
                            rows, (0.7, 0.8, 1.8, 0.9, 3.4, 1.0, 2.2)))
    goals = [g for g in (design.get("goals") or []) if isinstance(g, dict)]
    names = list(goals[0].get("goals", {})) if goals else []
    if goals and names:
        rows = tuple(tuple([Cell(_short(g.get("label"))), Cell(str(g.get("origin", "")))]
                           + [_goal_cell(g.get("goals", {}).get(n)) for n in names]) for g in goals)
        blocks.append(Table("design-goals", ("sample", "origin", *(_goal_header(n) for n in names)), rows,
                            (2.6, 1.6, *([5.8 / len(names)] * len(names)))))
    return Section("optimisation", "Design optimisation", tuple(blocks))
