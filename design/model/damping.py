"""The self-adjusting fuzzy damping of Figure 10 as a :class:`design.model.loop.DampingLaw`.

B(k) = B_t + K_B · u(E/T_E, EC/T_EC), with u the seed's 49-rule Mamdani FIS on normalised
universes [-1, 1] (inputs saturate at the edge, as the ±n saturation of eqs. 24-25 does), E
the force error T_L − T_d [N m] and EC its change per second [N m/s]. The loop then bounds B
to [B_min, B_max] and applies the rate limit. The FIS enters the closed-loop graph as a CasADi
expression (continuous: :func:`design.fuzzy.fis_function`; quantized table of eqs. 23-30:
:func:`design.fuzzy.table_function`), so simulation, linearisation and code generation all
use the same law. ``q = (T_E, T_EC, K_B, σ_1..σ_21)`` are parameters of the graph, not
constants, so an optimiser can vary the scaling and the membership widths.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from fuzzimp.design.fuzzy import (
    FuzzySystem,
    QuantizerSpec,
    build_table_controller,
    default_fis,
    fis_function,
    membership_widths,
    table_function,
    with_smooth_operators,
)
from fuzzimp.design.model.loop import DampingLaw
from fuzzimp.design.spec import FUZZY_WIDTHS, Fuzzy, Spec

__all__ = ["damping_fis", "physical_fis", "fuzzy_damping_law", "law_parameters_for", "LAW_PARAMETERS",
           "fuzzy_record", "SURFACE_POINTS"]

SURFACE_POINTS = 41  # per input axis of the recorded control surface

LAW_PARAMETERS = ("error_range", "change_range", "output_gain")  # then the FUZZY_WIDTHS sigmas


def damping_fis(fuzzy: Fuzzy) -> FuzzySystem:
    """The normalised FIS of a ``[fuzzy]`` section (operators and widths as configured)."""
    fis = default_fis(widths=fuzzy.widths or None)
    return with_smooth_operators(fis) if fuzzy.operators == "smooth" else fis


@functools.lru_cache(maxsize=16)
def fuzzy_damping_law(fuzzy: Fuzzy) -> DampingLaw:
    """The damping law of a ``[fuzzy]`` section (cached: building the table takes a moment)."""
    fis = damping_fis(fuzzy)
    if fuzzy.controller == "table":
        table = build_table_controller(
            fis, QuantizerSpec(levels=fuzzy.levels, stages=fuzzy.stages, companding=fuzzy.companding),
            mode="exact" if fuzzy.operators == "smooth" else "matlab")
        core = table_function(table)
    else:
        # Widths are a graph input, so the optimiser can shape the membership functions.
        core = fis_function(fis, method="smooth" if fuzzy.operators == "smooth" else "matlab", symbolic_widths=True)
    error = ca.SX.sym("force_error")
    rate = ca.SX.sym("force_rate")
    nominal = ca.SX.sym("nominal_damping")
    q = ca.SX.sym("q", len(LAW_PARAMETERS) + FUZZY_WIDTHS)
    x = ca.vertcat(ca.fmin(ca.fmax(error / q[0], -1), 1), ca.fmin(ca.fmax(rate / q[1], -1), 1))
    # The table is precomputed from the spec's widths, so its q widths are ignored.
    u = core(x)[0] if fuzzy.controller == "table" else core(x, q[len(LAW_PARAMETERS):])
    damping = nominal + q[2] * u[0]
    function = ca.Function("fuzzy_damping", [error, rate, nominal, q], [damping],
                           ["force_error", "force_rate", "nominal_damping", "q"], ["damping"])
    name = f"fuzzy-{fuzzy.controller}-{fuzzy.operators}"
    if fuzzy.controller == "table":
        name += f"-n{fuzzy.levels}-s{fuzzy.stages}" + (f"-mu{fuzzy.companding:g}" if fuzzy.companding else "")
    return DampingLaw(name=name, function=function, n_parameters=len(LAW_PARAMETERS) + FUZZY_WIDTHS)


def law_parameters_for(spec: Spec) -> np.ndarray:
    """``q`` of the spec's damping law (empty for fixed damping).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec, Fuzzy
    >>> q = law_parameters_for(Spec(fuzzy=Fuzzy(enabled=True)))
    >>> [float(v) for v in q[:3]], q.size  # T_E, T_EC, K_B, then the 21 membership widths
    ([0.05, 0.5, 0.5], 24)
    """
    if not spec.fuzzy.enabled:
        return np.zeros(0)
    widths = membership_widths(damping_fis(spec.fuzzy))
    return np.concatenate([[getattr(spec.fuzzy, name) for name in LAW_PARAMETERS], widths])


def physical_fis(fuzzy: Fuzzy) -> FuzzySystem:
    """The damping FIS in physical units, as a MATLAB user would build it.

    Inputs E [N m] on [−T_E, T_E] and EC [N m/s] on [−T_EC, T_EC], output ΔB [N m s/rad] on
    [−K_B, K_B]; widths scaled with their universes. ``evaluate(physical_fis(f), [[E, EC]])``
    equals K_B · u(E/T_E, EC/T_EC) for inputs inside the universes.

    Raises
    ------
    SpecError
        ``output_gain`` is 0 (a degenerate output universe cannot be written).

    Examples
    --------
    >>> from fuzzimp.design.spec import Fuzzy
    >>> fis = physical_fis(Fuzzy(error_range=0.05, change_range=0.5, output_gain=0.5))
    >>> [v.range for v in (*fis.inputs, *fis.outputs)]
    [(-0.05, 0.05), (-0.5, 0.5), (-0.5, 0.5)]
    """
    from fuzzimp.errors import SpecError

    if fuzzy.output_gain <= 0:
        raise SpecError("fuzzy.output_gain", fuzzy.output_gain, "> 0 to build a FIS in physical units")
    normalised = membership_widths(default_fis(widths=fuzzy.widths or None))
    scale = np.repeat([fuzzy.error_range, fuzzy.change_range, fuzzy.output_gain], 7)
    fis = default_fis((-fuzzy.error_range, fuzzy.error_range), (-fuzzy.change_range, fuzzy.change_range),
                      (-fuzzy.output_gain, fuzzy.output_gain), widths=normalised * scale)
    return with_smooth_operators(fis) if fuzzy.operators == "smooth" else fis


def fuzzy_record(fuzzy: Fuzzy) -> dict | None:
    """The damping FIS in physical units as plain data, for the run folder's ``fuzzy.json``.

    ``{"inputs": [...], "outputs": [...]}`` (each ``{"name", "range", "terms": [{"name",
    "shape", "params"}]}``), ``"rule_table"`` (consequent term names, rows = E terms, columns =
    EC terms), ``"surface"`` (``x`` E [N m], ``y`` EC [N m/s], ``z`` ΔB [N m s/rad] on a
    SURFACE_POINTS² grid, evaluated in the spec's operator mode, MATLAB's 101-point centroid
    for "matlab") and the quantization/output settings. None when the law is off or has no
    output range (output_gain = 0). The report draws from this record and never evaluates.
    """
    if not fuzzy.enabled or fuzzy.output_gain <= 0:
        return None
    import numpy as np

    from fuzzimp.design.fuzzy import evaluate

    fis = physical_fis(fuzzy)

    def variable(v) -> dict:
        return {"name": v.name, "range": [float(v.range[0]), float(v.range[1])],
                "terms": [{"name": t.name, "shape": t.shape, "params": [float(p) for p in t.params]} for t in v.terms]}

    e_terms, ec_terms = (len(v.terms) for v in fis.inputs)
    out_names = [t.name for t in fis.outputs[0].terms]
    table = [["" for _ in range(ec_terms)] for _ in range(e_terms)]
    for rule in fis.rules:
        i, j = rule.antecedent
        if i > 0 and j > 0 and rule.consequent[0] > 0:
            table[i - 1][j - 1] = out_names[rule.consequent[0] - 1]
    x = np.linspace(*fis.inputs[0].range, SURFACE_POINTS)
    y = np.linspace(*fis.inputs[1].range, SURFACE_POINTS)
    X, Y = np.meshgrid(x, y)
    mode = "exact" if fuzzy.operators == "smooth" else "matlab"
    Z = evaluate(fis, np.column_stack([X.ravel(), Y.ravel()]), mode=mode)[:, 0].reshape(X.shape)
    return {
        "inputs": [variable(v) for v in fis.inputs], "outputs": [variable(v) for v in fis.outputs],
        "rule_table": table, "operators": fuzzy.operators, "controller": fuzzy.controller,
        "damping_range": [fuzzy.damping_min, fuzzy.damping_max], "output_gain": fuzzy.output_gain,
        "surface": {"x": x.tolist(), "y": y.tolist(), "z": Z.tolist(), "mode": mode,
                    "note": "continuous FIS; a table controller quantizes it (eqs. 23-30)"
                    if fuzzy.controller == "table" else "the controller's FIS"},
    }
