r"""Environment stiffness K_e (and damping D_e) from a contact log, and the stiffness range to verify.

The contact model is eq. (21) with damping, as the loop simulates it
(:func:`~fuzzimp.design.model.plant.contact_torque`): T = K_e (θ − θ_e) + D_e ω while the tool
presses (θ > θ_e). Its samples are, with a ``surface`` column, the rows past the surface; without
one, the runs whose torque exceeds ``controller.contact_threshold`` (or 4 x the torque's noise
level where the sensor is noisier), each lasting while the torque stays above a quarter of that;
runs at most two rows apart are one press. The output-side speed ω is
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

from fuzzimp.design.identify.log import MIN_CONTACT_SAMPLES, Log, contact_threshold
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SpecError

__all__ = ["Press", "ContactFit", "identify_contact", "contact_rows"]


MERGE_GAP = 2  # rows: contact runs this close are one press (a noise dip below the threshold)
MAX_EXCLUDED = 0.1  # with a surface column: rows with torque but not past it, at most this fraction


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
    damping_fitted: bool  # False: the press moved at constant speed, D_e cannot be told from θ_e

    @property
    def usable(self) -> bool:
        """Its stiffness interval lies above 0 (a press too short or noisy to say otherwise is not)."""
        return self.stiffness_interval[0] > 0


@dataclass(frozen=True)
class ContactFit:
    """What :func:`identify_contact` found (written to identify.json by reports/identify.py)."""

    spec: Spec  # the input spec with environment.stiffness, stiffness_range (and damping) from the log
    stiffness: float
    stiffness_error: float
    stiffness_interval: tuple[float, float]
    damping: float | None  # None: no press let D_e be told from the surface position
    damping_error: float | None
    damping_interval: tuple[float, float] | None
    damping_note: str  # what environment.damping in identified.toml is, and why
    surfaces: tuple[float, ...]  # θ_e per press (estimated, each press on its own) or the surface column's median
    surface_known: bool
    presses: tuple[Press, ...]
    consistent: bool  # one stiffness lies in every usable press's interval (else the surface varies)
    suggested_range: tuple[float, float]
    residual_rms: float
    confidence: float
    samples: int
    speed_source: str
    dropped: tuple[tuple[float, int], ...]  # (start time, rows) of contact runs too short to fit
    excluded: tuple[int, int]  # rows with torque above the threshold but not past the surface, first line (0: none)


def contact_rows(log: Log, spec: Spec) -> np.ndarray:
    """Mask of the rows in contact. With a ``surface`` column, the rows past it: selecting by the
    torque, the fitted variable itself, would bias K_e upward where the torque is near its noise.
    Without one, by the torque, with hysteresis: a press starts where the torque exceeds the
    contact threshold (:func:`~fuzzimp.design.identify.log.contact_threshold`) and lasts while
    it stays above a quarter of that (noise near the threshold does not split a press)."""
    if "surface" in log.columns:
        return log.columns["position"] > log.columns["surface"]
    torque = log.columns["torque"]
    high = contact_threshold(spec, torque)
    low = max(spec.controller.contact_threshold, high / 4)
    above = torque > low
    keep = np.zeros(torque.size, dtype=bool)
    for run in _runs(above):
        if np.any(torque[run] > high):
            keep[run] = True
    return keep


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the contiguous True runs of ``mask``, runs at most :data:`MERGE_GAP` rows apart merged."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    runs: list[list[int]] = []
    for a, b in zip(edges[::2], edges[1::2]):
        if runs and a - runs[-1][1] <= MERGE_GAP:
            runs[-1][1] = b
        else:
            runs.append([a, b])
    return [np.arange(a, b) for a, b in runs]


def _regress(X: np.ndarray, y: np.ndarray, confidence: float):
    """OLS estimate, covariance, residual and the two-sided Student-t factor."""
    from scipy import stats

    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    residual = y - X @ beta
    dof = len(y) - X.shape[1]
    s2 = float(residual @ residual) / dof
    cov = s2 * np.linalg.pinv(X.T @ X)
    return beta, cov, residual, float(stats.t.ppf(0.5 + confidence / 2, dof))


def _design(theta, omega, surface, groups: list[np.ndarray], damping: bool):
    """Regressors: θ − θ_e (or θ and one intercept per press when θ_e is unknown), and ω with ``damping``."""
    columns = [theta - surface] if surface is not None else [theta]
    if damping:
        columns.append(omega)
    if surface is None:
        index = np.zeros((len(theta), len(groups)))
        start = 0
        for k, g in enumerate(groups):
            index[start:start + len(g), k] = 1.0
            start += len(g)
        columns.append(index)
    return np.column_stack(columns)


def _full_rank(X: np.ndarray) -> bool:
    return np.linalg.matrix_rank(X) == X.shape[1] and X.shape[0] > X.shape[1] + 1


def _fit_rows(rows: list[np.ndarray], log: Log, omega: np.ndarray, confidence: float):
    """OLS over the rows of the presses; D_e is left out when the speed cannot be told from the
    intercepts (presses at constant speed). Returns the fit and whether D_e is in it."""
    flat = np.concatenate(rows)
    theta, torque = log.columns["position"][flat], log.columns["torque"][flat]
    surface = log.columns["surface"][flat] if "surface" in log.columns else None
    damping = True
    X = _design(theta, omega[flat], surface, rows, damping)
    if not _full_rank(X):
        damping = False
        X = _design(theta, omega[flat], surface, rows, damping)
    if not _full_rank(X):
        raise SpecError(f"log {log.path} column position", "constant within every press",
                        "presses in which the position changes (the stiffness is the torque's slope over it)")
    beta, cov, residual, t = _regress(X, torque, confidence)
    return beta, cov, residual, t, damping, flat, theta, torque


def _press(rows: np.ndarray, log: Log, omega: np.ndarray, confidence: float) -> Press:
    b, c, _, t, damping, _, theta, torque = _fit_rows([rows], log, omega, confidence)
    err = float(np.sqrt(c[0, 0]))
    known = "surface" in log.columns
    surface = float(np.median(log.columns["surface"][rows])) if known else float(-b[-1] / b[0]) if b[0] else np.nan
    return Press(start_time=float(log.time[rows[0]]), end_time=float(log.time[rows[-1]]), samples=len(rows),
                 stiffness=float(b[0]), stiffness_interval=(float(b[0] - t * err), float(b[0] + t * err)),
                 surface=surface,
                 penetration=theta - (log.columns["surface"][rows] if known else surface), torque=torque,
                 damping_fitted=damping)


def _excluded(log: Log, spec: Spec) -> tuple[int, int]:
    """Rows whose torque says contact but whose position is not past the surface column: refused
    when they are more than :data:`MAX_EXCLUDED` of the torque rows (the surface is off, or the
    torque has a bias), else counted (sensor noise near the threshold)."""
    if "surface" not in log.columns:
        return 0, 0
    torque_rows = log.columns["torque"] > contact_threshold(spec, log.columns["torque"])
    off = torque_rows & ~(log.columns["position"] > log.columns["surface"])
    count = int(off.sum())
    first = int(log.lines[np.flatnonzero(off)[0]]) if count else 0
    if count > MAX_EXCLUDED * max(1, int(torque_rows.sum())):
        raise SpecError(f"log {log.path} line {first} columns torque, position, surface",
                        f"{count} of {int(torque_rows.sum())} rows with torque above the threshold are not past "
                        "the surface", f"at most {100 * MAX_EXCLUDED:g} % such rows (sensor noise)",
                        "the surface column is off, or the torque has a bias; drop the surface column to estimate it")
    return count, first


def _damping(spec: Spec, beta, cov, t, fitted: bool):
    """D_e, its error and interval (None when not fitted), and what identified.toml gets, with why."""
    if not fitted:
        return None, None, None, spec.environment.damping, "kept the spec's (the presses moved at constant speed)"
    d_e, d_err = float(beta[1]), float(np.sqrt(cov[1, 1]))
    interval = (d_e - t * d_err, d_e + t * d_err)
    if interval[0] > 0:
        return d_e, d_err, interval, d_e, f"{d_e:.4g} N m s/rad from the log"
    if interval[1] < 0:
        return d_e, d_err, interval, spec.environment.damping, \
            f"kept the spec's: the log's D_e = {d_e:.3g} is below 0, not eq. (21)'s damping"
    return d_e, d_err, interval, spec.environment.damping, "kept the spec's (the log does not resolve D_e from 0)"


def identify_contact(log: Log, spec: Spec) -> ContactFit:
    """Estimate K_e and D_e from a contact log and suggest ``environment.stiffness_range``.

    Raises
    ------
    SpecError
        The contact rows do not let the slope be fitted, or the torque does not rise with
        penetration (an estimated K_e whose interval reaches 0 or below), or (with a surface
        column) too many rows press without being past the surface.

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
    >>> round(fit.stiffness, 6), tuple(round(v, 6) for v in fit.stiffness_interval)  # noise-free: no width
    (50.0, (50.0, 50.0))
    """
    n, conf = spec.transmission.speed_ratio, spec.identify.confidence
    excluded = _excluded(log, spec)
    omega = (n * log.columns["speed"] if "speed" in log.columns
             else np.gradient(log.columns["position"], log.time, edge_order=2))
    runs = _runs(contact_rows(log, spec))
    presses = [r for r in runs if len(r) >= MIN_CONTACT_SAMPLES]
    dropped = tuple((float(log.time[r[0]]), len(r)) for r in runs if len(r) < MIN_CONTACT_SAMPLES)
    if not presses:
        raise SpecError(f"log {log.path} column torque", "no press of at least "
                        f"{MIN_CONTACT_SAMPLES} consecutive rows in contact",
                        "a log that presses the surface for at least that long")
    beta, cov, residual, t, damped, flat, _, _ = _fit_rows(presses, log, omega, conf)
    k_e, k_err = float(beta[0]), float(np.sqrt(cov[0, 0]))
    k_int = (k_e - t * k_err, k_e + t * k_err)
    if not k_int[0] > 0:
        raise SpecError(f"log {log.path} columns torque, position", f"K_e = {k_e:.4g} ± {t * k_err:.3g} N m/rad",
                        "torque rising with penetration (a stiffness whose interval is above 0)")
    fits = tuple(_press(rows, log, omega, conf) for rows in presses)
    usable = [p for p in fits if p.usable] or None
    low = min(p.stiffness_interval[0] for p in usable) if usable else k_int[0]
    high = max(p.stiffness_interval[1] for p in usable) if usable else k_int[1]
    margin = spec.identify.stiffness_margin
    suggested = (low / margin, high * margin)
    d_e, d_err, d_int, written, note = _damping(spec, beta, cov, t, damped)
    env = dataclasses.replace(spec.environment, stiffness=k_e, stiffness_range=suggested, damping=written)
    consistent = not usable or max(p.stiffness_interval[0] for p in usable) <= min(
        p.stiffness_interval[1] for p in usable)
    return ContactFit(spec=dataclasses.replace(spec, environment=env), stiffness=k_e, stiffness_error=k_err,
                      stiffness_interval=k_int, damping=d_e, damping_error=d_err, damping_interval=d_int,
                      damping_note=note, surfaces=tuple(p.surface for p in fits),
                      surface_known="surface" in log.columns, presses=fits, consistent=bool(consistent),
                      suggested_range=suggested, residual_rms=float(np.sqrt(np.mean(residual**2))), confidence=conf,
                      samples=len(flat), speed_source="speed column (x speed_ratio)" if "speed" in log.columns
                      else "position differentiated", dropped=dropped, excluded=excluded)
