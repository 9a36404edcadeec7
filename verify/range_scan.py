"""The range certificate's search for a counterexample (:mod:`fuzzimp.verify.range_certificate`):
a matrix of the loop itself, not of a hull, whose spectral radius is at or above the rate the
certificate proves, or a damping cycle that grows as fast. Then no certificate can exist and the
check fails naming it.

Three searches: the scan of the whole range before any cell (:func:`_scanned_counterexample`: the
nominal plant at the damping ends and between, every corner of the tolerance box at the ends), a
cell's corners and centre (:func:`_unstable_point`), and the dense search of a cell that cannot
be certified (:func:`_diagnosed`: its stiffnesses at the box's corners, the dampings inside the
range, switching cycles). Also the witness that A lies on the segment between its damping ends
(:func:`_damping_segment_residual`), without which the ends would not enclose the law's range.
How densely each searches is :class:`~fuzzimp.verify.range_settings.RangeCertificateSettings`'.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from fuzzimp.certificate import polynomial_values
from fuzzimp.design.model.linear import box_column, box_point, lifted_cell, spectral_radii, transition_matrices
from fuzzimp.design.model.loop import PARAMETERS, loop_parameters
from fuzzimp.design.spec import Spec
from fuzzimp.verify.range_pieces import _cell_values
from fuzzimp.verify.range_result import RangeCertificate
from fuzzimp.verify.range_settings import DEFAULT_RANGE_SETTINGS, RangeCertificateSettings


def _corner_columns(spec: Spec, dampings, k: np.ndarray, box) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """Stiffness, damping and parameter columns of every corner of the tolerance box at each K of
    ``k`` and each damping end, and the corners' factors."""
    corners = list(itertools.product((-1.0, 1.0), repeat=len(box)))
    base = loop_parameters(spec)
    K, B, columns, factors = [], [], [], []
    for b in dampings:
        for sigma in corners:
            for kk in k:
                K.append(kk)
                B.append(b)
                columns.append(box_column(base, (0.0, *sigma), box, float(kk)))
                factors.append(box_point((0.0, *sigma), box))
    return np.array(K), np.array(B), np.array(columns).T, factors


def _scanned_counterexample(spec: Spec, structure, dampings, lo: float, hi: float, box, rate: float,
                            settings: RangeCertificateSettings) -> dict | None:
    """First, a cheap search for an unstable matrix of the loop: ``settings.scan_stiffnesses``
    log-spaced stiffnesses of the nominal plant at the damping ends and ``settings.scan_dampings``
    dampings between, and ``settings.scan_corner_stiffnesses`` at every corner of the tolerance box
    at the damping ends. The worst one with spectral radius >= ``rate``, if any (then no cell can
    be certified)."""
    k = np.geomspace(lo, hi, settings.scan_stiffnesses) if hi > lo else np.array([lo])
    b = (np.linspace(dampings[0], dampings[-1], settings.scan_dampings + 2) if len(dampings) == 2
         else np.array(dampings))
    K, B = np.meshgrid(k, b, indexing="ij")
    K, B = K.ravel(), B.ravel()
    radii = spectral_radii(transition_matrices(spec, K, B, structure=structure))
    factors = [{}] * K.size
    if box:
        k_corner = np.geomspace(lo, hi, settings.scan_corner_stiffnesses) if hi > lo else np.array([lo])
        Kc, Bc, columns, corner_factors = _corner_columns(spec, dampings, k_corner, box)
        corner_radii = spectral_radii(transition_matrices(spec, Kc, Bc, structure=structure, parameters=columns))
        K, B = np.concatenate([K, Kc]), np.concatenate([B, Bc])
        radii, factors = np.concatenate([radii, corner_radii]), factors + corner_factors
    i = int(np.argmax(radii))
    if not radii[i] >= rate:
        return None
    return {"env_stiffness": float(K[i]), "damping": float(B[i]), "spectral_radius": float(radii[i]),
            "plant_scale": factors[i],
            "where": f"B = {B[i]:.6g}, found by the scan of {radii.size} points before the cells"}


def _damping_segment_residual(spec: Spec, structure, dampings, lo: float, hi: float,
                              rtol: float = DEFAULT_RANGE_SETTINGS.segment_rtol, stage: bool = False) -> float:
    """Largest relative distance of A at interior dampings from the ends' segment (0 with one
    damping); with ``stage``, of the controller's stage G (:func:`lifted_cell`), which a lifted
    cell's control points take at the damping ends. A point of the segment's line counts as on it
    within ``rtol`` of its ends (:attr:`~fuzzimp.verify.range_settings.RangeCertificateSettings.segment_rtol`)."""
    if len(dampings) < 2:
        return 0.0
    b = np.linspace(*dampings, 5)  # the ends and three between
    worst = 0.0
    for k in sorted({lo, math.sqrt(lo * hi), hi}):
        if stage:
            matrices = []
            for damping in b:
                p = loop_parameters(spec)
                p[PARAMETERS["impedance_damping"]] = damping
                G, _ = lifted_cell(spec, structure, p, k, k, ())
                matrices.append(polynomial_values(G, [[0.0]])[0])
            matrices = np.array(matrices)
        else:
            matrices = transition_matrices(spec, [k] * b.size, b, structure=structure)
        ends, inner = matrices[[0, -1]], matrices[1:-1]
        step = ends[1] - ends[0]
        scale = max(float(np.max(np.abs(ends))), 1e-300)
        for A in inner:
            lam = float(np.sum((A - ends[0]) * step) / max(np.sum(step * step), 1e-300))
            off = float(np.max(np.abs(A - ends[0] - lam * step))) / scale
            if not -rtol <= lam <= 1.0 + rtol:
                off = max(off, abs(lam - min(max(lam, 0.0), 1.0)))
            worst = max(worst, off)
    return worst


def _corner_sigmas(cell: dict) -> list[tuple[float, ...]]:
    """The cell's corners and its centre, in σ."""
    m = 1 + len(cell["box"].factors)
    return [(0.0,) * m] + list(itertools.product((-1.0, 1.0), repeat=m))


def _cell_radii(cell: dict, sigmas) -> np.ndarray:
    """ρ of the loop's own matrices (not hull vertices) in the cell, shape (dampings, sigmas)."""
    return np.array([spectral_radii(values) for values in _cell_values(cell, sigmas)])


def _unstable_point(cell: dict, sigmas, limit: float, radii: np.ndarray | None = None) -> dict | None:
    """The least stable matrix of the loop itself in this cell at ``sigmas``, if its spectral radius
    is >= ``limit`` (the certificate's rate; ``radii``: :func:`_cell_radii` of those sigmas, when
    already computed)."""
    radii = _cell_radii(cell, sigmas) if radii is None else radii
    i, j = np.unravel_index(int(np.argmax(radii)), radii.shape)
    if not radii[i, j] >= limit:
        return None
    box = cell["box"]
    return {"env_stiffness": 0.5 * (box.a + box.b) + float(sigmas[j][0]) * 0.5 * (box.b - box.a),
            "damping": cell["dampings"][i], "spectral_radius": float(radii[i, j]),
            "plant_scale": box_point(sigmas[j], box.factors)}


def _diagnosed(cell: dict, note: str, out: RangeCertificate) -> dict:
    """An uncertified cell, searched for a counterexample: a dense scan (each stiffness at the box's
    corners and centre), dampings inside the range, then switching cycles (``out.settings``: how
    densely)."""
    settings = out.settings
    box = cell["box"]
    m = 1 + len(box.factors)
    plants = [(0.0,) * (m - 1)] + list(itertools.product((-1.0, 1.0), repeat=m - 1)) if m > 1 else [()]
    scan = [(k, *pl) for k in np.linspace(-1.0, 1.0, settings.scan_points) for pl in plants]
    radii = _cell_radii(cell, scan)
    unstable = _unstable_point(cell, scan, out.rate, radii)
    record = {**box.record(), "reason": f"no common quadratic Lyapunov function on the cell: {note}",
              "max_spectral_radius_scanned": float(np.max(radii))}
    if unstable is None and len(cell["dampings"]) == 2:  # dampings inside the range, the loop's own matrices
        unstable = _unstable_inside(out, cell)
    if unstable is not None:
        out.counterexample = unstable
        return record
    if len(cell["coefficients"]) == 2:  # a damping sequence that diverges: a switching counterexample
        centre = (0.0,) * m
        ends = [values[0] for values in _cell_values(cell, [centre])]
        k = 0.5 * (box.a + box.b)
        for length in range(2, settings.switching_word + 1):
            for word in itertools.product((0, 1), repeat=length):
                if len(set(word)) < 2:
                    continue
                product = np.eye(ends[0].shape[0])
                for index in word:
                    product = ends[index] @ product
                growth = float(np.max(np.abs(np.linalg.eigvals(product)))) ** (1.0 / length)
                if growth >= out.rate:
                    sequence = ", ".join(f"{cell['dampings'][i]:.4g}" for i in word)
                    out.counterexample = {"env_stiffness": k, "damping": None, "spectral_radius": growth,
                                          "plant_scale": box_point(centre, box.factors),
                                          "where": f"damping repeated in the cycle ({sequence}) grows by "
                                                   f"{growth:.9g} per sample"}
                    return record
    record["reason"] += (f"; no counterexample found (largest spectral radius at {len(scan)} points of the "
                         f"cell {record['max_spectral_radius_scanned']:.9g}, no unstable damping cycle up to "
                         f"{settings.switching_word} samples)")
    return record


def _unstable_inside(out: RangeCertificate, cell: dict) -> dict | None:
    """The least stable of the loop's matrices at dampings between the ends (ρ is not convex along
    the segment), at the cell's stiffness ends and middle and its plant box's centre; a
    counterexample if one has ρ >= the certificate's rate."""
    box = cell["box"]
    dampings = np.linspace(*cell["dampings"], out.settings.interior_dampings + 2)[1:-1]
    spec, structure = out.context
    base = loop_parameters(spec)
    centre = (0.0,) * (1 + len(box.factors))
    worst = None
    for k in sorted({box.a, math.sqrt(box.a * box.b), box.b}):
        column = box_column(base, centre, box.factors, k)
        columns = np.repeat(column[:, None], dampings.size, axis=1)
        radii = spectral_radii(transition_matrices(spec, [k] * dampings.size, dampings, structure=structure,
                                                   parameters=columns))
        i = int(np.argmax(radii))
        if radii[i] >= out.rate and (worst is None or radii[i] > worst["spectral_radius"]):
            worst = {"env_stiffness": k, "damping": float(dampings[i]), "spectral_radius": float(radii[i]),
                     "plant_scale": box_point(centre, box.factors)}
    return worst
