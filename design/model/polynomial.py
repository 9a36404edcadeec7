"""A CasADi SX function of one scalar variable on an interval, evaluated as the exact polynomial it is.

:func:`polynomial_outputs` runs a function's instruction list on polynomials instead of numbers:
one input entry is the variable ``v = centre + half σ`` (σ in [-1, 1]), every other input a
number, and each instruction's result is the coefficient vector of a polynomial in σ. Sums and
products are exact polynomial operations (in floating point), so the outputs are the function's
polynomials on the interval, coefficients and degree together, with no derivatives taken and no
fitting. Anything that would not be a polynomial stops the evaluation with :class:`NotPolynomial`:

* a division by, or a transcendental function (tanh, cos, exp, sqrt, ...) of, an expression that
  depends on the variable;
* a comparison (``<``, ``<=``, ``==``, ``fmin``, ``fmax``, ``fabs``, ``if_else``) whose outcome
  changes inside the interval. A comparison is decided for the whole interval when the difference
  of its operands has Bernstein coefficients of one strict sign (then the difference has that sign
  at every σ in [-1, 1]), or is identically zero; otherwise the branch of the graph may switch
  inside the interval, which a single polynomial cannot represent. Narrower intervals may decide it.

So a returned polynomial is the function itself at every point of the interval, on the branches
it takes there (all of them proved constant over the interval).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["BranchSwitch", "NotPolynomial", "polynomial_outputs", "bernstein_coefficients"]

DECIDE_RTOL = 1e-12  # a Bernstein coefficient within this (relative) of zero decides no sign


class NotPolynomial(ValueError):
    """The function is not one polynomial in the variable on the interval; the message says where."""


class BranchSwitch(NotPolynomial):
    """A comparison of the graph is not decided on the interval: on a narrower one it may be."""


class _Opaque:
    """A value that is not a polynomial of the variable (a tanh of it, say), kept with why: it
    stops the evaluation only if it reaches an output other than through a product with an
    exact zero (Coulomb friction of 0 N m times its tanh is 0 at every point)."""

    __slots__ = ("why",)

    def __init__(self, why: str) -> None:
        self.why = why


def bernstein_coefficients(coefficients: np.ndarray) -> np.ndarray:
    """Bernstein coefficients on σ ∈ [-1, 1] of ``Σ_j c_j σ^j`` (``coefficients`` along axis 0)."""
    from fuzzimp.certificate import bernstein_vertices

    c = np.asarray(coefficients, float)
    return bernstein_vertices(c.reshape(c.shape[0], 1, 1)).reshape(c.shape) if c.ndim == 1 else bernstein_vertices(c)


def _sign(poly: np.ndarray) -> int | None:
    """+1 / -1 when ``poly`` has that strict sign on all of [-1, 1], 0 when it is identically 0, else None."""
    if poly.size == 1:
        return int(np.sign(poly[0]))
    if not np.any(poly):
        return 0
    b = bernstein_coefficients(poly)
    tol = DECIDE_RTOL * float(np.max(np.abs(b)))
    if np.all(b > tol):
        return 1
    if np.all(b < -tol):
        return -1
    return None


def _add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if a.size < b.size:
        a, b = b, a
    out = a.copy()
    out[: b.size] += b
    return out


_UNARY = {
    ca.OP_SQRT: math.sqrt, ca.OP_EXP: math.exp, ca.OP_LOG: math.log, ca.OP_SIN: math.sin, ca.OP_COS: math.cos,
    ca.OP_TAN: math.tan, ca.OP_ASIN: math.asin, ca.OP_ACOS: math.acos, ca.OP_ATAN: math.atan,
    ca.OP_SINH: math.sinh, ca.OP_COSH: math.cosh, ca.OP_TANH: math.tanh, ca.OP_FLOOR: math.floor,
    ca.OP_CEIL: math.ceil, ca.OP_ERF: math.erf, ca.OP_EXPM1: math.expm1, ca.OP_LOG1P: math.log1p,
    ca.OP_ASINH: math.asinh, ca.OP_ACOSH: math.acosh, ca.OP_ATANH: math.atanh,
}
_NAMES = {getattr(ca, name): name[3:].lower() for name in dir(ca) if name.startswith("OP_")}


def _apply(op: int, x, y, refuse, where: str):
    """One instruction on polynomials (``refuse(why, kind)`` builds the error naming it)."""
    one, zero = np.ones(1), np.zeros(1)
    if op == ca.OP_ASSIGN:
        return x
    if op == ca.OP_ADD:
        return _add(x, y)
    if op == ca.OP_SUB:
        return _add(x, -y)
    if op == ca.OP_NEG:
        return -x
    if op == ca.OP_TWICE:
        return 2.0 * x
    if op == ca.OP_MUL:
        return np.convolve(x, y)
    if op == ca.OP_SQ:
        return np.convolve(x, x)
    if op in (ca.OP_DIV, ca.OP_INV):
        denominator = y if op == ca.OP_DIV else x
        if denominator.size > 1:
            raise refuse("by an expression of the variable")
        return (x if op == ca.OP_DIV else one) / denominator[0]
    if op in (ca.OP_CONSTPOW, ca.OP_POW):
        if y.size > 1:
            raise refuse("with an exponent that depends on the variable")
        if x.size == 1:
            return np.array([x[0] ** y[0]])
        if not (float(y[0]).is_integer() and y[0] >= 0):
            raise refuse("of the variable with a non-integer exponent")
        out = one
        for _ in range(int(y[0])):
            out = np.convolve(out, x)
        return out
    if op in (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE):
        sign = _sign(_add(y, -x))  # sign of y - x
        if sign is None:
            raise refuse("of operands whose order changes inside the interval", BranchSwitch)
        return one if {ca.OP_LT: sign > 0, ca.OP_LE: sign >= 0, ca.OP_EQ: sign == 0,
                      ca.OP_NE: sign != 0}[op] else zero
    if op in (ca.OP_FMIN, ca.OP_FMAX):
        sign = _sign(_add(y, -x))
        if sign is None:
            raise refuse("of operands whose order changes inside the interval", BranchSwitch)
        return (x if sign >= 0 else y) if op == ca.OP_FMIN else (y if sign >= 0 else x)
    if op in (ca.OP_FABS, ca.OP_SIGN):
        sign = _sign(x)
        if sign is None:
            raise refuse("of an expression whose sign changes inside the interval", BranchSwitch)
        return (x if sign >= 0 else -x) if op == ca.OP_FABS else np.array([float(sign)])
    if op in (ca.OP_NOT, ca.OP_AND, ca.OP_OR, ca.OP_IF_ELSE_ZERO):
        if x.size > 1 or (op in (ca.OP_AND, ca.OP_OR) and y.size > 1):
            raise refuse("of a condition that depends on the variable")
        if op == ca.OP_NOT:
            return one if x[0] == 0 else zero
        if op == ca.OP_AND:
            return one if (x[0] != 0 and y[0] != 0) else zero
        if op == ca.OP_OR:
            return one if (x[0] != 0 or y[0] != 0) else zero
        return y if x[0] != 0 else zero
    if op in _UNARY:
        return (np.array([_UNARY[op](x[0])]) if x.size == 1 else
                _Opaque(f"{_NAMES.get(op, op)} of an expression of the variable ({where})"))
    raise refuse("is not supported by the polynomial evaluation")


def polynomial_outputs(function: ca.Function, inputs: list, variable: tuple[int, int], centre: float,
                       half: float) -> list[np.ndarray]:
    """Each output of an SX ``function`` as polynomials in σ, the variable ``centre + half σ``.

    ``inputs`` are the numeric inputs (dense arrays); ``variable = (input index, entry index)``
    names the entry replaced by the variable. Returns, per output, an array of shape
    (degree + 1, rows, columns) (dense, structural zeros included), ``out[j]`` multiplying σ^j.

    Raises
    ------
    NotPolynomial
        If an instruction is not a polynomial operation on the interval (module docstring).

    Examples
    --------
    >>> k = ca.SX.sym("k")
    >>> f = ca.Function("f", [k], [ca.vertcat(k * k + 1, ca.fmax(k, 0) * 2)])
    >>> out = polynomial_outputs(f, [0.0], (0, 0), 3.0, 1.0)  # k = 3 + σ on [2, 4]
    >>> out[0][:, :, 0].tolist()  # (3 + σ)² + 1 = 10 + 6σ + σ², and 2 (3 + σ)
    [[10.0, 6.0], [6.0, 2.0], [1.0, 0.0]]
    >>> try:  # k = σ on [-1, 1]: fmax(k, 0) switches at 0
    ...     polynomial_outputs(f, [0.0], (0, 0), 0.0, 1.0)
    ... except NotPolynomial as exc:
    ...     print(exc)
    fmax of operands whose order changes inside the interval (instruction 6)
    """
    if not function.is_a("SXFunction"):
        raise TypeError("polynomial_outputs needs an SX function")
    values = [np.asarray(v, float).ravel(order="F") for v in inputs]
    work: list[np.ndarray] = [np.zeros(1)] * function.sz_w()
    outputs = [np.zeros((1, function.nnz_out(i))) for i in range(function.n_out())]
    var_in, var_nz = variable
    zero = np.zeros(1)
    for k in range(function.n_instructions()):
        op = function.instruction_id(k)
        args = function.instruction_input(k)
        res = function.instruction_output(k)
        if op == ca.OP_INPUT:
            i, nz = args
            work[res[0]] = np.array([centre, half]) if (i, nz) == (var_in, var_nz) else np.array([values[i][nz]])
            continue
        if op == ca.OP_OUTPUT:
            i, nz = res
            poly = work[args[0]]
            if isinstance(poly, _Opaque):
                raise NotPolynomial(f"output {i} entry {nz} depends on a {poly.why}: not a polynomial")
            if poly.size > outputs[i].shape[0]:
                outputs[i] = np.vstack([outputs[i], np.zeros((poly.size - outputs[i].shape[0], outputs[i].shape[1]))])
            outputs[i][: poly.size, nz] = poly
            continue
        if op == ca.OP_CONST:
            work[res[0]] = np.array([function.instruction_constant(k)])
            continue
        x = work[args[0]]
        y = work[args[1]] if len(args) > 1 else None

        def refuse(why: str, kind: type[NotPolynomial] = NotPolynomial) -> NotPolynomial:
            return kind(f"{_NAMES.get(op, op)} {why} (instruction {k})")

        opaque = next((v for v in (x, y) if isinstance(v, _Opaque)), None)
        if opaque is not None:
            other = y if x is opaque else x
            exact_zero = isinstance(other, np.ndarray) and other.size == 1 and other[0] == 0.0
            # 0 * v and "if 0 then v" are 0 whatever v is (v finite: a real evaluation has a number)
            kills = exact_zero and (op == ca.OP_MUL or (op == ca.OP_IF_ELSE_ZERO and other is x))
            work[res[0]] = zero if kills else opaque
            continue
        work[res[0]] = _apply(op, x, y, refuse, f"instruction {k}")
    shaped = []
    for i, table in enumerate(outputs):
        sparsity = function.sparsity_out(i)
        rows, cols = sparsity.get_triplet()
        dense = np.zeros((table.shape[0], sparsity.size1(), sparsity.size2()))
        dense[:, rows, cols] = table
        shaped.append(dense)
    return shaped
