"""Gain and phase margins of a discrete SISO loop, from its realisation evaluated exactly.

python-control's :func:`control.margin` is the field's reference for these numbers, and the tests
hold this module to it on every loop the verification computes margins of. It is not called
here because of how it gets them for our loops: on a discrete transfer function its polynomial
method is judged numerically unsafe (the PID's filtered derivative and the RK4 plant put poles
near z = 1), so it falls back to a smoothed-spline fit of the frequency response on its own
grid, finds the crossings on the spline, and also minimises the distance to −1 (the stability
margin, which the verification does not use): about 50 ms per loop, 2 s for the 41 stiffnesses
of a default verification, on the critical path beside the range certificate. The spline also
costs accuracy where the loop resonates: on the direct-drive example pressing on 1,125 N m/rad
it puts the phase crossing at 372.58 rad/s, where the exact L is −1.0213 − 0.0021j (not on the
real axis), and gives −0.19 dB; the exact crossing is at 372.96 rad/s, −0.092 dB.

Here the loop L(z) = C (zI − A)⁻¹ B + D is evaluated from its state-space matrices directly: on a
dense log-spaced grid up to the Nyquist frequency (one batched solve), the sign changes of
∠(−L) (phase crossings, where Re L ≤ 0) and of |L| − 1 (gain crossings) bracket every
crossing the grid resolves, and each is refined by Brent's method on the exact response, not an
interpolant. The margins then follow python-control's conventions: the gain margin is 1/|L| at
the phase crossing whose gain margin is nearest 1 in log scale, the phase margin
``(∠L mod 360°) − 180°`` at the gain crossing of least |PM|, and either is infinite where the
loop never crosses. Like any frequency-grid method it can miss two crossings closer together
than one grid step (``GRID_POINTS`` per the range); the grid is ten times python-control's.

Examples
--------
>>> import control
>>> loop = control.ss(control.tf([0.5], [1, -0.5], 0.001))  # L(z) = 0.5 / (z - 0.5)
>>> loop_margins(loop)  # |L| < 1 everywhere and its phase never reaches -180 degrees
(inf, inf)
>>> gm, pm = loop_margins(control.ss(control.tf([0.6], [1, 0, 0], 0.001)))  # 0.6 / z^2
>>> round(gm, 12), pm  # L = -0.6 where wh = pi/2; |L| < 1 everywhere: no gain crossing
(1.666666666667, inf)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["GRID_POINTS", "LOWEST_FREQUENCY", "DiscreteLoop", "loop_crossings", "loop_margins"]

GRID_POINTS = 4000  # log-spaced frequencies from LOWEST_FREQUENCY to just below Nyquist
LOWEST_FREQUENCY = 1e-4  # rad/s: far below any crossing of an axis loop sampled at ms
_NYQUIST_FRACTION = 1.0 - 1e-6  # python-control keeps omega < pi / dt too
_EIG_CONDITION = 1e6  # eigenvectors this well conditioned give the grid's response to ~1e-10
_XTOL = 1e-12  # Brent's method's absolute frequency tolerance, rad/s


class _Realisation:
    """L(z) = C (zI − A)⁻¹ B + D of a SISO loop: through A's eigenvectors when they are well
    conditioned (a sum of first-order terms, exact to rounding), else by solving (zI − A) x = B."""

    def __init__(self, A: np.ndarray, B: np.ndarray, C: np.ndarray, D: float) -> None:
        self.A, self.B, self.C, self.D = A, B, C, D
        self.modal = None
        if A.shape[0]:
            lam, V = np.linalg.eig(A)
            if np.linalg.cond(V) < _EIG_CONDITION:
                self.modal = (lam, (C @ V)[0] * np.linalg.solve(V, B)[:, 0])

    def many(self, z: np.ndarray) -> np.ndarray:
        """L at every z (one batched solve without the modal form)."""
        n = self.A.shape[0]
        if n == 0:
            return np.full(z.shape, self.D, dtype=complex)
        if self.modal is not None:
            lam, residues = self.modal
            return residues @ (1.0 / (z[None, :] - lam[:, None])) + self.D
        X = np.linalg.solve(z[:, None, None] * np.eye(n)[None] - self.A[None], np.broadcast_to(self.B, (z.size, n, 1)))
        return (self.C @ X)[:, 0, 0] + self.D

    def one(self, z: complex) -> complex:
        n = self.A.shape[0]
        if n == 0:
            return complex(self.D)
        if self.modal is not None:
            lam, residues = self.modal
            return complex(np.sum(residues / (z - lam)) + self.D)
        return complex((self.C @ np.linalg.solve(z * np.eye(n) - self.A, self.B))[0, 0] + self.D)


@dataclass(frozen=True, eq=False)
class DiscreteLoop:
    """A discrete SISO loop's realisation ``x+ = A x + B u, y = C x + D u`` with sample time
    ``dt``: what :func:`loop_margins` reads of a ``control.StateSpace``, without python-control
    (whose import costs a verification about 2 s). Called at ``z``, it is L(z).

    Examples
    --------
    >>> loop = DiscreteLoop(np.array([[0.5]]), np.array([[1.0]]), np.array([[0.5]]), np.zeros((1, 1)), 0.001)
    >>> complex(loop(np.array([1.0]))[0])  # 0.5 / (z - 0.5) at z = 1
    (1+0j)
    >>> loop_margins(loop)
    (inf, inf)
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float

    @property
    def ninputs(self) -> int:
        return int(np.shape(self.B)[1])

    @property
    def noutputs(self) -> int:
        return int(np.shape(self.C)[0])

    def isdtime(self, strict: bool = False) -> bool:
        return bool(self.dt) and self.dt > 0

    def __call__(self, z) -> np.ndarray:
        D = float(np.asarray(self.D).ravel()[0])
        return _Realisation(np.asarray(self.A, float), np.asarray(self.B, float), np.asarray(self.C, float),
                            D).many(np.atleast_1d(np.asarray(z, dtype=complex)))


def _crossings(f, omega: np.ndarray, values: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
    """Roots of ``f`` bracketed by sign changes of ``values`` (f on ``omega``; only the brackets
    whose left end ``keep`` allows), refined by Brent's method."""
    from scipy.optimize import brentq

    signs = np.sign(values)
    change = signs[:-1] * signs[1:] < 0
    if keep is not None:
        change &= keep[:-1]
    return np.array([brentq(f, omega[i], omega[i + 1], xtol=_XTOL) for i in np.flatnonzero(change)], dtype=float)


def loop_crossings(loop) -> tuple[np.ndarray, np.ndarray]:
    """(phase-crossing frequencies, gain-crossing frequencies) [rad/s] of a discrete SISO
    ``control.StateSpace`` loop (or :class:`DiscreteLoop`): where L crosses the negative real axis, and where |L| = 1."""
    return _crossings_of(*_realised(loop))


def _realised(loop) -> tuple[_Realisation, float]:
    """``loop``'s :class:`_Realisation` and sample time, once it is checked discrete and SISO."""
    if not loop.isdtime(strict=True):
        raise ValueError("loop_margins takes a discrete-time loop (its sample time is not set)")
    if loop.ninputs != 1 or loop.noutputs != 1:
        raise ValueError(f"loop_margins takes a SISO loop, not {loop.noutputs} x {loop.ninputs}")
    A, B, C = (np.asarray(M, dtype=float) for M in (loop.A, loop.B, loop.C))
    return _Realisation(A, B, C, float(np.asarray(loop.D).ravel()[0])), float(loop.dt)


def _crossings_of(realisation: _Realisation, h: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`loop_crossings` of a realisation sampled at ``h``."""
    omega = np.geomspace(LOWEST_FREQUENCY, math.pi / h * _NYQUIST_FRACTION, GRID_POINTS)
    L = realisation.many(np.exp(1j * omega * h))

    def at(w: float) -> complex:
        return realisation.one(np.exp(1j * w * h))

    # phase crossings: angle(-L) changes sign where L crosses the negative real axis, and jumps
    # by 2 pi where it crosses the positive one: brackets starting at Re L > 0 are not refined (as
    # python-control), and a refined crossing off the negative axis is dropped
    w180 = _crossings(lambda w: np.angle(-at(w)), omega, np.angle(-L), keep=L.real <= 0.0)
    w180 = np.array([w for w in w180 if at(w).real <= 0.0], dtype=float)
    wc = _crossings(lambda w: abs(at(w)) - 1.0, omega, np.abs(L) - 1.0)
    return w180, wc


def loop_margins(loop) -> tuple[float, float]:
    """(gain margin as a ratio, phase margin in degrees) of a discrete SISO ``control.StateSpace``
    (or :class:`DiscreteLoop`) loop closed with negative feedback; ``inf`` where it never crosses (module docstring)."""
    realisation, h = _realised(loop)  # (one eigendecomposition for the crossings and the margins)
    w180, wc = _crossings_of(realisation, h)
    with np.errstate(divide="ignore"):
        gains = np.array([1.0 / abs(realisation.one(np.exp(1j * w * h))) for w in w180])
    finite = gains[np.isfinite(gains)]
    gm = float(finite[np.argmin(np.abs(np.log(finite)))]) if finite.size else math.inf
    phases = np.array([np.remainder(np.angle(realisation.one(np.exp(1j * w * h)), deg=True), 360.0) - 180.0
                       for w in wc])
    pm = float(phases[np.argmin(np.abs(phases))]) if phases.size else math.inf
    return gm, pm
