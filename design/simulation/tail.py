"""The whole press: the closed loop's future after the simulated window, in closed form.

A sign-off is a promise about the axis for as long as it presses; a simulation ends. Once the
axis is in contact, latched and unsaturated and the references are constant, one sample of
:func:`design.model.loop.closed_loop_step` is an affine map of the state, so the whole future is

    x[k] − x* = A^(k − K) (x[K] − x*),     T[k] = T* + c_T (x[k] − x*)

with A the Jacobian of the simulation's own step graph (nothing re-derived: the loop's one
linearisation, :func:`design.model.linearisation.loop_linearisation`, whose states it keeps) and x*
its equilibrium. :func:`whole_press_tail` builds that model at the end of a simulated window;
:meth:`Tail.analyse` answers, for a target torque and a settling band, what the window cannot:

* the **final value** T* (the steady-state force: a limit, not a window mean);
* the **last instant outside the band** over the infinite future, and whether T* itself lies
  inside it (if not, the force never settles);
* the **largest torque** of the future (an upper bound on it where the supremum is not reached);
* the **time out of contact** in the future: a valid answer keeps every predicted sample in
  contact (with positive force), so only the samples simulated after the window can add to it.

How the infinite future is covered
----------------------------------
The future samples are enumerated exactly, block by block (``C A^j`` by doubling, then one
matrix-vector product per block), until a Lyapunov bound proves that no later sample can change
an answer. With P from ``Aᵀ P A − P = −I`` (solved, then checked: ``max eig(Aᵀ P A − P) < 0``),
V(e) = eᵀ P e never increases, and by Cauchy-Schwarz every later output deviation obeys

    |c e[k]| <= sqrt(c P⁻¹ cᵀ) · sqrt(V(e[K]))    for all k >= K.

Enumeration stops once that bound keeps the force inside the band (when T* is inside), below
the largest torque already seen, and keeps the loop in contact and unsaturated, so that the
affine model holds for ever after. A predicted sample that leaves the linear regime (loss of
contact, saturation) or an unstable A makes the tail invalid: the metrics it feeds are then
undefined and the goals that need them fail, with :attr:`Tail.reason`.

Which laws are exact
--------------------
With fixed damping, no Coulomb friction and constant gravity the step is affine in the contact
region and everything above is exact up to rounding. A fuzzy damping law, Coulomb friction or
cosine gravity make the step nonlinear: the equilibrium is still found exactly (Newton on the
graph; the damping does not move it, because B(k) multiplies only velocities, so at x* the
Jacobian with respect to B vanishes and A is the frozen-damping Jacobian), but the future is
its linearisation (``status = "linearised"``). :mod:`design.simulation.simulate` checks it against the
nonlinear loop itself, continued with the reference held for :data:`WITNESS_TIME`: if they differ
by more than :data:`WITNESS_TOLERANCE` of T_d (the second-order terms are still large, e.g. the
damping still moving), the nonlinear simulation goes on and the check is repeated from where it
ends, up to :data:`WITNESS_EXTENSION_LIMIT`; the tail starts after the continuation that agreed
(:attr:`Tail.witness_error`), or is refused.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from fuzzimp.design.model.linearisation import (
    latch_free,
    linear_indices,
    LINEAR_OUTPUTS,
    linearisation_view,
    loop_linearisation,
)
from fuzzimp.design.model.loop import FIXED_DAMPING, LoopStructure, OUTPUTS, PARAMETER_NAMES, STATES

__all__ = [
    "BLOCK_SAMPLES",
    "HORIZON_LIMIT",
    "PEAK_TOLERANCE",
    "WITNESS_EXTENSION_LIMIT",
    "WITNESS_TIME",
    "WITNESS_TOLERANCE",
    "Tail",
    "TailAnalysis",
    "equilibrium_torque_function",
    "equilibrium_operating_point",
    "whole_press_tail",
    "invalid_tail",
    "tail_is_exact",
]

BLOCK_SAMPLES = 4096  # future samples enumerated per block (one matrix-vector product each)
HORIZON_LIMIT = 3600.0  # [s] enumeration stops here; an answer not proved by then is not given
PEAK_TOLERANCE = 1e-9  # relative to |T_d|: a supremum approached from below is reported as T* + bound
WITNESS_TIME = 1.0  # [s] each nonlinear continuation checking a linearised tail
WITNESS_TOLERANCE = 2e-4  # of |T_d| (1 % of the ±2 % band): largest linear-vs-nonlinear difference
WITNESS_EXTENSION_LIMIT = 60.0  # [s] the nonlinear loop is continued at most this long
NEWTON_ITERATIONS = 30
NEWTON_TOLERANCE = 1e-11  # relative change of the state per Newton step at convergence
LYAPUNOV_DECREASE = -0.5  # max eig(Aᵀ P A − P) must be below this (it is −1 when P is exact)

_ENGAGED = STATES["engaged"]
# The outputs whose future is tracked are the linearisation's (C is their Jacobian), in its order
_ROW_INDEX = OUTPUTS.indices(LINEAR_OUTPUTS)
_TORQUE, _POSITION, _COMMAND = (LINEAR_OUTPUTS.index(name) for name in ("torque", "position", "command"))


def tail_is_exact(structure: LoopStructure, parameters: np.ndarray) -> bool:
    """Whether the step is affine in the contact region (fixed damping, no friction, constant gravity)."""
    p = {name: parameters[k] for k, name in enumerate(PARAMETER_NAMES)}
    return (structure.damping_law.function is None and p["coulomb_friction"] == 0.0
            and (structure.gravity_mode == "constant" or p["gravity_torque"] == 0.0))


@dataclass(frozen=True, slots=True)
class TailAnalysis:
    """What the infinite future says about one run, for one target and band.

    Attributes
    ----------
    valid : bool
        False when the future could not be established (see ``reason``); every other field is
        then nan.
    reason : str
        Why not, or "".
    status : str
        ``"exact"`` (affine step) or ``"linearised"`` (checked against a nonlinear continuation).
    final_torque : float
        T* [N m], the limit of the contact torque.
    settles : bool
        T* lies inside the band, so the force eventually stays in it.
    last_outside : float
        Time [s] of the last future sample outside the band (nan: none; inf: never settles).
    peak : float
        Largest future torque [N m] (an upper bound, tight to PEAK_TOLERANCE, when approached
        from below without being reached).
    certified_time : float
        Time [s] from which the Lyapunov bound, not enumeration, covers the future.
    contact_loss : float
        Time [s] of the future without contact force (T_L <= 0, which θ <= θ_e implies): the
        samples the nonlinear loop simulated after the window (padding, witness continuation)
        that had none, times T_s. A predicted sample is in contact by construction: one that
        leaves it makes the analysis invalid, and the Lyapunov bound proves every later one in
        contact before enumeration stops.
    """

    valid: bool
    reason: str
    status: str
    final_torque: float
    settles: bool
    last_outside: float
    peak: float
    certified_time: float
    contact_loss: float = math.nan


def _invalid_analysis(reason: str, status: str = "") -> TailAnalysis:
    nan = math.nan
    return TailAnalysis(False, reason, status, nan, False, nan, nan, nan, nan)


@dataclass(frozen=True, slots=True, eq=False)
class Tail:
    """The closed loop's future after the simulated window of one run (see the module docstring).

    Attributes
    ----------
    reason : str
        Empty when the model is valid; else why there is no tail (the metrics it would feed are
        undefined).
    status : str
        ``"exact"`` or ``"linearised"``.
    start_time : float
        Time [s] of the first sample the linear model predicts.
    sample_time : float
        T_s [s].
    observed_time, observed_torque : ndarray
        Samples after the window that were simulated, not predicted (padding of the rollout, the
        witness continuation), with their times [s].
    A : ndarray (m, m)
        One-sample transition matrix of the deviation from the equilibrium (latch state removed).
    deviation : ndarray (m,)
        x − x* at ``start_time``.
    C : ndarray (3, m)
        Jacobians of torque, position and command with respect to the state.
    equilibrium : ndarray (3,)
        T* [N m], θ* [rad] and the command U* at x*.
    equilibrium_state : ndarray (n_x,)
        x* itself (:data:`design.model.loop.STATE_NAMES`).
    surface_position : float
        θ_e [rad] (contact means θ > θ_e).
    command_limit : float
        Saturation of the PID output.
    witness_error : float
        Largest |T_linear − T_nonlinear| over the witness continuation [N m] (0 when exact).
    """

    reason: str
    status: str = ""
    start_time: float = math.nan
    sample_time: float = math.nan
    observed_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    observed_torque: np.ndarray = field(default_factory=lambda: np.zeros(0))
    A: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    deviation: np.ndarray = field(default_factory=lambda: np.zeros(0))
    C: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))
    equilibrium: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    equilibrium_state: np.ndarray = field(default_factory=lambda: np.zeros(0))
    surface_position: float = math.nan
    command_limit: float = math.inf
    witness_error: float = 0.0

    @property
    def valid(self) -> bool:
        return not self.reason

    @property
    def final_torque(self) -> float:
        return float(self.equilibrium[_TORQUE])

    def predict(self, samples: int) -> np.ndarray:
        """The tracked outputs (torque, position, command) of the next ``samples`` samples, (samples, 3)."""
        # Rows A^k e by doubling ([E; E (A^m)ᵀ] with m = rows so far): log2(samples) products, not
        # one Python-level step per sample (the witness compares 1,000 samples per run).
        E, power = self.deviation[None, :], self.A
        while E.shape[0] < samples:
            E = np.vstack([E, E @ power.T])
            power = power @ power
        return self.equilibrium + E[:samples] @ self.C.T

    def advanced(self, state: np.ndarray, start_time: float, observed_time: np.ndarray,
                 observed_torque: np.ndarray, witness_error: float = 0.0) -> "Tail":
        """The same model restarted at ``state`` (full, at ``start_time``), after samples the
        nonlinear loop simulated (``observed_*``)."""
        deviation = (np.asarray(state, float) - self.equilibrium_state)[latch_free(self.equilibrium_state.size)]
        return dataclasses.replace(
            self, deviation=deviation, start_time=float(start_time),
            observed_time=np.concatenate([self.observed_time, observed_time]),
            observed_torque=np.concatenate([self.observed_torque, observed_torque]),
            witness_error=float(witness_error))

    def observed_contact_loss(self) -> float:
        """Time [s] without contact force over the samples simulated after the window (T_L <= 0;
        the contact torque of eq. (21) is 0 whenever θ <= θ_e)."""
        return float(np.count_nonzero(self.observed_torque <= 0.0)) * self.sample_time

    def analyse(self, target: float, band: float) -> TailAnalysis:
        """Final value, last band exit and peak of the infinite future for ``target`` ± ``band`` [N m]."""
        if not self.valid:
            return _invalid_analysis(self.reason, self.status)
        h = self.sample_time
        eq = self.equilibrium
        offset = abs(eq[_TORQUE] - target)
        settles = offset <= band
        outside = np.flatnonzero(np.abs(self.observed_torque - target) > band)
        last_out = float(self.observed_time[outside[-1]]) if outside.size else math.nan
        peak = float(np.max(self.observed_torque, initial=-math.inf))
        bound = _LyapunovBound.of(self.A, self.C)
        if bound is None:
            return _invalid_analysis("no Lyapunov bound for the linear tail (spectral radius "
                                     f"{np.max(np.abs(np.linalg.eigvals(self.A))):.9g}): the loop does not settle",
                                     self.status)
        powers, stride = _block_powers(self.A, self.C)
        torque_rows = np.ascontiguousarray(powers[_TORQUE::3])
        e = self.deviation.copy()
        blocks = max(1, math.ceil(HORIZON_LIMIT / (BLOCK_SAMPLES * h)))
        t0 = self.start_time
        tol = PEAK_TOLERANCE * max(abs(target), abs(eq[_TORQUE]), 1e-300)
        # What the bound proved at the end of the previous block holds for every later sample: a
        # block after the regime and the peak are proved needs its torque alone (its position and
        # command cannot leave the regime, its torque cannot pass the peak), a third of the work.
        regime_proved = below_peak = False
        for b in range(blocks):
            times = t0 + (b * BLOCK_SAMPLES + np.arange(BLOCK_SAMPLES)) * h
            if regime_proved:
                torque = torque_rows @ e + eq[_TORQUE]
            else:
                y = (powers @ e).reshape(BLOCK_SAMPLES, 3) + eq
                left = _regime_violation(y, self.surface_position, self.command_limit)
                if left is not None:
                    k, what = left
                    return _invalid_analysis(f"the loop leaves the linear regime after the window ({what} "
                                             f"predicted at t = {times[k]:.6g} s)", self.status)
                torque = y[:, _TORQUE]
            out = np.flatnonzero(np.abs(torque - target) > band)
            if out.size:
                last_out = float(times[out[-1]])
            if not below_peak:
                peak = max(peak, float(torque.max()))
            e = stride @ e
            s = bound.sup(e)  # bound on |row deviation| for every later sample
            regime_proved = (eq[_POSITION] - s[_POSITION] > self.surface_position and eq[_TORQUE] - s[_TORQUE] > 0.0
                             and abs(eq[_COMMAND]) + s[_COMMAND] < self.command_limit)
            below_peak = eq[_TORQUE] + s[_TORQUE] <= peak
            band_proved = (not settles) or offset + s[_TORQUE] <= band
            peak_proved = below_peak or s[_TORQUE] <= tol
            if regime_proved and band_proved and peak_proved:
                peak = max(peak, eq[_TORQUE] + s[_TORQUE])  # = peak unless proved by the tolerance
                certified = t0 + (b + 1) * BLOCK_SAMPLES * h
                return TailAnalysis(True, "", self.status, float(eq[_TORQUE]), bool(settles),
                                    math.inf if not settles else last_out, peak, certified,
                                    self.observed_contact_loss())
        horizon = t0 + blocks * BLOCK_SAMPLES * h
        return _invalid_analysis(f"the future is not bounded by t = {horizon:.6g} s (the force is still within "
                                 f"{s[_TORQUE]:.3g} N m of changing the answer)", self.status)


def _regime_violation(y: np.ndarray, surface: float, limit: float) -> tuple[int, str] | None:
    bad = np.flatnonzero((y[:, _POSITION] <= surface) | (y[:, _TORQUE] <= 0.0))
    sat = np.flatnonzero(np.abs(y[:, _COMMAND]) >= limit)
    first = min(bad[0] if bad.size else math.inf, sat[0] if sat.size else math.inf)
    if first == math.inf:
        return None
    k = int(first)
    return k, ("loss of contact" if bad.size and bad[0] == k else "command saturation")


def _block_powers(A: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[C; C A; …; C A^(B−1)]`` ((3B, m), rows by sample then output) and ``A^B``, by doubling."""
    rows, power = C, A
    while rows.shape[0] < 3 * BLOCK_SAMPLES:
        rows = np.vstack([rows, rows @ power])
        power = power @ power
    return rows, power


@dataclass(frozen=True, slots=True)
class _LyapunovBound:
    """sup over all later samples of |c_i e| <= g_i sqrt(eᵀ P e), from a checked P."""

    P: np.ndarray
    gains: np.ndarray

    @classmethod
    def of(cls, A: np.ndarray, C: np.ndarray) -> "_LyapunovBound | None":
        from scipy.linalg import matrix_balance, solve_discrete_lyapunov

        if not np.all(np.isfinite(A)) or np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
            return None
        # A diagonal similarity (states in rad, A, V differ by orders of magnitude) keeps the bound
        # tight; P is then expressed back in the original coordinates.
        _, (scale, _) = matrix_balance(np.abs(A) + np.eye(A.shape[0]), permute=False, separate=True)
        Ab = A * (1.0 / scale)[:, None] * scale[None, :]
        try:
            Pb = solve_discrete_lyapunov(Ab.T, np.eye(A.shape[0]))
        except (np.linalg.LinAlgError, ValueError):
            return None
        Pb = 0.5 * (Pb + Pb.T)
        if not np.all(np.isfinite(Pb)):
            return None
        decrease = np.linalg.eigvalsh(Ab.T @ Pb @ Ab - Pb)
        if decrease.max() >= LYAPUNOV_DECREASE or np.linalg.eigvalsh(Pb).min() <= 0.0:
            return None
        P = Pb * (1.0 / scale)[:, None] * (1.0 / scale)[None, :]  # V = (T⁻¹e)ᵀ Pb (T⁻¹e)
        Cb = C * scale[None, :]
        gains = np.sqrt(np.maximum(np.sum(Cb.T * np.linalg.solve(Pb, Cb.T), axis=0), 0.0))
        return cls(P, gains)

    def sup(self, e: np.ndarray) -> np.ndarray:
        return self.gains * math.sqrt(max(float(e @ self.P @ e), 0.0))


def invalid_tail(reason: str) -> Tail:
    """A run without a future model (the metrics it would feed are undefined)."""
    return Tail(reason=reason)


def whole_press_tail(structure: LoopStructure, state: np.ndarray, reference: np.ndarray, parameters: np.ndarray,
                     law_parameters: np.ndarray, start_time: float) -> Tail:
    """The linear model of a run's future from ``state`` at ``start_time`` with the reference held.

    Parameters
    ----------
    structure : LoopStructure
        The graph the run was simulated with.
    state : ndarray (n_x,)
        Closed-loop state at ``start_time`` (:data:`design.model.loop.STATE_NAMES`).
    reference : ndarray (4,)
        The reference held for ever after (:data:`design.model.loop.REFERENCE_NAMES`).
    parameters, law_parameters : ndarray
        The run's ``p`` and ``q``.
    start_time : float
        [s].

    Returns
    -------
    Tail
        Invalid (with the reason) when the state is not in the linear regime (out of contact,
        latch open, saturated), no equilibrium is found, or the equilibrium lies outside the
        regime.

    Examples
    --------
    The future of a simulated run from its last state (the simulation does this for every run):

    >>> from fuzzimp.design.simulation.simulate import simulate
    >>> from fuzzimp.design.spec import Spec
    >>> tail = simulate(Spec()).tails[0]
    >>> tail.status, round(tail.final_torque, 8)  # T* = the force the press settles at
    ('exact', 0.05014985)
    """
    model = loop_linearisation(structure)
    P = {name: parameters[k] for k, name in enumerate(PARAMETER_NAMES)}
    surface, limit = float(reference[2]), float(P["output_limit"])
    exact = tail_is_exact(structure, parameters)
    x = np.asarray(state, float).copy()

    def evaluate(point):
        x_next, y, A, C = model(point, reference, parameters, law_parameters)
        return (np.asarray(x_next, float).ravel(), np.asarray(y, float).ravel()[_ROW_INDEX], np.asarray(A, float),
                np.asarray(C, float))

    _, rows, _, _ = evaluate(x)
    where = _outside_regime(x, rows, surface, limit)
    if where:
        return invalid_tail(f"not in the linear regime at the end of the window ({where}); lengthen "
                            "scenario.duration")
    x[_ENGAGED] = 1.0
    keep = linear_indices(structure)
    for _ in range(NEWTON_ITERATIONS):
        x_next, rows, A, C = evaluate(x)
        residual = (x_next - x)[keep]
        Ak = A[np.ix_(keep, keep)]
        try:
            step = np.linalg.solve(np.eye(keep.size) - Ak, residual)
        except np.linalg.LinAlgError:
            return invalid_tail("the linearised loop has an eigenvalue at 1 (no isolated equilibrium)")
        x[keep] += step
        if np.all(np.abs(step) <= NEWTON_TOLERANCE * (1.0 + np.abs(x[keep]))):
            break
    else:
        return invalid_tail(f"no equilibrium found in {NEWTON_ITERATIONS} Newton steps")
    _, rows, A, C = evaluate(x)
    where = _outside_regime(x, rows, surface, limit)
    if where:
        return invalid_tail(f"the equilibrium is outside the linear regime ({where}): the press cannot hold")
    return Tail(reason="", status="exact" if exact else "linearised", start_time=float(start_time),
                sample_time=structure.sample_time, A=A[np.ix_(keep, keep)], deviation=(state - x)[keep],
                C=C[:, keep], equilibrium=rows, equilibrium_state=x, surface_position=surface, command_limit=limit)


def _outside_regime(x: np.ndarray, rows: np.ndarray, surface: float, limit: float) -> str:
    if x[_ENGAGED] < 0.5:
        return "contact latch open"
    if rows[_POSITION] <= surface or rows[_TORQUE] <= 0.0:
        return "out of contact"
    if abs(rows[_COMMAND]) >= limit:
        return "command saturated"
    return ""


# Penetration of the operating point the equilibrium is solved from [rad]: any point of the contact
# region gives the same affine map, one with (almost) no tracking error keeps every branch linear.
_OPERATING_PENETRATION = 1e-9


def equilibrium_operating_point(reference: np.ndarray, state_size: int) -> np.ndarray:
    """A state in the contact region, at rest, with a negligible tracking error for ``reference``.

    At the reference position (or just past the surface when the reference is on it): the PID
    output is then tiny for any gains, so the point is unsaturated and in contact, latched, for
    every design a solver may try; the step's affine map there is the map of the whole region.
    """
    x = np.zeros(state_size)
    x[STATES["position"]] = max(float(reference[0]), float(reference[2]) + _OPERATING_PENETRATION)
    x[_ENGAGED] = 1.0
    return x


@functools.lru_cache(maxsize=32)
def equilibrium_torque_function(structure: LoopStructure) -> ca.Function:
    """``(x, r, p) -> T*``: the final contact torque of the loop, algebraic in the parameters.

    In the contact region the step is affine, ``f(x) = f(x_o) + A (x − x_o)``, so from any point
    ``x_o`` of the region ``x* = x_o + (I − A)⁻¹ (f(x_o) − x_o)`` (latch state held) and
    ``T* = torque(x*)``. Built on the fixed-damping graph: the damping multiplies only velocities,
    so it does not move the equilibrium, and a damping law's equilibrium is the same. The design
    NLP evaluates it at :func:`equilibrium_operating_point` with ``p`` as an expression of the
    design variables, which makes the steady-state goal an exact, differentiable row.
    """
    affine = linearisation_view(dataclasses.replace(structure, damping_law=FIXED_DAMPING), ("x_next", "A", "y"),
                                ("x", "r", "p"), name="affine_step")  # no q: the fixed-damping graph has none
    x = ca.MX.sym("x", affine.size1_in(0))
    r = ca.MX.sym("r", affine.size1_in(1))
    p = ca.MX.sym("p", affine.size1_in(2))
    x_next, A, _ = affine(x, r, p)
    keep = [int(k) for k in linear_indices(structure)]
    # LAPACK LU with pivoting (the states span rad, A, V: a symbolic QR loses ~8 digits here)
    change = ca.solve(ca.MX.eye(len(keep)) - A[keep, keep], (x_next - x)[keep], "lapacklu", {})
    x_star = ca.vertcat(*[x[k] + change[keep.index(k)] if k in keep else x[k] for k in range(x.numel())])
    _, _, y = affine(x_star, r, p)
    return ca.Function("equilibrium_torque", [x, r, p], [y[OUTPUTS["torque"]]],
                       ["x", "r", "p"], ["T_final"])
