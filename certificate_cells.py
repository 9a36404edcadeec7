"""The range certificate's cells re-checked (``lmi_range_certificate``: claims 6-8 of :mod:`fuzzimp.certificate`).

Each certified cell at the Bernstein control points of the checker's own polynomial of its piece,
re-expressed on the cell (``_cell``; through the sample's stages, ``_lifted_cell``); the cells'
cover of the spec's box (:func:`covered`) and the share of it proved at the decay rate (``_share``);
the evidence's labels against the spec's (``_evidence_labels``); and all of it with the check's rate,
axes, substeps and verdict (:func:`range_findings`).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from fuzzimp.certificate_claims import (RANGE_TOL, Finding, _close, _damping_cover, _lyapunov_stack, _matrix,
                                        _normalised, _segment)
from fuzzimp.certificate_loop import RECIPROCAL_FACTORS, SampledLoop
from fuzzimp.certificate_pieces import _pieces
from fuzzimp.certificate_polynomials import (LIFTED_INPUT, axis_map, bernstein_tensor, lifted_coordinates,
                                             lifted_reduced, lifted_selection, polynomial_product, reduced,
                                             substituted)
from fuzzimp.certificate_records import RANGE_CHECK

STABILITY_RHO_GAP = 1e-6  # the range certificate's rate where the spec's decay requirement is looser: 1 - this
MAX_ELEMENTARY = 2_000_000  # elementary boxes x cells the cover check may test (beyond: reported, not checked)


def range_findings(verdict: dict, loop: SampledLoop) -> list[Finding]:
    """Every claim of the range certificate (:mod:`fuzzimp.certificate`, 6-8), on the checker's own loop."""
    stiffness_range, damping = loop.stiffness_range, (loop.damping_ends[0], loop.damping_ends[-1])
    check = next((c for c in verdict["checks"] if c.get("name") == RANGE_CHECK), None)
    if check is None:
        return [Finding(RANGE_CHECK, True, "not in this verdict (written before the range certificate): only "
                                           "the points are re-verified")]
    try:
        evidence = check["evidence"]
        cells = list(evidence["cells"])
        failed = list(evidence.get("failed_cells") or [])
        axes = [{"name": str(a["name"]), "map": str(a["map"])} for a in evidence["axes"]]
        all_states = [str(s) for s in evidence["states"]]
        boxed = verdict["provenance"]["spec"]["verify"].get("box_certificate", True) is not False
        required = min(math.exp(-float(verdict["provenance"]["spec"]["verify"]["min_decay_rate"])
                                * float(verdict["provenance"]["spec"]["controller"]["sample_time"])),
                       1.0 - STABILITY_RHO_GAP)
        rate = float(evidence["rate"])
        recorded_share = float(evidence["decay_share"])
        recorded_substeps = evidence.get("substeps")
        lifted = bool(evidence.get("lifted"))
        # the box is the plant factors with a tolerance (the law's tolerances do not move A: B is frozen)
        spec_box = {f: (1.0 - t, 1.0 + t) for f, t in loop.tolerances.items()} if boxed else {}
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(RANGE_CHECK, False, f"malformed evidence: {exc!r}")]
    names = [a["name"] for a in axes[1:]]
    facts = [a["map"] == ("reciprocal" if a["name"] in RECIPROCAL_FACTORS else "linear") for a in axes]
    axes_ok = bool(axes) and axes[0]["name"] == "env_stiffness" and sorted(names) == sorted(spec_box) and all(facts)
    findings = [Finding(f"{RANGE_CHECK} rate", rate <= required,
                        f"every cell proves rho(A) < {rate!r}" + (
                            "" if rate <= required else
                            f", not the spec's decay requirement exp(-min_decay_rate T_s) = {required!r}")),
                Finding(f"{RANGE_CHECK} axes", axes_ok,
                        f"coordinates K_e and {names or 'no plant factor'}" + (
                            "" if axes_ok else f"; the spec's tolerance box has {sorted(spec_box)}" + (
                                "" if all(facts) else ", and A is polynomial in the reciprocal of J and L, in the "
                                                      "others' values")))]
    labels = _evidence_labels(evidence, loop, spec_box)
    findings.append(Finding(f"{RANGE_CHECK} labels", not labels, "the evidence's range, damping ends and box are the "
                                                                 "spec's" if not labels else "; ".join(labels)))
    substeps_ok = recorded_substeps == loop.substeps
    findings.append(Finding(f"{RANGE_CHECK} substeps", substeps_ok,
                            f"{recorded_substeps!r} RK4 substeps per sample recorded" + (
                                ", the spec's loop's" if substeps_ok else f", the spec's loop takes {loop.substeps}")))
    if axes_ok:
        whole_box = [tuple(stiffness_range)] + [spec_box[n] for n in names]
        findings.append(_segment(loop, whole_box, names, "A", f"{RANGE_CHECK} damping segment"))
        if lifted:
            findings.append(_segment(loop, whole_box, names, "G", f"{RANGE_CHECK} damping segment"))
    pieces, tied, piece_findings = _pieces(evidence, names, all_states, loop, cells) if axes_ok else ([], [], [])
    findings += piece_findings
    boxes, decayed, certified = [], [], axes_ok
    for k, cell in enumerate(cells):
        cell_findings, box = _cell(k, cell if isinstance(cell, dict) else {}, damping, pieces, tied, axes, all_states)
        findings += cell_findings
        certified = certified and all(f.ok for f in cell_findings)
        if box is not None:
            boxes.append(box)
            if all(f.ok for f in cell_findings) and float(cell["decay_rate"]) <= rate:
                decayed.append(box)
    whole = [tuple(stiffness_range)] + [spec_box.get(n, (math.nan, math.nan)) for n in names]
    covers, why = covered(boxes, whole) if axes_ok else (False, "the axes are not the spec's")
    findings.append(Finding(f"{RANGE_CHECK} cover", covers or not check.get("passed"),
                            f"{len(boxes)} certified cells" + (" cover the box" if covers else f": {why}")))
    if covers and decayed and len(decayed) == len(cells) and not failed:  # every cell, the whole box: exactly 1
        share = 1.0
    else:
        share = min(1.0, math.fsum(_share(b, whole) for b in decayed)) if axes_ok else 0.0
    shares_ok = abs(share - recorded_share) <= 1e-9
    findings.append(Finding(f"{RANGE_CHECK} decay share", shares_ok,
                            f"cells proving rho < {rate!r} (the decay requirement) cover {share:.6g} of the box"
                            + ("" if shares_ok else f", not the recorded decay_share {recorded_share!r}")))
    value = check.get("value")
    value = math.inf if value is None else float(value)
    passed = bool(check.get("passed"))
    consistent = passed == (covers and certified and not failed and rate <= required) and (not passed or value == 0.0)
    findings.append(Finding(f"{RANGE_CHECK} verdict", consistent,
                            f"check {'passed' if passed else 'failed'} with value {value!r}; {len(cells)} cells, "
                            f"{len(failed)} recorded as not certified"
                            + ("" if consistent else ": the recorded verdict does not follow from its cells")))
    return findings


def _evidence_labels(evidence: dict, loop: SampledLoop, spec_box: dict) -> list[str]:
    """What the range certificate's evidence says it covers (its stiffness range, damping ends and
    tolerance box) where that is not the spec's: each as the recorded value and the spec's."""
    out = []
    try:
        recorded = [float(v) for v in evidence.get("stiffness_range", [])]
        if len(recorded) != 2 or not all(_close(a, b) for a, b in zip(recorded, loop.stiffness_range)):
            out.append(f"stiffness_range {recorded}, the spec's {list(loop.stiffness_range)}")
        ends = sorted(set(loop.damping_ends))
        dampings = [float(b) for b in evidence.get("dampings", [])]
        if len(dampings) != len(ends) or not all(_close(a, b) for a, b in zip(dampings, ends)):
            out.append(f"dampings {dampings}, the spec's damping ends {ends}")
        box = {str(k): [float(v[0]), float(v[1])] for k, v in (evidence.get("plant_box") or {}).items()}
        want = {k: [lo, hi] for k, (lo, hi) in spec_box.items()}
        if sorted(box) != sorted(want) or not all(_close(a, b) for k in box for a, b in zip(box[k], want[k])):
            out.append(f"plant_box {box}, the spec's tolerance box {want}")
    except (TypeError, ValueError, IndexError, AttributeError) as exc:
        out.append(f"unreadable labels ({exc!r})")
    return out


def _cell(k: int, cell: dict, expected_damping: tuple[float, float], pieces: list, tied: list, axes: list,
          all_states: list) -> tuple[list[Finding], tuple | None]:
    """Findings for one certified cell and its box as ((lo, hi) per axis) (None if malformed): its
    inequalities at the control points of the checker's own polynomial of its piece's box, re-expressed
    on the cell, at the spec's damping ends (``expected_damping``)."""
    try:
        lo, hi = (float(v) for v in cell["stiffness"])
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(f"cell {k}", False, f"malformed cell: stiffness bounds {exc!r}")], None
    where = f"cell {k} (K_e in [{lo:.6g}, {hi:.6g}]"
    try:
        factors = {str(n): (float(v[0]), float(v[1])) for n, v in dict(cell.get("plant_box") or {}).items()}
        where += "".join(f", {n} x [{a:.6g}, {b:.6g}]" for n, (a, b) in factors.items()) + ")"
        names = [a["name"] for a in axes[1:]]
        if sorted(factors) != sorted(names):
            raise ValueError(f"plant box {sorted(factors)} is not the factors {names}")
        states = list(cell["states"])
        m = len(states)
        P = _matrix(cell["P"], "P", m)
        rho, margin = float(cell["decay_rate"]), float(cell["margin"])
        damping = [float(b) for b in cell["dampings"]]
        scaling = np.asarray(cell["state_scaling"], dtype=float)
        if scaling.shape != (m,) or not np.all(np.isfinite(scaling)) or not np.all(scaling > 0):
            raise ValueError(f"state_scaling is not {m} positive finite numbers")
        kept = [all_states.index(name) for name in states]
        if len(set(kept)) != m:
            raise ValueError("a state is recorded twice")
        index = int(cell["piece"])
        if not 0 <= index < len(pieces) or pieces[index] is None:
            raise ValueError(f"piece {cell['piece']!r} is not a readable piece of the evidence")
        (h_lo, h_hi, h_box, confined), polys, stages = pieces[index]
        if bool(cell.get("lifted")) != (stages is not None):
            raise ValueError(f"the cell is {'' if cell.get('lifted') else 'not '}lifted but piece {index} is "
                             f"{'' if stages is not None else 'not '}(the sample's stages)")
        box = [(lo, hi)] + [factors[n] for n in names]
        home = [(h_lo, h_hi)] + [h_box[n] for n in names]
        if not all(0 < a <= b and math.isfinite(b) for a, b in box):  # 1/J, 1/L and log K_e divide by them
            raise ValueError(f"bounds {box} are not positive intervals")
    except (KeyError, TypeError, ValueError, IndexError) as exc:  # IndexError: an interval of one number
        return [Finding(where, False, f"malformed cell: {exc}")], None
    if not polys or len(polys) != len(damping):
        return [Finding(where, False, f"{len(polys)} polynomials for {len(damping)} dampings")], None
    outside = [(i, c, w) for i, (c, w) in enumerate(zip(box, home))
               if c[0] < w[0] * (1 - RANGE_TOL) or c[1] > w[1] * (1 + RANGE_TOL)]
    if confined and outside:
        i, c, w = outside[0]
        return [Finding(where, False, f"reaches outside its piece {index}'s box along {axes[i]['name']} ([{c[0]!r}, "
                                      f"{c[1]!r}] is not in [{w[0]!r}, {w[1]!r}]), where the piece stands for the "
                                      "loop only inside it")], None
    piece_tie = Finding(where, tied[index], f"its piece {index} is the spec's loop" if tied[index] else
                        f"its piece {index} is not the spec's loop (the piece's findings say where); the cell is "
                        "checked with the checker's own polynomial")
    ends = sorted(set(expected_damping))
    damping = ends if len(ends) == len(polys) else damping  # the labels of the spec's ends the polynomials are at
    maps = [axis_map("reciprocal" if a["name"] in RECIPROCAL_FACTORS else "linear", w, c)
            for a, w, c in zip(axes, home, box)]
    if stages is not None:
        return [piece_tie] + _lifted_cell(where, cell, P, rho, margin, damping, expected_damping, polys, stages, kept,
                                          scaling, maps, all_states), tuple(box)
    dropped = [i for i in range(len(all_states)) if i not in kept]
    feeding = [all_states[i] for i in dropped if any(np.any(C[..., :, i]) for C in polys)]
    if feeding:
        return [Finding(where, False, f"states {feeding} are left out of P but feed the loop (non-zero columns "
                                      "in the piece): the kept states' certificate says nothing then")], None
    stacks = [bernstein_tensor(substituted(reduced(C, kept, scaling), maps), len(axes)).reshape(-1, m, m)
              for C in polys]
    starts = np.cumsum([0] + [V.shape[0] for V in stacks])

    def label(i: int) -> str:
        j = int(np.searchsorted(starts, i, side="right")) - 1
        return f"control point {i - int(starts[j])} at B = {damping[j]:.6g}"

    out = _lyapunov_stack(where, P, rho, margin, np.concatenate(stacks), label) + [
        _damping_cover(where, [float(b) for b in cell["dampings"]], expected_damping)]
    return [piece_tie] + out, tuple(box)


def _lifted_cell(where: str, cell: dict, P: np.ndarray, rho: float, margin: float, damping: list,
                 expected_damping: tuple[float, float], polys: list, stages: tuple, kept: list, scaling: np.ndarray,
                 maps: list, all_states: list) -> list[Finding]:
    """A cell certified through the sample's stages (docs/verify.md): ``A = E S^n G`` with G the
    controller's stage per damping and S one RK4 substep, the first stage ``H = S G`` (their
    polynomial product); P on the loop's kept states, Q_1 .. Q_{n-1} on the substeps' states,
    ``Q_n = Eᵀ P E``. Checked: P as in 1-2; every Q_j symmetric and positive definite (so each
    stage's inequality, convex in its matrix, holds on the hull of its control points);
    ``max eig(Hᵀ Q_1 H - ρ² P) < -margin`` at every control point of H at every damping end and
    ``max eig(Sᵀ Q_j S - Q_{j-1}) < -margin`` at every control point of S for j = 2 .. n. Then
    ``V(z) = zᵀ P z`` falls by ρ² per sample through the n substeps."""
    substep, substeps, spec_substeps = stages
    m = P.shape[0]
    try:
        Q = [_matrix(q, f"Q[{j}]", m + 1) for j, q in enumerate(cell["Q"])]
        input_scaling = float(cell["input_scaling"])
        if len(Q) != substeps - 1:
            raise ValueError(f"{len(Q)} stage forms Q for {substeps} substeps (one fewer: Q_n = EᵀPE)")
        if len(Q) != spec_substeps - 1:
            raise ValueError(f"{len(Q)} stage forms Q, but the spec's loop takes {spec_substeps} substeps")
        if not (math.isfinite(input_scaling) and input_scaling > 0):
            raise ValueError(f"input_scaling {input_scaling!r} is not a positive finite number")
        if list(kept[:LIFTED_INPUT]) != list(range(LIFTED_INPUT)):  # in order: the substep's block is theirs
            raise ValueError(f"the plant's states {all_states[:LIFTED_INPUT]} are not all kept first, in order (a "
                             "lifted cell keeps them: the substep acts on them)")
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(where, False, f"malformed lifted cell: {exc}")]
    rows = lifted_coordinates(kept)
    dropped = [i for i in range(len(all_states)) if i not in kept]
    feeding = [all_states[i] for i in dropped if any(np.any(G[..., rows, i]) for G in polys)]
    if feeding:
        return [Finding(where, False, f"states {feeding} are left out of P but the kept states read them (non-zero "
                                      "columns of the controller's stage): the kept states' certificate says "
                                      "nothing then")]
    found, P, top = _normalised(where, P, rho, margin, [(f"Q[{j}]", q) for j, q in enumerate(Q)])
    out = [_damping_cover(where, [float(b) for b in cell["dampings"]], expected_damping)] + found
    if P is None:
        return out
    Q = [0.5 * (q + q.T) / top for q in Q]
    q_low = min((float(np.linalg.eigvalsh(q)[0]) for q in Q), default=math.inf)
    out.append(Finding(where, q_low > 0, f"the {len(Q)} stage forms Q are positive definite (smallest eigenvalue "
                                         f"{q_low:.4g})" if q_low > 0 else
                       f"a stage form Q is not positive definite (smallest eigenvalue {q_low:.4g})"))
    E = lifted_selection(kept)
    h_top, s_top = -math.inf, -math.inf
    S = None
    forms = [*Q, E.T @ P @ E]  # Q_1 .. Q_n
    for G in polys:
        g, st = lifted_reduced(G, substep, kept, scaling, input_scaling)
        g, st = substituted(g, maps), substituted(st, maps)
        H = bernstein_tensor(polynomial_product(st, g, len(maps)), len(maps)).reshape(-1, m + 1, m)
        if S is None:
            S = bernstein_tensor(st, len(maps)).reshape(-1, m + 1, m + 1)
        M = H.transpose(0, 2, 1) @ (forms[0] @ H) - rho * rho * P
        h_top = max(h_top, float(np.max(np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, -1])))
    for j in range(1, len(forms)):
        M = S.transpose(0, 2, 1) @ (forms[j] @ S) - forms[j - 1]
        s_top = max(s_top, float(np.max(np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, -1])))
    out.append(Finding(where, h_top < -margin, f"controller sample and first substep, {len(damping)} damping(s): "
                                               f"max eig(HᵀQ_1H - rho² P) = {h_top:.4g} "
                                               f"{'<' if h_top < -margin else 'is not <'} -margin"))
    if substeps > 1:
        out.append(Finding(where, s_top < -margin, f"{substeps - 1} later substeps at {S.shape[0]} control points: "
                                                   f"max eig(SᵀQ_jS - Q_j-1) = {s_top:.4g} "
                                                   f"{'<' if s_top < -margin else 'is not <'} -margin"))
    return out


def covered(boxes: list, whole: list[tuple[float, float]]) -> tuple[bool, str]:
    """Whether the union of ``boxes`` (each (lo, hi) per axis) is the box ``whole``: they lie in
    it, their outer bounds are its own, and every elementary box of their bounds' grid is inside
    one of them (the cells' faces are grid lines, so a cell holding an elementary box's centre
    holds all of it)."""
    if not boxes:
        return False, "no certified cell"
    B = np.array(boxes, dtype=float)  # (cells, axes, 2)
    W = np.array(whole, dtype=float)
    if np.any(B[:, :, 0] < W[:, 0]) or np.any(B[:, :, 1] > W[:, 1]):
        return False, "a cell reaches outside the box"
    grids = [np.unique(B[:, i, :]) for i in range(W.shape[0])]
    for i, g in enumerate(grids):
        if g[0] != W[i, 0] or g[-1] != W[i, 1]:
            return False, (f"the cells' bounds along axis {i} run from {float(g[0])!r} to {float(g[-1])!r}, not "
                           f"{float(W[i, 0])!r} to {float(W[i, 1])!r}")
    counts = [max(g.size - 1, 1) for g in grids]
    if int(np.prod(counts)) * B.shape[0] > MAX_ELEMENTARY:
        return False, f"the cells make {int(np.prod(counts))} elementary boxes: too many to check the cover"
    centres = [0.5 * (g[:-1] + g[1:]) if g.size > 1 else g for g in grids]
    for point in itertools.product(*centres):
        c = np.array(point)
        if not np.any(np.all((B[:, :, 0] <= c) & (c <= B[:, :, 1]), axis=1)):
            return False, f"the point {tuple(float(v) for v in c)} is in no certified cell"
    return True, ""


def _share(box: tuple, whole: list[tuple[float, float]]) -> float:
    """A cell's share of the whole box: of log K_e (the first axis) times each plant factor's interval."""
    (a, b), (lo, hi) = box[0], whole[0]
    out = math.log(b / a) / math.log(hi / lo) if hi > lo else 1.0
    for (c_lo, c_hi), (w_lo, w_hi) in zip(box[1:], whole[1:]):
        out *= (c_hi - c_lo) / (w_hi - w_lo)
    return out

