"""The closed-loop step over several runs at once: C emitted from the step's own SX instructions,
each value a vector of runs ("lanes"), so one instruction of the step advances every lane.

CasADi's ``CodeGenerator`` writes a step as scalar C, one run at a time; the compiler cannot
vectorise across runs it never sees together. Here the same SX Function is walked instruction by
instruction (``Function.instruction_id/input/output/constant``) and each becomes one statement on
GCC/Clang vector types of ``FIMP_L`` doubles: ``+ - * /`` are the vector operators, comparisons
give lane masks turned into the 1.0 / 0.0 CasADi computes, ``if_else_zero`` and fmin/fmax (the
VM's rules: a NaN argument returns the other, a tie returns the first, as
``codegen.controller.inline_min_max`` writes them for the scalar code) are bit selects, and libm functions (exp, tanh, ...) are called lane by
lane. Every lane is therefore computed by the same IEEE operations, in the same order, as the
scalar code and the VM: the results are the same bits (tests/design/simulation/test_lanes.py).
``-std=c99`` keeps floating-point contraction off, so no multiply-add is fused where the VM
rounds twice.

The lane count is the compiler's: 8 with AVX-512, 4 with AVX2 (the translation unit is built with
``-march=native``); otherwise 0 and the driver rolls every run on the scalar step, as it does for
a remainder of fewer than half the lanes. Side by side with the scalar step of the same library
(benchmarks/bench_lanes.py, one thread, 10.5 s window, two runs): the MATLAB-mode fuzzy loop
4.2-4.5x at 8-64 runs (3.2x and 4.4x at 200), fixed damping 1.5-1.8x, the smooth law 1.3-1.4x
(its 14 exp and 4 tanh a sample stay scalar libm calls: a vector exp would not round as libm's
does). A two-lane (SSE2) prototype ran the MATLAB-mode loop at 0.75x the scalar step, so
machines without AVX2 get none.
"""

from __future__ import annotations

import casadi as ca

from fuzzimp.design.simulation.emit import UnsupportedStep, step_source

__all__ = ["LANE_CFLAGS", "LANES", "MAX_LANES", "UnsupportedStep", "lane_source", "lane_units"]

# Doubles a vector holds, by the instruction set the compiler targets (its predefined macro), first
# match wins; none of these: no lanes. Callers that split batches keep groups whole with MAX_LANES
# (every count here divides it).
LANES = (("__AVX512F__", 8), ("__AVX2__", 4))
MAX_LANES = max(count for _, count in LANES)

# -O2, not -O3: at -O3 the same lane code measured 2-4x slower (0.6 against 0.26 s on the
# MATLAB-mode loop) and no faster to build. -march=native picks the vector width; the cache key
# holds what it resolves to (native.target_identity).
LANE_CFLAGS = ("-std=c99", "-O2", "-march=native", "-fPIC", "-fno-semantic-interposition", "-Wno-psabi")


_TYPES = """
#include <math.h>
#include <stdlib.h>
#include <string.h>
""" + "".join(f"#{'elif' if k else 'if'} defined({macro})\n#define FIMP_L {count}\n" for k, (macro, count) in enumerate(LANES)) + """\
#else
#define FIMP_L 0
#endif
#define FIMP_HIDDEN __attribute__((visibility("hidden")))
#if FIMP_L
typedef double fimp_v __attribute__((vector_size(8 * FIMP_L)));
typedef long long fimp_m __attribute__((vector_size(8 * FIMP_L)));
typedef double fimp_vu __attribute__((vector_size(8 * FIMP_L), aligned(8)));  /* unaligned loads */
#define FIMP_SEL(m, a, b) ((fimp_v) (((fimp_m) (a) & (m)) | ((fimp_m) (b) & ~(m))))
#define FIMP_ONE(m) ((fimp_v) ((m) & (fimp_m) ((fimp_v) {0} + 1.0)))
static inline fimp_v fimp_vmin(fimp_v x, fimp_v y) { fimp_v t = FIMP_SEL(y < x, y, x); return FIMP_SEL(x != x, y, t); }
static inline fimp_v fimp_vmax(fimp_v x, fimp_v y) { fimp_v t = FIMP_SEL(y > x, y, x); return FIMP_SEL(x != x, y, t); }
#endif
"""

_GROUP = """
int FIMP_PRE(const double** arg, double** res, long long int* iw, double* w, int mem);
int FIMP_PRE_work(long long int* sz_arg, long long int* sz_res, long long int* sz_iw, long long int* sz_w);

/* Roll runs first <= run < first + count (count <= FIMP_L) of `runs` in lockstep over n samples;
   lanes past count repeat the last run and are dropped. Layouts as fimp_rollout's. */
int fimp_lane_group(const double* z0, const double* R, long long n, long long first, long long count,
                    long long runs, double* Y, double* z_end) {
  long long sz_arg, sz_res, sz_iw, sz_w, k;
  long long* iw;
  double *w, *x, *next, *swap, *c, *hw, *y, *cz, *hz, *buf;
  const double* arg[1];
  double* res[1];
  int l, i, j, failed = 0;
  FIMP_PRE_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  iw = (long long*) malloc(sizeof(long long) * (size_t) (sz_iw > 0 ? sz_iw : 1));
  w = (double*) malloc(sizeof(double) * (size_t) (sz_w > 0 ? sz_w : 1));
  buf = (double*) malloc(sizeof(double) * (size_t) ((2 * FIMP_NX + FIMP_NC + FIMP_NW + FIMP_NY) * FIMP_L
                                                    + FIMP_NC + FIMP_NW + 1));
  if (!iw || !w || !buf) { free(iw); free(w); free(buf); return 1; }
  x = buf; next = x + FIMP_NX * FIMP_L; c = next + FIMP_NX * FIMP_L; hw = c + FIMP_NC * FIMP_L;
  y = hw + FIMP_NW * FIMP_L; cz = y + FIMP_NY * FIMP_L; hz = cz + FIMP_NC;
  for (l = 0; l < FIMP_L && !failed; ++l) {
    const double* z = z0 + (first + (l < count ? l : count - 1)) * FIMP_NZ;
    for (i = 0; i < FIMP_NX; ++i) x[i * FIMP_L + l] = z[i];
    for (i = 0; i < FIMP_NC; ++i) c[i * FIMP_L + l] = cz[i] = z[FIMP_NX + i];
    arg[0] = cz;
    res[0] = hz;
    failed = FIMP_PRE(arg, res, iw, w, 0);
    for (i = 0; i < FIMP_NW; ++i) hw[i * FIMP_L + l] = hz[i];
  }
  for (k = 0; k < n && !failed; ++k) {
    fimp_lane_step(x, R + k * FIMP_NR, c, hw, next, y);
    for (j = 0; j < FIMP_NY; ++j)
      for (l = 0; l < count; ++l) Y[(j * runs + first + l) * n + k] = y[j * FIMP_L + l];
    swap = x; x = next; next = swap;
  }
  for (l = 0; l < count; ++l) {
    for (i = 0; i < FIMP_NX; ++i) z_end[(first + l) * FIMP_NZ + i] = x[i * FIMP_L + l];
    for (i = 0; i < FIMP_NC; ++i) z_end[(first + l) * FIMP_NZ + FIMP_NX + i] = c[i * FIMP_L + l];
  }
  free(iw); free(w); free(buf);
  return failed;
}
#else
int fimp_lane_group(const double* z0, const double* R, long long n, long long first, long long count,
                    long long runs, double* Y, double* z_end) {
  (void) z0; (void) R; (void) n; (void) first; (void) count; (void) runs; (void) Y; (void) z_end;
  return 1;  /* never called: fimp_lane_count() is 0 */
}
#endif
"""


def lane_units(step: ca.Function, shared: tuple[int, ...] = (1,), **parts) -> tuple[str, tuple[str, ...]]:
    """The lanes' translation units for ``step(x, r, c, w) -> (x_next, y)``: the main one (the lane
    step calling its parts, ``fimp_lane_group`` and ``fimp_lane_count``; it needs ``FIMP_NX`` ...
    ``FIMP_NY`` and ``FIMP_PRE`` defined first) and the parts' (:func:`emit.step_source`; keyword
    arguments go to it).

    Inputs listed in ``shared`` (the reference column ``r``) are one column for every lane; the
    others hold nonzero ``i`` of lane ``l`` at ``[i * FIMP_L + l]``.

    Raises
    ------
    UnsupportedStep
        An operation outside the emitter's table, or a sparse input or output.

    Examples
    --------
    >>> x = ca.SX.sym("x", 2)
    >>> f = ca.Function("f", [x], [ca.vertcat(ca.fmin(x[0], x[1]), ca.exp(-x[0]))])
    >>> main, units = lane_units(f, shared=())
    >>> print(main.split("static void fimp_lane_step")[1].split("}")[0])
    (const double* restrict i0, double* restrict o0) {
      fimp_v w[2];
      fimp_lane_part_0(i0, o0, w);
    <BLANKLINE>
    >>> print(units[0].split("void fimp_lane_part_0")[1].split("}")[0])
    (const double* restrict i0, double* restrict o0, fimp_v* restrict w) {
      int l; (void) l;
      w[0] = *(const fimp_vu*) (i0 + 0 * FIMP_L);
      w[1] = *(const fimp_vu*) (i0 + 1 * FIMP_L);
      w[1] = fimp_vmin(w[0], w[1]);
      *(fimp_vu*) (o0 + 0 * FIMP_L) = w[1];
      w[0] = -w[0];
      for (l = 0; l < FIMP_L; ++l) w[0][l] = exp(w[0][l]);
      *(fimp_vu*) (o0 + 1 * FIMP_L) = w[0];
    <BLANKLINE>
    """
    written = step_source(step, "fimp_lane", vector=True, shared=shared, **parts)
    args = ", ".join([f"const double* restrict i{k}" for k in range(step.n_in())]
                     + [f"double* restrict o{k}" for k in range(step.n_out())])
    main = (_TYPES + "int fimp_lane_count(void) { return FIMP_L; }\n#if FIMP_L\n" + written.declarations
            + f"static void fimp_lane_step({args}) {{\n  fimp_v w[{written.work}];\n" + written.calls + "}\n"
            + _GROUP)
    return main, tuple(_TYPES + "#if FIMP_L\n" + unit + "#endif\n" for unit in written.units)


def lane_source(step: ca.Function, shared: tuple[int, ...] = (1,)) -> str:
    """The lanes' C in one translation unit (:func:`lane_units`, its parts appended to the main unit).

    Raises
    ------
    UnsupportedStep
        As :func:`lane_units`.
    """
    main, units = lane_units(step, shared)
    return main + "".join(unit.replace(_TYPES, "", 1) for unit in units)
