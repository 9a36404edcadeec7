"""Common quadratic Lyapunov certificate for a polytope of discrete-time closed-loop matrices.

The fuzzy damping B(k) moves inside [B_min, B_max] from one sample to the next and the
environment stiffness K_e lies in a range, so the sampled closed loop is
``x[k+1] = A(theta[k]) x[k]`` with ``theta[k]`` free to jump anywhere in a box. When A is
affine in theta, every ``A(theta)`` is a convex combination of the vertex matrices
``A_1 .. A_m`` that the caller evaluates at the corners of that box.

What a certificate proves
-------------------------
If one P > 0 satisfies ``A_i^T P A_i - rho^2 P < 0`` for every vertex, then ``V(x) = x^T P x``
obeys ``V(x[k+1]) <= rho^2 V(x[k])`` for *every* matrix in the convex hull, because
``A -> A^T P A`` is convex (Schur complement: the LMI is linear in A once written as
``[[rho^2 P, A^T P], [P A, P]] >= 0``). The bound holds at each sample separately, so it
does not care how theta moves between samples: arbitrarily fast switching or variation of
B(k) inside its range is covered, and ``|x[k]| <= sqrt(cond(P)) rho^k |x[0]|``.

What it does not prove
----------------------
A common quadratic Lyapunov function (CQLF) is only sufficient. "Infeasible" means that no
*quadratic* function with one P for all vertices was found; the switched system may still be
stable (a polyhedral or parameter-dependent Lyapunov function might exist), and a slowly
varying B(k) may well be stable even when fast switching is not. A certificate also says
nothing about matrices outside the hull: if A is not affine in the parameters the caller
must make the vertices enclose the true family. Quantisation, saturation and delays that
are not in the matrices are not covered.

Numerical formulation
---------------------
For a trial rate rho the SDP, posed in the caller's coordinates,

    maximise t  subject to  t I <= P <= I,
                            A_i^T P A_i - rho^2 P + t I <= 0   for every vertex

is always feasible (P = 0, t = 0) and bounded (t <= 1). The scale of P is fixed by P <= I and
t* is the margin of both strict inequalities at once, i.e. exactly the quantity re-checked
below, so the solver reports the size of the decrease instead of having to prove
infeasibility, and cond(P) <= 1/t* is bounded implicitly. (A diagonal balancing of the
vertices was tried and dropped: it changes which P is optimal without improving solver
accuracy on sampled systems with A close to I.) With Clarabel (the default) the SDP is posed for
``clarabel.DefaultSolver`` directly (P's upper triangle and t as the variables, each matrix
inequality a ``PSDTriangleConeT``), rebuilt for each trial rate: cvxpy's canonicalisation was
most of the time of these small SDPs (the point LMI of a 200-point fuzzy verify: 0.58 against
0.36 s, the same decay rates). Through cvxpy (``modelling="cvxpy"``, any installed cvxpy
solver) rho^2 is a Parameter, so the problem is canonicalised once and re-solved along the
bisection.

The answer is never trusted: only the status ``"optimal"`` is considered, and the returned P
is re-checked with numpy eigenvalues after symmetrising it and normalising its largest
eigenvalue to 1 (``min eig P > margin`` and ``max eig(A_i^T P A_i - rho^2 P) < -margin``).
Stability is checked at ``rho = 1 - STABILITY_RHO_GAP`` first; the best rate is then found by
bisection on rho between the largest vertex spectral radius (a lower bound for any
certificate) and the last verified rate, so ``decay_rate`` always belongs to the returned,
verified P. A rejected solve only makes the rate more conservative.

The margins are absolute on the normalised P, so they are not invariant to the units of the
states: if the states differ by orders of magnitude, P is ill-conditioned, the certifiable
decrease shrinks to ~ min eig P (1 - rho^2), and the rate found is conservative (or the
check fails). Scale the states to comparable magnitudes before calling.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from fuzzimp.errors import SolverFailure, SpecError

__all__ = [
    "DEFAULT_MARGIN",
    "DEFAULT_MAX_BISECTION",
    "DEFAULT_RHO_TOL",
    "STABILITY_RHO_GAP",
    "LyapunovCertificate",
    "common_lyapunov",
    "stability_certificate",
]

# Required strictness of both inequalities, measured on P normalised to largest eigenvalue 1:
# min eig P > margin (so cond(P) < 1/margin) and max eig (A_i^T P A_i - rho^2 P) < -margin.
# Over 1e4 times the rounding error of forming and diagonalising A^T P A for |A| <= 10
# (~n eps |A|^2). Smaller is less conservative with ill-conditioned P, larger more robust.
DEFAULT_MARGIN = 1e-9
# Bisection stops when the bracket on rho is narrower than this.
DEFAULT_RHO_TOL = 1e-6
# Upper limit on bisection steps (each one is one SDP solve).
DEFAULT_MAX_BISECTION = 60
# Stability is asked as "rate <= 1 - gap"; a vertex closer than this to the unit circle fails.
STABILITY_RHO_GAP = 1e-6

_SOLVER_OK = "optimal"
# Clarabel settings tried in turn until one returns "optimal". Clarabel's row equilibration
# was seen to stall the dual residual just above tolerance ("AlmostSolved") on sampled
# systems with A close to I; a shorter step is the fallback. Tolerances stay at the defaults.
_CLARABEL_ATTEMPTS: tuple[dict[str, object], ...] = (
    {"equilibrate_enable": False},
    {"equilibrate_enable": False, "max_step_fraction": 0.9},
)
# stability_certificate's solves stop at looser tolerances than Clarabel's defaults (1e-8): its
# answer must pass the numpy re-check at the margin anyway, which is the proof, and the solver's
# last digits do not make it stronger (on the shipped design's range certificate: the same 29 cells
# and 44 solves as at the defaults).
# Clarabel's LDL factorisation: QDLDL, single-threaded, not faer (Clarabel 0.11's "auto" choice). faer
# runs on rayon's global thread pool; once a process has used it, a process forked from it (the
# verification's second process, the range certificate) waits forever on pool threads the fork did
# not copy — a commission run hung so after its design stage's certificate. On these SDPs (8-32
# matrices of 8 states) QDLDL takes about as long (measured side by side: 0.66-0.77 s against
# 0.64-1.07 s for 15 families), and one method everywhere keeps a verdict the same whether or not
# the certificate ran in a forked process.
_CLARABEL_METHOD: dict[str, object] = {"direct_solve_method": "qdldl"}
_CERTIFICATE_TOLERANCES: dict[str, object] = {"tol_gap_rel": 1e-6, "tol_gap_abs": 1e-9, "tol_feas": 1e-7,
                                              "tol_ktratio": 1e-5}


@dataclass(frozen=True, slots=True, eq=False)
class LyapunovCertificate:
    """Outcome of a common-quadratic-Lyapunov search over a polytope of matrices.

    Attributes
    ----------
    feasible : bool
        True when a verified P with ``decay_rate < 1`` was found.
    P : ndarray of shape (n, n) or None
        Symmetric certificate, normalised so its largest eigenvalue is 1; None if infeasible.
    decay_rate : float
        Best verified contraction factor rho per sample, ``V(x+) <= rho^2 V(x)``; nan if
        infeasible.
    vertex_matrices : tuple of ndarray of shape (n, n)
        The vertices the certificate is about (read-only copies).
    solver : str
        Name of the SDP solver.
    status : str
        Solver status of the accepted solve, or of the solve that failed.
    solve_time : float
        Wall-clock time of the whole search, canonicalisation included [s].
    bisection_steps : int
        Number of SDP solves after the first stability check.
    min_eig_P : float
        Smallest eigenvalue of the normalised P; nan if infeasible.
    max_eig_decrease : float
        ``max_i lambda_max(A_i^T P A_i - P)`` for the normalised P (negative for a
        certificate); nan if infeasible.
    max_eig_decrease_at_rate : float
        ``max_i lambda_max(A_i^T P A_i - decay_rate^2 P)``, below ``-margin``; nan if
        infeasible.
    spectral_radii : tuple of float
        Spectral radius of each vertex; their maximum is a lower bound on any rate.
    margin : float
        Strictness required of both inequalities (see ``DEFAULT_MARGIN``).
    reason : str
        Why the search failed; empty when feasible.
    """

    feasible: bool
    P: np.ndarray | None
    decay_rate: float
    vertex_matrices: tuple[np.ndarray, ...]
    solver: str
    status: str
    solve_time: float  # [s]
    bisection_steps: int
    min_eig_P: float
    max_eig_decrease: float
    max_eig_decrease_at_rate: float
    spectral_radii: tuple[float, ...]
    margin: float
    reason: str

    def to_dict(self) -> dict[str, object]:
        """Plain JSON-ready dict: arrays become nested lists, nan/inf become None."""
        return {
            "feasible": bool(self.feasible),
            "P": None if self.P is None else self.P.tolist(),
            "decay_rate": _json_float(self.decay_rate),
            "vertex_matrices": [matrix.tolist() for matrix in self.vertex_matrices],
            "solver": self.solver,
            "status": self.status,
            "solve_time": _json_float(self.solve_time),
            "bisection_steps": int(self.bisection_steps),
            "min_eig_P": _json_float(self.min_eig_P),
            "max_eig_decrease": _json_float(self.max_eig_decrease),
            "max_eig_decrease_at_rate": _json_float(self.max_eig_decrease_at_rate),
            "spectral_radii": [_json_float(radius) for radius in self.spectral_radii],
            "margin": _json_float(self.margin),
            "reason": self.reason,
        }


def common_lyapunov(
    vertex_matrices: Iterable[np.ndarray],
    *,
    margin: float = DEFAULT_MARGIN,
    rho_tol: float = DEFAULT_RHO_TOL,
    max_bisection: int = DEFAULT_MAX_BISECTION,
    solver: str = "CLARABEL",
    modelling: str | None = None,
) -> LyapunovCertificate:
    """Search a common P > 0 with ``A_i^T P A_i < rho^2 P`` for all vertices, minimising rho.

    Parameters
    ----------
    vertex_matrices : sequence of array_like, each of shape (n, n)
        Discrete-time closed-loop matrices at the vertices of the parameter polytope.
    margin : float, optional
        Strictness required of both inequalities after normalising P to largest eigenvalue 1.
    rho_tol : float, optional
        Width of the final bisection bracket on rho.
    max_bisection : int, optional
        Largest number of bisection solves after the stability check.
    solver : str, optional
        ``"CLARABEL"`` (the default), or with ``modelling="cvxpy"`` any installed cvxpy SDP solver.
    modelling : {"direct", "cvxpy"}, optional
        How the SDP reaches the solver: ``"direct"`` (Clarabel only; the default for it) poses it
        for ``clarabel.DefaultSolver`` as :func:`stability_certificate` does, without cvxpy's
        canonicalisation (most of a small SDP's time) or its import (0.4 s); ``"cvxpy"`` (the
        default for any other solver) builds it once in cvxpy with rho² as a Parameter. Both
        accept only a P that passes the same numpy re-check; tests/verify/test_lmi.py holds them to
        the same decay rates.

    Returns
    -------
    LyapunovCertificate
        ``feasible`` is False (with ``reason``) when a vertex is unstable or no verified
        certificate exists at ``rho = 1 - STABILITY_RHO_GAP``.

    Raises
    ------
    SpecError
        If the matrices are empty, not square, of mixed size, not real or not finite, or an
        option is out of range.
    SolverFailure
        If the solver raises an error during the stability check (a failed run, not a
        failed check). An error during bisection counts as "not feasible" at that rate.

    Examples
    --------
    Two stable matrices with a common quadratic Lyapunov function (both are contractions in the
    Euclidean norm), and a pair whose switching product is unstable (no common one can exist):

    >>> import numpy as np
    >>> ok = common_lyapunov([np.array([[0.5, 0.2], [0.0, 0.6]]), np.array([[0.6, 0.0], [-0.2, 0.5]])])
    >>> ok.feasible, bool(ok.decay_rate < 1)
    (True, True)
    >>> A1, A2 = np.array([[0.0, 2.0], [0.0, 0.0]]) + 0.5 * np.eye(2), np.array([[0.0, 0.0], [2.0, 0.0]]) + 0.5 * np.eye(2)
    >>> bool(max(abs(np.linalg.eigvals(A1 @ A2))) > 1), common_lyapunov([A1, A2]).feasible
    (True, False)
    """
    start = time.perf_counter()
    vertices = _validated_vertices(vertex_matrices)
    _require_in_open_interval("margin", margin, 0.0, 1.0)
    _require_in_open_interval("rho_tol", rho_tol, 0.0, 1.0)
    if isinstance(max_bisection, bool) or not isinstance(max_bisection, int) or max_bisection < 0:
        raise SpecError("max_bisection", max_bisection, "an integer >= 0")
    modelling, solver_errors = _posing(solver, modelling)

    radii = _radii(vertices)

    def failed(reason: str, status: str = "", steps: int = 0) -> LyapunovCertificate:
        return _certificate(
            vertices, radii, solver, margin, start, steps, status, reason=reason,
        )

    for index, radius in enumerate(radii):
        if not radius < 1.0:
            return failed(
                f"vertex_matrices[{index}] has spectral radius {radius:.9g} >= 1: that vertex "
                "alone is not asymptotically stable, so no Lyapunov function exists; "
                "fix the design at that vertex",
                status="not_solved",
            )
    rho_high = 1.0 - STABILITY_RHO_GAP
    worst = int(np.argmax(radii))
    if not radii[worst] < rho_high:
        return failed(
            f"vertex_matrices[{worst}] has spectral radius {radii[worst]:.9g}, within "
            f"STABILITY_RHO_GAP = {STABILITY_RHO_GAP:g} of 1: it cannot be certified with "
            f"rate <= {rho_high!r}",
            status="not_solved",
        )

    family = _ClarabelFamily(vertices) if modelling == "direct" else _LmiFamily(vertices)

    try:
        best = _attempt(family, vertices, rho_high, margin, solver)
    except solver_errors as error:
        raise SolverFailure(
            f"{solver} failed on the stability LMI at rho = {rho_high!r}: {error}; "
            "try another solver or rescale the states", status="solver_error",
        ) from error
    if not best.accepted:
        return failed(
            f"no common quadratic Lyapunov function found at rho = {rho_high!r}: {best.note}. "
            "A CQLF is only sufficient, so this does not prove instability; narrow the "
            "damping/stiffness range or try a parameter-dependent certificate",
            status=best.status,
        )

    # rho >= max spectral radius for any certificate, so that is a (strict) lower bound.
    rho_low = radii[worst]
    steps = 0
    while rho_high - rho_low > rho_tol and steps < max_bisection:
        rho_mid = 0.5 * (rho_low + rho_high)
        steps += 1
        try:
            trial = _attempt(family, vertices, rho_mid, margin, solver)
        except solver_errors:
            trial = None
        if trial is not None and trial.accepted:
            best, rho_high = trial, rho_mid
        else:
            rho_low = rho_mid

    decrease = _decrease(vertices, best.P)
    return _certificate(
        vertices, radii, solver, margin, start, steps, best.status,
        P=best.P, decay_rate=best.rho, min_eig_P=best.min_eig, max_eig_decrease=decrease,
        max_eig_decrease_at_rate=best.max_decrease,
    )


def _posing(solver: str, modelling: str | None) -> tuple[str, tuple[type[BaseException], ...]]:
    """The modelling ``common_lyapunov`` uses and the errors its solver raises; SpecError for an
    unknown one, or a solver it cannot take."""
    if modelling is None:
        modelling = "direct" if solver == "CLARABEL" else "cvxpy"
    if modelling not in ("direct", "cvxpy"):
        raise SpecError("modelling", modelling, "'direct' (Clarabel) or 'cvxpy'")
    if modelling == "direct":
        if solver != "CLARABEL":
            raise SpecError("solver", solver, "'CLARABEL' with modelling = 'direct'",
                            hint="modelling = 'cvxpy' takes any installed cvxpy solver")
        return modelling, (RuntimeError, ValueError, ArithmeticError)
    import cvxpy as cp  # here, not at import: cvxpy costs 0.6 s to import, and most commands never solve an LMI

    if solver not in cp.installed_solvers():
        raise SpecError("solver", solver, f"one of the installed cvxpy solvers {cp.installed_solvers()}",
                        hint="CLARABEL is the tested default")
    return modelling, (cp.error.SolverError,)


def stability_certificate(vertex_matrices: Iterable[np.ndarray], *, margin: float = DEFAULT_MARGIN,
                          rho: float | None = None) -> LyapunovCertificate:
    """:func:`common_lyapunov` at one rate, no bisection: ``rho`` (in (0, 1); default the
    stability rate ``1 - STABILITY_RHO_GAP``), posed for Clarabel directly: the same SDP (module docstring) and the same
    acceptance (only a solved status whose P passes the numpy re-check), without cvxpy's
    canonicalisation, which is most of the time of a small SDP solved many times (the range
    certificate's cells).

    The SDP's variables are the upper triangle of P and t; each matrix inequality is a
    ``PSDTriangleConeT`` over the scaled upper triangle (off-diagonal entries times √2) of
    ``I - P``, ``P - t I`` and ``rho² P - A_iᵀ P A_i - t I``, all linear in (P, t).

    Examples
    --------
    >>> import numpy as np
    >>> A1, A2 = np.array([[0.5, 0.2], [0.0, 0.6]]), np.array([[0.6, 0.0], [-0.2, 0.5]])
    >>> stability_certificate([A1, A2]).feasible
    True
    >>> A1, A2 = np.array([[0.5, 2.0], [0.0, 0.5]]), np.array([[0.5, 0.0], [2.0, 0.5]])
    >>> stability_certificate([A1, A2]).feasible  # switching between them diverges
    False
    """
    start = time.perf_counter()
    vertices = _validated_vertices(vertex_matrices)
    _require_in_open_interval("margin", margin, 0.0, 1.0)
    radii = _radii(vertices)
    rho = 1.0 - STABILITY_RHO_GAP if rho is None else float(rho)
    _require_in_open_interval("rho", rho, 0.0, 1.0)
    worst = int(np.argmax(radii))
    if not radii[worst] < rho:
        return _certificate(vertices, radii, "CLARABEL", margin, start, 0, "not_solved",
                            reason=f"vertex_matrices[{worst}] has spectral radius {radii[worst]:.9g}, not below "
                                   f"rho = {rho!r}: no certificate at this rate")
    trial = _attempt(_ClarabelFamily(vertices), vertices, rho, margin, "CLARABEL")
    if not trial.accepted:
        return _certificate(vertices, radii, "CLARABEL", margin, start, 0, trial.status,
                            reason=f"no common quadratic Lyapunov function found at rho = {rho!r}: {trial.note}")
    decrease = _decrease(vertices, trial.P)
    return _certificate(vertices, radii, "CLARABEL", margin, start, 0, trial.status, P=trial.P, decay_rate=rho,
                        min_eig_P=trial.min_eig, max_eig_decrease=decrease,
                        max_eig_decrease_at_rate=trial.max_decrease)


class Triangles:
    """Clarabel's scaled upper triangle of symmetric k x k matrices: ``of`` takes a stack to the
    cone's vector (the upper triangle column by column, off-diagonal entries times √2);
    ``basis`` is the symmetric matrix of each variable of a k x k symmetric unknown (its upper
    triangle row by row), ``matrix`` the unknown from its variables' values."""

    def __init__(self, k: int) -> None:
        self.k = k
        self.rows, self.cols = np.triu_indices(k)  # row-major upper triangle: the unknown's variables
        self.size = self.rows.size
        basis = np.zeros((self.size, k, k))  # E_i: the symmetric matrix of variable i
        basis[np.arange(self.size), self.rows, self.cols] = 1.0
        basis[np.arange(self.size), self.cols, self.rows] = 1.0
        self.basis = basis

    @staticmethod
    def of(matrices: np.ndarray) -> np.ndarray:
        """Scaled upper triangles (Clarabel's order) of a stack (n, s, s) -> (n_tri, n)."""
        matrices = np.asarray(matrices)
        rows, cols = np.triu_indices(matrices.shape[-1])
        order = np.lexsort((rows, cols))  # (i, j), i <= j, ordered by j
        r, c = rows[order], cols[order]
        return (matrices[:, r, c] * np.where(r == c, 1.0, math.sqrt(2.0))).T

    def matrix(self, values: np.ndarray) -> np.ndarray:
        out = np.zeros((self.k, self.k))
        out[self.rows, self.cols] = values
        out[self.cols, self.rows] = values
        return out


def clarabel_solutions(n_var: int, q: np.ndarray, A, b: np.ndarray, cones: list):
    """Clarabel's solutions of ``min qᵀz, b - A z in cones`` (no quadratic term) under each of
    :data:`_CLARABEL_ATTEMPTS` in turn, at the certificates' tolerances (a generator: the caller
    stops at the first it takes)."""
    import clarabel
    from scipy import sparse

    for options in _CLARABEL_ATTEMPTS:
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        for key, value in {**options, **_CERTIFICATE_TOLERANCES, **_CLARABEL_METHOD}.items():
            setattr(settings, key, value)
        yield clarabel.DefaultSolver(sparse.csc_matrix((n_var, n_var)), q, A, b, cones, settings).solve()


class _ClarabelFamily:
    """The SDP of the module docstring for ``clarabel.DefaultSolver`` (``stability_certificate``)."""

    def __init__(self, vertices: tuple[np.ndarray, ...]) -> None:
        self.size = vertices[0].shape[0]
        self.triangles = Triangles(self.size)
        basis = self.triangles.basis
        # what the constraint matrix is made of, the same at every rate (a bisection re-solves it)
        self.identity_tri = Triangles.of(np.eye(self.size)[None])[:, 0]
        self.P_tri = Triangles.of(basis)  # linear map vars -> tri(P)
        self.image_tris = [Triangles.of(A.T @ basis @ A) for A in vertices]  # tri(A^T E_k A)

    def solve(self, rho: float, solver: str) -> tuple[str, float, np.ndarray | None]:
        import clarabel
        from scipy import sparse

        n_p = self.triangles.size
        identity_tri, P_tri = self.identity_tri, self.P_tri
        blocks_A, blocks_b = [], []
        # s = b - A z in the cone; z = (P's variables, t)
        blocks_A.append(np.hstack([P_tri, np.zeros((n_p, 1))]))  # I - P
        blocks_b.append(identity_tri)
        blocks_A.append(np.hstack([-P_tri, identity_tri[:, None]]))  # P - t I
        blocks_b.append(np.zeros(n_p))
        for image_tri in self.image_tris:  # rho² P - Aᵀ P A - t I
            blocks_A.append(np.hstack([-(rho * rho * P_tri - image_tri), identity_tri[:, None]]))
            blocks_b.append(np.zeros(n_p))
        A = sparse.csc_matrix(np.vstack(blocks_A))
        b = np.concatenate(blocks_b)
        q = np.zeros(n_p + 1)
        q[-1] = -1.0  # maximise t
        cones = [clarabel.PSDTriangleConeT(self.size)] * len(blocks_A)
        status, slack, P = "not_solved", math.nan, None
        for solution in clarabel_solutions(n_p + 1, q, A, b, cones):
            status = str(solution.status)
            if solution.status == clarabel.SolverStatus.Solved:
                z = np.array(solution.x)
                return _SOLVER_OK, float(z[-1]), self.triangles.matrix(z[:n_p])
        return status, slack, P


@dataclass(frozen=True, slots=True, eq=False)
class _Trial:
    """One SDP solve at a trial rate, after re-verification."""

    rho: float
    accepted: bool
    status: str
    P: np.ndarray | None  # caller's coordinates, largest eigenvalue 1
    min_eig: float
    max_decrease: float
    note: str


class _LmiFamily:
    """The SDP of the module docstring, built once with rho^2 as a cvxpy Parameter."""

    def __init__(self, vertices: tuple[np.ndarray, ...]) -> None:
        import cvxpy as cp

        size = vertices[0].shape[0]
        identity = np.eye(size)
        self.rho_squared = cp.Parameter(nonneg=True, value=1.0)
        self.P = cp.Variable((size, size), symmetric=True)
        self.slack = cp.Variable()
        constraints = [self.P << identity, self.P >> self.slack * identity]
        for matrix in vertices:
            lhs = matrix.T @ self.P @ matrix - self.rho_squared * self.P + self.slack * identity
            constraints.append(0.5 * (lhs + lhs.T) << 0)
        self.problem = cp.Problem(cp.Maximize(self.slack), constraints)

    def solve(self, rho: float, solver: str) -> tuple[str, float, np.ndarray | None]:
        """Solve at rate ``rho``; return (status, slack t, P or None)."""
        import cvxpy as cp

        self.rho_squared.value = rho * rho
        attempts = tuple({**a, **_CLARABEL_METHOD} for a in _CLARABEL_ATTEMPTS) if solver == cp.CLARABEL else ({},)
        for settings in attempts:
            with warnings.catch_warnings():
                # The status carries the same news as cvxpy's "may be inaccurate" warning.
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=solver, verbose=False, **settings)
            if self.problem.status == _SOLVER_OK:
                break
        slack = math.nan if self.slack.value is None else float(self.slack.value)
        value = self.P.value
        return (
            str(self.problem.status),
            slack,
            None if value is None else np.array(value, dtype=float),
        )


def _attempt(
    family: _LmiFamily,
    vertices: tuple[np.ndarray, ...],
    rho: float,
    margin: float,
    solver: str,
) -> _Trial:
    """Solve at ``rho``; accept only an "optimal" answer whose P passes the numpy re-check."""
    status, slack, solver_P = family.solve(rho, solver)
    if status != _SOLVER_OK or solver_P is None:
        return _Trial(rho, False, status, None, math.nan, math.nan,
                      f"solver status {status!r} is not {_SOLVER_OK!r}")
    if not np.all(np.isfinite(solver_P)):
        return _Trial(rho, False, status, None, math.nan, math.nan,
                      "re-verification failed: the solver returned a non-finite P")
    P = _sym(solver_P)
    top = float(np.max(np.linalg.eigvalsh(P)))
    if not top > 0.0:
        return _Trial(rho, False, status, None, math.nan, math.nan,
                      f"re-verification failed: P has no positive eigenvalue (largest {top:.3g})")
    P = P / top
    min_eig = float(np.min(np.linalg.eigvalsh(P)))
    decreases = [
        float(np.max(np.linalg.eigvalsh(_sym(matrix.T @ P @ matrix - rho * rho * P))))
        for matrix in vertices
    ]
    max_decrease = max(decreases)
    if min_eig > margin and max_decrease < -margin:
        return _Trial(rho, True, status, P, min_eig, max_decrease, "")
    if not slack > 0.0:
        note = (f"the LMI has no strictly feasible point at this rate (best slack "
                f"t = {slack:.3g} <= 0)")
    elif not min_eig > margin:
        note = (f"re-verification failed: min eig P = {min_eig:.3g} is not > margin {margin:g} "
                "(P is too ill-conditioned; states in very different units make this likely, "
                "so rescale them)")
    else:
        index = int(np.argmax(decreases))
        note = (f"re-verification failed at vertex_matrices[{index}]: max eig of "
                f"A^T P A - rho^2 P = {max_decrease:.3g} is not < -margin {-margin:g}")
    return _Trial(rho, False, status, P, min_eig, max_decrease, note)


def _certificate(
    vertices: tuple[np.ndarray, ...],
    radii: tuple[float, ...],
    solver: str,
    margin: float,
    start: float,
    steps: int,
    status: str,
    *,
    P: np.ndarray | None = None,
    decay_rate: float = math.nan,
    min_eig_P: float = math.nan,
    max_eig_decrease: float = math.nan,
    max_eig_decrease_at_rate: float = math.nan,
    reason: str = "",
) -> LyapunovCertificate:
    """Assemble the result with read-only arrays."""
    if P is not None:
        P = P.copy()
        P.setflags(write=False)
    return LyapunovCertificate(
        feasible=P is not None,
        P=P,
        decay_rate=float(decay_rate),
        vertex_matrices=vertices,
        solver=solver,
        status=status,
        solve_time=time.perf_counter() - start,
        bisection_steps=steps,
        min_eig_P=float(min_eig_P),
        max_eig_decrease=float(max_eig_decrease),
        max_eig_decrease_at_rate=float(max_eig_decrease_at_rate),
        spectral_radii=radii,
        margin=float(margin),
        reason=reason,
    )


def _validated_vertices(vertex_matrices: object) -> tuple[np.ndarray, ...]:
    """Read-only float copies; SpecError naming the argument or the offending vertex."""
    name = "vertex_matrices"
    allowed = "a non-empty sequence of real, finite, square (n, n) arrays of one size"
    if isinstance(vertex_matrices, np.ndarray) and vertex_matrices.ndim != 3:
        raise SpecError(name, f"array of shape {vertex_matrices.shape}", allowed,
                        hint="wrap a single matrix in a list")
    try:
        items = list(vertex_matrices)  # type: ignore[call-overload]
    except TypeError:
        raise SpecError(name, vertex_matrices, allowed) from None
    if not items:
        raise SpecError(name, items, allowed, hint="pass at least one vertex matrix")
    vertices = []
    for index, item in enumerate(items):
        field = f"{name}[{index}]"
        try:
            matrix = np.array(item)
        except (TypeError, ValueError):
            raise SpecError(field, item, allowed) from None
        if matrix.dtype == object or not (
            np.issubdtype(matrix.dtype, np.floating) or np.issubdtype(matrix.dtype, np.integer)
        ):
            raise SpecError(field, f"array of dtype {matrix.dtype}", "a real numeric array")
        if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1] or matrix.shape[0] == 0:
            raise SpecError(field, f"array of shape {matrix.shape}",
                            "a square (n, n) array, n >= 1")
        if vertices and matrix.shape != vertices[0].shape:
            raise SpecError(field, f"array of shape {matrix.shape}",
                            f"the shape of vertex_matrices[0], {vertices[0].shape}")
        matrix = matrix.astype(float)
        if not np.all(np.isfinite(matrix)):
            raise SpecError(field, "an array containing nan or inf", "finite entries only")
        matrix.setflags(write=False)
        vertices.append(matrix)
    return tuple(vertices)


def _require_in_open_interval(name: str, value: object, low: float, high: float) -> None:
    """SpecError unless ``value`` is a real number strictly between ``low`` and ``high``."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.floating, np.integer))
        or not low < float(value) < high
    ):
        raise SpecError(name, value, f"a number in ({low:g}, {high:g})")


def _radii(vertices: tuple[np.ndarray, ...]) -> tuple[float, ...]:
    """Spectral radius of each vertex (their maximum is a lower bound on any certificate's rate)."""
    return tuple(float(np.max(np.abs(np.linalg.eigvals(matrix)))) for matrix in vertices)


def _decrease(vertices: tuple[np.ndarray, ...], P: np.ndarray) -> float:
    """``max_i lambda_max(A_iᵀ P A_i - P)``: the certificate's decrease per sample at rate 1."""
    return max(float(np.max(np.linalg.eigvalsh(_sym(m.T @ P @ m - P)))) for m in vertices)


def _sym(matrix: np.ndarray) -> np.ndarray:
    return 0.5 * (matrix + matrix.T)


def _json_float(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
