"""The same Mamdani systems as CasADi expressions, for optimisation and code generation.

Two transcriptions of one :class:`~design.fuzzy.system.FuzzySystem`:

``method="matlab"``
    Any operator set. The output range is sampled at 101 points exactly as
    ``evaluate(fis, x, mode="matlab")`` and defuzzified discretely (centroid, bisector,
    mom, som, lom). Piecewise, so only sub-gradients; ~1,500 nodes for the default system.

``method="smooth"``
    The smooth operator set (AND = prod, OR = probor, implication = prod, aggregation
    = sum, centroid) with Gaussian output terms. The aggregate is ``sum_g S_g m_g(y)``
    and its centroid over the bounded output range is

        y* = sum_g S_g M1_g / sum_g S_g M0_g,
        M0_g = sigma sqrt(pi/2) [erf((b - c)/(sigma sqrt 2)) - erf((a - c)/(sigma sqrt 2))],
        M1_g = c M0_g + sigma^2 [g(a) - g(b)],

    the continuous centroid, i.e. ``evaluate(fis, x, mode="exact")``. For the default
    system that is 14 exponentials and ~150 multiply-adds: small enough to sit inside a
    10,000-step ``Function.mapaccum`` at 1 kHz.

Both share the rule plan (:func:`~design.fuzzy.plan.rule_plan`) and the membership
formulas (:mod:`design.fuzzy.membership`) with the NumPy engine, so the paths are one
definition evaluated two ways; tests hold them together to 1e-9.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from fuzzimp.errors import SpecError
from fuzzimp.design.fuzzy.exact import gaussian_moments
from fuzzimp.design.fuzzy.plan import MATLAB_POINTS, OutputPlan, output_grid, rule_plan
from fuzzimp.design.fuzzy.membership import membership_value
from fuzzimp.design.fuzzy.system import FuzzySystem, MembershipFunction, membership_widths

__all__ = ["FIS_METHODS", "fis_function", "fis_expression", "require_smooth"]

FIS_METHODS = ("smooth", "matlab")

_SQRT_HALF_PI = math.sqrt(0.5 * math.pi)
_SQRT2 = math.sqrt(2.0)


def require_smooth(fis: FuzzySystem) -> None:
    """Raise unless ``fis`` uses the smooth operator set with Gaussian output terms.

    Parameters
    ----------
    fis : FuzzySystem

    Raises
    ------
    SpecError
        Naming the first offending field.

    Examples
    --------
    >>> from fuzzimp.design.fuzzy.system import default_fis, with_smooth_operators
    >>> require_smooth(with_smooth_operators(default_fis()))  # passes silently
    >>> require_smooth(default_fis())  # min/max
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: ...
    """
    hint = "use with_smooth_operators(fis), or method='matlab'"
    required = {"and_method": "prod", "implication": "prod", "aggregation": "sum", "defuzzification": "centroid"}
    for name, value in required.items():
        if getattr(fis, name) != value:
            raise SpecError(f"fis.{name}", getattr(fis, name), f"{value!r} for the smooth closed form", hint)
    if any(r.connective == "or" for r in fis.rules) and fis.or_method != "probor":
        raise SpecError("fis.or_method", fis.or_method, "'probor' (OR rules present) for the smooth closed form", hint)
    for variable in fis.outputs:
        for term in variable.terms:
            if term.shape != "gaussmf":
                raise SpecError(f"{variable.name}.{term.name}.shape", term.shape, "'gaussmf' output terms for the smooth closed form", hint)


def _term_expression(term: MembershipFunction, x: ca.SX | ca.DM, width: ca.SX | None) -> ca.SX:
    params = (width, term.params[1]) if width is not None else term.params
    return membership_value(term.shape, x, params)


def _width_lookup(fis: FuzzySystem, widths: ca.SX | None) -> dict[tuple[str, int, int], ca.SX]:
    """Map (group, variable, term) of each gaussmf term to its symbolic width."""
    if widths is None:
        return {}
    slots = [
        (group, v, t)
        for group in ("inputs", "outputs")
        for v, variable in enumerate(getattr(fis, group))
        for t, term in enumerate(variable.terms)
        if term.shape == "gaussmf"
    ]
    if widths.numel() != len(slots):
        raise SpecError("widths", widths.shape, f"{len(slots)} symbols, one per gaussmf term")
    return {slot: widths[k] for k, slot in enumerate(slots)}


def _combine(values: Sequence[ca.SX], method: str) -> ca.SX:
    result = values[0]
    for value in values[1:]:
        if method == "min":
            result = ca.fmin(result, value)
        elif method == "max":
            result = ca.fmax(result, value)
        elif method == "prod":
            result = result * value
        else:
            result = result + value - result * value
    return result


def _group_strengths(out: OutputPlan, strengths: list[ca.SX]) -> list[ca.SX]:
    bounds = list(out.starts) + [len(out.rule_order)]
    groups = []
    for start, stop in zip(bounds[:-1], bounds[1:]):
        members = [strengths[r] for r in out.rule_order[start:stop]]
        if out.merge == "sum":
            groups.append(sum(members[1:], members[0]))
        else:  # "max" merges exactly; "none" groups hold one rule each
            groups.append(_combine(members, "max"))
    return groups


def _gauss_moments(sigma: ca.SX | float, centre: float, low: float, high: float) -> tuple[ca.SX, ca.SX]:
    if isinstance(sigma, float):
        # Numeric widths: evaluate once in double precision and embed constants.
        m0, m1 = gaussian_moments(sigma, centre, low, high)
        return ca.DM(m0), ca.DM(m1)
    scale = sigma * _SQRT2
    area = sigma * _SQRT_HALF_PI * (ca.erf((high - centre) / scale) - ca.erf((low - centre) / scale))
    g_low = ca.exp(-((low - centre) ** 2) / (2.0 * sigma**2))
    g_high = ca.exp(-((high - centre) ** 2) / (2.0 * sigma**2))
    return area, centre * area + sigma**2 * (g_low - g_high)


def _ratio_or_middle(numerator: ca.SX, total: ca.SX, middle: float) -> ca.SX:
    fired = total > 0
    # Guard the division so the unused branch never produces NaN derivatives.
    return ca.if_else(fired, numerator / ca.if_else(fired, total, 1.0), middle)


def _grid_defuzzify(aggregate: ca.SX, y: np.ndarray, method: str, middle: float) -> ca.SX:
    grid = ca.DM(y)
    total = ca.sum1(aggregate)
    if method == "centroid":
        return _ratio_or_middle(ca.dot(grid, aggregate), total, middle)
    if method == "bisector":
        # MATLAB returns the first sample where the running sum reaches half; with a
        # non-decreasing running sum its index is the count of samples still below half.
        below = ca.sum1(ca.cumsum(aggregate) < 0.5 * total)
        step = (y[-1] - y[0]) / (len(y) - 1)
        return ca.if_else(total > 0, y[0] + step * below, middle)
    peak = ca.mmax(aggregate)
    at_peak = aggregate == peak
    if method == "mom":
        return ca.if_else(total > 0, ca.dot(grid, at_peak) / ca.sum1(at_peak), middle)
    magnitude = ca.DM(np.abs(y))
    if method == "som":
        best = ca.mmin(ca.if_else(at_peak, magnitude, ca.inf))
    else:
        best = ca.mmax(ca.if_else(at_peak, magnitude, -ca.inf))
    # Among maximisers of that |y|, MATLAB keeps the first, i.e. the smallest y.
    chosen = ca.mmin(ca.if_else(at_peak * (magnitude == best), grid, ca.inf))
    return ca.if_else(total > 0, chosen, middle)


def fis_expression(fis: FuzzySystem, x: ca.SX, *, method: str = "smooth", widths: ca.SX | None = None) -> ca.SX:
    """Crisp outputs of ``fis`` as a CasADi expression of ``x`` (and ``widths``).

    Parameters
    ----------
    fis : FuzzySystem
    x : casadi.SX of shape (n_inputs, 1)
        Inputs [units of each input].
    method : {"smooth", "matlab"}, optional
        Transcription, see the module docstring.
    widths : casadi.SX of shape (n_widths, 1), optional
        Symbolic sigmas of every ``gaussmf`` term in
        :func:`~design.fuzzy.system.membership_widths` order (inputs then outputs,
        variable-major then term); ``None`` embeds the numeric sigmas of ``fis``.

    Returns
    -------
    casadi.SX of shape (n_outputs, 1)

    Examples
    --------
    >>> import casadi as ca
    >>> from fuzzimp.design.fuzzy.system import default_fis, with_smooth_operators
    >>> x = ca.SX.sym("x", 2)
    >>> y = fis_expression(with_smooth_operators(default_fis()), x)
    >>> y.shape, bool(ca.depends_on(y, x))
    ((1, 1), True)
    """
    if method not in FIS_METHODS:
        raise SpecError("method", method, "one of " + ", ".join(FIS_METHODS))
    if method == "smooth":
        require_smooth(fis)
    if x.numel() != len(fis.inputs):
        raise SpecError("x", x.shape, f"{len(fis.inputs)} inputs")
    plan = rule_plan(fis)
    width_of = _width_lookup(fis, widths)
    extended = []
    for i, variable in enumerate(fis.inputs):
        grades = [_term_expression(t, x[i], width_of.get(("inputs", i, k))) for k, t in enumerate(variable.terms)]
        extended.append(grades + [1.0 - g for g in grades] + [ca.SX(1.0), ca.SX(0.0)])
    strengths = []
    for r, rule in enumerate(fis.rules):
        values = [extended[i][plan.columns[i][r]] for i in range(len(fis.inputs))]
        strength = _combine(values, fis.or_method if plan.is_or[r] else fis.and_method)
        strengths.append(strength * rule.weight if rule.weight != 1.0 else strength)
    outputs = []
    for o, (variable, out) in enumerate(zip(fis.outputs, plan.outputs)):
        if out.rule_order.size == 0:
            outputs.append(ca.SX(out.middle))
            continue
        groups = _group_strengths(out, strengths)
        term_index = [variable.terms.index(t) for t in out.terms]
        group_widths = [width_of.get(("outputs", o, k)) for k in term_index]
        if method == "smooth":
            numerator, total = ca.SX(0.0), ca.SX(0.0)
            for strength, term, width, negated in zip(groups, out.terms, group_widths, out.negated):
                m0, m1 = _gauss_moments(width if width is not None else term.params[0], term.params[1], out.low, out.high)
                if negated:
                    m0, m1 = (out.high - out.low) - m0, 0.5 * (out.high**2 - out.low**2) - m1
                numerator += strength * m1
                total += strength * m0
            outputs.append(_ratio_or_middle(numerator, total, out.middle))
            continue
        y = output_grid(variable, MATLAB_POINTS)
        aggregate = None
        for strength, term, width, negated in zip(groups, out.terms, group_widths, out.negated):
            grade = _term_expression(term, ca.DM(y), width) if width is not None else ca.DM(np.asarray(term(y), dtype=float))
            grade = 1.0 - grade if negated else grade
            implied = ca.fmin(strength, grade) if fis.implication == "min" else strength * grade
            if aggregate is None:
                aggregate = implied if fis.aggregation != "probor" else 1.0 - implied
            elif fis.aggregation == "max":
                aggregate = ca.fmax(aggregate, implied)
            elif fis.aggregation == "sum":
                aggregate = aggregate + implied
            else:  # probor: carry prod(1 - s) and complement at the end
                aggregate = aggregate * (1.0 - implied)
        if fis.aggregation == "probor":
            aggregate = 1.0 - aggregate
        outputs.append(_grid_defuzzify(aggregate, y, fis.defuzzification, out.middle))
    return ca.vertcat(*outputs)


def fis_function(fis: FuzzySystem, *, method: str = "smooth", symbolic_widths: bool = False, name: str | None = None) -> ca.Function:
    """``fis`` as a named CasADi Function.

    Parameters
    ----------
    fis : FuzzySystem
    method : {"smooth", "matlab"}, optional
        ``"smooth"`` (default) is the closed-form continuous centroid of the smooth
        operator set and equals ``evaluate(fis, x, mode="exact")``; ``"matlab"`` is the
        101-point ``evalfis`` transcription for any operators and equals
        ``evaluate(fis, x, mode="matlab")``.
    symbolic_widths : bool, optional
        Add an input ``"widths"`` holding every ``gaussmf`` sigma, in
        :func:`~design.fuzzy.system.membership_widths` order, so an optimiser can vary them.
    name : str, optional
        Function name; default ``"<fis.name>_<method>"``.

    Returns
    -------
    casadi.Function
        Inputs ``x`` (n_inputs x 1) [and ``widths`` (n_widths x 1)], output ``y``
        (n_outputs x 1).

    Examples
    --------
    The CasADi closed form of the smooth (prod/sum) system equals the numpy engine's exact mode:

    >>> import numpy as np
    >>> from fuzzimp.design.fuzzy.inference import evaluate
    >>> from fuzzimp.design.fuzzy.system import default_fis, with_smooth_operators
    >>> fis = with_smooth_operators(default_fis())
    >>> f = fis_function(fis)
    >>> x = np.array([0.3, -0.2])
    >>> bool(abs(float(f(x)) - evaluate(fis, [x], "exact")[0, 0]) < 1e-12)
    True
    """
    x = ca.SX.sym("x", len(fis.inputs))
    inputs, names = [x], ["x"]
    widths = None
    if symbolic_widths:
        widths = ca.SX.sym("widths", membership_widths(fis).size)
        inputs.append(widths)
        names.append("widths")
    y = fis_expression(fis, x, method=method, widths=widths)
    return ca.Function(name or f"{fis.name}_{method}", inputs, [y], names, ["y"])
