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

With ``compute.backend`` compiled (the default when a C compiler is found), the nominal loop
and this sensitivity step are compiled by :mod:`design.simulation.native` and the NLP calls
them through :class:`NativeTrajectories`, a CasADi Callback whose Jacobian is the compiled
sensitivity rollout: the same per-sample expressions evaluated in C, with the scenarios split
over ``threads`` threads (tests hold values and Jacobian to the VM path to 1e-12).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from fuzzimp.design.model.loop import LoopStructure, OUTPUTS, PARAMETERS, closed_loop_step
from fuzzimp.design.optimisation.space import DesignSpace
from fuzzimp.design.simulation.native import NativeRollout, compile_loop, native_rollout
from fuzzimp.design.simulation.simulate import ROLLOUT_BLOCK, _padded, rollout_function

__all__ = ["NativeTrajectories", "native_sensitivity", "sensitivity_rollout", "torque_trajectories"]

_TORQUE = OUTPUTS["torque"]


def _seed_matrices(n_p: int, nq: int, p_seeds: tuple[int, ...], q_seeds: tuple[int, ...]) -> tuple[ca.DM, ca.DM]:
    """∂p/∂v and ∂q/∂v: a one in the entry each design value sets."""
    Sp, Sq = ca.DM.zeros(n_p, len(p_seeds)), ca.DM.zeros(nq, len(p_seeds))
    for d, (ip, iq) in enumerate(zip(p_seeds, q_seeds)):
        if ip >= 0:
            Sp[ip, d] = 1.0
        if iq >= 0:
            Sq[iq, d] = 1.0
    return Sp, Sq


def _sample(structure: LoopStructure, p_seeds: tuple[int, ...], q_seeds: tuple[int, ...], hold_law: bool = False):
    """The step, its sizes and ``one(x, S, r, p, q) -> (x_next, S_next, T, ∂T/∂v)``: one sample of
    the loop with its forward sensitivities, the expressions both rollouts below are made of.

    With ``hold_law`` and a fuzzy law, the law is held out of the step
    (``closed_loop_step(..., law_held=True)``) and its derivative enters by the chain rule,
    ``dB = ∂B/∂u · du + ∂B/∂(B_t, q) · (dB_t, dq)`` with ``u`` = (force error, rate), the law's
    gradient taken once by reverse mode instead of the law's whole graph being carried along
    each of the ``n_d`` directions. Same derivative to rounding (tests hold it to CasADi's AD
    through the rollout); for the MATLAB-mode law and the worst-case search's 7 directions the
    step's code is 2.3x smaller and runs 2x faster (``docs/compute.md``). The NLP keeps the
    direct form: its fuzzy design is sensitive to last-bit changes of its Jacobian, and the
    shipped design was found with it.
    """
    law = structure.damping_law.function if hold_law else None
    step = closed_loop_step(structure)
    nx, nr, n_p, nq = (step.size1_in(k) for k in range(4))
    nd = len(p_seeds)
    Sp, Sq = (ca.SX(m) for m in _seed_matrices(n_p, nq, p_seeds, q_seeds))
    zero_r = ca.SX.zeros(nr, nd)
    if law is None:
        forward = step.forward(nd)

        def one(x, S, r, p, q):
            x_next, y = step(x, r, p, q)
            dx, dy = forward(x, r, p, q, x_next, y, S, zero_r, Sp, Sq)
            return x_next, dx, y[_TORQUE], dy[_TORQUE, :].T

        return (nx, nr, n_p, nq, nd), one

    held = closed_loop_step(structure, True)
    forward = held.forward(nd)
    # The law reads p only for B_t; its gradient is taken to u and to the seeded values it reads.
    nominal = PARAMETERS["impedance_damping"]
    p_read = [nominal] if nominal in p_seeds else []
    q_read = sorted({i for i in q_seeds if i >= 0})
    u_, p_, q_ = ca.SX.sym("u", 2), ca.SX.sym("p", n_p), ca.SX.sym("q", nq)
    B = law(u_[0], u_[1], p_[nominal], q_)
    # ca.gradient: one reverse sweep (CasADi's jacobian picks forward mode for two inputs: 1.2x the code)
    gradient = ca.Function("law_gradient", [u_, p_, q_], [B, ca.gradient(B, ca.vertcat(u_, p_[p_read], q_[q_read]))])
    seeds_read = ca.vertcat(Sp[p_read, :], Sq[q_read, :])

    def one(x, S, r, p, q):
        u = held(x, r, p, q, 0)[2]  # the law's inputs do not depend on its output
        b, dB = gradient(u, p, q)
        x_next, y, _ = held(x, r, p, q, b)
        du = forward(x, r, p, q, 0, x_next, y, u, S, zero_r, Sp, Sq, ca.SX.zeros(1, nd))[2]
        db = ca.mtimes(dB.T, ca.vertcat(du, seeds_read))
        dx, dy, _ = forward(x, r, p, q, b, x_next, y, u, S, zero_r, Sp, Sq, db)
        return x_next, dx, y[_TORQUE], dy[_TORQUE, :].T

    return (nx, nr, n_p, nq, nd), one


@functools.lru_cache(maxsize=32)
def native_sensitivity(structure: LoopStructure, p_seeds: tuple[int, ...], q_seeds: tuple[int, ...],
                       backend: str, hold_law: bool = False) -> NativeRollout | None:
    """The step with its forward sensitivities, compiled: ``z = [x; vec(S); p; q]``, outputs
    ``[T; ∂T/∂v]`` per sample (the one-sample form of :func:`sensitivity_rollout`), or None for the VM.
    ``hold_law``: see :func:`_sample`."""
    (nx, nr, n_p, nq, nd), one = _sample(structure, p_seeds, q_seeds, hold_law)
    x, S, r = ca.SX.sym("x", nx), ca.SX.sym("S", nx, nd), ca.SX.sym("r", nr)
    p, q = ca.SX.sym("p", n_p), ca.SX.sym("q", nq)
    x_next, dx, T, dT = one(x, S, r, p, q)
    return compile_loop(ca.vertcat(x, ca.vec(S)), r, ca.vertcat(p, q), ca.vertcat(x_next, ca.vec(dx)),
                        ca.vertcat(T, dT), backend,
                        f"the closed loop's sensitivities to {nd} parameters ({structure.damping_law.name})")


def _target_factors(space: DesignSpace, scale: np.ndarray) -> np.ndarray:
    """(n_u, n_scenarios): each design variable's factor in each scenario (its q entry's factor, 1
    for a p entry)."""
    return np.array([scale[idx] if kind == "q" else np.ones(scale.shape[1]) for kind, idx in space.targets])


@functools.lru_cache(maxsize=32)
def _sensitivity_block(structure: LoopStructure, p_seeds: tuple[int, ...], q_seeds: tuple[int, ...],
                       hold_law: bool) -> ca.Function:
    (nx, nr, n_p, nq, nd), one = _sample(structure, p_seeds, q_seeds, hold_law)
    x, S = ca.SX.sym("x", nx), ca.SX.sym("S", nx, nd)
    p, q = ca.SX.sym("p", n_p), ca.SX.sym("q", nq)
    R = ca.SX.sym("R", nr, ROLLOUT_BLOCK)
    state, sens, torque, dtorque = x, S, [], []
    for j in range(ROLLOUT_BLOCK):
        state, sens, T, dT = one(state, sens, R[:, j], p, q)
        torque.append(T)
        dtorque.append(dT)
    z = ca.vertcat(x, ca.vec(S), p, q)
    return ca.Function("sensitivity_block", [z, R],
                       [ca.vertcat(state, ca.vec(sens), p, q), ca.horzcat(*torque), ca.horzcat(*dtorque)],
                       ["z", "R"], ["z_next", "T", "dT"])


@functools.lru_cache(maxsize=32)
def sensitivity_rollout(structure: LoopStructure, p_seeds: tuple[int, ...], q_seeds: tuple[int, ...],
                        n_blocks: int, hold_law: bool = False) -> ca.Function:
    """``roll(z0, R) -> (Z, T, dT)`` over ``n_blocks * ROLLOUT_BLOCK`` samples.

    Parameters
    ----------
    structure : LoopStructure
    p_seeds, q_seeds : tuple of int
        For each design value d, the entry of ``p`` (resp. ``q``) it sets, or -1.
    n_blocks : int
    hold_law : bool
        Differentiate a fuzzy law by the chain rule on its inputs (:func:`_sample`).

    Notes
    -----
    ``z0 = [x0; vec(S0); p; q]`` with ``S0 = 0`` (the initial state does not depend on the
    design); ``T`` is (1, N) contact torque [N m] and ``dT`` (n_d, N) its derivative with
    respect to each design value.
    """
    return _sensitivity_block(structure, p_seeds, q_seeds, hold_law).mapaccum("sensitivity_rollout", n_blocks,
                                                                              [0], [0])


class NativeTrajectories(ca.Callback):
    """``trajectories(u) -> T`` on the compiled loop, with the compiled sensitivity rollout as
    its Jacobian (CasADi asks for it through ``get_jacobian``).

    The Jacobian call rolls the loop and its sensitivities together and keeps the torque it
    computed, so IPOPT's ``g`` at the point whose ``jac_g`` it just took costs nothing. Keep
    the object alive as long as any Function built on it (CasADi holds no Python reference).
    """

    def __init__(self, nominal: NativeRollout, sensitivities: NativeRollout, space: DesignSpace,
                 x0: np.ndarray, columns: Sequence[np.ndarray], q0: np.ndarray, signals: np.ndarray,
                 threads: int, law_scale: np.ndarray) -> None:
        ca.Callback.__init__(self)
        self._nominal, self._sens, self._space = nominal, sensitivities, space
        self._signals = np.asfortranarray(signals, dtype=float)
        self._threads = threads
        n_s = len(columns)
        self._x0 = np.repeat(np.asarray(x0, float)[:, None], n_s, axis=1)
        self._P = np.column_stack([np.asarray(c, float) for c in columns])
        self._scale = np.asarray(law_scale, float).reshape(-1, n_s)
        self._Q = np.asarray(q0, float).reshape(-1, 1) * self._scale
        factors = _target_factors(space, self._scale)  # (n_u, n_s), on every sample of its scenario
        self._factors = None if np.all(factors == 1.0) else np.repeat(factors, self._signals.shape[1], axis=1)
        self._S0 = np.zeros((x0.size * space.size, n_s))
        self._rows = n_s * self._signals.shape[1]
        self._last: tuple[bytes, np.ndarray] | None = None
        self._jacobian: _NativeJacobian | None = None
        self.construct("trajectories", {})

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return "u"

    def get_name_out(self, i: int) -> str:
        return "T"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self._space.size)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self._rows)

    def _parameters(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P, Q, ∂v/∂u) at the scaled point ``u``: design values written into every column."""
        space = self._space
        # math.exp (libm, as CasADi evaluates the VM path): numpy's vectorised exp can differ in the last bit
        values = np.asarray(space.from_unit([float(v) for v in u], exp=math.exp), float)
        P, Q = self._P.copy(), self._Q.copy()
        for (kind, idx), value in zip(space.targets, values):
            if kind == "p":
                P[idx, :] = value
            else:
                Q[idx, :] = value * self._scale[idx]
        span = np.array([v * math.log(hi / lo) if log else hi - lo  # the chain rule of the scaling v(u)
                         for v, lo, hi, log in zip(values, space.lower, space.upper, space.logarithmic)])
        return P, Q, span

    def torque(self, u: np.ndarray) -> np.ndarray:
        """Every scenario's contact torque stacked, (n_s·N,)."""
        u = np.asarray(u, float).ravel()
        if self._last is not None and self._last[0] == u.tobytes():
            return self._last[1]
        P, Q, _ = self._parameters(u)
        Y, _ = self._nominal(np.vstack([self._x0, P, Q]), self._signals, self._threads)
        T = Y[_TORQUE].ravel()
        self._last = (u.tobytes(), T)
        return T

    def jacobian_at(self, u: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """∂T/∂u from one compiled rollout of the loop and its sensitivities, as (n_u, n_s·N):
        the column-major buffer of the (n_s·N, n_u) Jacobian (written into ``out`` if given)."""
        u = np.asarray(u, float).ravel()
        P, Q, span = self._parameters(u)
        Y, _ = self._sens(np.vstack([self._x0, self._S0, P, Q]), self._signals, self._threads)
        self._last = (u.tobytes(), Y[0].ravel())
        out = np.empty((span.size, self._rows)) if out is None else out
        np.multiply(Y[1:].reshape(span.size, self._rows), span[:, None], out=out)
        if self._factors is not None:
            out *= self._factors
        return out

    # eval_buffer: CasADi's copy-free interface (the nonzeros as memoryviews). Converting a
    # 50,000 x 6 numpy Jacobian to a DM costs more than the compiled rollout that computed it.
    def has_eval_buffer(self) -> bool:
        return True

    def eval_buffer(self, arg, res) -> int:
        np.frombuffer(res[0], dtype=float)[:] = self.torque(np.frombuffer(arg[0], dtype=float))
        return 0

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jacobian = _NativeJacobian(name, self, opts)
        return self._jacobian


class _NativeJacobian(ca.Callback):
    """``(u, T) -> ∂T/∂u`` of a :class:`NativeTrajectories`."""

    def __init__(self, name: str, owner: NativeTrajectories, opts) -> None:
        ca.Callback.__init__(self)
        self._owner = owner
        self.construct(name, dict(opts))

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return self._owner.get_sparsity_in(0) if i == 0 else self._owner.get_sparsity_out(0)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self._owner.get_sparsity_out(0).size1(), self._owner.get_sparsity_in(0).size1())

    def has_eval_buffer(self) -> bool:
        return True

    def eval_buffer(self, arg, res) -> int:
        owner = self._owner
        out = np.frombuffer(res[0], dtype=float).reshape(owner.get_sparsity_in(0).size1(), -1)
        owner.jacobian_at(np.frombuffer(arg[0], dtype=float), out)
        return 0


def torque_trajectories(structure: LoopStructure, space: DesignSpace, x0: np.ndarray, columns: Sequence[np.ndarray],
                        q0: np.ndarray, signals: np.ndarray, jacobian: str = "sensitivity",
                        threads: int = 2, backend: str = "vm", law_scale: np.ndarray | None = None) -> ca.Function:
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
        Scenarios are evaluated on this many threads (CasADi ``map(..., "thread", n)``, or the
        compiled driver's threads).
    backend : {"auto", "compiled", "vm"}
        ``compute.backend``: with a compiled loop (and ``jacobian = "sensitivity"``) the result
        is a :class:`NativeTrajectories`, which the caller must keep alive.
    law_scale : ndarray (n_q, n_scenarios), optional
        Each scenario's factor on each entry of ``q``, designed or not (a case with the fuzzy
        law's quantization ranges off nominal, ``[uncertainty]``); default 1.
    """
    scale = np.ones((q0.size, len(columns))) if law_scale is None else np.asarray(law_scale, float)
    if jacobian == "sensitivity" and backend != "vm":
        p_seeds = tuple(idx if kind == "p" else -1 for kind, idx in space.targets)
        q_seeds = tuple(idx if kind == "q" else -1 for kind, idx in space.targets)
        nominal = native_rollout(structure, backend)
        sensitivities = native_sensitivity(structure, p_seeds, q_seeds, backend) if nominal is not None else None
        if sensitivities is not None:
            return NativeTrajectories(nominal, sensitivities, space, x0, columns, q0, signals, threads, scale)
    N = signals.shape[1]
    R = ca.DM(_padded(signals))
    n_blocks = R.shape[1] // ROLLOUT_BLOCK
    U = ca.MX.sym("u", space.size)
    values = space.from_unit(ca.vertsplit(U), exp=ca.exp)
    design_p = {idx: v for (kind, idx), v in zip(space.targets, values) if kind == "p"}
    design_q = {idx: v for (kind, idx), v in zip(space.targets, values) if kind == "q"}

    def column(p: np.ndarray, s: np.ndarray) -> tuple[ca.MX, ca.MX]:
        return (ca.vertcat(*[design_p.get(k, p[k]) for k in range(p.size)]),
                ca.vertcat(*[design_q.get(k, q0[k]) * s[k] for k in range(q0.size)]) if q0.size else ca.MX(0, 1))

    n_s = len(columns)
    R_all = ca.repmat(R, 1, n_s)
    padded = n_blocks * ROLLOUT_BLOCK
    roll = rollout_function(structure, n_blocks).map(n_s, "thread", threads)
    Z0 = ca.horzcat(*[ca.vertcat(ca.DM(x0), *column(p, scale[:, j])) for j, p in enumerate(columns)])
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
    zeros = ca.DM.zeros(len(structure.state_names) * space.size)
    columns_j = []
    for j, p in enumerate(columns):
        pp = ca.vertcat(*[jp.get(k, p[k]) for k in range(p.size)])
        qq = ca.vertcat(*[jq.get(k, q0[k]) * scale[k, j] for k in range(q0.size)]) if q0.size else ca.MX(0, 1)
        columns_j.append(ca.vertcat(ca.DM(x0), zeros, pp, qq))
    _, _, dT = sens(ca.horzcat(*columns_j), R_all)
    # A scenario's designed q entry is the design value times its factor: dq/dv = the factor
    factors = _target_factors(space, scale)
    blocks = [ca.mtimes(dT[:, j * padded:j * padded + N].T, ca.diag(ca.DM(factors[:, j]))) for j in range(n_s)]
    J = ca.mtimes(ca.vertcat(*blocks), ca.diag(ca.vertcat(*dv_du)))
    jac = ca.Function("jac_trajectories", [Uj, Tj], [J], ["u", "out_T"], ["jac_T_u"])
    return ca.Function("trajectories", [U], [T], ["u"], ["T"],
                       {"custom_jacobian": jac, "jac_penalty": 0, "never_inline": True})
