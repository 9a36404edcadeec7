r"""Environment stiffness K_e (and damping D_e) from a contact log, and the stiffness range to verify.

The contact model is eq. (21) with damping, as the loop simulates it
(:func:`~fuzzimp.design.model.plant.contact_torque`): T = K_e (θ − θ_e) + D_e ω while the tool
presses (θ > θ_e). Its samples are the rows whose torque exceeds ``controller.contact_threshold``
(and, with a ``surface`` column, whose position is past the surface). The output-side speed ω is
n × the ``speed`` column where the log has one, else the derivative of position
(:func:`numpy.gradient`, second order, uneven steps allowed).

T is linear in (K_e, D_e, K_e θ_e), so ordinary least squares gives the estimate and its
covariance exactly for that model: with ``surface`` known the regressors are (θ − θ_e, ω);
without it each press (a contiguous run of contact rows) gets its own intercept −K_e θ_e,k,
because a tool pressing at several spots of a mould meets the surface at several heights.
Intervals are Student-t at ``identify.confidence`` on the residual's own variance.

Every press with at least :data:`~fuzzimp.design.identify.log.MIN_CONTACT_SAMPLES` rows is also
fitted on its own: the stiffness a mould shows varies from spot to spot (``consistent`` says
whether one stiffness lies in every press's interval; when not, the joint K_e is only a blend,
and the presses' own values are the result), and the suggested
``environment.stiffness_range`` is the envelope of the presses' intervals (or the whole log's,
with one press), widened by ``identify.stiffness_margin`` each way. It covers what the log
measured; a surface the log never touched is the user's to add.

What it does not model: torque from friction or inertia while pressing (they add to T as
unexplained residual), errors in the measured position (they bias K_e low by the ratio of the
position noise variance to the penetration's), and a differentiated speed's noise (it biases D_e
towards 0, so a D_e whose interval holds 0 is reported as not resolved).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from fuzzimp.design.identify.log import MIN_CONTACT_SAMPLES, Log
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SpecError

__all__ = ["Press", "ContactFit", "identify_contact", "contact_rows"]


@dataclass(frozen=True)
class Press:
    """One contiguous run of contact rows and its own fit."""

    start_time: float
    end_time: float
    samples: int
    stiffness: float
    stiffness_interval: tuple[float, float]
    surface: float
    penetration: np.ndarray  # θ − θ_e of each row, with this press's own θ_e
    torque: np.ndarray


@dataclass(frozen=True)
class ContactFit:
    """What :func:`identify_contact` found (written to identify.json by reports/identify.py)."""

    spec: Spec  # the input spec with environment.stiffness, stiffness_range (and damping) from the log
    stiffness: float
    stiffness_error: float
    stiffness_interval: tuple[float, float]
    damping: float
    damping_error: float
    damping_interval: tuple[float, float]
    damping_resolved: bool  # its interval excludes 0
    surfaces: tuple[float, ...]  # θ_e per press (estimated) or the surface column's median
    surface_known: bool
    presses: tuple[Press, ...]
    consistent: bool  # one stiffness lies in every press's interval (else the surface varies)
    suggested_range: tuple[float, float]
    residual_rms: float
    confidence: float
    samples: int
    speed_source: str


def contact_rows(log: Log, spec: Spec) -> np.ndarray:
    """Mask of the rows in contact: torque above the threshold (and past the surface where known)."""
    touching = log.columns["torque"] > spec.controller.contact_threshold
    if "surface" in log.columns:
        touching &= log.columns["position"] > log.columns["surface"]
    return touching


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the contiguous True runs of ``mask``."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    return [np.arange(a, b) for a, b in zip(edges[::2], edges[1::2])]


def _regress(X: np.ndarray, y: np.ndarray, confidence: float):
    """OLS estimate, covariance, residual and the two-sided Student-t factor."""
    from scipy import stats

    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    residual = y - X @ beta
    dof = len(y) - X.shape[1]
    s2 = float(residual @ residual) / dof
    cov = s2 * np.linalg.pinv(X.T @ X)
    return beta, cov, residual, float(stats.t.ppf(0.5 + confidence / 2, dof))


def _design(theta, omega, surface, groups: list[np.ndarray]):
    """Regressors (θ − θ_e or θ, ω, one intercept per press when θ_e is unknown)."""
    if surface is not None:
        return np.column_stack([theta - surface, omega])
    index = np.zeros((len(theta), len(groups)))
    start = 0
    for k, g in enumerate(groups):
        index[start:start + len(g), k] = 1.0
        start += len(g)
    return np.column_stack([theta, omega, index])


def _fit_rows(rows: list[np.ndarray], log: Log, omega: np.ndarray, confidence: float):
    flat = np.concatenate(rows)
    theta, torque = log.columns["position"][flat], log.columns["torque"][flat]
    surface = log.columns["surface"][flat] if "surface" in log.columns else None
    X = _design(theta, omega[flat], surface, rows)
    if np.linalg.matrix_rank(X) < X.shape[1] or len(flat) <= X.shape[1] + 1:
        raise SpecError(f"--data {log.path} column position", "contact rows",
                        "presses in which the position changes (the stiffness is the torque's slope over it)")
    beta, cov, residual, t = _regress(X, torque, confidence)
    if surface is None:
        surfaces = tuple(float(-c / beta[0]) if beta[0] else float("nan") for c in beta[2:])
    else:
        surfaces = (float(np.median(surface)),)
    return beta, cov, residual, t, surfaces, flat, theta, torque


def identify_contact(log: Log, spec: Spec) -> ContactFit:
    """Estimate K_e and D_e from a contact log and suggest ``environment.stiffness_range``.

    Raises
    ------
    SpecError
        The contact rows do not let the slope be fitted, or the torque does not rise with
        penetration (an estimated K_e whose interval reaches 0 or below).

    Examples
    --------
    A press 2 mrad into a 50 N m/rad surface at 0.1 rad, logged with its surface position:

    >>> import tempfile, pathlib
    >>> from fuzzimp.design.identify.log import read_log
    >>> from fuzzimp.design.spec import Spec
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "press.csv"
    >>> rows = [(k * 1e-3, 0.098 + 4e-6 * k) for k in range(1000)]
    >>> _ = path.write_text("time,torque,position,surface\\n" + "".join(
    ...     f"{t},{max(0.0, 50 * (x - 0.1))},{x},0.1\\n" for t, x in rows))
    >>> fit = identify_contact(read_log(path, Spec()), Spec())
    >>> round(fit.stiffness, 6), fit.stiffness_interval[0] <= 50 <= fit.stiffness_interval[1]
    (50.0, True)
    """
    n, conf = spec.transmission.speed_ratio, spec.identify.confidence
    omega = (n * log.columns["speed"] if "speed" in log.columns
             else np.gradient(log.columns["position"], log.time, edge_order=2))
    presses = [r for r in _runs(contact_rows(log, spec)) if len(r) >= MIN_CONTACT_SAMPLES]
    if not presses:
        raise SpecError(f"--data {log.path} column torque", "no press of at least "
                        f"{MIN_CONTACT_SAMPLES} consecutive rows in contact",
                        "a log that presses the surface for at least that long")
    beta, cov, residual, t, surfaces, flat, _, _ = _fit_rows(presses, log, omega, conf)
    k_e, d_e = float(beta[0]), float(beta[1])
    k_err, d_err = float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1]))
    k_int, d_int = (k_e - t * k_err, k_e + t * k_err), (d_e - t * d_err, d_e + t * d_err)
    if not k_int[0] > 0:
        raise SpecError(f"--data {log.path} columns torque, position", f"K_e = {k_e:.4g} ± {t * k_err:.3g} N m/rad",
                        "torque rising with penetration (a stiffness whose interval is above 0)")
    fits = []
    for rows in presses:
        b, c, _, tk, surf, _, th, tq = _fit_rows([rows], log, omega, conf)
        err = float(np.sqrt(c[0, 0]))
        fits.append(Press(start_time=float(log.time[rows[0]]), end_time=float(log.time[rows[-1]]),
                          samples=len(rows), stiffness=float(b[0]),
                          stiffness_interval=(float(b[0] - tk * err), float(b[0] + tk * err)), surface=surf[0],
                          penetration=th - (log.columns["surface"][rows] if "surface" in log.columns else surf[0]),
                          torque=tq))
    low = min(p.stiffness_interval[0] for p in fits) if len(fits) > 1 else k_int[0]
    high = max(p.stiffness_interval[1] for p in fits) if len(fits) > 1 else k_int[1]
    margin = spec.identify.stiffness_margin
    suggested = (max(low, k_int[0] * 1e-3) / margin, high * margin)
    resolved = d_int[0] > 0 or d_int[1] < 0
    env = dataclasses.replace(spec.environment, stiffness=k_e, stiffness_range=suggested,
                              damping=max(d_e, 0.0) if resolved else spec.environment.damping)
    consistent = max(p.stiffness_interval[0] for p in fits) <= min(p.stiffness_interval[1] for p in fits)
    return ContactFit(spec=dataclasses.replace(spec, environment=env), stiffness=k_e, stiffness_error=k_err,
                      stiffness_interval=k_int, damping=d_e, damping_error=d_err, damping_interval=d_int,
                      damping_resolved=bool(resolved), surfaces=surfaces, surface_known="surface" in log.columns,
                      presses=tuple(fits), consistent=bool(consistent), suggested_range=suggested,
                      residual_rms=float(np.sqrt(np.mean(residual**2))), confidence=conf, samples=len(flat),
                      speed_source="speed column (x speed_ratio)" if "speed" in log.columns else
                      "position differentiated")
