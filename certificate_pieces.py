"""The range certificate's pieces re-derived (``lmi_range_certificate``, :mod:`fuzzimp.certificate`).

A piece records the loop's A per damping end (or, lifted, the controller's stage G and one RK4
substep S) over its home box as a sparse polynomial (``_dense`` reads it). The checker interpolates
its own loop there and over its cells' boxes (``_own_piece``: a Chebyshev-Lobatto tensor grid, checked
at random points; ``_grid_sigma`` names a grid point), ties the record to it and hands its own
polynomial to the cells (``_pieces``). Where its own interpolation of a high degree misses, the
record tied at the grid stands in, on the piece's box only, within the grid's Lebesgue constant
(``_lebesgue``) times the largest difference.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from fuzzimp.certificate_claims import TIE_RTOL, Finding, _tie, _tie_text
from fuzzimp.certificate_loop import (PLANT, SampledLoop, box_parameters, degree_bound,
                                      interpolated, lobatto_nodes)
from fuzzimp.certificate_polynomials import LIFTED_INPUT, _along, polynomial_values
from fuzzimp.certificate_records import RANGE_CHECK

TIE_RANDOM_POINTS = 16  # random points of a piece's box (seeded) beside its interpolation grid
# Entries of one piece's dense polynomial (degrees + 1 per axis x the matrix): the shipped ones hold ~10^5
# (3490 terms), a degree-8 tensor over six axes of 13 x 12 matrices 8.3 x 10^7; beyond, a shape is refused.
MAX_DENSE = 2 ** 27


def _pieces(evidence: dict, names: list, all_states: list, loop: SampledLoop, cells: list) -> tuple[list, list, list]:
    """Each recorded piece re-derived: the checker's own polynomial of the spec's loop over the piece's box
    (per damping end of the spec), which the cells are then checked with, and the recorded one tied to it.
    Returns (per piece ``(home, own polynomials, own stages)`` or None when unreadable; per piece whether
    the record is the spec's loop; the findings)."""
    out, tied, findings = [], [], []
    states = loop.states
    order = [states.index(s) for s in all_states if s in states]
    if sorted(order) != list(range(len(states))) or len(all_states) != len(states):
        findings.append(Finding(f"{RANGE_CHECK} states", False,
                                f"the evidence's states {all_states} are not the loop's {list(states)} "
                                "(in some order)"))
        pieces = evidence.get("pieces") or []
        return [None] * len(pieces), [False] * len(pieces), findings
    n_states = len(all_states)
    ends = tuple(sorted(set(loop.damping_ends)))
    for i, piece in enumerate(evidence.get("pieces") or []):
        try:
            lifted = "substep" in piece
            rows = n_states + 1 if lifted else n_states  # a lifted piece's G: substep states x loop states
            polys = [_dense(poly, 1 + len(names), (rows, n_states)) for poly in piece["polynomials"]]
            stages = None
            if lifted:
                substeps = piece["substeps"]
                if not isinstance(substeps, int) or isinstance(substeps, bool) or substeps < 1:
                    raise ValueError(f"substeps {substeps!r} is not a positive whole number")
                stages = (_dense(piece["substep"], 1 + len(names), (LIFTED_INPUT + 1,) * 2), substeps)
                if list(all_states[:PLANT]) != list(states[:PLANT]):
                    raise ValueError(f"the evidence's first states {all_states[:PLANT]} are not the plant's "
                                     f"{list(states[:PLANT])} (the substep acts on them)")
            home = (float(piece["stiffness"][0]), float(piece["stiffness"][1]),
                    {k: (float(v[0]), float(v[1])) for k, v in piece["plant_box"].items()})
            if sorted(home[2]) != sorted(names):
                raise ValueError(f"plant box {sorted(home[2])} is not the factors {names}")
            box = [(home[0], home[1])] + [home[2][n] for n in names]
            if not all(0 < a <= b and math.isfinite(b) for a, b in box):
                raise ValueError(f"bounds {box} are not positive intervals")
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            findings.append(Finding(f"piece {i}", False, f"malformed piece: {exc}"))
            out.append(None)
            tied.append(False)
            continue
        where = f"piece {i} (K_e in [{home[0]:.6g}, {home[1]:.6g}]" + "".join(
            f", {n} x [{a:.6g}, {b:.6g}]" for n, (a, b) in zip(names, box[1:])) + ")"
        if len(polys) != len(ends):
            findings.append(Finding(where, False, f"{len(polys)} polynomials, one per damping end, but the spec's law "
                                                  f"has {len(ends)}: {[float(f'{b:.6g}') for b in ends]}"))
            out.append(None)
            tied.append(False)
            continue
        hull = [list(c) for c in box]  # the piece and every cell re-expressed from it (a polynomial extends)
        for cell in cells:
            try:
                if int(cell["piece"]) == i:
                    bounds = [cell["stiffness"]] + [cell["plant_box"][n] for n in names]
                    for interval, (a, b) in zip(hull, bounds):
                        if 0 < float(a) <= float(b) and math.isfinite(float(b)):
                            interval[0], interval[1] = min(interval[0], float(a)), max(interval[1], float(b))
            except (KeyError, TypeError, ValueError, AttributeError):
                continue  # a malformed cell fails on its own
        hull = [tuple(c) for c in hull]
        own, piece_findings = _own_piece(where, loop, names, box, hull, ends, order, polys, stages)
        if own[2]:  # the record, tied on its own box, stands in for the checker's polynomial there only
            hull = box
        home = (hull[0][0], hull[0][1], dict(zip(names, hull[1:])), own[2])  # the cells re-express the checker's own
        findings += piece_findings
        out.append((home, *own[:2]))
        tied.append(all(f.ok for f in piece_findings))
    return out, tied, findings


def _own_piece(where: str, loop: SampledLoop, names: list, box: list, hull: list, ends: tuple, order: list,
               polys: list, stages) -> tuple[tuple, list[Finding]]:
    """The checker's own polynomials over ``hull`` (the piece's box ``box`` and its cells'; interpolated
    from its loop at a tensor grid of Chebyshev-Lobatto points, more per axis than the larger of the
    recorded degree and the loop's own bound, the corners among them) and the findings tying the recorded
    ones to the loop: at the same grid over the piece's own box and at TIE_RANDOM_POINTS random points of
    it; and the own polynomial against the loop at random points of the hull (that the loop is the
    polynomial of those degrees there)."""
    m = 1 + len(names)
    rng = np.random.default_rng(20180)  # seeded: the same points on every check of the same record
    random = rng.uniform(-1.0, 1.0, (TIE_RANDOM_POINTS, m))
    states, all_rows = loop.states, loop.stage_rows
    stage_rows = [all_rows.index(s) for s in (*[states[j] for j in order[:PLANT]], "held_command",
                                              *[states[j] for j in order[PLANT:]])]

    def values(kind: str, damping: float, over: list):
        def evaluate(sigmas):
            k, factors = box_parameters(names, over, sigmas)
            if kind == "A":
                return loop.transition(k, damping, factors)[:, order][:, :, order]
            G, S = loop.stages(k, damping, factors)
            return G[:, stage_rows][:, :, order] if kind == "G" else S
        return evaluate

    findings, confined, own_box = [], False, []  # own_box: on the piece's own box (what a confined piece holds)
    objects = [("A" if stages is None else "G", b, C) for b, C in zip(ends, polys)]
    if stages is not None:
        objects.append(("S", ends[0], stages[0]))  # one substep: the plant does not see the damping
    own = []
    labels = {"A": "A", "G": "the controller stage G", "S": "the RK4 substep S"}
    for kind, b, recorded in objects:
        bound = degree_bound(loop, kind, m - 1)
        degrees = tuple(max(int(d) - 1, e) for d, e in zip(recorded.shape[:m], bound))
        evaluate = values(kind, b, box)
        home_own, grid_values = interpolated(evaluate, degrees)
        if hull == box:
            mine, whole = home_own, evaluate
        else:
            whole = values(kind, b, hull)
            mine, _ = interpolated(whole, degrees)
        own.append(mine)
        own_box.append(home_own)
        rec_grid = recorded
        for axis, d in enumerate(degrees):
            x = lobatto_nodes(d)
            rec_grid = _along(x[:, None] ** np.arange(recorded.shape[axis])[None, :], rec_grid, axis)
        at_random = np.asarray(evaluate(random))
        rows = all_rows if kind == "G" else ("position", "speed", "current", "held_command") if kind == "S" \
            else tuple(states[j] for j in order)
        columns = ("position", "speed", "current", "held_command") if kind == "S" else \
            tuple(states[j] for j in order)
        n_grid = math.prod(d + 1 for d in degrees)
        shape = grid_values.shape[m:]
        grid_dev, p, entry = _tie(rec_grid.reshape((-1,) + shape), grid_values.reshape((-1,) + shape), rows, columns)
        rand_dev, q, r_entry = _tie(polynomial_values(recorded, random), at_random, rows, columns)
        own_dev, _, _ = _tie(polynomial_values(mine, random), np.asarray(whole(random)), rows, columns)
        label = f"{labels[kind]}" + ("" if kind == "S" else f" at B = {b:.6g}")
        if grid_dev > TIE_RTOL or rand_dev > TIE_RTOL:
            worst, at, entry = (grid_dev, _grid_sigma(degrees, p), entry) if grid_dev >= rand_dev else \
                (rand_dev, random[q], r_entry)
            k, factors = box_parameters(names, box, np.atleast_2d(at))
            place = f"K_e = {float(k[0]):.6g}" + "".join(f", {n} x {float(v[0]):.6g}" for n, v in factors.items())
            findings.append(Finding(where, False, f"{label}: the recorded polynomial at {place} "
                                    + _tie_text(worst, entry)))
        else:
            findings.append(Finding(where, True, f"{label}: the recorded polynomial is the spec's loop at {n_grid} "
                                                 f"grid points (degrees {list(degrees)}: one more point per axis, the "
                                                 f"corners among them) and {TIE_RANDOM_POINTS} random points of the "
                                                 f"box, to {max(grid_dev, rand_dev):.2g} (<= TIE_RTOL = {TIE_RTOL:g})"))
        if own_dev > TIE_RTOL:  # the monomial basis of a high degree (8 substeps: 32) interpolates badly
            spread = math.prod(_lebesgue(d) for d in degrees) * grid_dev
            if grid_dev <= TIE_RTOL and rand_dev <= TIE_RTOL and spread <= TIE_RTOL:
                own_box[-1], confined = recorded, True  # tied at every grid point: within `spread` of the loop
                findings.append(Finding(where, True, f"{label}: the checker's own interpolation of degrees "
                                                     f"{list(degrees)} misses its loop by {own_dev:.2g} (monomials "
                                                     "of that degree); the recorded polynomial, tied at the grid, is "
                                                     f"within {spread:.2g} of the loop everywhere on the piece's box "
                                                     "(the grid's Lebesgue constant times the largest difference), "
                                                     "and its cells, which must lie in that box, are checked with it"))
            else:
                findings.append(Finding(where, False, f"{label}: the spec's loop is not one polynomial of degrees "
                                                      f"{list(degrees)} over the box (the checker's interpolation "
                                                      f"misses it by {own_dev:.3g} at random points, and the record "
                                                      "is no closer): a branch or a non-polynomial term (Coulomb "
                                                      "friction, cosine gravity) is in it"))
    if stages is not None:  # (the substeps' finding)
        ok = stages[1] == loop.substeps
        findings.append(Finding(where, ok, f"records {stages[1]} RK4 substeps per sample" + (
            ", the spec's" if ok else f", the spec's loop takes {loop.substeps} (controller.substeps, or the fewest "
                                      "keeping h |λ|max <= 0.25 on the stiffest surface)")))
    own = own_box if confined else own
    if stages is not None:
        return (own[:-1], (own[-1], stages[1], loop.substeps), confined), findings
    return (own, None, confined), findings


@functools.lru_cache(maxsize=64)
def _lebesgue(degree: int) -> float:
    """The Lebesgue constant of :func:`lobatto_nodes` (max of Σ_k |ℓ_k| over [-1, 1], on 64 points per
    node interval, x 1.01 for what falls between them): how much a polynomial of that degree can exceed,
    anywhere on the interval, its largest value at the nodes."""
    if degree == 0:
        return 1.0
    x = lobatto_nodes(degree)
    t = np.linspace(-1.0, 1.0, 64 * degree + 1)
    total = np.zeros_like(t)
    for k in range(x.size):
        others = np.delete(x, k)
        total += np.abs(np.prod((t[:, None] - others[None, :]) / (x[k] - others[None, :]), axis=1))
    return 1.01 * float(np.max(total))


def _grid_sigma(degrees, flat: int) -> np.ndarray:
    """The σ of point ``flat`` of the interpolation grid of ``degrees``."""
    index = np.unravel_index(flat, tuple(d + 1 for d in degrees))
    return np.array([lobatto_nodes(d)[i] for d, i in zip(degrees, index)])


def _dense(poly: dict, n_axes: int, matrix: tuple[int, int]) -> np.ndarray:
    """A sparse polynomial of the evidence (``shape``, ``terms``) as its dense coefficient tensor."""
    shape = tuple(int(v) for v in poly["shape"])
    if len(shape) != n_axes + 2 or shape[-2:] != matrix or min(shape) < 1:
        raise ValueError(f"shape {shape} is not {n_axes} degrees + 1 and {matrix[0]} x {matrix[1]}")
    if math.prod(shape) > MAX_DENSE:  # exact (Python ints): a hostile shape must not ask for terabytes
        raise ValueError(f"shape {shape} has {math.prod(shape):.3g} entries, more than MAX_DENSE = {MAX_DENSE:g}")
    terms = np.asarray(poly["terms"], dtype=float).reshape(-1, 2)
    flat = np.zeros(int(np.prod(shape)))
    index = terms[:, 0]
    if not np.all(np.isfinite(terms)) or np.any(index != np.round(index)) or np.any(index < 0) or \
            np.any(index >= flat.size) or np.unique(index).size != index.size:
        raise ValueError("a term's index is not a distinct entry of the shape, or a value is not finite")
    flat[index.astype(int)] = terms[:, 1]
    return flat.reshape(shape)
