"""Forward sensitivities of the closed-loop torque with respect to design variables.

The NLP needs the Jacobian of every contact-torque sample of every scenario with respect to
a handful of design values: a tall, dense matrix (n_scenarios·N × n). Forward-mode AD is the
right mode for it, and CasADi provides it — but applied to the whole ``mapaccum`` rollout,
its MX machinery re-evaluates the nominal block inside each derivative block and carries
seeds for the reference input; measured, that costs ~0.15 s per scenario at N = 10,000 and
five directions. Here the same forward AD is applied to the per-sample step
(``closed_loop_step(...).forward(n)``, an SX expression) and the sensitivity matrix
``S = ∂x/∂v`` is carried along with the state inside one ``mapaccum``:

    S_{k+1} = ∂step/∂x · S_k + ∂step/∂v,    ∂T_k/∂v = ∂y_T/∂x · S_k + ∂y_T/∂v

evaluated by ``step.forward`` without forming the step Jacobians. Same graph, same
derivative (tests hold it to CasADi's own AD through the rollout to 1e-9), about 3x cheaper
(``docs/design.md``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from fuzzimp.design.model.loop import LoopStructure, OUTPUTS, STATE_NAMES, closed_loop_step
from fuzzimp.design.optimisation.space import DesignSpace
from fuzzimp.design.simulation.simulate import ROLLOUT_BLOCK, rollout_function

__all__ = ["sensitivity_rollout", "torque_trajectories"]

_TORQUE = OUTPUTS["torque"]


@functools.lru_cache(maxsize=32)
def _sensitivity_block(structure: LoopStructure, p_seeds: tuple[int, ...], q_seeds: tuple[int, ...]) -> ca.Function:
    step = closed_loop_step(structure)
    nx, nr, n_p, nq = (step.size1_in(k) for k in range(4))
    nd = len(p_seeds)
    Sp = ca.DM.zeros(n_p, nd)
    Sq = ca.DM.zeros(nq, nd)
    for d, (ip, iq) in enumerate(zip(p_seeds, q_seeds)):
        if ip >= 0:
            Sp[ip, d] = 1.0
        if iq >= 0:
            Sq[iq, d] = 1.0
    forward = step.forward(nd)
    x = ca.SX.sym("x", nx)
    S = ca.SX.sym("S", nx, nd)
    p = ca.SX.sym("p", n_p)
    q = ca.SX.sym("q", nq)
    R = ca.SX.sym("R", nr, ROLLOUT_BLOCK)
    zero_r = ca.SX.zeros(nr, nd)
    state, sens, torque, dtorque = x, S, [], []
    for j in range(ROLLOUT_BLOCK):
        x_next, y = step(state, R[:, j], p, q)
        dx, dy = forward(state, R[:, j], p, q, x_next, y, sens, zero_r, ca.SX(Sp), ca.SX(Sq))
        torque.append(y[_TORQUE])
        dtorque.append(dy[_TORQUE, :].T)
        state, sens = x_next, dx
    z = ca.vertcat(x, ca.vec(S), p, q)
    return ca.Function("sensitivity_block", [z, R],
                       [ca.vertcat(state, ca.vec(sens), p, q), ca.horzcat(*torque), ca.horzcat(*dtorque)],
                       ["z", "R"], ["z_next", "T", "dT"])


@functools.lru_cache(maxsize=32)
def sensitivity_rollout(structure: LoopStructure, p_seeds: tuple[int, ...], q_seeds: tuple[int, ...],
                        n_blocks: int) -> ca.Function:
    """``roll(z0, R) -> (Z, T, dT)`` over ``n_blocks * ROLLOUT_BLOCK`` samples.

    Parameters
    ----------
    structure : LoopStructure
    p_seeds, q_seeds : tuple of int
        For each design value d, the entry of ``p`` (resp. ``q``) it sets, or -1.
    n_blocks : int

    Notes
    -----
    ``z0 = [x0; vec(S0); p; q]`` with ``S0 = 0`` (the initial state does not depend on the
    design); ``T`` is (1, N) contact torque [N m] and ``dT`` (n_d, N) its derivative with
    respect to each design value.
    """
    return _sensitivity_block(structure, p_seeds, q_seeds).mapaccum("sensitivity_rollout", n_blocks, [0], [0])


def torque_trajectories(structure: LoopStructure, space: DesignSpace, x0: np.ndarray, columns: Sequence[np.ndarray],
                        q0: np.ndarray, signals: np.ndarray, jacobian: str = "sensitivity",
                        threads: int = 2) -> ca.Function:
    """``trajectories(u) -> T``: contact torque of every scenario stacked, (n_scenarios·N, 1).

    Parameters
    ----------
    structure : LoopStructure
    space : DesignSpace
        Maps the scaled design vector ``u`` to entries of ``p`` and ``q``.
    x0 : ndarray (n_x,)
        Initial state (the same for every scenario).
    columns : sequence of ndarray (n_p,)
        Constant parameter column of each scenario (design entries are overwritten).
    q0 : ndarray (n_q,)
        Constant damping-law parameters.
    signals : ndarray (4, N)
        Reference of the horizon.
    jacobian : {"sensitivity", "mapaccum"}
        ``"sensitivity"`` attaches :func:`sensitivity_rollout` as the function's Jacobian;
        ``"mapaccum"`` leaves CasADi's AD through the rollout graph (same values, slower).
    threads : int
        Scenarios are evaluated on this many threads (CasADi ``map(..., "thread", n)``).
    """
    N = signals.shape[1]
    n_blocks = -(-N // ROLLOUT_BLOCK)
    pad = n_blocks * ROLLOUT_BLOCK - N
    R = ca.DM(np.hstack([signals, np.repeat(signals[:, -1:], pad, axis=1)]) if pad else signals)
    U = ca.MX.sym("u", space.size)
    values = space.from_unit(ca.vertsplit(U), exp=ca.exp)
    design_p = {idx: v for (kind, idx), v in zip(space.targets, values) if kind == "p"}
    design_q = {idx: v for (kind, idx), v in zip(space.targets, values) if kind == "q"}

    def column(p: np.ndarray) -> tuple[ca.MX, ca.MX]:
        return (ca.vertcat(*[design_p.get(k, p[k]) for k in range(p.size)]),
                ca.vertcat(*[design_q.get(k, q0[k]) for k in range(q0.size)]) if q0.size else ca.MX(0, 1))

    n_s = len(columns)
    R_all = ca.repmat(R, 1, n_s)
    padded = n_blocks * ROLLOUT_BLOCK
    roll = rollout_function(structure, n_blocks).map(n_s, "thread", threads)
    Z0 = ca.horzcat(*[ca.vertcat(ca.DM(x0), *column(p)) for p in columns])
    _, Y = roll(Z0, R_all)
    T = ca.vertcat(*[Y[_TORQUE, j * padded:j * padded + N].T for j in range(n_s)])
    if jacobian == "mapaccum":
        return ca.Function("trajectories", [U], [T], ["u"], ["T"])
    if jacobian != "sensitivity":
        raise ValueError(f"jacobian = {jacobian!r}: expected 'sensitivity' or 'mapaccum'")
    p_seeds = tuple(idx if kind == "p" else -1 for kind, idx in space.targets)
    q_seeds = tuple(idx if kind == "q" else -1 for kind, idx in space.targets)
    sens = sensitivity_rollout(structure, p_seeds, q_seeds, n_blocks).map(n_s, "thread", threads)
    Uj = ca.MX.sym("u", space.size)
    Tj = ca.MX.sym("out_T", T.shape[0])
    vj = space.from_unit(ca.vertsplit(Uj), exp=ca.exp)
    dv_du = []  # chain rule of the scaling v(u)
    for k in range(space.size):
        if space.logarithmic[k]:
            dv_du.append(vj[k] * math.log(space.upper[k] / space.lower[k]))
        else:
            dv_du.append(ca.MX(space.upper[k] - space.lower[k]))
    jp = {idx: v for (kind, idx), v in zip(space.targets, vj) if kind == "p"}
    jq = {idx: v for (kind, idx), v in zip(space.targets, vj) if kind == "q"}
    zeros = ca.DM.zeros(len(STATE_NAMES) * space.size)
    columns_j = []
    for p in columns:
        pp = ca.vertcat(*[jp.get(k, p[k]) for k in range(p.size)])
        qq = ca.vertcat(*[jq.get(k, q0[k]) for k in range(q0.size)]) if q0.size else ca.MX(0, 1)
        columns_j.append(ca.vertcat(ca.DM(x0), zeros, pp, qq))
    _, _, dT = sens(ca.horzcat(*columns_j), R_all)
    blocks = [dT[:, j * padded:j * padded + N].T for j in range(n_s)]
    J = ca.mtimes(ca.vertcat(*blocks), ca.diag(ca.vertcat(*dv_du)))
    jac = ca.Function("jac_trajectories", [Uj, Tj], [J], ["u", "out_T"], ["jac_T_u"])
    return ca.Function("trajectories", [U], [T], ["u"], ["T"],
                       {"custom_jacobian": jac, "jac_penalty": 0, "never_inline": True})
