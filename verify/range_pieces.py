"""The range certificate's cells and their polynomial pieces (:mod:`fuzzimp.verify.range_certificate`).

A *piece* is A (or, through the sample's stages, the controller's stage G and one RK4 substep S)
as an exact polynomial on a home box, straight from the step graph and checked against the loop's
own matrices at 20 points (:func:`_piece`, :func:`_agrees`); a *cell* is a piece re-expressed on
the cell's own box, its states reduced and balanced, and its Bernstein control points
(:func:`_cell`): exactly what ``fimp certificate check`` computes from the record. Here too: the
numpy check of a P at every control point (:func:`_all_hold`, batched Cholesky factorisations,
and :func:`_violations`, where it fails), and what verdict.json keeps of a piece and of a
certified cell (:func:`_piece_record`, :func:`_record`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fuzzimp.certificate import (LIFTED_INPUT, axis_map, bernstein_tensor, lifted_coordinates, lifted_reduced,
                                 lifted_selection, lifted_values, polynomial_product, polynomial_values, reduced,
                                 substituted)
from fuzzimp.design.model.linear import (
    linear_states,
    RECIPROCAL_FACTORS,
    box_cell,
    box_column,
    box_point,
    lifted_cell,
    minimal_coordinates,
    transition_matrices,
)
from fuzzimp.design.model.loop import PARAMETERS
from fuzzimp.design.model.polynomial import BranchSwitch
from fuzzimp.design.requirements import PLANT_TOLERANCES, decay_limit
from fuzzimp.design.spec import Spec
from fuzzimp.verify.lifted import lifted_tops
from fuzzimp.verify.lmi import STABILITY_RHO_GAP
from fuzzimp.verify.range_control import ControlPoints, SparsePolynomial
from fuzzimp.verify.range_settings import DEFAULT_RANGE_SETTINGS

if TYPE_CHECKING:  # (the outcome's module reads this one's records)
    from fuzzimp.verify.range_result import RangeCertificate

__all__ = ["STABILITY_RATE", "plant_box", "certificate_rate"]

STABILITY_RATE = 1.0 - STABILITY_RHO_GAP  # the ρ a cell proves where the decay requirement is looser or unprovable


@dataclass(frozen=True)
class _Box:
    """A cell: a stiffness interval and a plant sub-box ((field, lo, hi) per factor)."""

    a: float
    b: float
    factors: tuple[tuple[str, float, float], ...]
    rate: float | None = None  # the ρ to prove on it: STABILITY_RATE after a fallback; None, decided by _cell

    def record(self) -> dict:
        return {"stiffness": [self.a, self.b], "plant_box": {n: [lo, hi] for n, lo, hi in self.factors}}


def plant_box(spec: Spec) -> tuple[tuple[str, float, float], ...]:
    """(field, 1 - t, 1 + t) of every ``[uncertainty]`` factor with a tolerance t > 0, in
    :data:`~fuzzimp.design.requirements.PLANT_TOLERANCES` order."""
    u = spec.uncertainty
    return tuple((f, 1.0 - float(getattr(u, f)), 1.0 + float(getattr(u, f)))
                 for f in PLANT_TOLERANCES if getattr(u, f) > 0)


def certificate_rate(spec: Spec) -> float:
    """The ρ the range certificate proves in every cell: the spec's decay requirement
    ``exp(-verify.min_decay_rate T_s)`` (:func:`~fuzzimp.design.requirements.decay_limit`), or the
    stability rate :data:`STABILITY_RATE` where that requirement is looser."""
    return min(decay_limit(spec), STABILITY_RATE)


def _check_sigmas(m: int, degenerate: bool) -> np.ndarray:
    """Points of the cell where the polynomial must equal the loop's own A: 5 stiffnesses (1 on a
    point cell) × the plant box's centre, its two extreme corners and an alternating corner."""
    ks = (0.0,) if degenerate else (-1.0, -0.5, 0.0, 0.5, 1.0)
    plants = [(0.0,) * (m - 1)]
    if m > 1:
        plants += [(-1.0,) * (m - 1), (1.0,) * (m - 1), tuple((-1.0) ** i for i in range(m - 1))]
    return np.array([(k, *pl) for k in ks for pl in plants])


def _axes(factors) -> list[dict]:
    """The box's coordinates as verdict.json names them: K_e, then each factor (and how A is
    polynomial in it: in the value, or in its reciprocal)."""
    return [{"name": "env_stiffness", "map": "linear"}] + [
        {"name": n, "map": "reciprocal" if n in RECIPROCAL_FACTORS else "linear"} for n, _, _ in factors]


def _maps(home: _Box, box: _Box) -> list[tuple[float, float]]:
    """(α, β) per coordinate taking the cell ``box``'s σ to the piece's ``home`` σ."""
    out = [axis_map("linear", (home.a, home.b), (box.a, box.b))]
    for (name, lo, hi), (_, c, d) in zip(home.factors, box.factors):
        out.append(axis_map("reciprocal" if name in RECIPROCAL_FACTORS else "linear", (lo, hi), (c, d)))
    return out


def _piece(spec: Spec, structure, parameters, box: _Box, lifted: bool = False, *, end_rtol: float,
           own=None) -> dict:
    """A on ``box`` per damping, straight from the step graph (its home), checked against the
    loop's own matrices at :func:`_check_sigmas`; with ``lifted`` (a box with several substeps),
    the sample's two stages instead (:func:`~fuzzimp.design.model.linear.lifted_cell`: the
    controller's per damping, one substep's for all: the plant does not see the damping); ``end_rtol``:
    :attr:`~fuzzimp.verify.range_settings.RangeCertificateSettings.end_rtol`; ``own``: the loop's
    matrices at the check points (:func:`_own_matrices`), when already computed."""
    if lifted and box.factors:
        stages = [lifted_cell(spec, structure, p, box.a, box.b, box.factors) for p in parameters]
        piece = {"home": box, "coefficients": [G for G, _ in stages], "substep": stages[0][1],
                 "substeps": structure.substeps}
        kept, scale, input_scale = _lifted_coordinates(piece, 1 + len(box.factors))
        piece["home_stages"] = _lifted_reduced(piece, kept, scale, input_scale)  # (the new cell's own, if it is one)
        _agrees(spec, structure, parameters, box, piece["home_stages"], (kept, scale), end_rtol=end_rtol)
        return piece
    coefficients = [box_cell(spec, structure, p, box.a, box.b, box.factors) for p in parameters]
    _agrees(spec, structure, parameters, box, [SparsePolynomial(C, 1 + len(box.factors)) for C in coefficients],
            end_rtol=end_rtol, own=own)
    return {"home": box, "coefficients": coefficients}


def _lifted_reduced(piece: dict, kept, scale, input_scale, maps=None) -> list:
    """A lifted piece in a cell's coordinates, per damping: (G, S, substeps), each re-expressed by
    ``maps`` if given."""
    out = []
    for G in piece["coefficients"]:
        g, st = lifted_reduced(G, piece["substep"], kept, scale, input_scale)
        if maps is not None:
            g, st = substituted(g, maps), substituted(st, maps)
        out.append((g, st, piece["substeps"]))
    return out


def _values(polynomial, sigmas) -> np.ndarray:
    """A at ``sigmas`` of one damping's polynomial (an A polynomial, or a lifted (G, S, n))."""
    if isinstance(polynomial, tuple):
        return lifted_values(*polynomial[:2], polynomial[2], sigmas)
    if isinstance(polynomial, SparsePolynomial):
        return polynomial.values(sigmas)
    return polynomial_values(polynomial, sigmas)


def _own_matrices(spec: Spec, structure, parameters, box: _Box) -> list[np.ndarray]:
    """The loop's own A at the cell's check points (:func:`_check_sigmas`), per damping: each
    stiffness at its own operating point, CasADi's numbers (the same whichever piece is tried)."""
    sigmas = _check_sigmas(1 + len(box.factors), box.b == box.a)
    centre, half = 0.5 * (box.a + box.b), 0.5 * (box.b - box.a)
    k = centre + half * sigmas[:, 0]
    out = []
    for p in parameters:
        columns = np.array([box_column(p, sg, box.factors, float(kk)) for sg, kk in zip(sigmas, k)]).T
        out.append(transition_matrices(spec, k, np.full(k.size, p[PARAMETERS["impedance_damping"]]),
                                       structure=structure, parameters=columns))
    return out


def _agrees(spec: Spec, structure, parameters, box: _Box, coefficients, coordinates=None, *,
            end_rtol: float, maps=None, own=None) -> None:
    """BranchSwitch unless each polynomial is the loop's own A (each stiffness at its own
    operating point, CasADi's numbers) at the cell's check points, to ``end_rtol``; the
    polynomials in the ``coordinates`` (kept states, balancing) if given. With ``maps`` (the
    cell's σ to the polynomials' own, :func:`_maps`) the polynomials are a piece's, evaluated at
    the check points' images (what the piece re-expressed on the cell is there); ``own``: the
    loop's matrices there (:func:`_own_matrices`), when already computed."""
    sigmas = _check_sigmas(1 + len(box.factors), box.b == box.a)
    centre, half = 0.5 * (box.a + box.b), 0.5 * (box.b - box.a)
    at = sigmas if maps is None else np.array([a for a, _ in maps]) + np.array([b for _, b in maps]) * sigmas
    own = _own_matrices(spec, structure, parameters, box) if own is None else own
    for A_own, C in zip(own, coefficients):
        if coordinates is not None:
            dropped = np.setdiff1d(np.arange(A_own.shape[-1]), coordinates[0])
            if np.any(A_own[:, :, dropped]):
                raise BranchSwitch("a state the piece's coordinates drop (it feeds nothing there) feeds the loop "
                                   "in this cell")
            A_own = reduced(A_own, *coordinates)
        values = _values(C, at)
        for sigma, A, V in zip(sigmas, A_own, values):
            error = float(np.max(np.abs(V - A)))
            if not error <= end_rtol * max(float(np.max(np.abs(A))), 1e-300):
                raise BranchSwitch(f"the loop's own A at K_e = {centre + half * sigma[0]:.6g}"
                                   f"{_plant_text(box_point(sigma, box.factors))} differs from the cell's "
                                   f"polynomial by {error:.3g} (its linearisation takes other branches there)")


def _cell(out: RangeCertificate, parameters, box: _Box, own_piece: bool = False) -> dict:
    """The cell's polynomial per damping (a piece re-expressed on it, or a new piece), its
    Bernstein control points, in balanced coordinates: exactly what ``fimp certificate check``
    computes from the record (:mod:`fuzzimp.certificate`)."""
    spec, structure = out.context
    settings = out.settings
    m = 1 + len(box.factors)
    lifted = out.lifted and bool(box.factors)
    index = None
    own = None
    for i, piece in enumerate(out.pieces if not own_piece else []):
        if [n for n, _, _ in piece["home"].factors] != [n for n, _, _ in box.factors] or ("substep" in piece) != lifted:
            continue  # a piece of other coordinates (the box's, for a nominal cell) cannot be re-expressed
        maps = _maps(piece["home"], box)
        own = _own_matrices(spec, structure, parameters, box) if own is None else own
        if lifted:
            kept, scale, input_scale = _lifted_coordinates(piece, m)
            candidate = _lifted_reduced(piece, kept, scale, input_scale, maps)
            at = None
        else:  # tried at the check points' images first: the piece is re-expressed only once it agrees
            kept, scale = _coordinates(piece, m)
            candidate, at = _sparse_reduced(piece, kept, scale), maps
        try:
            _agrees(spec, structure, parameters, box, candidate, (kept, scale), end_rtol=settings.end_rtol, maps=at,
                    own=own)
        except BranchSwitch:
            continue
        index, small = i, (candidate if lifted else _reduced(piece, kept, scale))
        break
    if index is None:
        piece = _piece(spec, structure, parameters, box, lifted, end_rtol=settings.end_rtol,
                       own=None if lifted else own)
        if lifted:
            kept, scale, input_scale = _lifted_coordinates(piece, m)
            small = piece["home_stages"]
        else:
            kept, scale = _coordinates(piece, m)
            small = _reduced(piece, kept, scale)
        if not own_piece:
            out.pieces.append(piece)
            index = len(out.pieces) - 1
    if not lifted:
        home = piece if index is None else out.pieces[index]
        home_maps, sparse = _maps(home["home"], box), _sparse_reduced(home, kept, scale)
    rate = box.rate if box.rate is not None else out.rate if out.solves < settings.decay_solves else STABILITY_RATE
    k = kept.size
    common = {"box": box, "rate": rate, "dampings": list(out.dampings), "piece": index, "coefficients": small,
              "kept": kept, "scale": scale, "states": linear_states(structure)}
    if lifted:  # the first stage H = S G per damping, the later substeps' S
        control = [bernstein_tensor(polynomial_product(st, g, m), m) for g, st, _ in small]
        substep = bernstein_tensor(small[0][1], m)
        grid = np.maximum(np.array(control[0].shape[:m]), np.array(substep.shape[:m]))
        return {**common, "lifted": True, "input_scale": input_scale, "substeps": small[0][2],
                "control": control + [substep], "E": lifted_selection(kept),
                "h_vertices": np.concatenate([B.reshape(-1, k + 1, k) for B in control]),
                "s_vertices": substep.reshape(-1, k + 1, k + 1),
                "h_corners": np.concatenate([_corner_indices(B.shape[:m]) + j * math.prod(B.shape[:m])
                                             for j, B in enumerate(control)]),
                "s_corners": _corner_indices(substep.shape[:m]), "degree": [int(d) - 1 for d in grid]}
    # the piece's polynomial re-expressed on the cell, its control points (verify.range_control: the
    # plant factors' passes kept for a march along K_e); the polynomial itself is evaluated where it is
    # needed at the images of the cell's points (_cell_values)
    grid = np.array(small[0].shape[:m])
    vertices = np.concatenate([out.control.of(None if index is None else (index, j), C, home_maps)
                               for j, C in enumerate(small)])
    corner = _corner_indices(tuple(grid))
    corners = np.concatenate([corner + j * math.prod(grid) for j in range(len(small))])
    return {**common, "maps": home_maps, "sparse": sparse, "control": list(vertices.reshape(len(small), *grid, k, k)),
            "vertices": vertices, "corners": corners, "degree": [int(d) - 1 for d in grid]}


def _reduced(piece: dict, kept, scale) -> list[np.ndarray]:
    """The piece's polynomial per damping on its kept states, balanced (computed once)."""
    if "reduced" not in piece:
        piece["reduced"] = [reduced(C, kept, scale) for C in piece["coefficients"]]
    return piece["reduced"]


def _sparse_reduced(piece: dict, kept, scale) -> list[SparsePolynomial]:
    """:func:`_reduced`'s polynomials as their non-zero monomials (kept with the piece): what the
    piece is at points, evaluated without the whole tensor."""
    if "sparse" not in piece:
        m = 1 + len(piece["home"].factors)
        piece["sparse"] = [SparsePolynomial(C, m) for C in _reduced(piece, kept, scale)]
    return piece["sparse"]


def _cell_values(cell: dict, sigmas) -> list[np.ndarray]:
    """The loop's A (in the cell's coordinates) at points ``sigmas`` of the cell, per damping: its
    piece's polynomial at their images (a lifted cell's re-expressed stages at the points)."""
    sigmas = np.atleast_2d(np.asarray(sigmas, dtype=float))
    maps = cell.get("maps")
    if maps is None:
        return [_values(C, sigmas) for C in cell["coefficients"]]
    at = np.array([a for a, _ in maps]) + np.array([b for _, b in maps]) * sigmas
    return [polynomial.values(at) for polynomial in cell["sparse"]]


def _corner_indices(grid) -> np.ndarray:
    """Flat indices of the corners of a control-point grid (its first and last along every axis)."""
    grid = np.array(grid)
    flat_index = np.indices(grid).reshape(grid.size, -1).T
    return np.flatnonzero(np.all((flat_index == 0) | (flat_index == grid - 1), axis=1))


def _coordinates(piece: dict, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The states kept and their balancing for every cell of a piece, from the control points on
    its home box (computed once)."""
    if "coordinates" not in piece:
        n = piece["coefficients"][0].shape[-1]
        full = [bernstein_tensor(C, m).reshape(-1, n, n) for C in piece["coefficients"]]
        _, kept, scale = minimal_coordinates(np.concatenate(full))
        piece["coordinates"] = (kept, scale)
    return piece["coordinates"]


def _lifted_coordinates(piece: dict, m: int) -> tuple[np.ndarray, np.ndarray, float]:
    """A lifted piece's kept states, their balancing and the command's scale (computed once):
    a memory state is dropped when no kept substep state reads it (zero columns of G there, every
    coefficient: the checker tests exactly that); the plant's states are always kept. The
    balancing is that of A at the home box's corners and centre; the command's scale the largest
    entry of its row of G on those states."""
    if "coordinates" not in piece:
        n = piece["coefficients"][0].shape[-1]
        keep = np.arange(n)
        while True:
            rows = lifted_coordinates(keep)
            alive = np.array([i < LIFTED_INPUT or any(np.any(G[..., rows, i]) for G in piece["coefficients"])
                              for i in keep])
            if alive.all():
                break
            keep = keep[alive]
        sigmas = np.array([(0.0,) * m] + list(itertools.product((-1.0, 1.0), repeat=m)))
        ones = np.ones(keep.size)
        matrices = np.concatenate([lifted_values(*lifted_reduced(G, piece["substep"], keep, ones, 1.0),
                                                 piece["substeps"], sigmas) for G in piece["coefficients"]])
        _, kept, scale = minimal_coordinates(matrices)
        if kept.size != keep.size:  # (a state A does not read although G does: kept, balancing over all of them)
            from scipy.linalg import matrix_balance

            _, (scale, _) = matrix_balance(np.sum(np.abs(matrices), axis=0) + 1e-300, permute=False, separate=True)
        g = np.concatenate([polynomial_values(G, sigmas)[:, LIFTED_INPUT, keep] for G in piece["coefficients"]])
        input_scale = float(np.max(np.abs(g * scale[None, :])))
        piece["coordinates"] = (keep, np.asarray(scale, float), input_scale if input_scale > 0 else 1.0)
    return piece["coordinates"]


def _piece_record(piece: dict) -> dict:
    """A piece as verdict.json keeps it: its home box and, per damping, its polynomial sparse, as
    ``shape`` and ``terms`` ``[flat index, value]`` for every non-zero coefficient (most of the
    tensor is zero: few entries of A depend on each factor)."""
    polynomials = [_sparse(C) for C in piece["coefficients"]]
    if "substep" in piece:  # lifted: the controller's stage per damping, one substep's plant block, n
        return {**piece["home"].record(), "polynomials": polynomials, "substep": _sparse(piece["substep"]),
                "substeps": piece["substeps"]}
    return {**piece["home"].record(), "polynomials": polynomials}


def _sparse(C: np.ndarray) -> dict:
    flat = C.ravel()
    nz = np.flatnonzero(flat)
    return {"shape": list(C.shape), "terms": [[int(i), float(flat[i])] for i in nz]}


def _record(cell: dict, cert) -> dict:
    """What verdict.json keeps of a certified cell: enough for ``fimp certificate check`` to
    re-verify it with the piece it names (the polynomial, re-expressed on the cell)."""
    out = {
        **cell["box"].record(), "piece": cell["piece"], "dampings": cell["dampings"], "degree": cell["degree"],
        "states": [cell["states"][i] for i in cell["kept"]], "state_scaling": cell["scale"],
        "P": cert.P, "decay_rate": cert.decay_rate, "margin": cert.margin,
    }
    if cell.get("lifted"):
        out.update(lifted=True, Q=list(cert.Q), input_scaling=cell["input_scale"])
    return out


def _plant_text(scale: dict | None) -> str:
    return "".join(f", {name} x {factor:.6g}" for name, factor in (scale or {}).items())


def _lifted_holds(cell: dict, cert) -> bool:
    """Whether a lifted cell's inequalities hold at every control point for ``cert``'s P and Q's."""
    h, s = lifted_tops(cert.P, cert.Q, cell["E"], cell["h_vertices"], cell["s_vertices"], cert.decay_rate)
    return bool(np.all(h < -cert.margin) and (cell["substeps"] == 1 or np.all(s < -cert.margin)))


def _all_hold(points: np.ndarray, P: np.ndarray, rho: float, margin: float, first=None,
              chunk: int = DEFAULT_RANGE_SETTINGS.hold_chunk) -> bool:
    """``max eig(VᵀPV - ρ²P) < -margin`` at every control point V, by a Cholesky factorisation of
    each ``ρ²P - VᵀPV - margin I`` (a few times faster than their eigenvalues; the certificate
    checker computes those).

    Most P's tried on a cell fail (the earlier cells' P's, an SDP's on a few of its points), and
    usually at a few points: the points ``first`` (indices: those likeliest to fail, see
    ``_certify_cell`` of :mod:`~fuzzimp.verify.range_certificate`) are checked first, then all of
    them ``chunk`` at a time (:attr:`~fuzzimp.verify.range_settings.RangeCertificateSettings.hold_chunk`),
    so a P that fails is rejected after a fraction of the work. The answer is the same as one factorisation of
    them all (each matrix's is its own)."""
    return next(_failing(points, P, rho, margin, first, chunk), None) is None


def _violations(points: np.ndarray, P: np.ndarray, rho: float, margin: float,
                chunk: int = DEFAULT_RANGE_SETTINGS.hold_chunk) -> tuple[np.ndarray, np.ndarray]:
    """The control points where :func:`_all_hold`'s inequality fails (indices, ascending) and their
    ``max eig(VᵀPV - ρ²P)``: in each batch whose factorisation fails, the points whose own
    factorisation fails (:func:`_factorable`, all of the batch's at once), and only their
    eigenvalues (a P of an SDP on a few points usually fails at a few)."""
    bad, tops = [np.zeros(0, dtype=int)], [np.zeros(0)]
    identity = margin * np.eye(P.shape[0])
    for index, V in _failing(points, P, rho, margin, chunk=chunk):
        M = rho * rho * P - V.transpose(0, 2, 1) @ (P @ V)
        where = np.flatnonzero(~_factorable(0.5 * (M + M.transpose(0, 2, 1)) - identity))
        if where.size == 0:  # (LAPACK's factorisation failed by a hair where this one passes: still a failure)
            where = np.array([int(np.argmax(_tops(V, P, rho)))])
        bad.append(index[where])
        tops.append(_tops(V[where], P, rho))
    return np.concatenate(bad), np.concatenate(tops)


def _factorable(M: np.ndarray) -> np.ndarray:
    """Whether each symmetric matrix of a stack (n, k, k) has a Cholesky factor (every pivot
    positive): the factorisation column by column, over the whole stack at once."""
    n, k, _ = M.shape
    L = np.zeros_like(M)
    ok = np.ones(n, dtype=bool)
    for j in range(k):
        row = L[:, j, :j]
        pivot = M[:, j, j] - np.einsum("ik,ik->i", row, row)
        ok &= pivot > 0.0
        L[:, j, j] = np.sqrt(np.where(pivot > 0.0, pivot, 1.0))
        if j + 1 < k:
            L[:, j + 1:, j] = (M[:, j + 1:, j] - np.einsum("irk,ik->ir", L[:, j + 1:, :j], row)) / L[:, j, j, None]
    return ok


def _failing(points: np.ndarray, P: np.ndarray, rho: float, margin: float, first=None,
             chunk: int = DEFAULT_RANGE_SETTINGS.hold_chunk):
    """(indices, matrices) of each batch of control points whose factorisation of
    ``ρ²P - VᵀPV - margin I`` fails: the points ``first``, then all of them ``chunk`` at a
    time (a generator: :func:`_all_hold` stops at the first)."""
    n = points.shape[0]
    batches = [(np.asarray(first), points[first])] if first is not None and len(first) else []
    batches += [(np.arange(a, min(a + chunk, n)), points[a:a + chunk]) for a in range(0, n, chunk)]
    identity = margin * np.eye(P.shape[0])
    for index, V in batches:
        M = rho * rho * P - V.transpose(0, 2, 1) @ (P @ V)
        M = 0.5 * (M + M.transpose(0, 2, 1)) - identity
        try:
            np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            yield index, V


def _tops(points: np.ndarray, P: np.ndarray, rho: float) -> np.ndarray:
    """``max eig(VᵀPV - ρ²P)`` at every control point V."""
    M = points.transpose(0, 2, 1) @ (P @ points) - rho * rho * P
    return np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, -1]
