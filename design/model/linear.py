"""The sampled closed loop linearised in contact, taken from the simulation graph itself.

In contact, below saturation and with the latch closed, :func:`design.model.loop.closed_loop_step`
is affine in its state, so its Jacobian with respect to the state is the exact one-sample
transition matrix of the real loop (plant + RK4 substeps, inner PID, admittance, ZOH,
optional delay and force filter). No second model is written: the matrices come from
``ca.jacobian`` of the same graph the simulator rolls.

The contact latch is dropped from the state (it is constant once closed).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from fuzzimp.design.model.loop import (
    FIXED_DAMPING,
    PARAMETER_NAMES,
    REFERENCE_NAMES,
    STATE_NAMES,
    LoopStructure,
    closed_loop_step,
    loop_parameters,
    loop_structure,
)
from fuzzimp.design.spec import Spec

__all__ = [
    "LINEAR_STATES",
    "transition_matrices",
    "spectral_radii",
    "stiffness_margin",
    "operating_point",
    "STIFFNESS_SEARCH_LIMIT",
    "minimal_coordinates",
]

LINEAR_STATES = tuple(n for n in STATE_NAMES if n != "engaged")
_KEEP = np.array([STATE_NAMES.index(n) for n in LINEAR_STATES])
STIFFNESS_SEARCH_LIMIT = 100.0  # k_e,max search stops at this multiple of the range's upper end


@functools.lru_cache(maxsize=16)
def _jacobian_function(structure: LoopStructure) -> ca.Function:
    step = closed_loop_step(structure)
    x = ca.SX.sym("x", len(STATE_NAMES))
    r = ca.SX.sym("r", len(REFERENCE_NAMES))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    q = ca.SX.sym("q", step.size1_in(3))
    x_next, _ = step(x, r, p, q)
    jac = ca.jacobian(x_next, x)
    return ca.Function("transition", [x, r, p, q], [jac], ["x", "r", "p", "q"], ["A"])


def operating_point(spec: Spec, env_stiffness: float) -> tuple[np.ndarray, np.ndarray]:
    """A state and reference inside the contact region with every branch at its linear side.

    Pressing at T_d (or, with T_d = 0, at a small positive torque) with zero tracking error,
    so contact is active, the command is unsaturated and the latch is closed.
    """
    torque = max(spec.scenario.desired_torque, 2.0 * spec.controller.contact_threshold, 1e-6)
    theta = spec.environment.position + torque / env_stiffness
    x = np.zeros(len(STATE_NAMES))
    x[STATE_NAMES.index("position")] = theta
    x[STATE_NAMES.index("engaged")] = 1.0
    x[STATE_NAMES.index("filtered_torque")] = torque
    r = np.array([theta, 0.0, spec.environment.position, torque])
    return x, r


def transition_matrices(spec: Spec, env_stiffness: Sequence[float], damping: Sequence[float] | None = None,
                        *, structure: LoopStructure | None = None) -> np.ndarray:
    """One-sample transition matrices A(K_e, B), shape (n_points, n, n).

    ``damping`` (same length as ``env_stiffness``) freezes the admittance damping at each point;
    default: the spec's B_t.
    """
    stiffness = np.asarray(env_stiffness, float)
    damp = np.full(stiffness.shape, spec.impedance.damping) if damping is None else np.asarray(damping, float)
    if structure is None:
        structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=float(stiffness.max()))
    jac = _jacobian_function(structure)
    base = loop_parameters(spec)
    k_e, k_b = PARAMETER_NAMES.index("env_stiffness"), PARAMETER_NAMES.index("impedance_damping")
    out = np.empty((stiffness.size, _KEEP.size, _KEEP.size))
    q = np.zeros(jac.size1_in(3))
    for i, (ke, b) in enumerate(zip(stiffness, damp)):
        p = base.copy()
        p[k_e], p[k_b] = ke, b
        x, r = operating_point(spec, ke)
        A = np.array(jac(x, r, p, q))
        out[i] = A[np.ix_(_KEEP, _KEEP)]
    return out


def spectral_radii(matrices: np.ndarray) -> np.ndarray:
    """ρ(A) of each matrix, shape (n_points,)."""
    return np.array([np.max(np.abs(np.linalg.eigvals(A))) for A in matrices])


def stiffness_margin(spec: Spec, *, spectral_limit: float = 1.0, damping: float | None = None,
                     rel_tol: float = 1e-3) -> float:
    """Largest K_e [N m/rad] keeping ρ(A) < ``spectral_limit``, searched upward from the range.

    Returns 0 if the loop is unstable already at the lower end of the range, and
    ``STIFFNESS_SEARCH_LIMIT × K_e,max`` (``inf``) if no instability is found below it.
    """
    lo_range, hi_range = spec.environment.stiffness_range
    b = spec.impedance.damping if damping is None else damping
    limit_k = hi_range * STIFFNESS_SEARCH_LIMIT
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=limit_k)

    def stable(k: float) -> bool:
        return spectral_radii(transition_matrices(spec, [k], [b], structure=structure))[0] < spectral_limit

    if not stable(lo_range):
        return 0.0
    k_ok, k = lo_range, lo_range
    while True:
        k = min(k * 4.0, limit_k)
        if not stable(k):
            break
        k_ok = k
        if k >= limit_k:
            return math.inf
    k_bad = k
    while k_bad / k_ok > 1.0 + rel_tol:
        mid = math.sqrt(k_ok * k_bad)
        if stable(mid):
            k_ok = mid
        else:
            k_bad = mid
    return k_ok


def minimal_coordinates(matrices: np.ndarray, tol: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop pure-output states and balance the rest with one diagonal similarity.

    A state whose column is zero in every matrix feeds nothing back (a stored previous value
    that the chosen structure never reads); removing it leaves the other eigenvalues and any
    common Lyapunov function of the rest unchanged. A diagonal similarity T (from
    ``scipy.linalg.matrix_balance`` of the summed magnitudes) keeps spectra and CQLF
    feasibility (P' = Tᵀ P T) but conditions the LMI far better across states in rad, A, V.

    Returns
    -------
    reduced : ndarray (n_points, m, m)
        T⁻¹ A[kept][:, kept] T for every matrix.
    kept : ndarray (m,)
        Indices (into :data:`LINEAR_STATES`) of the states kept.
    scaling : ndarray (m,)
        Diagonal of T.
    """
    from scipy.linalg import matrix_balance

    keep = np.arange(matrices.shape[1])
    while True:
        sub = matrices[:, keep][:, :, keep]
        alive = np.max(np.abs(sub), axis=(0, 1)) > tol
        if alive.all():
            break
        keep = keep[alive]
    sub = matrices[:, keep][:, :, keep]
    _, (scale, _) = matrix_balance(np.sum(np.abs(sub), axis=0), permute=False, separate=True)
    reduced = sub * (1.0 / scale)[None, :, None] * scale[None, None, :]
    return reduced, keep, scale
