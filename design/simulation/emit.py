"""The closed-loop step as C written from its own SX instructions, in parts that compile at once.

CasADi's ``CodeGenerator`` writes a step as one C function. gcc's time grows faster than a
function's length (register allocation and scheduling over thousands of live values), so the
MATLAB-mode fuzzy loop's sensitivity step (14,800 instructions) took 10-12 s at -O1 and ~30 s at
-O3 as one function, and its lane form 40 s at -O1. Here the step's instructions
(``Function.instruction_id/input/output/constant``) are written in order, one statement each,
cut into parts of :data:`PART_INSTRUCTIONS` instructions. Each part is a function on the step's
work vector ``w`` (passed by pointer: what one part leaves there the next reads) and the parts
are spread over translation units that the compiler builds at once, then links. The arithmetic
is the step's own in the same order; only where a value waits between two parts changes (a
register or memory), which does not change a bit of it.

Two forms share the table of operations: the scalar step (one run, ``double``; the C calling
convention CasADi's generated functions have, so the driver calls either) and the lane step
(:mod:`design.simulation.lanes`: each value a vector of ``FIMP_L`` runs). ``+ - * /`` are the C
operators, comparisons give the 1.0 / 0.0 CasADi computes, ``if_else_zero`` and fmin/fmax follow
the VM's rules (a NaN argument returns the other, a tie returns the first, as
``codegen.controller.inline_min_max`` writes them), libm functions are called (lane by lane in
the vector form). Every value is therefore computed by the same IEEE operations, in the same
order, as CasADi's C and the VM: tests/design/simulation/test_native.py and test_lanes.py hold the
results to the VM and the two forms to each other bit for bit. ``-std=c99`` keeps floating-point
contraction off, so no multiply-add is fused where the VM rounds twice, at any optimisation level.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

__all__ = ["PART_INSTRUCTIONS", "StepSource", "UnsupportedStep", "step_source"]

# Instructions per part function. gcc's time per instruction grows with the function (its RTL
# combiner over one long basic block took 76 % of a lane unit's time); on the MATLAB-mode
# sensitivity step (14,756 instructions, gcc 12, user CPU of the whole step): as one CasADi
# function 7.3 s at -O1 (~30 s at -O3); in parts of 1,500 4.2 s at -O1 and ~20 s for the lane
# form at -O2; in parts of 200, 2.6 s at -O1, 4.7 s at -O3 and 5.2 s for the lane form at -O2.
PART_INSTRUCTIONS = 200
# Translation units the parts are spread over: enough to keep two cores busy to the end, few
# enough that each compiler start (parsing math.h) stays a small share.
UNITS = 4


class UnsupportedStep(ValueError):
    """The step uses an operation or a sparsity the emitter does not write."""


_ARITH = {ca.OP_ADD: "{a} + {b}", ca.OP_SUB: "{a} - {b}", ca.OP_MUL: "{a} * {b}", ca.OP_DIV: "{a} / {b}"}
_TESTS = {ca.OP_LT: "{a} < {b}", ca.OP_LE: "{a} <= {b}", ca.OP_EQ: "{a} == {b}", ca.OP_NE: "{a} != {b}",
          ca.OP_AND: "({a} != 0) & ({b} != 0)", ca.OP_OR: "({a} != 0) | ({b} != 0)"}
_UNARY = {ca.OP_NEG: "-{a}", ca.OP_SQ: "{a} * {a}", ca.OP_TWICE: "{a} + {a}", ca.OP_INV: "1.0 / {a}",
          ca.OP_ASSIGN: "{a}"}
_LIBM = {ca.OP_EXP: "exp", ca.OP_LOG: "log", ca.OP_SQRT: "sqrt", ca.OP_FABS: "fabs", ca.OP_TANH: "tanh",
         ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan", ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil",
         ca.OP_ATAN: "atan", ca.OP_SINH: "sinh", ca.OP_COSH: "cosh", ca.OP_ERF: "erf", ca.OP_LOG1P: "log1p",
         ca.OP_EXPM1: "expm1"}
_LIBM2 = {ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow", ca.OP_ATAN2: "atan2", ca.OP_FMOD: "fmod",
          ca.OP_COPYSIGN: "copysign", ca.OP_HYPOT: "hypot"}
_NAMES = {getattr(ca, name): name for name in dir(ca) if name.startswith("OP_")}

# The scalar parts' prelude: fmin/fmax as the VM computes them (inline_min_max's selects).
SCALAR_HEAD = """
#include <math.h>
static inline double fimp_smin(double x, double y) { double t = y < x ? y : x; return x != x ? y : t; }
static inline double fimp_smax(double x, double y) { double t = y > x ? y : x; return x != x ? y : t; }
#define FIMP_HIDDEN __attribute__((visibility("hidden")))
"""


def literal(value: float) -> str:
    """A C double literal that reads back as ``value`` exactly (hex float; inf and NaN by name).

    Examples
    --------
    >>> literal(0.1), literal(float("-inf"))
    ('0x1.999999999999ap-4', '-INFINITY')
    """
    if value != value:
        return "NAN"
    if value in (float("inf"), float("-inf")):
        return "INFINITY" if value > 0 else "-INFINITY"
    return value.hex()


def _statement(step: ca.Function, k: int, shared: tuple[int, ...], vector: bool) -> str:
    """Instruction ``k`` of ``step`` as one C statement on ``w``: doubles, or lane vectors."""
    op, ins, outs = step.instruction_id(k), step.instruction_input(k), step.instruction_output(k)
    a = f"w[{ins[0]}]" if ins else ""
    b = f"w[{ins[1]}]" if len(ins) > 1 else ""
    target = f"w[{outs[0]}]" if outs else ""
    if op == ca.OP_INPUT:
        if not vector:
            return f"w[{outs[0]}] = i{ins[0]}[{ins[1]}];"
        src = (f"(fimp_v) {{0}} + i{ins[0]}[{ins[1]}]" if ins[0] in shared
               else f"*(const fimp_vu*) (i{ins[0]} + {ins[1]} * FIMP_L)")
        return f"w[{outs[0]}] = {src};"
    if op == ca.OP_OUTPUT:
        if not vector:
            return f"o{outs[0]}[{outs[1]}] = w[{ins[0]}];"
        return f"*(fimp_vu*) (o{outs[0]} + {outs[1]} * FIMP_L) = w[{ins[0]}];"
    if op == ca.OP_CONST:
        value = literal(float(step.instruction_constant(k)))
        return f"{target} = {'(fimp_v) {0} + ' if vector else ''}{value};"
    if op in _ARITH:
        return f"{target} = {_ARITH[op].format(a=a, b=b)};"
    if op in _TESTS:
        test = _TESTS[op].format(a=a, b=b)
        return f"{target} = FIMP_ONE({test});" if vector else f"{target} = ({test}) ? 1.0 : 0.0;"
    if op == ca.OP_NOT:
        return f"{target} = FIMP_ONE({a} == 0);" if vector else f"{target} = ({a} == 0) ? 1.0 : 0.0;"
    if op == ca.OP_IF_ELSE_ZERO:  # CasADi's (a ? b : 0): b where a != 0 (NaN counts as true), else +0
        return (f"{target} = (fimp_v) ((fimp_m) {b} & ({a} != 0));" if vector
                else f"{target} = ({a} != 0) ? {b} : 0.0;")
    if op in (ca.OP_FMIN, ca.OP_FMAX):
        name = ("fimp_v" if vector else "fimp_s") + ("min" if op == ca.OP_FMIN else "max")
        return f"{target} = {name}({a}, {b});"
    if op in _UNARY:
        return f"{target} = {_UNARY[op].format(a=a)};"
    if op in _LIBM:
        if vector:
            return f"for (l = 0; l < FIMP_L; ++l) {target}[l] = {_LIBM[op]}({a}[l]);"
        return f"{target} = {_LIBM[op]}({a});"
    if op in _LIBM2:
        if vector:
            return f"for (l = 0; l < FIMP_L; ++l) {target}[l] = {_LIBM2[op]}({a}[l], {b}[l]);"
        return f"{target} = {_LIBM2[op]}({a}, {b});"
    raise UnsupportedStep(f"the step emitter does not write {_NAMES.get(op, op)}")


@dataclass(frozen=True, slots=True)
class StepSource:
    """A step written in parts: ``declarations`` of the part functions, ``calls`` to them in order
    (the body of the step), and ``units``, the parts' definitions, each a translation unit after
    its prelude (the types and helpers the statements use)."""

    declarations: str
    calls: str
    units: tuple[str, ...]
    work: int  # entries of w


def check_dense(step: ca.Function) -> None:
    """UnsupportedStep where an input or output of ``step`` is sparse (the emitter indexes nonzeros
    as entries)."""
    for k in range(step.n_in()):
        if not step.sparsity_in(k).is_dense():
            raise UnsupportedStep(f"input {k} of the step is sparse")
    for k in range(step.n_out()):
        if not step.sparsity_out(k).is_dense():
            raise UnsupportedStep(f"output {k} of the step is sparse")


def step_source(step: ca.Function, prefix: str, vector: bool, shared: tuple[int, ...] = (1,),
                part_instructions: int = PART_INSTRUCTIONS, units: int = UNITS) -> StepSource:
    """``step``'s instructions as C part functions ``<prefix>_part_<k>`` (``part_instructions``
    each, spread over at most ``units`` translation units) on a work vector of
    doubles (``vector`` False) or of lane vectors ``fimp_v`` (True; inputs in ``shared`` are one
    column for every lane, the others hold nonzero ``i`` of lane ``l`` at ``[i * FIMP_L + l]``).

    Raises
    ------
    UnsupportedStep
        An operation outside the table above, or a sparse input or output.

    Examples
    --------
    >>> x = ca.SX.sym("x", 2)
    >>> f = ca.Function("f", [x], [ca.vertcat(ca.fmin(x[0], x[1]), ca.exp(-x[0]))])
    >>> written = step_source(f, "demo", vector=False)
    >>> print(written.calls, end="")
      demo_part_0(i0, o0, w);
    >>> print(written.units[0].split("{", 1)[1])
    <BLANKLINE>
      int l; (void) l;
      w[0] = i0[0];
      w[1] = i0[1];
      w[1] = fimp_smin(w[0], w[1]);
      o0[0] = w[1];
      w[0] = -w[0];
      w[0] = exp(w[0]);
      o0[1] = w[0];
    }
    <BLANKLINE>
    """
    check_dense(step)
    kind = "fimp_v" if vector else "double"
    params = ", ".join([f"const double* restrict i{k}" for k in range(step.n_in())]
                       + [f"double* restrict o{k}" for k in range(step.n_out())] + [f"{kind}* restrict w"])
    names = ", ".join([f"i{k}" for k in range(step.n_in())] + [f"o{k}" for k in range(step.n_out())] + ["w"])
    n = step.n_instructions()
    bounds = list(range(0, n, part_instructions)) + [n]
    parts = []
    for j, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
        body = "\n".join(f"  {_statement(step, k, shared, vector)}" for k in range(lo, hi))
        parts.append(f"FIMP_HIDDEN void {prefix}_part_{j}({params}) {{\n  int l; (void) l;\n{body}\n}}\n")
    declarations = "".join(f"FIMP_HIDDEN void {prefix}_part_{j}({params});\n" for j in range(len(parts)))
    per_unit = max(1, -(-len(parts) // units))
    grouped = tuple("".join(parts[j:j + per_unit]) for j in range(0, len(parts), per_unit))
    calls = "".join(f"  {prefix}_part_{j}({names});\n" for j in range(len(parts)))
    return StepSource(declarations, calls, grouped, max(step.sz_w(), 1))
