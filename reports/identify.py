"""``fimp identify``'s folder: identify.json, identified.toml and the fit's figure.

- ``identify.json`` (schema ``fuzzimp.identify/1``): the log (path, SHA-256, rows, columns), the
  spec it started from (source, hash), and for a free-space log each parameter's start, value,
  whether the log identifies it, its standard error and relative error (or why not), the
  correlations among the identified ones, the combinations the log cannot identify (named by
  their exponents, never as numbers), the residual RMS per signal, the fitted initial state, the
  solver's starts and status; for a contact log K_e and D_e with their intervals, each press's
  own stiffness and the suggested ``stiffness_range``.
- ``identified.toml``: the whole input spec with the estimates in place, readable by ``--spec``;
  its header comments say what was identified and what only fits.
- ``fit.png`` (free space: measured against simulated, and the residual, per signal) or
  ``contact.png`` (torque against penetration with the fitted law, per press).

Written by :func:`write_identification` into a staging folder (the CLI's transaction): a
reader never sees a half-written identification.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from fuzzimp.design.identify import ContactFit, Log, MotorFit
from fuzzimp.design.model.plant import transfer_functions
from fuzzimp.design.spec import Spec, spec_hash, spec_to_toml
from fuzzimp.reports.design_file import finite_or_none
from fuzzimp.reports.mpl import plt
from fuzzimp.reports.plots import FAIL_COLOUR, WIDE, _layout, _png
from fuzzimp.reports.provenance import TOOL_VERSION, environment
from fuzzimp.reports.rundir import file_sha256

__all__ = ["IDENTIFY_FILE", "IDENTIFIED_SPEC", "IDENTIFY_SCHEMA", "COMMISSION_IDENTIFY_SCHEMA", "identification_to_dict",
           "write_identification", "write_identify_figures", "commission_identification", "commissioned_spec",
           "START_SPEC"]

IDENTIFY_FILE, IDENTIFIED_SPEC, IDENTIFY_SCHEMA = "identify.json", "identified.toml", "fuzzimp.identify/1"
COMMISSION_IDENTIFY_SCHEMA = "fuzzimp.commission-identify/1"  # fimp commission's identify.json: both logs
START_SPEC = "start.toml"  # in a commissioned folder: the spec the run started from, as given
UNITS = {"position": "rad", "speed": "rad/s", "current": "A"}


def _coefficients(tf) -> dict[str, list[float]]:
    return {"num": [float(c) for c in tf.num[0][0]], "den": [float(c) for c in tf.den[0][0]]}


def _motor_section(fit: MotorFit) -> dict:
    names = [e.name for e in fit.identified]
    return {
        "parameters": [{"name": e.name, "symbol": e.symbol, "unit": e.unit, "start": e.start, "value": e.value,
                        "identified": e.identified, "standard_error": e.standard_error,
                        "relative_error": finite_or_none(e.relative_error), "reason": e.reason or None}
                       for e in fit.estimates],
        "emf_constant": "equals torque_constant (identify.emf_equals_torque_constant)" if fit.emf_tied else "as given",
        "correlations": {"names": names, "matrix": [[float(v) for v in row] for row in fit.correlations]},
        "unidentified": [{"kind": d.kind, "exponents": d.exponents, "spread_log": d.spread, "text": d.text()}
                         for d in fit.directions],
        "residual_rms": {s: {"value": v, "unit": UNITS[s]} for s, v in fit.residual_rms.items()},
        "model_fits": fit.model_fits,
        "fit_quality": {s: {"residual_rms": fit.residual_rms[s], "noise_level": fit.noise_levels[s],
                            "residual_to_noise": finite_or_none(fit.residual_rms[s] / fit.noise_levels[s])
                            if fit.noise_levels[s] > 0 else None,
                            "input_correlation": fit.input_correlations[s], "explained": s not in fit.misfits}
                        for s in fit.residual_rms},
        "initial_state": fit.initial_state,
        "uncertainty_box": None if fit.box is None else fit.box.record(),
        "friction_test": fit.friction_test or {"tested": False},
        "delay_test": fit.delay_test or {"tested": False},
        "flags": list(fit.flags),
        "prior_shift_in_standard_errors": fit.prior_shift,
        "fitted_speed_tf": _coefficients(transfer_functions(fit.spec).speed_tf),
        "solver": {"method": "single shooting, IPOPT with the Gauss-Newton Hessian", "status": fit.status,
                   "cost": fit.cost, "samples": fit.samples, "rk4_substeps": fit.substeps,
                   "starts": list(fit.starts)},
    }


def _contact_section(fit: ContactFit) -> dict:
    return {
        "stiffness": {"value": fit.stiffness, "standard_error": fit.stiffness_error,
                      "interval": list(fit.stiffness_interval), "unit": "N m/rad"},
        "damping": {"value": fit.damping, "standard_error": fit.damping_error,
                    "interval": None if fit.damping_interval is None else list(fit.damping_interval),
                    "unit": "N m s/rad", "written": fit.spec.environment.damping, "note": fit.damping_note},
        "confidence": fit.confidence,
        "surface": {"known": fit.surface_known, "positions": list(fit.surfaces), "unit": "rad"},
        "presses": [{"start_time": p.start_time, "end_time": p.end_time, "samples": p.samples,
                     "stiffness": p.stiffness, "stiffness_interval": list(p.stiffness_interval), "surface": p.surface,
                     "usable": p.usable, "damping_fitted": p.damping_fitted}
                    for p in fit.presses],
        "dropped_presses": [{"start_time": t, "rows": rows} for t, rows in fit.dropped],
        "rows_with_torque_not_past_surface": {"count": fit.excluded[0], "first_line": fit.excluded[1] or None},
        "presses_consistent": fit.consistent,
        "suggested_stiffness_range": list(fit.suggested_range),
        "residual_rms": {"value": fit.residual_rms, "unit": "N m"},
        "speed_source": fit.speed_source,
        "contact_samples": fit.samples,
    }


def identification_to_dict(fit: MotorFit | ContactFit, log: Log, spec: Spec, spec_source: str) -> dict:
    """identify.json's content (module docstring)."""
    section = _motor_section(fit) if isinstance(fit, MotorFit) else _contact_section(fit)
    return {
        "schema": IDENTIFY_SCHEMA,
        "tool_version": TOOL_VERSION,
        "kind": log.kind,
        "log": {"path": log.path, "sha256": file_sha256(log.path), "rows": int(len(log.time)),
                "columns": list(log.columns), "ignored_columns": list(log.ignored),
                "duration": float(log.time[-1] - log.time[0])},
        "spec": {"source": spec_source, "hash": spec_hash(spec)},
        "identified_spec": {"file": IDENTIFIED_SPEC, "hash": spec_hash(fit.spec)},
        log.kind: section,
        "environment": environment(),
    }


def _header(fit: MotorFit | ContactFit, log: Log, spec_source: str) -> list[str]:
    lines = [f"# Identified by fimp identify {TOOL_VERSION} from {log.path} ({log.kind.replace('_', '-')} log,",
             f"# {len(log.time)} rows), starting from {spec_source}. identify.json holds the errors and the fit.", "#"]
    if isinstance(fit, MotorFit):
        if not fit.model_fits:
            lines.append("# THE MODEL DOES NOT FIT THE LOG (identify.json fit_quality): the values below are a "
                         "least-squares answer, not estimates")
        for e in fit.estimates:
            status = (f"{e.value:.6g} {e.unit}, one standard error {e.standard_error:.2g} (identified)"
                      if e.identified
                      else f"{e.value:.6g} {e.unit}: NOT identified ({e.reason}); the value fits the log, "
                           "placed along what the log cannot see by the spec's values")
            lines.append(f"# {e.name} = {status}")
        if fit.emf_tied:
            lines.append("# motor.emf_constant = motor.torque_constant (identify.emf_equals_torque_constant)")
        for d in fit.directions:
            lines.append(f"# unidentified ({d.kind}): {d.text()}")
        lines += (_friction_lines(fit) + _delay_lines(fit) + [f"# FLAGGED: {flag}" for flag in fit.flags]
                  + _box_lines(fit))
    else:
        lines.append(f"# environment.stiffness = {fit.stiffness:.6g} N m/rad, {100 * fit.confidence:g} % interval "
                     f"[{fit.stiffness_interval[0]:.6g}, {fit.stiffness_interval[1]:.6g}]")
        margin = fit.spec.identify.stiffness_margin
        lines.append(f"# environment.stiffness_range = [{fit.suggested_range[0]:.6g}, {fit.suggested_range[1]:.6g}]:"
                     f" the {len(fit.presses)} press(es)' intervals, their lowest end / {margin:g} and highest x "
                     f"{margin:g} (identify.stiffness_margin); it covers only the surfaces the log touched")
        if not fit.consistent:
            lines.append("# the presses differ beyond their intervals: the surface is not one stiffness "
                         "(identify.json lists each press)")
        lines.append(f"# environment.damping: {fit.damping_note}")
    return lines + [""]


def _delay_lines(fit: MotorFit) -> list[str]:
    test = fit.delay_test
    if not test:
        return []
    low, top = test["searched_rows"]
    return [f"# identify.command_delay_samples estimated among {low} … {top} rows (the input's "
            f"identify.command_delay_samples … max_command_delay_samples; the fit's profile likelihood): "
            f"{test['reason']}",
            f"#   {test['controller_note']}"]


def _friction_lines(fit: MotorFit) -> list[str]:
    test = fit.friction_test
    if not test:
        return []
    return [f"# loads.coulomb_friction tested (identify.friction = \"auto\"): {test.get('reason', '')}"]


def _box_lines(fit: MotorFit) -> list[str]:
    """Where every [uncertainty] number came from (:mod:`fuzzimp.design.identify.box`)."""
    box = fit.box
    if box is None:
        return []
    if not box.built:
        return [f"# [uncertainty] is the input spec's, NOT from the fit: no box was built ({box.refused})"]
    lines = [f"# [uncertainty]: the smallest box holding the estimate's confidence ellipsoid at "
             f"identify.confidence_sigma = {box.sigma:g} standard errors (marginal errors, correlations included;"
             + (f" the linearised estimate puts the truth in it with probability at least {box.coverage:.3g})"
                if box.coverage is not None else ")")]
    lines += [f"#   {row.text(box.sigma)}" for row in box.rows]
    if box.estimated_outside:
        lines.append("#   estimated but outside the box (it has no field for them; verified at the estimate): "
                     + ", ".join(box.estimated_outside))
    return lines


def _plot_motor(fit: MotorFit) -> bytes:
    signals = list(fit.measured)
    fig, axes = plt.subplots(2, len(signals), figsize=(WIDE, 5.2), squeeze=False, sharex=True,
                             gridspec_kw={"height_ratios": [2.2, 1]})
    for k, s in enumerate(signals):
        top, bottom = axes[0, k], axes[1, k]
        top.plot(fit.time, fit.measured[s], color="#888888", lw=0.8, label="measured")
        top.plot(fit.time, fit.simulated[s], color="#1f5fa8", lw=1.0, label="simulated (identified)")
        top.set_title(f"{s} [{UNITS[s]}]", fontsize=10)
        bottom.plot(fit.time, fit.measured[s] - fit.simulated[s], color=FAIL_COLOUR, lw=0.6)
        bottom.set_xlabel("time [s]")
        bottom.set_ylabel(f"residual [{UNITS[s]}]", fontsize=9)
        if k == 0:
            top.legend(fontsize=8, loc="best")
    _layout(fig, left=0.9, hspace=0.25, wspace=0.45)
    return _png(fig)


def _plot_contact(fit: ContactFit) -> bytes:
    fig, ax = plt.subplots(figsize=(WIDE * 0.7, 4.4))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, p in enumerate(fit.presses):
        if not p.usable:
            continue
        colour = colours[k % len(colours)]
        ax.plot(p.penetration * 1e3, p.torque, ".", ms=2, color=colour, alpha=0.35)
        depth = np.array([0.0, float(np.max(p.penetration))])
        ax.plot(depth * 1e3, p.stiffness * depth, "-", lw=1.2, color=colour,
                label=f"press {k + 1} (t = {p.start_time:.3g} s): K_e = {p.stiffness:.4g} N m/rad")
    ax.set_xlabel("penetration θ − θ_e [mrad] (each press's own θ_e)")
    ax.set_ylabel("torque [N m]")
    damping = "" if fit.damping is None else f", D_e = {fit.damping:.3g} N m s/rad"
    ax.set_title(f"measured (dots), each press's K_e (penetration) (lines)\nall presses together: "
                 f"K_e = {fit.stiffness:.4g} N m/rad{damping}", fontsize=9)
    if len(fit.presses) <= 12:
        ax.legend(fontsize=7, loc="upper left")
    _layout(fig, left=0.8, top=0.6)
    return _png(fig)


def write_identification(stage: str | os.PathLike[str], fit: MotorFit | ContactFit, log: Log, spec: Spec,
                         spec_source: str) -> list[str]:
    """Write identify.json, identified.toml and the figure into ``stage``; returns the file names."""
    stage = Path(stage)
    data = identification_to_dict(fit, log, spec, spec_source)
    (stage / IDENTIFY_FILE).write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    (stage / IDENTIFIED_SPEC).write_text("\n".join(_header(fit, log, spec_source)) + spec_to_toml(fit.spec),
                                         encoding="utf-8")
    return [IDENTIFY_FILE, IDENTIFIED_SPEC, *write_identify_figures(stage, fit)]



def write_identify_figures(stage: str | os.PathLike[str], fit: MotorFit | ContactFit) -> list[str]:
    """The fit's figure (fit.png or contact.png) into ``stage``; returns its name."""
    name = "fit.png" if isinstance(fit, MotorFit) else "contact.png"
    (Path(stage) / name).write_bytes(_plot_motor(fit) if isinstance(fit, MotorFit) else _plot_contact(fit))
    return [name]


def commissioned_spec(identified: Spec, rounds: int) -> Spec:
    """The spec ``fimp commission`` designs and verifies: the identified one with
    ``design.max_rounds`` the run's budget and the box certificate on."""
    return dataclasses.replace(identified, design=dataclasses.replace(identified.design, max_rounds=rounds),
                               verify=dataclasses.replace(identified.verify, box_certificate=True))


def commission_identification(motor: MotorFit, free_log: Log, surface: ContactFit | None, contact_log: Log | None,
                              start: Spec, source: str, rounds: int, spec: Spec | None = None
                              ) -> tuple[dict, list[str]]:
    """``fimp commission``'s identify.json (schema :data:`COMMISSION_IDENTIFY_SCHEMA`: each log's
    identification as ``fimp identify`` records it, the box's derivation, the spec they make) and
    identified.toml's header lines."""
    data = {"schema": COMMISSION_IDENTIFY_SCHEMA, "tool_version": TOOL_VERSION,
            "start_spec": {"source": source, "hash": spec_hash(start)},
            "free_space": identification_to_dict(motor, free_log, start, source),
            "contact": None if surface is None else identification_to_dict(surface, contact_log, motor.spec,
                                                                           "the free-space fit's spec"),
            "identified_spec": None if spec is None else {"file": IDENTIFIED_SPEC, "hash": spec_hash(spec)},
            "design_rounds_budget": rounds}
    for part in ("free_space", "contact"):
        if data[part] is not None:
            del data[part]["identified_spec"]  # each part's own spec is a step; the commission's is above
    lines = _header(motor, free_log, source)[:-1]
    if surface is not None:
        lines += ["#"] + _header(surface, contact_log, "the free-space fit's spec")[:-1]
    lines += ["#", f"# design.max_rounds = {rounds}: fimp commission's budget of worst-case rounds (the design "
                   "stops as soon as nothing is violated); verify.box_certificate = true", ""]
    return data, lines
