"""Membership functions with MATLAB's parameter order and semantics.

Every function is written once and evaluated either with NumPy (vectorised, any array
shape) or with CasADi (``SX``/``MX``/``DM`` expressions): the backend is chosen from the
types of ``x`` and ``params``, so the numeric and symbolic paths cannot drift apart.
Parameters follow the Fuzzy Logic Toolbox exactly, e.g. ``gaussmf(x, [sigma, c])``.

Piecewise shapes branch in Python on *numeric* breakpoints (``a == b`` and the like are
decided once, when the expression is built), and in the backend only on ``x``; this keeps
NumPy from dividing by zero in unselected branches and keeps CasADi graphs small.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from fuzzimp.errors import SpecError

__all__ = [
    "MEMBERSHIP_SHAPES",
    "gaussmf",
    "trimf",
    "trapmf",
    "gbellmf",
    "gauss2mf",
    "sigmf",
    "smf",
    "zmf",
    "pimf",
    "membership_value",
    "validate_membership_params",
]

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)


@dataclass(frozen=True, slots=True)
class _Backend:
    """Element-wise primitives of one numeric backend."""

    exp: Callable[[Any], Any]
    where: Callable[[Any, Any, Any], Any]
    minimum: Callable[[Any, Any], Any]
    maximum: Callable[[Any, Any], Any]
    fabs: Callable[[Any], Any]
    power: Callable[[Any, Any], Any]


_NUMPY = _Backend(np.exp, np.where, np.minimum, np.maximum, np.abs, np.power)
_CASADI = _Backend(ca.exp, ca.if_else, ca.fmin, ca.fmax, ca.fabs, ca.power)


def _backend(x: Any, params: Sequence[Any]) -> tuple[_Backend, Any]:
    """Pick the backend from the argument types; NumPy inputs become float arrays."""
    if isinstance(x, _CASADI_TYPES) or any(isinstance(p, _CASADI_TYPES) for p in params):
        return _CASADI, x
    return _NUMPY, np.asarray(x, dtype=float)


def _gaussian(be: _Backend, x: Any, sigma: Any, centre: Any) -> Any:
    return be.exp(-((x - centre) ** 2) / (2.0 * sigma**2))


def gaussmf(x: Any, params: Sequence[Any]) -> Any:
    """Gaussian curve ``exp(-(x - c)^2 / (2 sigma^2))`` (MATLAB ``gaussmf``).

    Parameters
    ----------
    x : array_like or casadi.SX/MX
        Points of the universe, any shape [units of the variable].
    params : sequence of 2
        ``[sigma, c]``: standard deviation (> 0) and centre, same units as ``x``.
        ``sigma`` may be symbolic (membership-width optimisation).

    Returns
    -------
    ndarray or casadi expression
        Membership grades in (0, 1], shape of ``x``.

    Examples
    --------
    >>> import math
    >>> float(gaussmf(0.0, (1.0, 0.0))), round(float(gaussmf(1.0, (1.0, 0.0))), 12) == round(math.exp(-0.5), 12)
    (1.0, True)
    """
    be, x = _backend(x, params)
    sigma, centre = params
    with np.errstate(under="ignore"):
        return _gaussian(be, x, sigma, centre)


def trimf(x: Any, params: Sequence[float]) -> Any:
    """Triangle with feet ``a``, ``c`` and peak ``b`` (MATLAB ``trimf``).

    Parameters
    ----------
    x : array_like or casadi.SX/MX
        Points of the universe, any shape.
    params : sequence of 3
        ``[a, b, c]`` with ``a <= b <= c``. ``a == b`` or ``b == c`` give a vertical side,
        exactly as MATLAB (grade 1 at ``x == b``).

    Returns
    -------
    ndarray or casadi expression
        Grades in [0, 1], shape of ``x``.

    Examples
    --------
    >>> [float(v) for v in trimf(np.array([0.0, 0.5, 1.0, 1.5, 3.0]), (0.0, 1.0, 2.0))]
    [0.0, 0.5, 1.0, 0.5, 0.0]
    """
    be, x = _backend(x, params)
    a, b, c = (float(p) for p in params)
    left = (x - a) / (b - a) if a < b else be.where(x >= b, 1.0, 0.0)
    right = (c - x) / (c - b) if b < c else be.where(x <= b, 1.0, 0.0)
    return be.maximum(be.minimum(left, right), 0.0)


def trapmf(x: Any, params: Sequence[float]) -> Any:
    """Trapezoid with feet ``a``, ``d`` and shoulders ``b``, ``c`` (MATLAB ``trapmf``).

    Parameters
    ----------
    x : array_like or casadi.SX/MX
        Points of the universe, any shape.
    params : sequence of 4
        ``[a, b, c, d]`` with ``a <= b <= c <= d``.

    Returns
    -------
    ndarray or casadi expression
        Grades in [0, 1], shape of ``x``.

    Examples
    --------
    >>> [float(v) for v in trapmf(np.array([0.0, 0.5, 1.5, 2.5, 3.0]), (0.0, 1.0, 2.0, 3.0))]
    [0.0, 0.5, 1.0, 0.5, 0.0]
    """
    be, x = _backend(x, params)
    a, b, c, d = (float(p) for p in params)
    # MATLAB: rising side is 1 from x >= b, falling side is 1 up to x <= c.
    rise = be.minimum(be.maximum((x - a) / (b - a), 0.0), 1.0) if a < b else be.where(x >= b, 1.0, 0.0)
    fall = be.minimum(be.maximum((d - x) / (d - c), 0.0), 1.0) if c < d else be.where(x <= c, 1.0, 0.0)
    return be.minimum(rise, fall)


def gbellmf(x: Any, params: Sequence[float]) -> Any:
    """Generalised bell ``1 / (1 + |(x - c)/a|^(2b))`` (MATLAB ``gbellmf``).

    Parameters
    ----------
    x : array_like or casadi.SX/MX
        Points of the universe, any shape.
    params : sequence of 3
        ``[a, b, c]``: half-width ``a > 0``, slope exponent ``b > 0``, centre ``c``.

    Returns
    -------
    ndarray or casadi expression
        Grades in (0, 1], shape of ``x``.

    Examples
    --------
    The generalised bell 1 / (1 + |(x − c)/a|^(2b)) is 1/2 at x = c ± a:

    >>> float(gbellmf(2.0, (1.0, 3.0, 1.0))), float(gbellmf(1.0, (1.0, 3.0, 1.0)))
    (0.5, 1.0)
    """
    be, x = _backend(x, params)
    a, b, c = params
    # MATLAB evaluates ((x - c)/a)^2 first, then raises it to b.
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + be.power(((x - c) / a) ** 2, b))


def gauss2mf(x: Any, params: Sequence[Any]) -> Any:
    """Two-sided Gaussian (MATLAB ``gauss2mf``).

    Left of ``c1`` the curve is ``gaussmf(x, [sig1, c1])``, right of ``c2`` it is
    ``gaussmf(x, [sig2, c2])``; the two factors are multiplied, as in MATLAB, so the
    plateau between the centres is 1 when ``c1 <= c2``.

    Parameters
    ----------
    x : array_like or casadi.SX/MX
        Points of the universe, any shape.
    params : sequence of 4
        ``[sig1, c1, sig2, c2]`` with both ``sig > 0``.

    Returns
    -------
    ndarray or casadi expression
        Grades in (0, 1], shape of ``x``.

    Examples
    --------
    Flat (= 1) between the two centres:

    >>> [float(v) for v in gauss2mf(np.array([0.0, 0.5, 1.0]), (1.0, 0.0, 1.0, 1.0))]
    [1.0, 1.0, 1.0]
    """
    be, x = _backend(x, params)
    sig1, c1, sig2, c2 = params
    with np.errstate(under="ignore"):
        left = be.where(x <= c1, _gaussian(be, x, sig1, c1), 1.0)
        right = be.where(x >= c2, _gaussian(be, x, sig2, c2), 1.0)
    return left * right


def sigmf(x: Any, params: Sequence[float]) -> Any:
    """Sigmoid ``1 / (1 + exp(-a (x - c)))`` (MATLAB ``sigmf``).

    Parameters
    ----------
    x : array_like or casadi.SX/MX
        Points of the universe, any shape.
    params : sequence of 2
        ``[a, c]``: slope [1/units] (sign gives the direction) and crossover point.

    Returns
    -------
    ndarray or casadi expression
        Grades in [0, 1], shape of ``x``.

    Examples
    --------
    >>> float(sigmf(2.0, (5.0, 2.0)))  # 1 / (1 + exp(−a (x − c))) is 1/2 at x = c
    0.5
    """
    be, x = _backend(x, params)
    a, c = params
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + be.exp(-a * (x - c)))


def _s_curve(be: _Backend, x: Any, a: float, b: float) -> Any:
    """Rising quadratic spline of ``smf`` for ``a < b``."""
    middle = 0.5 * (a + b)
    with np.errstate(over="ignore"):  # far from [a, b] the unselected branches overflow harmlessly
        lower = 2.0 * ((x - a) / (b - a)) ** 2
        upper = 1.0 - 2.0 * ((x - b) / (b - a)) ** 2
    return be.where(x <= a, 0.0, be.where(x <= middle, lower, be.where(x <= b, upper, 1.0)))


def smf(x: Any, params: Sequence[float]) -> Any:
    """S-shaped quadratic spline from 0 at ``a`` to 1 at ``b`` (MATLAB ``smf``).

    Parameters
    ----------
    x : array_like or casadi.SX/MX
        Points of the universe, any shape.
    params : sequence of 2
        ``[a, b]``. As in MATLAB, ``a >= b`` gives the step ``x >= (a + b)/2``.

    Returns
    -------
    ndarray or casadi expression
        Grades in [0, 1], shape of ``x``.

    Examples
    --------
    >>> [float(v) for v in smf(np.array([0.0, 1.0, 2.0]), (0.0, 2.0))]  # 0, the midpoint 1/2, 1
    [0.0, 0.5, 1.0]
    """
    be, x = _backend(x, params)
    a, b = (float(p) for p in params)
    if a >= b:
        return be.where(x >= 0.5 * (a + b), 1.0, 0.0)
    return _s_curve(be, x, a, b)


def zmf(x: Any, params: Sequence[float]) -> Any:
    """Z-shaped quadratic spline from 1 at ``a`` to 0 at ``b`` (MATLAB ``zmf``).

    Parameters
    ----------
    x : array_like or casadi.SX/MX
        Points of the universe, any shape.
    params : sequence of 2
        ``[a, b]``. As in MATLAB, ``a >= b`` gives the step ``x <= (a + b)/2``.

    Returns
    -------
    ndarray or casadi expression
        Grades in [0, 1], shape of ``x``.

    Examples
    --------
    >>> [float(v) for v in zmf(np.array([0.0, 1.0, 2.0]), (0.0, 2.0))]  # the mirror of smf
    [1.0, 0.5, 0.0]
    """
    be, x = _backend(x, params)
    a, b = (float(p) for p in params)
    if a >= b:
        return be.where(x <= 0.5 * (a + b), 1.0, 0.0)
    middle = 0.5 * (a + b)
    with np.errstate(over="ignore"):
        upper = 1.0 - 2.0 * ((x - a) / (b - a)) ** 2
        lower = 2.0 * ((x - b) / (b - a)) ** 2
    return be.where(x <= a, 1.0, be.where(x <= middle, upper, be.where(x <= b, lower, 0.0)))


def pimf(x: Any, params: Sequence[float]) -> Any:
    """Pi-shaped curve ``smf(x, [a, b]) * zmf(x, [c, d])`` (MATLAB ``pimf``).

    Parameters
    ----------
    x : array_like or casadi.SX/MX
        Points of the universe, any shape.
    params : sequence of 4
        ``[a, b, c, d]``: foot, shoulder, shoulder, foot.

    Returns
    -------
    ndarray or casadi expression
        Grades in [0, 1], shape of ``x``.

    Examples
    --------
    >>> [float(v) for v in pimf(np.array([0.0, 1.0, 2.0, 3.0, 4.0]), (0.0, 1.0, 3.0, 4.0))]
    [0.0, 1.0, 1.0, 1.0, 0.0]
    """
    a, b, c, d = params
    return smf(x, [a, b]) * zmf(x, [c, d])


_FUNCTIONS: MappingProxyType[str, Callable[[Any, Sequence[Any]], Any]] = MappingProxyType({
    "gaussmf": gaussmf,
    "trimf": trimf,
    "trapmf": trapmf,
    "gbellmf": gbellmf,
    "gauss2mf": gauss2mf,
    "sigmf": sigmf,
    "smf": smf,
    "zmf": zmf,
    "pimf": pimf,
})

#: Supported shapes and their parameter names, in MATLAB order.
MEMBERSHIP_SHAPES: MappingProxyType[str, tuple[str, ...]] = MappingProxyType(
    {
        "gaussmf": ("sigma", "c"),
        "trimf": ("a", "b", "c"),
        "trapmf": ("a", "b", "c", "d"),
        "gbellmf": ("a", "b", "c"),
        "gauss2mf": ("sig1", "c1", "sig2", "c2"),
        "sigmf": ("a", "c"),
        "smf": ("a", "b"),
        "zmf": ("a", "b"),
        "pimf": ("a", "b", "c", "d"),
    }
)

_POSITIVE = MappingProxyType({"gaussmf": (0,), "gbellmf": (0, 1), "gauss2mf": (0, 2)})
_ORDERED = MappingProxyType({"trimf": (0, 1, 2), "trapmf": (0, 1, 2, 3)})


def validate_membership_params(shape: str, params: Sequence[float], field: str = "params") -> tuple[float, ...]:
    """Check a shape name and its parameters; return the parameters as floats.

    Parameters
    ----------
    shape : str
        One of :data:`MEMBERSHIP_SHAPES`.
    params : sequence of float
        MATLAB-ordered parameters.
    field : str, optional
        Dotted name used in the error, e.g. ``"force_error.NB.params"``.

    Returns
    -------
    tuple of float
        The parameters, converted.

    Raises
    ------
    SpecError
        Unknown shape, wrong number of parameters, non-finite values, a width that is
        not positive, or breakpoints out of order.
    """
    if shape not in MEMBERSHIP_SHAPES:
        raise SpecError(f"{field}.shape", shape, "one of " + ", ".join(MEMBERSHIP_SHAPES))
    names = MEMBERSHIP_SHAPES[shape]
    try:
        values = tuple(float(p) for p in params)
    except (TypeError, ValueError) as exc:
        raise SpecError(field, params, f"{len(names)} numbers {list(names)}") from exc
    if len(values) != len(names):
        raise SpecError(field, values, f"{len(names)} numbers {list(names)} for {shape}")
    for name, value in zip(names, values):
        if not math.isfinite(value):
            raise SpecError(f"{field}.{name}", value, "a finite number")
    for index in _POSITIVE.get(shape, ()):
        if values[index] <= 0.0:
            raise SpecError(f"{field}.{names[index]}", values[index], "a finite number > 0")
    ordered = _ORDERED.get(shape)
    if ordered and any(values[i] > values[j] for i, j in zip(ordered, ordered[1:])):
        raise SpecError(field, values, " <= ".join(names) + f" for {shape}")
    return values


def membership_value(shape: str, x: Any, params: Sequence[Any]) -> Any:
    """Evaluate the named membership function.

    Parameters
    ----------
    shape : str
        One of :data:`MEMBERSHIP_SHAPES`.
    x : array_like or casadi.SX/MX
        Points of the universe, any shape.
    params : sequence
        MATLAB-ordered parameters (numeric, or CasADi symbols for the widths).

    Returns
    -------
    ndarray or casadi expression
        Grades, shape of ``x``.

    Examples
    --------
    >>> float(membership_value("trimf", 0.5, (0.0, 1.0, 2.0)))
    0.5
    """
    try:
        function = _FUNCTIONS[shape]
    except KeyError:
        raise SpecError("shape", shape, "one of " + ", ".join(MEMBERSHIP_SHAPES)) from None
    return function(x, params)
