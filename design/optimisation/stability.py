"""Exact sampled-loop stability as NLP rows: ``design.stability = "exact"``.

Eq. (22) is a continuous-time bound on the admittance alone. The verification judges stability
by the one-sample transition matrix A(K_e, B) of the whole sampled loop (plant with its RK4
substeps, PID, admittance, ZOH, delay, filter: :func:`fuzzimp.design.model.linear.transition_matrices`),
requiring every mode to decay at ``verify.min_decay_rate`` or faster. With ``design.stability =
"exact"`` the NLP carries that requirement itself, so a design may go below eq. (22) where the
real loop allows it, and may not rely on eq. (22) where it is optimistic.

The row, per stiffness and per damping the law can reach (B_t, or B_min and B_max of a fuzzy
law, each frozen), is a smooth lower bound on the slowest decay rate::

    σ_i = −ln|λ_i(A)| / T_s,    σ_smooth = −(1/s) ln Σ_i exp(−s σ_i)  <=  min_i σ_i,

with ``σ_smooth >= (1 + decay_margin) · min_decay_rate``. The soft minimum never exceeds the true
minimum and is within ln(n)/s of it; s = ``DECAY_SHARPNESS / min_decay_rate``, so the gap is at
most 2 % of the required rate for the loop's 12 states. The eigenvalues come from LAPACK in a
CasADi callback; its Jacobian is the first-order perturbation of simple eigenvalues,
∂ln|λ|/∂A = Re(w̄ vᵀ / (λ wᴴv)) with right and left eigenvectors v, w, and CasADi chains it
through the graph's own A(p). A repeated eigenvalue (where the derivative does not exist) is
rare in a sampled loop; IPOPT then sees a large but finite gradient, and the post-check (the
exact spectral radius on the verification's grid) still decides the design.

The rows are taken on the verification's stiffness grid (``verify.grid_points``, nominal plant)
and at every NLP case (its stiffness and plant), so the verification's exact check is a
constraint of the design rather than only a post-check.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence

import casadi as ca
import numpy as np
import scipy.linalg

from fuzzimp.design.model.linear import transition_matrix
from fuzzimp.design.model.loop import FIXED_DAMPING, PARAMETERS, loop_structure, spec_state_names
from fuzzimp.design.requirements import LAW_TOLERANCES, PlantCase, damping_extreme_parameters, stiffness_grid
from fuzzimp.design.spec import Spec

__all__ = ["DECAY_SHARPNESS", "DecayRate", "decay_function", "decay_margins", "smooth_decay", "smooth_decay_gradient",
           "stiffness_margin_decay", "stiffness_margin_points"]

DECAY_SHARPNESS = 125.0  # s · min_decay_rate: ln(12) / 125 = 2 % of the required rate at most
SCALE_FLOOR = 1e-12  # |λ wᴴv| is kept above this (unit eigenvectors): a defective eigenvalue's gradient stays finite


def _decay_terms(A: np.ndarray, sample_time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues, left and right eigenvectors, and each eigenvalue's decay rate −ln|λ|/T_s
    (all NaN for a matrix with a non-finite entry: IPOPT treats NaN as a failed evaluation)."""
    if not np.all(np.isfinite(A)):
        n = A.shape[0]
        nan = np.full(n, np.nan)
        return nan, np.full((n, n), np.nan), np.full((n, n), np.nan), nan
    lam, vl, vr = scipy.linalg.eig(A, left=True, right=True)
    modulus = np.maximum(np.abs(lam), 1e-300)
    return lam, vl, vr, -np.log(modulus) / sample_time


def smooth_decay(A: np.ndarray, sample_time: float, sharpness: float) -> float:
    """The soft minimum over A's eigenvalues of their decay rates −ln|λ|/T_s [1/s].

    Examples
    --------
    >>> import numpy as np
    >>> A = np.diag([0.9, 0.5, 0.0])  # decay rates 105.4, 693.1 and infinite at T_s = 1 ms
    >>> round(smooth_decay(A, 1e-3, 1.0), 3), round(float(-np.log(0.9) / 1e-3), 3)
    (105.361, 105.361)
    """
    _, _, _, sigma = _decay_terms(A, sample_time)
    m = float(np.min(sigma))
    return m - math.log(float(np.sum(np.exp(-sharpness * (sigma - m))))) / sharpness


def smooth_decay_gradient(A: np.ndarray, sample_time: float, sharpness: float) -> np.ndarray:
    """∂ smooth_decay / ∂A (n × n), from the simple-eigenvalue perturbation formula."""
    lam, vl, vr, sigma = _decay_terms(A, sample_time)
    if not np.all(np.isfinite(lam)):
        return np.full(A.shape, np.nan)
    weights = np.exp(-sharpness * (sigma - np.min(sigma)))
    weights /= weights.sum()
    grad = np.zeros(A.shape)
    for i in np.flatnonzero(weights > 1e-14):
        w, v = vl[:, i], vr[:, i]
        scale = lam[i] * np.vdot(w, v)  # λ wᴴv; ~0 only at a defective eigenvalue: large but finite
        if abs(scale) < SCALE_FLOOR:
            scale = SCALE_FLOOR * (scale / abs(scale) if scale != 0 else 1.0)
        grad += weights[i] * -np.real(np.outer(w.conj(), v) / scale) / sample_time
    return grad


class _Gradient(ca.Callback):
    def __init__(self, name: str, n: int, sample_time: float, sharpness: float, opts: dict) -> None:
        ca.Callback.__init__(self)
        self.n, self.sample_time, self.sharpness = n, sample_time, sharpness
        self.construct(name, opts)

    def get_n_in(self) -> int:
        return 2  # the input and the nominal output

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.n * self.n, 1) if i == 0 else ca.Sparsity.dense(1, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(1, self.n * self.n)

    def eval(self, arg):
        A = np.asarray(arg[0].full()).reshape((self.n, self.n), order="F")
        grad = smooth_decay_gradient(A, self.sample_time, self.sharpness)
        return [ca.DM(grad.reshape(1, -1, order="F"))]


class DecayRate(ca.Callback):
    """``vec(A) -> σ_smooth`` [1/s] as a CasADi function (column-major ``vec``, as ``ca.vec``),
    with its exact Jacobian; keep a reference for as long as a graph uses it."""

    def __init__(self, name: str, n: int, sample_time: float, sharpness: float, opts: dict | None = None) -> None:
        ca.Callback.__init__(self)
        self.n, self.sample_time, self.sharpness = n, sample_time, sharpness
        self._gradient: _Gradient | None = None
        self.construct(name, dict(opts or {}))

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.n * self.n, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(1, 1)

    def eval(self, arg):
        A = np.asarray(arg[0].full()).reshape((self.n, self.n), order="F")
        return [ca.DM(smooth_decay(A, self.sample_time, self.sharpness))]

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._gradient = _Gradient(name, self.n, self.sample_time, self.sharpness, dict(opts))
        return self._gradient


@functools.cache  # unbounded: an evicted callback would be freed under a live NLP graph
def decay_function(n: int, sample_time: float, sharpness: float) -> DecayRate:
    """The one :class:`DecayRate` per size, sample time and sharpness (the cache keeps it alive
    for the process, as long as any NLP graph may call it)."""
    return DecayRate(f"decay_rate_{n}", n, sample_time, sharpness)


def decay_margins(spec: Spec, cases: Sequence[PlantCase], design_p: Mapping[int, ca.MX]) -> list[tuple[str, ca.MX]]:
    """``(label, σ_smooth / verify.min_decay_rate)`` per point and damping, as CasADi expressions.

    The points are the verification's stiffness grid (nominal plant) and every case that is not
    on it (another plant, or another stiffness). ``design_p`` maps a loop-parameter index to its
    expression in the NLP's variables; every other parameter is the point's own value. Each
    damping of the law (B_t, or B_min and B_max) is frozen into the fixed-damping loop, as the
    verification's exact check freezes it. A row's value is >= 1 where every mode decays at the
    required rate (the smooth bound is below the true slowest rate by at most 2 % of it).
    """
    grid = {float(k) for k in stiffness_grid(spec, spec.verify.grid_points)}
    points = [PlantCase(k, (), "grid") for k in sorted(grid)]
    # A is the plant's and the stiffness's: a case off them only in the law's q is a point already there
    seen = {(p.env_stiffness, ()) for p in points}
    for case in cases:
        key = (case.env_stiffness, tuple((f, v) for f, v in case.plant_scale if f not in LAW_TOLERANCES))
        if key not in seen:
            seen.add(key)
            points.append(case)
    return _decay_rows(spec, points, design_p, max(p.env_stiffness for p in points), "decay")


MARGIN_POINTS = 4  # design rows above the range: K_max g^(j/4), j = 1..4, g = MARGIN_HEADROOM x the margin
# The margin's proof stops verify's MARGIN_GAP (5 %) short of the first instability it finds, so a
# loop unstable just above f K_max fails it (a design kept stable at 2.0 x K_max went unstable at
# 2.005 x): the rows reach 10 % beyond (tests/design check it against MARGIN_GAP).
MARGIN_HEADROOM = 1.1


def stiffness_margin_points(spec: Spec) -> list[float]:
    """The stiffnesses above the range where the design keeps the loop decaying: log-spaced up to
    :data:`MARGIN_HEADROOM` × ``verify.min_stiffness_margin`` × K_max (none when the margin is 1)."""
    hi, f = float(spec.environment.stiffness_range[1]), float(spec.verify.min_stiffness_margin)
    top = MARGIN_HEADROOM * f
    return [] if f <= 1.0 else [hi * top ** (j / MARGIN_POINTS) for j in range(1, MARGIN_POINTS + 1)]


def stiffness_margin_decay(spec: Spec, design_p: Mapping[int, ca.MX]) -> list[tuple[str, ca.MX]]:
    """:func:`decay_margins`' rows at :func:`stiffness_margin_points` (nominal plant, each damping
    end frozen): the verification's ``stiffness_margin`` proves stability up to
    ``min_stiffness_margin`` × K_max, which a design on the range alone need not keep (a design
    of the harmonic-drive axis on [1,200, 3,750] N m/rad went unstable at 1.87 × K_max). The
    loop's RK4 substeps are those of the highest point, as the margin's proof takes them."""
    points = [PlantCase(k, (), "stiffness margin") for k in stiffness_margin_points(spec)]
    return _decay_rows(spec, points, design_p, points[-1].env_stiffness, "stiffness margin") if points else []


def _decay_rows(spec: Spec, points: Sequence[PlantCase], design_p: Mapping[int, ca.MX], max_stiffness: float,
                what: str) -> list[tuple[str, ca.MX]]:
    rate = spec.verify.min_decay_rate
    decay = decay_function(len(spec_state_names(spec)) - 1, spec.controller.sample_time, DECAY_SHARPNESS / rate)  # but the latch
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=max_stiffness)
    out = []
    for case in points:
        column = case.parameter_column(spec)
        p = [design_p.get(k, ca.MX(column[k])) for k in range(column.size)]
        for name in damping_extreme_parameters(spec):
            frozen = list(p)
            frozen[PARAMETERS["impedance_damping"]] = p[PARAMETERS[name]]
            A = transition_matrix(spec, structure, case.env_stiffness, ca.vertcat(*frozen))
            out.append((f"{what} {name} {case.label}", decay(ca.vec(A)) / rate))
    return out
