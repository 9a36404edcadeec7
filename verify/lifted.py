"""A Lyapunov certificate through the RK4 substeps of one sample (the lifted SDP).

With several RK4 substeps per sample the one-sample matrix ``A`` of the contact loop is a
polynomial of degree 4 per substep in each plant factor: too many monomials for the range
certificate's polynomial over the tolerance box (:mod:`fuzzimp.verify.range_certificate`). The
sample is the product of much smaller pieces, each polynomial of low degree,

    A = E S^n G

where ``G`` (the controller's sample: the plant state copied, the command it holds ``u`` and
the controller's next memory) maps the loop's state ``z`` to the substeps' state
``w = (plant state, u, controller memory)``, ``S`` is one RK4 substep of the plant with ``u``
held (the identity on ``u`` and the memory) and ``E`` drops ``u`` again. The first stage is
``H = S G`` (the controller's sample and the first substep, one polynomial: the stiffness the
sensor measures and the one the plant feels stay the same there). One quadratic form per stage,
``V(z) = zᵀ P z`` and ``W_j(w) = wᵀ Q_j w`` (``Q_n = Eᵀ P E``), with

    Hᵀ Q_1 H - ρ² P < 0,        Sᵀ Q_j S - Q_{j-1} < 0   (j = 2 .. n)

gives ``V(z⁺) = W_n(w_n) < W_{n-1}(w_{n-1}) < ... < W_1(w_1) < ρ² V(z)``: the loop's sample
contracts V by ρ², whatever ``H`` and ``S`` are inside the hulls the inequalities hold on (each
is convex in its matrix for ``Q_j >= 0``; ``Q_1 .. Q_{n-1}`` are then positive definite, ``Q_n``
semidefinite). Every Q absorbs the decrease of its stage, so only the product of the stages'
rates matters: all of it is asked of the first. With one substep this is the one-sample LMI
itself (``Eᵀ P E`` is the only form); for one matrix the conditions are as strong as the single
LMI (``Q_j = (S^(n-j))ᵀ Q_n S^(n-j)`` plus a little); over a cell they let every later substep
take its own point of the cell, which the loop does not need.

:func:`lifted_certificate` poses the SDP for Clarabel directly, the same way as
:func:`fuzzimp.verify.lmi.stability_certificate` (maximise the common slack t, ``t I <= P <= I``),
and re-checks the answer with numpy at its own points; the range certificate re-checks it at
every control point and ``fimp certificate check`` once more from verdict.json.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fuzzimp.verify.lmi import DEFAULT_MARGIN, Triangles, clarabel_solutions

__all__ = ["LiftedCertificate", "lifted_certificate", "Q_BOUND", "lifted_tops"]

# Q_j <= Q_BOUND I: Q is only bounded on G's range by the first inequality, and the solver then
# wanders along the rest; any bound makes the problem compact (the check does not use it)
Q_BOUND = 1e4


@dataclass(frozen=True, eq=False)
class LiftedCertificate:
    """``P`` (largest eigenvalue 1) and ``Q`` (the n stage forms) re-checked at the SDP's points,
    or not feasible with ``reason``."""

    feasible: bool
    P: np.ndarray | None
    Q: tuple[np.ndarray, ...]
    decay_rate: float
    margin: float
    reason: str = ""


def lifted_certificate(h_points, s_points, E: np.ndarray, substeps: int, rho: float,
                       margin: float = DEFAULT_MARGIN, affine: bool = False) -> LiftedCertificate:
    """P, Q_1 .. Q_{n-1} with the module's inequalities at ``h_points`` (matrices (k_w, k_z) of
    the first stage H = S G) and ``s_points`` (matrices (k_w, k_w) of S, every later stage), each
    by more than ``margin`` on P normalised to largest eigenvalue 1; ``E`` (k_z, k_w) takes w
    back to z.

    With ``affine`` the forms are sought as ``Q_j = Eᵀ P E + (n - j) D``: then
    ``Q_{j-1} - Sᵀ Q_j S`` is affine in j, so the inequalities at j = 2 and j = n hold it at every
    stage between (two cones per substep point instead of n - 1, one free matrix instead of n - 1).
    A restriction: where it finds nothing the free forms may. The answer is re-checked at every
    stage either way, and its Q's are returned explicitly.

    Examples
    --------
    >>> S = np.array([[1.0, 0.01], [0.0, 1.0]])  # a substep: x += 0.01 u, u held
    >>> G = np.array([[1.0], [-20.0]])  # the controller: u = -20 x
    >>> E = np.array([[1.0, 0.0]])
    >>> cert = lifted_certificate([S @ G], [S], E, 2, rho=0.9)  # x+ = (1 - 0.4) x
    >>> cert.feasible, len(cert.Q)
    (True, 1)
    >>> lifted_certificate([S @ G], [S], E, 2, rho=0.5).feasible  # 0.6 > 0.5
    False
    """
    import clarabel
    from scipy import sparse

    h_points = np.asarray(h_points, dtype=float)
    s_points = np.asarray(s_points, dtype=float)
    n = int(substeps)
    kz, kw = E.shape
    tz, tw = Triangles(kz), Triangles(kw)
    free = 1 if affine else n - 1  # D, or Q_1 .. Q_{n-1}
    offsets = [0] + [tz.size + j * tw.size for j in range(free + 1)]  # P, the free forms, then t
    n_var = offsets[-1] + 1
    t_col = n_var - 1
    lifted = E.T @ tz.basis @ E  # Q_n = Eᵀ P E, linear in P's variables

    def form(j: int) -> list[tuple[int, np.ndarray]]:
        """Q_j as (first variable, the matrices its variables multiply) terms."""
        if affine:  # Q_j = Eᵀ P E + (n - j) D
            return [(offsets[0], lifted)] + ([(offsets[1], (n - j) * tw.basis)] if j < n else [])
        return [(offsets[j], tw.basis)] if j < n else [(offsets[0], lifted)]

    blocks, rhs, cones = [], [], []

    def add(terms: list[tuple[int, np.ndarray]], constant: np.ndarray, with_t: bool) -> None:
        """s = b - A z in the cone, s = tri(constant + Σ coefficient images) - t tri(I)."""
        size = constant.shape[-1]
        parts_r, parts_c, parts_v = [], [], []
        for start, images in terms:
            r, c = np.nonzero(images)
            parts_r.append(r), parts_c.append(c + start), parts_v.append(-images[r, c])
        if with_t:
            identity = Triangles.of(np.eye(size)[None])[:, 0]
            r = np.flatnonzero(identity)
            parts_r.append(r), parts_c.append(np.full(r.size, t_col)), parts_v.append(identity[r])
        rows = size * (size + 1) // 2
        blocks.append(sparse.coo_matrix((np.concatenate(parts_v), (np.concatenate(parts_r), np.concatenate(parts_c))),
                                        shape=(rows, n_var)))
        rhs.append(Triangles.of(constant[None])[:, 0])
        cones.append(clarabel.PSDTriangleConeT(size))

    zero_z, zero_w = np.zeros((kz, kz)), np.zeros((kw, kw))
    add([(offsets[0], -tz.of(tz.basis))], np.eye(kz), False)  # I - P
    add([(offsets[0], tz.of(tz.basis))], zero_z, True)  # P - t I
    for j in range(1, free + 1):  # Q_BOUND I - Q_j (or D)
        add([(offsets[j], -tw.of(tw.basis))], Q_BOUND * np.eye(kw), False)
    for V in h_points:  # ρ² P - Hᵀ Q_1 H - t I (P's terms add up in the sparse matrix)
        add([(offsets[0], rho * rho * tz.of(tz.basis))] + [(start, -tz.of(V.T @ basis @ V)) for start, basis in form(1)],
            zero_z, True)
    # Q_{j-1} - Sᵀ Q_j S is affine in j when the forms are: its two ends hold it for every stage between
    stages = sorted({2, n}) if affine else range(2, n + 1)
    for V in s_points if n > 1 else ():
        for j in stages:  # Q_{j-1} - Sᵀ Q_j S - t I
            add([(start, tw.of(basis)) for start, basis in form(j - 1)]
                + [(start, -tw.of(V.T @ basis @ V)) for start, basis in form(j)], zero_w, True)
    A = sparse.vstack(blocks).tocsc()
    b = np.concatenate(rhs)
    q = np.zeros(n_var)
    q[t_col] = -1.0
    status = "not solved"
    for solution in clarabel_solutions(n_var, q, A, b, cones):
        status = str(solution.status)
        # an almost-solved answer is taken to the re-check too: the re-check is the proof
        if solution.status in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
            z = np.array(solution.x)
            P = tz.matrix(z[:tz.size])
            if affine:
                D = tw.matrix(z[offsets[1]:offsets[2]])
                Q = [E.T @ P @ E + (n - j) * D for j in range(1, n)]
            else:
                Q = [tw.matrix(z[offsets[j]:offsets[j + 1]]) for j in range(1, n)]
            return _rechecked(P, Q, h_points, s_points, E, rho, margin, float(z[t_col]))
    return LiftedCertificate(False, None, (), rho, margin, f"solver status {status!r} is not optimal")


def lifted_tops(P: np.ndarray, Q, E: np.ndarray, h_points: np.ndarray, s_points: np.ndarray,
                rho: float) -> tuple[np.ndarray, np.ndarray]:
    """``max eig(Hᵀ Q_1 H - ρ² P)`` at each H point and, at each S point, the largest over the
    later stages of ``max eig(Sᵀ Q_j S - Q_{j-1})`` (-inf with one substep)."""
    forms = [*Q, E.T @ P @ E]  # Q_1 .. Q_n
    h = _top(h_points.transpose(0, 2, 1) @ (forms[0] @ h_points) - rho * rho * P)
    s = np.full(s_points.shape[0], -np.inf)
    for j in range(1, len(forms)):
        s = np.maximum(s, _top(s_points.transpose(0, 2, 1) @ (forms[j] @ s_points) - forms[j - 1]))
    return h, s


def _top(M: np.ndarray) -> np.ndarray:
    return np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, -1]


def _rechecked(P, Q, h_points, s_points, E, rho, margin, slack) -> LiftedCertificate:
    """The solver's answer, symmetrised, normalised (P's largest eigenvalue 1) and re-checked."""
    if not (np.all(np.isfinite(P)) and all(np.all(np.isfinite(q)) for q in Q)):
        return LiftedCertificate(False, None, (), rho, margin, "the solver returned a non-finite P or Q")
    P = 0.5 * (P + P.T)
    top = float(np.linalg.eigvalsh(P)[-1])
    if not top > 0.0:
        return LiftedCertificate(False, None, (), rho, margin, f"P has no positive eigenvalue (largest {top:.3g})")
    P = P / top
    Q = tuple(0.5 * (q + q.T) / top for q in Q)
    low = float(np.linalg.eigvalsh(P)[0])
    g, s = lifted_tops(P, Q, E, h_points, s_points, rho)
    worst = max(float(np.max(g, initial=-np.inf)), float(np.max(s, initial=-np.inf)))
    if low > margin and worst < -margin:
        return LiftedCertificate(True, P, Q, rho, margin)
    if not slack > 0.0:
        why = f"the lifted LMI has no strictly feasible point at this rate (best slack t = {slack:.3g} <= 0)"
    elif not low > margin:
        why = f"min eig P = {low:.3g} is not > margin {margin:g}"
    else:
        why = f"re-verification failed: the largest stage inequality is {worst:.3g}, not < -margin {-margin:g}"
    return LiftedCertificate(False, None, (), rho, margin, why)
