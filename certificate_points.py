"""The point certificate re-checked (``lmi_common_lyapunov``: claims 1-5 of :mod:`fuzzimp.certificate`).

The spec's stiffness grid and vertex dampings (``_spec_points``); each certified point's P at the
checker's own matrices of the spec's loop, its recorded vertex matrices tied to them (``_point``);
and the points' cover of the range and the check's verdict (:func:`point_findings`).
"""

from __future__ import annotations

import math

import numpy as np

from fuzzimp.certificate_claims import (TIE_RTOL, Finding, _close, _damping_cover, _lyapunov, _matrix, _segment, _tie,
                                        _tie_text)
from fuzzimp.certificate_loop import SampledLoop
from fuzzimp.certificate_polynomials import reduced


def point_findings(check: dict, points: list, spec: dict, loop: SampledLoop,
                   stiffness_range: tuple[float, float]) -> list[Finding]:
    """Every claim of the point certificate ``check`` (its evidence's ``points``, their cover of the spec's
    ``stiffness_range``, the check's pass and value), on the checker's own ``loop`` of the verdict's ``spec``."""
    k_lo, k_hi = stiffness_range
    findings: list[Finding] = []
    grid, dampings = _spec_points(spec, loop)
    stiffness = [float(p.get("env_stiffness", math.nan)) for p in points]
    n_points = grid.size  # verify.lmi_stiffness_points, or the one value of a degenerate range
    covers = (len(points) == n_points and stiffness == sorted(stiffness) and len(stiffness) > 0
              and _close(stiffness[0], k_lo) and _close(stiffness[-1], k_hi))
    findings.append(Finding("stiffness points", covers,
                            f"{len(points)} points from K_e = {min(stiffness, default=math.nan):.6g} to "
                            f"{max(stiffness, default=math.nan):.6g}" + ("" if covers else
                            f"; the spec asks for {n_points} from {k_lo:.6g} to {k_hi:.6g}")))
    off_grid = [(k, s, float(g)) for k, (s, g) in enumerate(zip(stiffness, grid)) if not _close(s, float(g))]
    on_grid = len(stiffness) == grid.size and not off_grid
    grid_text = "every point is at its K_e of the spec's grid" if on_grid else (
        f"point {off_grid[0][0]} records K_e = {off_grid[0][1]!r}, the spec's grid (verify.lmi_stiffness_points "
        f"log-spaced over the range) has {off_grid[0][2]!r} there" if off_grid else
        f"{len(stiffness)} points, the spec's grid has {grid.size}")
    findings.append(Finding("stiffness points", on_grid, grid_text))
    findings.append(_segment(loop, [(k_lo, k_hi)], [], "A", "damping segment (points)"))
    certified = []
    for k, point in enumerate(points):
        if not point.get("feasible"):
            findings.append(Finding(f"point {k} (K_e = {point.get('env_stiffness')})", True,
                                    f"recorded as not certified ({point.get('reason', '')}): nothing to re-check"))
            certified.append(False)
            continue
        at = float(grid[k]) if k < grid.size else float(point.get("env_stiffness", math.nan))
        point_findings = _point(k, point, loop, at, dampings)
        findings += point_findings
        certified.append(all(f.ok for f in point_findings))
    rates = [float(p["decay_rate"]) if p.get("feasible") else math.inf for p in points]
    value = float(check.get("value") if check.get("value") is not None else math.inf)
    passed = bool(check.get("passed"))
    consistent = (passed == (all(certified) and bool(points))) and (not passed or value == max(rates))
    findings.append(Finding("verdict", consistent,
                            f"check {'passed' if passed else 'failed'} with value {value!r}; "
                            f"{sum(certified)} of {len(points)} points re-verified, largest rate {max(rates, default=math.nan)!r}"
                            + ("" if consistent else ": the recorded verdict does not follow from its points")))
    return findings


def _spec_points(spec: dict, loop: SampledLoop) -> tuple[np.ndarray, np.ndarray]:
    """The point certificate's stiffnesses and vertex dampings as the spec sets them: verify.lmi_stiffness_points
    log-spaced over the range (its ends included; one point: the geometric middle), verify.lmi_damping_points
    evenly over [B_min, B_max] (B_t alone with fixed damping)."""
    lo, hi = loop.stiffness_range
    n = int(spec["verify"]["lmi_stiffness_points"])
    if hi <= lo:
        grid = np.array([lo])
    elif n == 1:
        grid = np.array([math.sqrt(lo * hi)])
    else:
        grid = np.logspace(math.log10(lo), math.log10(hi), n)
    if len(loop.damping_ends) == 2:
        dampings = np.linspace(*loop.damping_ends, int(spec["verify"]["lmi_damping_points"]))
    else:
        dampings = np.array(loop.damping_ends)
    return grid, dampings


def _point(k: int, point: dict, loop: SampledLoop, env_stiffness: float, dampings: np.ndarray) -> list[Finding]:
    """A point's certificate, its inequalities at the checker's own matrices of the spec's loop at the
    spec's stiffness ``env_stiffness`` and vertex ``dampings``, and its recorded matrices tied to them."""
    where = f"point {k} (K_e = {point.get('env_stiffness')})"
    try:
        states = [str(s) for s in point["states"]]
        P = _matrix(point["P"], "P", len(states))
        vertices = [_matrix(A, f"vertex_matrices[{i}]", len(states)) for i, A in enumerate(point["vertex_matrices"])]
        rho, margin = float(point["decay_rate"]), float(point["margin"])
        damping = [float(b) for b in point["vertex_damping"]]
        scaling = np.asarray(point["state_scaling"], dtype=float)
        if scaling.shape != (len(states),) or not np.all(np.isfinite(scaling)) or not np.all(scaling > 0):
            raise ValueError(f"state_scaling is not {len(states)} positive finite numbers")
        unknown = [s for s in states if s not in loop.states]
        if unknown or len(set(states)) != len(states):
            raise ValueError(f"states {unknown or states} are not distinct states of the loop {list(loop.states)}")
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(where, False, f"malformed certificate: {exc}")]
    if not vertices or len(vertices) != len(damping):
        return [Finding(where, False, f"{len(vertices)} vertex matrices for {len(damping)} vertex dampings")]
    kept = [loop.states.index(s) for s in states]
    full = loop.transition(np.full(dampings.size, env_stiffness), dampings)
    out = [_damping_cover(where, damping, (loop.damping_ends[0], loop.damping_ends[-1]))]
    labelled = len(damping) == dampings.size and all(_close(a, b) for a, b in zip(damping, dampings))
    out.append(Finding(where, labelled, f"vertex dampings {[float(f'{b:.6g}') for b in damping]}" + (
        " are the spec's" if labelled else
        f", the spec's are {[float(f'{b:.6g}') for b in dampings]} (verify.lmi_damping_points over the law's range)")))
    feeding = [loop.states[i] for i in range(len(loop.states)) if i not in kept and np.any(full[:, :, i])]
    if feeding:
        return out + [Finding(where, False, f"states {feeding} are left out of P but feed the spec's loop (non-zero "
                                            "columns of its matrices): the kept states' certificate says nothing then")]
    own = reduced(full, kept, scaling)
    if labelled:
        deviation, p, entry = _tie(np.array(vertices), own, states, states)
        tied = deviation <= TIE_RTOL
        text = (f"the {len(vertices)} recorded vertex matrices are the spec's loop at K_e = {env_stiffness:.6g} to "
                f"{deviation:.2g} (<= TIE_RTOL = {TIE_RTOL:g})" if tied else
                f"vertex B = {dampings[p]:.6g}: the recorded matrix " + _tie_text(deviation, entry))
        out.append(Finding(where, tied, text))
    # the inequalities at the checker's own matrices: what is proved is the spec's loop, whatever was recorded
    return out + _lyapunov(where, P, rho, margin, [(f"vertex B = {b:.6g}", A) for b, A in zip(dampings, own)])
