"""A CasADi SX function of scalar variables on a box, evaluated as the exact polynomial it is.

:func:`polynomial_outputs` runs a function's instruction list on polynomials instead of numbers:
one input entry is the variable ``v = centre + half σ`` (σ in [-1, 1]), every other input a
number, and each instruction's result is the coefficient vector of a polynomial in σ.
:func:`polynomial_tensor` does the same with several variables σ_1 … σ_m on [-1, 1]^m, an
input entry being any polynomial of them (two entries may share a variable) or the reciprocal
``1 / q(σ)`` of one (a parameter that the graph only divides by, such as an inertia: x / J is
then the polynomial x q); each result is a coefficient tensor, axis i holding the powers of σ_i. Sums and
products are exact polynomial operations (in floating point), so the outputs are the function's
polynomials on the interval, coefficients and degree together, with no derivatives taken and no
fitting. Anything that would not be a polynomial stops the evaluation with :class:`NotPolynomial`:

* a division by, or a transcendental function (tanh, cos, exp, sqrt, ...) of, an expression that
  depends on the variable (other than a division by a reciprocal input, which is its product);
* a comparison (``<``, ``<=``, ``==``, ``fmin``, ``fmax``, ``fabs``, ``if_else``) whose outcome
  changes inside the interval. A comparison is decided for the whole interval when the difference
  of its operands has Bernstein coefficients of one strict sign (then the difference has that sign
  at every point of the box), or is identically zero; otherwise the branch of the graph may switch
  inside the interval, which a single polynomial cannot represent. Narrower intervals may decide it.

So a returned polynomial is the function itself at every point of the interval, on the branches
it takes there (all of them proved constant over the interval).
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

__all__ = ["BranchSwitch", "NotPolynomial", "Reciprocal", "polynomial_outputs", "polynomial_tensor",
           "bernstein_coefficients"]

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


class Reciprocal:
    """An input entry that is ``1 / q`` for a polynomial ``q`` of the variables (a coefficient
    tensor of :func:`polynomial_tensor`'s shape): the box of a positive parameter J in
    [J_lo, J_hi] is the box of its reciprocal, so ``q = 1/J`` runs over [1/J_hi, 1/J_lo] and
    every ``x / J`` of the graph is the polynomial ``x q``. Used any other way than as a divisor,
    scaled by a number or added to an exact 0, it is not a polynomial (the evaluation refuses it)."""

    __slots__ = ("of",)

    def __init__(self, of: np.ndarray) -> None:
        self.of = np.asarray(of, float)


def bernstein_coefficients(coefficients: np.ndarray) -> np.ndarray:
    """Bernstein coefficients on [-1, 1]^m of a scalar polynomial's coefficient tensor (m = ndim)."""
    from fuzzimp.certificate import bernstein_tensor

    c = np.asarray(coefficients, float)
    return bernstein_tensor(c, c.ndim)


def _sign(value) -> int | None:
    """+1 / -1 when ``value`` has that strict sign on all of [-1, 1], 0 when it is identically 0, else None."""
    if not (np.all(np.isfinite(value)) if isinstance(value, np.ndarray) else math.isfinite(value)):
        raise NotPolynomial(f"a comparison with a value that is not finite ({value!r})")
    if not isinstance(value, np.ndarray):
        return (value > 0) - (value < 0)
    if not np.any(value):
        return 0
    b = bernstein_coefficients(value)
    tol = DECIDE_RTOL * float(np.max(np.abs(b)))
    if np.all(b > tol):
        return 1
    if np.all(b < -tol):
        return -1
    return None


# A value is a float (a constant on the box) or a coefficient array with one axis per variable.
def _add(a, b):
    if not isinstance(a, np.ndarray):
        if not isinstance(b, np.ndarray):
            return a + b
        a, b = b, a
    if not isinstance(b, np.ndarray):
        out = a.copy()
        out[(0,) * out.ndim] += b
        return out
    if a.ndim == 1:
        if a.size < b.size:
            a, b = b, a
        out = a.copy()
        out[: b.size] += b
        return out
    out = np.zeros(np.maximum(a.shape, b.shape))
    out[tuple(slice(0, n) for n in a.shape)] += a
    out[tuple(slice(0, n) for n in b.shape)] += b
    return out


def _mul(a, b):
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        if a.ndim == 1:
            return np.convolve(a, b)
        return _convolved(a, b)
    return a * b


def _convolved(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The product of two coefficient tensors of the same number of axes: every product of a
    non-zero coefficient of each added at the sum of their exponents (the exact sums, rounded),
    one ``bincount`` (scipy.signal's ``convolve`` did the same at the cost of importing
    scipy.signal, 1.5 s, into every process that proves a box)."""
    shape = tuple(x + y - 1 for x, y in zip(a.shape, b.shape))
    ia, ib = np.flatnonzero(a), np.flatnonzero(b)
    if ia.size == 0 or ib.size == 0:
        return np.zeros(shape)
    # each non-zero's flat index in the product's layout: its exponents, strided as the product
    flat_a = np.ravel_multi_index(np.unravel_index(ia, a.shape), shape)
    flat_b = np.ravel_multi_index(np.unravel_index(ib, b.shape), shape)
    where = (flat_a[:, None] + flat_b[None, :]).ravel()
    terms = (a.ravel()[ia][:, None] * b.ravel()[ib][None, :]).ravel()
    return np.bincount(where, weights=terms, minlength=math.prod(shape)).reshape(shape)


_UNARY = {
    ca.OP_SQRT: math.sqrt, ca.OP_EXP: math.exp, ca.OP_LOG: math.log, ca.OP_SIN: math.sin, ca.OP_COS: math.cos,
    ca.OP_TAN: math.tan, ca.OP_ASIN: math.asin, ca.OP_ACOS: math.acos, ca.OP_ATAN: math.atan,
    ca.OP_SINH: math.sinh, ca.OP_COSH: math.cosh, ca.OP_TANH: math.tanh, ca.OP_FLOOR: math.floor,
    ca.OP_CEIL: math.ceil, ca.OP_ERF: math.erf, ca.OP_EXPM1: math.expm1, ca.OP_LOG1P: math.log1p,
    ca.OP_ASINH: math.asinh, ca.OP_ACOSH: math.acosh, ca.OP_ATANH: math.atanh,
}
_NAMES = {getattr(ca, name): name[3:].lower() for name in dir(ca) if name.startswith("OP_")}
_SPECIAL = (_Opaque, Reciprocal)
_FAST = {ca.OP_ADD: _add, ca.OP_SUB: lambda a, b: _add(a, -b), ca.OP_MUL: _mul}


def _refused(op: int, k: int, why: str, kind: type[NotPolynomial] = NotPolynomial) -> NotPolynomial:
    return kind(f"{_NAMES.get(op, op)} {why} (instruction {k})")


def _apply(op: int, x, y, k: int):
    """One instruction on values (floats or coefficient arrays); ``k`` names it in an error."""
    poly_x, poly_y = isinstance(x, np.ndarray), isinstance(y, np.ndarray)
    if op == ca.OP_ASSIGN:
        return x
    if op == ca.OP_NEG:
        return -x
    if op == ca.OP_TWICE:
        return 2.0 * x
    if op == ca.OP_SQ:
        return _mul(x, x)
    if op in (ca.OP_DIV, ca.OP_INV):
        denominator = y if op == ca.OP_DIV else x
        if isinstance(denominator, np.ndarray):
            raise _refused(op, k, "by an expression of the variable")
        return (x if op == ca.OP_DIV else 1.0) / denominator
    if op in (ca.OP_CONSTPOW, ca.OP_POW):
        if poly_y:
            raise _refused(op, k, "with an exponent that depends on the variable")
        if not poly_x:
            return x ** y
        if not (float(y).is_integer() and y >= 0):
            raise _refused(op, k, "of the variable with a non-integer exponent")
        out = 1.0
        for _ in range(int(y)):
            out = _mul(out, x)
        return out
    if op in (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE):
        sign = _sign(_add(y, -x))  # sign of y - x
        if sign is None:
            raise _refused(op, k, "of operands whose order changes inside the interval", BranchSwitch)
        return 1.0 if {ca.OP_LT: sign > 0, ca.OP_LE: sign >= 0, ca.OP_EQ: sign == 0,
                       ca.OP_NE: sign != 0}[op] else 0.0
    if op in (ca.OP_FMIN, ca.OP_FMAX):
        sign = _sign(_add(y, -x))
        if sign is None:
            raise _refused(op, k, "of operands whose order changes inside the interval", BranchSwitch)
        return (x if sign >= 0 else y) if op == ca.OP_FMIN else (y if sign >= 0 else x)
    if op in (ca.OP_FABS, ca.OP_SIGN):
        sign = _sign(x)
        if sign is None:
            raise _refused(op, k, "of an expression whose sign changes inside the interval", BranchSwitch)
        return (x if sign >= 0 else -x) if op == ca.OP_FABS else float(sign)
    if op in (ca.OP_NOT, ca.OP_AND, ca.OP_OR, ca.OP_IF_ELSE_ZERO):
        if poly_x or (op in (ca.OP_AND, ca.OP_OR) and poly_y):
            raise _refused(op, k, "of a condition that depends on the variable")
        if op == ca.OP_NOT:
            return 1.0 if x == 0 else 0.0
        if op == ca.OP_AND:
            return 1.0 if (x != 0 and y != 0) else 0.0
        if op == ca.OP_OR:
            return 1.0 if (x != 0 or y != 0) else 0.0
        return y if x != 0 else 0.0
    if op in _UNARY:
        return (float(_UNARY[op](x)) if not poly_x else
                _Opaque(f"{_NAMES.get(op, op)} of an expression of the variable (instruction {k})"))
    raise _refused(op, k, "is not supported by the polynomial evaluation")


@functools.lru_cache(maxsize=32)
def _program(function: ca.Function) -> tuple:
    """The function's instructions as (op, inputs, outputs, constant) tuples, read from CasADi once."""
    return tuple((function.instruction_id(k), tuple(function.instruction_input(k)),
                  tuple(function.instruction_output(k)),
                  function.instruction_constant(k) if function.instruction_id(k) == ca.OP_CONST else 0.0)
                 for k in range(function.n_instructions()))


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
    variable = (int(variable[0]), int(variable[1]))
    return polynomial_tensor(function, inputs, {variable: np.array([float(centre), float(half)])}, 1)


def polynomial_tensor(function: ca.Function, inputs: list, substitutions: dict, variables: int) -> list[np.ndarray]:
    """Each output of an SX ``function`` as a polynomial of ``variables`` variables σ_i ∈ [-1, 1].

    ``substitutions`` maps ``(input index, entry index)`` to what that entry is: a coefficient
    array with ``variables`` axes (``c[j_1, ..., j_m]`` multiplies ``σ_1^j_1 ... σ_m^j_m``) or a
    :class:`Reciprocal` of one; every other entry is the number in ``inputs``. Returns, per
    output, an array of shape (d_1 + 1, ..., d_m + 1, rows, columns), d_i its degree in σ_i.

    Examples
    --------
    >>> a, j = ca.SX.sym("a"), ca.SX.sym("j")
    >>> f = ca.Function("f", [a, j], [(a * a + 1) / j])
    >>> q = np.array([[0.5, 0.25]])  # 1/j = 0.5 + 0.25 σ_2: j in [4/3, 4]
    >>> (out,) = polynomial_tensor(f, [0.0, 0.0], {(0, 0): np.array([[2.0], [1.0]]),
    ...                                              (1, 0): Reciprocal(q)}, 2)  # a = 2 + σ_1
    >>> out[:, :, 0, 0].tolist()  # ((2 + σ_1)² + 1)(0.5 + 0.25 σ_2)
    [[2.5, 1.25], [2.0, 1.0], [0.5, 0.25]]
    """
    if not function.is_a("SXFunction"):
        raise TypeError("polynomial_outputs needs an SX function")
    if not all(function.sparsity_in(i).is_dense() for i in range(function.n_in())):
        raise TypeError("polynomial_outputs needs dense inputs (an input's nonzero index is its entry index)")
    values = [np.asarray(v, float).ravel(order="F") for v in inputs]
    substituted = {(int(i), int(nz)): v if isinstance(v, Reciprocal) else np.asarray(v, float)
                   for (i, nz), v in substitutions.items()}
    for key, v in substituted.items():
        if (v.of if isinstance(v, Reciprocal) else v).ndim != variables:
            raise ValueError(f"substitution {key} needs {variables} axes (one per variable)")
    work: list = [0.0] * function.sz_w()
    entries: list[list] = [[] for _ in range(function.n_out())]  # (nonzero, coefficients) per output
    for k, (op, args, res, constant) in enumerate(_program(function)):
        fast = _FAST.get(op)
        if fast is not None:
            x, y = work[args[0]], work[args[1]]
            if not (isinstance(x, _SPECIAL) or isinstance(y, _SPECIAL)):
                work[res[0]] = fast(x, y)
                continue
        if op == ca.OP_CONST:
            work[res[0]] = constant
            continue
        if op == ca.OP_INPUT:
            v = substituted.get(args)
            work[res[0]] = float(values[args[0]][args[1]]) if v is None else v
            continue
        if op == ca.OP_OUTPUT:
            i, nz = res
            value = work[args[0]]
            if isinstance(value, _Opaque):
                raise NotPolynomial(f"output {i} entry {nz} depends on a {value.why}: not a polynomial")
            if isinstance(value, Reciprocal):
                raise NotPolynomial(f"output {i} entry {nz} is the reciprocal of a polynomial: not a polynomial")
            value = np.asarray(value, float).reshape((1,) * variables) if not isinstance(value, np.ndarray) else value
            if not np.all(np.isfinite(value)):
                raise NotPolynomial(f"output {i} entry {nz} is not finite")
            entries[i].append((nz, value))
            continue
        x = work[args[0]]
        y = work[args[1]] if len(args) > 1 else None
        if isinstance(x, Reciprocal) or isinstance(y, Reciprocal):
            work[res[0]] = _reciprocal(op, x, y, k)
            continue
        opaque = next((v for v in (x, y) if isinstance(v, _Opaque)), None)
        if opaque is not None:
            other = y if x is opaque else x
            exact_zero = not isinstance(other, (np.ndarray, _Opaque)) and other == 0.0
            # 0 * v and "if 0 then v" are 0 whatever v is (v finite: a real evaluation has a number)
            kills = exact_zero and (op == ca.OP_MUL or (op == ca.OP_IF_ELSE_ZERO and other is x))
            work[res[0]] = 0.0 if kills else opaque
            continue
        try:
            with np.errstate(all="raise"):
                value = _apply(op, x, y, k)
        except (ArithmeticError, ValueError) as exc:  # 1/0, a log of a negative number, an overflow
            if isinstance(exc, NotPolynomial):
                raise
            raise _refused(op, k, f"cannot be evaluated here ({exc})") from None
        if isinstance(value, complex) or (isinstance(value, float) and not math.isfinite(value)) or (
                isinstance(value, np.ndarray) and not np.all(np.isfinite(value))):
            raise _refused(op, k, f"gives {value!r}, not finite real numbers")
        work[res[0]] = value
    shaped = []
    for i, found in enumerate(entries):
        sparsity = function.sparsity_out(i)
        rows, cols = sparsity.get_triplet()
        dims = np.max([v.shape for _, v in found], axis=0) if found else np.ones(variables, int)
        table = np.zeros((*dims, sparsity.nnz()))
        for nz, v in found:
            table[tuple(slice(0, n) for n in v.shape) + (nz,)] = v
        dense = np.zeros((*dims, sparsity.size1(), sparsity.size2()))
        dense[..., rows, cols] = table
        shaped.append(dense)
    return shaped


def _reciprocal(op: int, x, y, k: int):
    """An instruction with a :class:`Reciprocal` operand: a polynomial where it is one (x / (1/q)
    = x q), another reciprocal (c / q, a sign change, + 0), else a value that is not a polynomial."""
    def plain(v) -> bool:
        return not isinstance(v, _SPECIAL)

    if op == ca.OP_DIV and isinstance(y, Reciprocal) and plain(x):
        return _mul(x, y.of)
    if op == ca.OP_INV or op == ca.OP_ASSIGN:
        return x.of if op == ca.OP_INV else x
    if op == ca.OP_NEG:
        return Reciprocal(-x.of)
    if op == ca.OP_TWICE:
        return Reciprocal(0.5 * x.of)
    number = y if isinstance(x, Reciprocal) else x
    recip = x if isinstance(x, Reciprocal) else y
    if isinstance(number, float) and math.isfinite(number):
        if op == ca.OP_MUL:
            return 0.0 if number == 0.0 else Reciprocal(recip.of / number)  # c / q = 1 / (q / c)
        if op == ca.OP_DIV and recip is x and number != 0.0:
            return Reciprocal(recip.of * number)
        if op in (ca.OP_ADD, ca.OP_SUB) and number == 0.0:
            return recip if (op == ca.OP_ADD or recip is x) else Reciprocal(-recip.of)
    return _Opaque(f"{_NAMES.get(op, op)} of a reciprocal parameter, which the graph must only divide by "
                   f"(instruction {k})")
