"""The report's identification section: where a commissioned spec's numbers came from.

Drawn from ``fimp commission``'s identify.json (schema ``fuzzimp.commission-identify/1``) and the
figures beside it (fit.png, contact.png), read as recorded (a field edited by hand shows as "-"
rather than stopping the report; the manifest has already refused an edited file). Imports no
solver: a reviewer renders it without CasADi.
"""

from __future__ import annotations

from typing import Any

from fuzzimp.reports.document import BulletList, Cell, Figure, Paragraph, Section, Table
from fuzzimp.reports.formatting import NO_VALUE, format_value
from fuzzimp.reports.plots import Plot
from fuzzimp.reports.run_inputs import RunInputs

__all__ = ["identification_section"]

SCHEMA = "fuzzimp.commission-identify/1"
FIGURES = (("fit.png", "identify_fit", "Free-space fit: measured against simulated",
            "Each logged signal against the identified model's rollout on the logged command, and the residual."),
           ("contact.png", "identify_contact", "Contact: torque against penetration",
            "Each press's torque against penetration with the fitted spring-damper law and its K_e."))


def _get(data: Any, *keys: str) -> Any:
    for key in keys:
        if not isinstance(data, dict):
            return None
        data = data.get(key)
    return data


def _pct(value: Any) -> str:
    return f"±{100 * value:.3g} %" if isinstance(value, (int, float)) and not isinstance(value, bool) else NO_VALUE


def _log_text(part: Any) -> str:
    log = _get(part, "log")
    if not isinstance(log, dict):
        return NO_VALUE
    return (f"{log.get('path', NO_VALUE)} ({log.get('rows', NO_VALUE)} rows, SHA-256 "
            f"{str(log.get('sha256', ''))[:12] or NO_VALUE}…)")


def _parameter_rows(motor: Any, box: Any) -> tuple[tuple[Cell, ...], ...]:
    fields = {f.get("parameter"): f for f in (_get(box, "fields") or []) if isinstance(f, dict)}
    rows = []
    for p in _get(motor, "parameters") or []:
        if not isinstance(p, dict):
            continue
        field = fields.get(p.get("name"), {})
        error, unit = p.get("standard_error"), str(p.get("unit") or "")
        rows.append((Cell(str(p.get("name", NO_VALUE))), Cell(f"{format_value(p.get('start'))} {unit}".strip()),
                     Cell(f"{format_value(p.get('value'))} {unit}".strip(), data=(("value", repr(p.get("value"))),)),
                     Cell(f"{format_value(error)} {unit}".strip() if error is not None else NO_VALUE),
                     Cell("yes" if p.get("identified") else "no", "" if p.get("identified") else "warn"),
                     Cell(_pct(field.get("tolerance")) if field else "not in the box",
                          data=(("tolerance", repr(field.get("tolerance"))),) if field else ()),
                     Cell(_source(field) if field else "verified at the estimate")))
    for f in fields.values():
        if f.get("source") == "spec":
            rows.append((Cell(str(f.get("parameter"))), Cell(NO_VALUE), Cell(format_value(f.get("value"))),
                         Cell(NO_VALUE), Cell("not estimated"), Cell(_pct(f.get("tolerance"))), Cell(_source(f))))
    return tuple(rows)


def _source(field: dict) -> str:
    if field.get("source") == "spec":
        return "the start spec's (not estimated)"
    se, width = field.get("standard_error_log"), field.get("half_width_log")
    if isinstance(se, (int, float)) and isinstance(width, (int, float)):
        return f"exp({width:.4g}) - 1: {width / se:g} x the marginal standard error {100 * se:.3g} %"
    return NO_VALUE


def identification_section(run: RunInputs) -> Section | None:
    """The section, or None for a folder that was not commissioned."""
    data = run.identification
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        return None
    free, contact = data.get("free_space"), data.get("contact")
    motor, surface = _get(free, "free_space"), _get(contact, "contact")
    box = _get(motor, "uncertainty_box")
    sigma = _get(box, "confidence_sigma")
    coverage = _get(box, "coverage_at_least")
    blocks: list[Any] = [Paragraph(
        f"The verified spec was identified by fimp commission from two logs of the machine, starting from "
        f"{_get(data, 'start_spec', 'source') or NO_VALUE}: the free-space log {_log_text(free)} and the contact log "
        f"{_log_text(contact)}. Both are in the folder's logs/ as given.")]
    blocks.append(Paragraph(
        f"The tolerance box ([uncertainty]) is the smallest box holding the linearised estimate's confidence "
        f"ellipsoid at {format_value(sigma)} standard errors: each estimated parameter's marginal standard error "
        f"(every correlation included) times {format_value(sigma)}, in log terms, made symmetric. Under the "
        f"linearised Gaussian estimate the truth lies in it with probability at least "
        f"{f'{coverage:.3g}' if isinstance(coverage, float) else NO_VALUE}; "
        "that holds only where the model fits the log (below). The range certificate proves the loop over this box."))
    blocks.append(Table("identified_parameters", ("parameter", "start (spec)", "estimate", "standard error",
                                                  "identified", "box tolerance", "tolerance's source"),
                        _parameter_rows(motor, box), (1.9, 1.2, 1.4, 1.2, 0.95, 0.9, 2.05)))
    notes = []
    fits = _get(motor, "model_fits")
    notes.append(("model fits the free-space log", "yes" if fits is True else "NO" if fits is False else NO_VALUE))
    friction = _get(motor, "friction_test")
    if isinstance(friction, dict) and friction.get("tested"):
        notes.append(("Coulomb friction", str(friction.get("reason", NO_VALUE))))
    outside = _get(box, "estimated_outside_the_box") or []
    if outside:
        notes.append(("estimated, outside the box (verified at the estimate)", ", ".join(map(str, outside))))
    for flag in _get(motor, "flags") or []:
        notes.append(("flagged", str(flag)))
    suggested = _get(surface, "suggested_stiffness_range")
    if isinstance(suggested, list) and len(suggested) == 2:
        margin = _get(run.spec, "identify", "stiffness_margin")
        notes.append(("environment.stiffness_range", f"[{format_value(suggested[0])}, {format_value(suggested[1])}] "
                      f"N m/rad: the usable presses' intervals, their lowest end / {format_value(margin)} and highest "
                      f"x {format_value(margin)} (identify.stiffness_margin); it covers only the surfaces the log "
                      "touched"))
    notes.append(("design rounds budget", format_value(data.get("design_rounds_budget"))))
    blocks.append(BulletList(tuple(notes)))
    presses = [p for p in (_get(surface, "presses") or []) if isinstance(p, dict)]
    if presses:
        blocks.append(Table("identified_presses", ("press", "start [s]", "rows", "K_e [N m/rad]", "interval", "used"),
                            tuple((Cell(str(k)), Cell(format_value(p.get("start_time"))), Cell(str(p.get("samples"))),
                                   Cell(format_value(p.get("stiffness"))),
                                   Cell(" – ".join(format_value(v) for v in (p.get("stiffness_interval") or []))),
                                   Cell("yes" if p.get("usable") else "no", "" if p.get("usable") else "warn"))
                                  for k, p in enumerate(presses, start=1)),
                            (0.6, 1.0, 0.8, 1.4, 2.2, 0.6)))
    for name, key, title, caption in FIGURES:
        path = run.run_dir / name
        if path.is_file():
            blocks.append(Figure(Plot(key, title, caption, path.read_bytes())))
    return Section("identification", "Identification: from the machine's logs", tuple(blocks))
