"""The sampled closed loop linearised in contact, taken from the simulation graph itself.

In contact, below saturation and with the latch closed, :func:`design.model.loop.closed_loop_step`
is affine in its state, so its Jacobian with respect to the state is the exact one-sample
transition matrix of the real loop (plant + RK4 substeps, inner PID, admittance, ZOH,
optional delay and force filter). No second model is written: the matrices come from
``ca.jacobian`` of the same graph the simulator rolls, built once per loop structure in
:mod:`fuzzimp.design.model.linearisation`, which also holds the states kept
(:data:`LINEAR_STATES`: the contact latch is dropped, it is constant once closed).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from fuzzimp.design.model.loop import (
    CONTROLLER_REFERENCE_NAMES,
    CONTROLLER_STATES,
    FIXED_DAMPING,
    LoopStructure,
    MEASUREMENTS,
    MEASUREMENT_NAMES,
    PARAMETERS,
    PARAMETER_NAMES,
    REFERENCE_NAMES,
    STATES,
    controller_step,
    force_filter_coefficients,
    loop_parameters,
    loop_structure,
    plant_step,
    rk4_substep,
    sampled_controller,
    spec_state_names,
)
from fuzzimp.design.model.linearisation import LINEAR_STATES, linear_indices, linear_states, linearisation_view
from fuzzimp.design.requirements import factor_parameters, scaled_plant, stiffness_grid
from fuzzimp.design.spec import Spec

__all__ = [
    "LINEAR_STATES",
    "linear_states",
    "transition_matrices",
    "transition_matrix",
    "stiffness_cell",
    "RECIPROCAL_FACTORS",
    "box_cell",
    "lifted_cell",
    "LIFTED_STATES",
    "PLANT_STATE_COUNT",
    "box_point",
    "box_column",
    "box_value",
    "spectral_radii",
    "loop_radii",
    "stiffness_margin",
    "first_unstable_stiffness",
    "MARGIN_SCAN_POINTS",
    "command_delay_split",
    "command_delay_matrices",
    "delay_tolerance",
    "operating_point",
    "STIFFNESS_SEARCH_LIMIT",
    "minimal_coordinates",
    "INNER_LOOP_CASES",
    "InnerMargins",
    "inner_loop",
    "inner_loop_realisation",
    "inner_margins",
]

STIFFNESS_SEARCH_LIMIT = 100.0  # k_e,max search stops at this multiple of the range's upper end


def _transition_function(structure: LoopStructure) -> ca.Function:
    """``(x, r, p, q) -> A`` over the whole state (the callers keep ``LINEAR_INDICES``)."""
    return linearisation_view(structure, ("A",), name="transition")


def operating_point(spec: Spec, env_stiffness: float) -> tuple[np.ndarray, np.ndarray]:
    """A state and reference inside the contact region with every branch at its linear side.

    Pressing at T_d (or, with T_d = 0, at a small positive torque) with zero tracking error,
    so contact is active, the command is unsaturated and the latch is closed.
    """
    torque = max(spec.scenario.desired_torque, 2.0 * spec.controller.contact_threshold, 1e-6)
    theta = spec.environment.position + torque / env_stiffness
    names = spec_state_names(spec)
    x = np.zeros(len(names))
    x[STATES["position"]] = theta
    x[STATES["engaged"]] = 1.0
    x[STATES["filtered_torque"]] = torque
    x[[k for k, name in enumerate(names) if name.startswith("force_delay_")]] = torque  # the readings it had
    if "force_filter_state" in names:  # the second-order filter at rest on the torque (its states at unit gain)
        b0, _, a2 = force_filter_coefficients(spec)
        x[STATES["filtered_torque"]] = (1.0 - b0) * torque
        x[names.index("force_filter_state")] = (b0 - a2) * torque
    r = np.array([theta, 0.0, spec.environment.position, torque])
    return x, r


def transition_matrices(spec: Spec, env_stiffness: Sequence[float], damping: Sequence[float] | None = None,
                        *, structure: LoopStructure | None = None, parameters: np.ndarray | None = None) -> np.ndarray:
    """One-sample transition matrices A(K_e, B), shape (n_points, n, n).

    ``damping`` (same length as ``env_stiffness``) freezes the admittance damping at each point;
    default: the spec's B_t. ``parameters`` (n_parameters, n_points), if given, are the loop
    parameter columns of the points (a plant of the tolerance box, say) in place of the spec's;
    their stiffness and damping entries are set from ``env_stiffness`` and ``damping``.

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> A = transition_matrices(Spec(), [1.0, 100.0])
    >>> A.shape  # two stiffnesses, the loop's states but the latch
    (2, 12, 12)
    """
    stiffness = np.asarray(env_stiffness, float)
    damp = np.full(stiffness.shape, spec.impedance.damping) if damping is None else np.asarray(damping, float)
    if structure is None:
        structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=float(stiffness.max()))
    n = stiffness.size
    keep = linear_indices(structure)
    if n == 0:
        return np.empty((0, keep.size, keep.size))
    p = np.repeat(loop_parameters(spec)[:, None], n, axis=1) if parameters is None else \
        np.array(parameters, float).reshape(len(PARAMETER_NAMES), n)
    p[PARAMETERS["env_stiffness"]], p[PARAMETERS["impedance_damping"]] = stiffness, damp
    points = [operating_point(spec, float(k)) for k in stiffness]
    x = np.stack([point[0] for point in points], axis=1)
    r = np.stack([point[1] for point in points], axis=1)
    jac = _mapped_jacobian(structure, n)  # one call for all the points (each column as transition_matrix's)
    full = np.array(jac(x, r, p, np.zeros((jac.size1_in(3), n))))  # (m, m n): the matrices side by side
    m = full.shape[0]
    return full.reshape(m, n, m).transpose(1, 0, 2)[:, keep][:, :, keep]


@functools.lru_cache(maxsize=64)
def _mapped_jacobian(structure: LoopStructure, n: int) -> ca.Function:
    return _transition_function(structure).map(n)


def transition_matrix(spec: Spec, structure: LoopStructure, env_stiffness: float, parameters):
    """A(K_e, p) at one stiffness (the latch dropped), for a parameter column of numbers (a DM)
    or of CasADi expressions (an MX: the design NLP's exact-stability rows): the same graph and
    operating point either way."""
    jac = _transition_function(structure)
    x, r = operating_point(spec, env_stiffness)
    A = jac(x, r, parameters, np.zeros(jac.size1_in(3)))
    keep = linear_indices(structure).tolist()
    return A[keep, keep]


def stiffness_cell(spec: Spec, structure: LoopStructure, parameters: np.ndarray, low: float,
                   high: float) -> np.ndarray:
    """A(K_e) of :func:`transition_matrix` on ``[low, high]`` as the exact polynomial it is there.

    Returns ``C`` of shape (degree + 1, n, n) with ``A(c + h σ) = Σ_j C[j] σ^j`` for every σ in
    [-1, 1] (c, h the interval's centre and half-width): the step graph's Jacobian evaluated on
    polynomials (:mod:`fuzzimp.design.model.polynomial`) at the centre's operating point, every
    other parameter at its value in ``parameters``. K_e enters the loop through the contact torque
    K_e (θ − θ_e), which the plant integrates (one RK4 substep raises the power by two) and the
    sensor measures.

    Raises
    ------
    NotPolynomial
        If A is not one polynomial on the interval: a branch of the graph (contact, saturation)
        switches inside it, or K_e reaches a tanh or a cosine (Coulomb friction, cosine gravity).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> from fuzzimp.design.model.loop import loop_structure
    >>> spec = Spec()
    >>> C = stiffness_cell(spec, loop_structure(spec), loop_parameters(spec), 8.0, 12.0)
    >>> C.shape[0] - 1  # one RK4 substep: K_e and K_e² terms
    2
    >>> A = transition_matrices(spec, [11.0])[0]  # σ = 0.5
    >>> bool(np.allclose(C[0] + 0.5 * C[1] + 0.25 * C[2], A, rtol=0, atol=1e-12 * abs(A).max()))
    True
    """
    return box_cell(spec, structure, parameters, low, high, ())  # no plant factor: K_e alone


# [uncertainty] factors whose parameters the step graph only divides by (J and L): the factor's box
# is then the box of the parameter's reciprocal, and A is polynomial in that
RECIPROCAL_FACTORS = frozenset({"inertia", "inductance"})


def box_cell(spec: Spec, structure: LoopStructure, parameters: np.ndarray, low: float, high: float,
             factors: Sequence[tuple[str, float, float]]) -> np.ndarray:
    """A over a stiffness interval × a box of plant factors, as the exact polynomial it is there.

    ``factors`` lists ``(field, lo, hi)``: the ``[uncertainty]`` field whose loop parameters
    (:func:`~fuzzimp.design.requirements.factor_parameters`) are the nominal ones in ``parameters`` times a factor in [lo, hi].
    Returns ``C`` of shape (d_0 + 1, d_1 + 1, ..., n, n): ``A = Σ C[j_0, j_1, ...] σ_0^j_0 σ_1^j_1 …``
    with ``K_e = c + h σ_0`` as in :func:`stiffness_cell` and, for factor i, σ_i in [-1, 1] running
    over its interval: linearly for a parameter the graph multiplies (b, K_T, R), and through its
    reciprocal for one it only divides by (J, L: ``1/(J f)`` is linear in σ_i from
    ``1/(J hi)`` at σ_i = -1 to ``1/(J lo)`` at +1, so σ_i = +1 is the *lightest* inertia).
    :func:`box_point` gives the factors of a point σ.

    Raises
    ------
    NotPolynomial
        As :func:`stiffness_cell`, or if a reciprocal parameter is used other than as a divisor.

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> from fuzzimp.design.model.loop import loop_structure
    >>> spec = Spec()
    >>> C = box_cell(spec, loop_structure(spec), loop_parameters(spec), 8.0, 12.0, [("inertia", 0.9, 1.1)])
    >>> C.ndim - 2, C.shape[0] - 1  # two variables; degree 2 in K_e
    (2, 2)
    >>> sigma = (0.5, -1.0)  # K_e = 11, J x 1.1
    >>> k, f = 11.0, box_point(sigma, [("inertia", 0.9, 1.1)])
    >>> p = loop_parameters(spec); p[PARAMETERS["motor_inertia"]] *= f["inertia"]
    >>> p[PARAMETERS["env_stiffness"]] = k
    >>> A = transition_matrix(spec, loop_structure(spec), k, p).full()
    >>> bool(np.allclose(box_value(C, sigma), A, rtol=0, atol=1e-12 * abs(A).max()))
    True
    """
    from fuzzimp.design.model.polynomial import polynomial_tensor

    jac = _transition_function(structure)
    x, r, p, substitutions = _cell_inputs(spec, parameters, low, high, factors, 2)
    (C,) = polynomial_tensor(jac, [x, r, p, np.zeros(jac.size1_in(3))], substitutions, 1 + len(factors))
    keep = linear_indices(structure)
    return C[..., keep, :][..., keep]


def _cell_inputs(spec: Spec, parameters: np.ndarray, low: float, high: float,
                 factors: Sequence[tuple[str, float, float]], index: int):
    """The centre's operating point (x, r), the parameter column at the centre and the
    substitutions making K_e and the factors' parameters (input ``index`` of the graph) the
    polynomials of :func:`box_cell`'s coordinates."""
    from fuzzimp.design.model.polynomial import Reciprocal

    m = 1 + len(factors)
    centre, half = 0.5 * (low + high), 0.5 * (high - low)
    x, r = operating_point(spec, centre)
    p = np.asarray(parameters, float).copy()
    p[PARAMETERS["env_stiffness"]] = centre

    def linear(axis: int, c: float, h: float) -> np.ndarray:
        out = np.zeros([2 if i == axis else 1 for i in range(m)])
        out[(0,) * m] = c
        out[tuple(1 if i == axis else 0 for i in range(m))] = h
        return out

    substitutions: dict = {(index, PARAMETERS["env_stiffness"]): linear(0, centre, half)}
    for axis, (name, lo, hi) in enumerate(factors, start=1):
        reciprocal = name in RECIPROCAL_FACTORS
        for parameter in factor_parameters(name):
            nominal = float(p[PARAMETERS[parameter]])
            key = (index, PARAMETERS[parameter])
            if reciprocal:
                a, b = 1.0 / (nominal * hi), 1.0 / (nominal * lo)
                substitutions[key] = Reciprocal(linear(axis, 0.5 * (a + b), 0.5 * (b - a)))
            else:
                substitutions[key] = linear(axis, nominal * 0.5 * (lo + hi), nominal * 0.5 * (hi - lo))
    return x, r, p, substitutions


# the substeps' state w of lifted_cell: the plant's states, the command they hold, the controller's memory
PLANT_STATE_COUNT = 3
LIFTED_STATES = (*LINEAR_STATES[:PLANT_STATE_COUNT], "held_command", *LINEAR_STATES[PLANT_STATE_COUNT:])


@functools.lru_cache(maxsize=16)
def _lifted_functions(structure: LoopStructure) -> tuple[ca.Function, ca.Function]:
    """The Jacobians of the sample's two stages (:func:`lifted_cell`)."""
    x = ca.SX.sym("x", len(structure.state_names))
    r = ca.SX.sym("r", len(REFERENCE_NAMES))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    q = ca.SX.sym("q", structure.damping_law.n_parameters)
    _, (c_next, applied, _) = sampled_controller(structure, x, r, p, q)
    w = ca.vertcat(x[:PLANT_STATE_COUNT], applied, c_next)
    stage = ca.Function("controller_stage", [x, r, p, q], [ca.jacobian(w, x)], ["x", "r", "p", "q"], ["G"])
    xp, u = ca.SX.sym("xp", PLANT_STATE_COUNT), ca.SX.sym("u")
    surface = ca.SX.sym("surface")
    pp = ca.SX.sym("pp", len(PARAMETER_NAMES))
    after = rk4_substep(structure)(xp, u, surface, pp)
    v = ca.vertcat(xp, u)
    substep = ca.Function("substep", [xp, u, surface, pp], [ca.jacobian(ca.vertcat(after, u), v)],
                          ["x", "u", "surface", "p"], ["S"])
    return stage, substep


def lifted_cell(spec: Spec, structure: LoopStructure, parameters: np.ndarray, low: float, high: float,
                factors: Sequence[tuple[str, float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """The sample's two stages over a cell, as exact polynomials (coordinates of :func:`box_cell`).

    ``A = E S^n G`` with n the structure's RK4 substeps: ``G`` (shape (…, 13, 12) over
    :data:`LIFTED_STATES` x :data:`LINEAR_STATES`) is the controller's sample, which copies the
    plant's states, computes the command the substeps hold and the controller's next memory;
    ``S`` (shape (…, 4, 4)) is one RK4 substep of the plant with the command held, over (the
    plant's states, the command); the substep is the identity on the memory, and ``E`` drops the
    command. Each is of low degree where A is of degree 4n in every plant factor. Both are
    evaluated at the centre's operating point (the substep's Jacobian is the same at every state
    of its branches, which the caller checks by comparing the product with the loop's own A).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> from fuzzimp.design.model.loop import loop_structure
    >>> spec = Spec()
    >>> s = loop_structure(spec)
    >>> G, S = lifted_cell(spec, s, loop_parameters(spec), 8.0, 12.0, [("inertia", 0.9, 1.1)])
    >>> G.shape[-2:], S.shape[-2:], S.shape[1] - 1  # one substep: degree 4 in 1/J
    ((13, 12), (4, 4), 4)
    >>> from fuzzimp.certificate import polynomial_values
    >>> g, st = polynomial_values(G, [(0.5, -1.0)])[0], polynomial_values(S, [(0.5, -1.0)])[0]
    >>> big = np.eye(13); big[:4, :4] = st
    >>> product = np.delete(np.linalg.matrix_power(big, s.substeps) @ g, 3, axis=0)
    >>> bool(np.allclose(product, box_value(box_cell(spec, s, loop_parameters(spec), 8.0, 12.0,
    ...                                              [("inertia", 0.9, 1.1)]), (0.5, -1.0)), rtol=0, atol=1e-9))
    True
    """
    from fuzzimp.design.model.polynomial import polynomial_tensor

    stage, substep = _lifted_functions(structure)
    x, r, p, substitutions = _cell_inputs(spec, parameters, low, high, factors, 2)
    m = 1 + len(factors)
    (G,) = polynomial_tensor(stage, [x, r, p, np.zeros(stage.size1_in(3))], substitutions, m)
    moved = {(3, entry): value for (_, entry), value in substitutions.items()}
    (S,) = polynomial_tensor(substep, [x[:PLANT_STATE_COUNT], 0.0, r[2], p], moved, m)
    # rows: the plant's states and the command, then the memory's kept states (each one further down in w)
    keep = linear_indices(structure)
    rows = np.concatenate([np.arange(PLANT_STATE_COUNT + 1), 1 + keep[PLANT_STATE_COUNT:]])
    return G[..., rows, :][..., keep], S


def box_point(sigma: Sequence[float], factors: Sequence[tuple[str, float, float]]) -> dict[str, float]:
    """The plant factors at ``sigma`` (its entries 1, 2, … as in :func:`box_cell`; entry 0 is K_e's)."""
    out = {}
    for s, (name, lo, hi) in zip(sigma[1:], factors):
        if name in RECIPROCAL_FACTORS:
            a, b = 1.0 / hi, 1.0 / lo
            out[name] = 1.0 / (0.5 * (a + b) + 0.5 * (b - a) * float(s))
        else:
            out[name] = 0.5 * (lo + hi) + 0.5 * (hi - lo) * float(s)
    return out


def box_column(parameters: np.ndarray, sigma: Sequence[float], factors: Sequence[tuple[str, float, float]],
               env_stiffness: float) -> np.ndarray:
    """The loop parameter column at the point ``sigma`` of a :func:`box_cell` box (stiffness
    ``env_stiffness``, the plant parameters of ``parameters`` times the point's factors)."""
    p = np.asarray(parameters, float).copy()
    p[PARAMETERS["env_stiffness"]] = env_stiffness
    return scaled_plant(p, box_point(sigma, factors).items())


def box_value(coefficients: np.ndarray, sigma: Sequence[float]) -> np.ndarray:
    """``Σ C[j] σ^j`` of a :func:`box_cell` polynomial at the point ``sigma``."""
    C = np.asarray(coefficients, float)
    for axis in range(len(sigma) - 1, -1, -1):  # Horner along the last variable's axis first
        C = _horner_last(C, axis, float(sigma[axis]))
    return C


def _horner_last(C: np.ndarray, axis: int, s: float) -> np.ndarray:
    out = np.zeros(C.shape[:axis] + C.shape[axis + 1:])
    for j in range(C.shape[axis] - 1, -1, -1):
        out = out * s + np.take(C, j, axis=axis)
    return out


def loop_radii(spec: Spec, env_stiffness: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """ρ(A) at each stiffness, the largest over the law's damping extremes, and the matrices.

    Returns ``(radii (n,), [A(K_e, B) (n, m, m) for each damping of
    :func:`~fuzzimp.design.requirements.damping_extremes`])``.
    """
    from fuzzimp.design.requirements import damping_extremes

    grid = np.asarray(env_stiffness, float)
    matrices = [transition_matrices(spec, grid, np.full(grid.size, b)) for b in damping_extremes(spec)]
    return np.max([spectral_radii(m) for m in matrices], axis=0), matrices


def spectral_radii(matrices: np.ndarray) -> np.ndarray:
    """ρ(A) of each matrix, shape (n_points,).

    Examples
    --------
    >>> import numpy as np
    >>> spectral_radii(np.array([[[0.5, 1.0], [0.0, 0.9]], [[0.0, -1.0], [1.0, 0.0]]]))
    array([0.9, 1. ])
    """
    stack = np.asarray(matrices, dtype=float)  # one LAPACK call per matrix either way: the same bits as one
    return np.max(np.abs(np.linalg.eigvals(stack)), axis=-1)  # by one, without a Python loop (2x on 5,000)


def command_delay_split(spec: Spec, env_stiffness: Sequence[float],
                        damping: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The loop broken where its command enters the delay line: ``x' = A_o x + b u`` with ``u`` the
    command the plant gets, and the command the PID computes ``k x``, at each stiffness.

    Read off the transition matrices of the loop with one sample of command delay (the spec's
    force-sensor delay kept): there the applied command is the state ``previous_command``, whose
    column is ``b`` and whose row is ``k`` (the PID does not read it). Exact, as the loop's own A is:
    :func:`command_delay_matrices` closes the loop through any delay from it.

    Returns ``(A_o (n, m, m), b (n, m), k (n, m))`` over :func:`linear_states` but
    ``previous_command``.
    """
    one = dataclasses.replace(spec, controller=dataclasses.replace(spec.controller, delay_samples=1))
    A = transition_matrices(one, env_stiffness, damping)
    names = [n for n in spec_state_names(one) if n != "engaged"]
    j = names.index("previous_command")
    if np.any(A[:, j, j] != 0.0):
        raise RuntimeError("the PID's command reads the delay line's own state: the loop cannot be broken there")
    rest = [i for i in range(len(names)) if i != j]
    return A[:, rest][:, :, rest], A[:, rest, j], A[:, j, rest]


def command_delay_matrices(split: tuple[np.ndarray, np.ndarray, np.ndarray], delay: int) -> np.ndarray:
    """The transition matrices of the loop of :func:`command_delay_split` closed through ``delay``
    samples of command delay: states the loop's, then the commands of 1 … ``delay`` samples ago
    (``previous_command``, ``command_delay_2``, …), shape (n, m + delay, m + delay); for 0 the
    loop ``A_o + b k`` itself.

    Examples
    --------
    >>> from fuzzimp.specs import load_spec
    >>> spec = load_spec(None, ["controller.delay_samples=2"])
    >>> built = command_delay_matrices(command_delay_split(spec, [100.0]), 2)[0]
    >>> own = transition_matrices(spec, [100.0])[0]  # the loop graph with its two-sample delay line
    >>> bool(np.allclose(np.sort_complex(np.linalg.eigvals(built)), np.sort_complex(np.linalg.eigvals(own)),
    ...                  rtol=0, atol=1e-9))
    True
    """
    A, b, k = split
    n, m = b.shape
    if delay == 0:
        return A + b[:, :, None] * k[:, None, :]
    out = np.zeros((n, m + delay, m + delay))
    out[:, :m, :m] = A
    out[:, :m, m + delay - 1] = b  # the plant gets the oldest command
    out[:, m, :m] = k  # the newest is the PID's
    for i in range(1, delay):
        out[:, m + i, m + i - 1] = 1.0  # each sample the line moves on
    return out


def delay_tolerance(spec: Spec, env_stiffness: Sequence[float], dampings: Sequence[float],
                    top: int) -> tuple[int, dict | None]:
    """The largest command delay d (samples, at most ``top``) such that the loop is stable, ρ(A) < 1,
    at every stiffness and fixed damping given with every delay from 0 to d; and the first
    instability: ``{"delay", "env_stiffness", "damping", "spectral_radius"}``, or None when every
    delay up to ``top`` is stable there. -1 if the loop is unstable without delay. Sampled, at
    those points with the spec's plant: a witness when it finds an instability, no proof when it
    does not."""
    grid = np.asarray(env_stiffness, float)
    splits = [(float(b), command_delay_split(spec, grid, np.full(grid.size, b))) for b in dampings]
    for d in range(top + 1):
        for b, split in splits:
            radii = spectral_radii(command_delay_matrices(split, d))
            if np.any(radii >= 1.0):
                i = int(np.argmax(radii))
                return d - 1, {"delay": d, "env_stiffness": float(grid[i]), "damping": b,
                               "spectral_radius": float(radii[i])}
    return top, None


MARGIN_SCAN_POINTS = 2000  # log-spaced stiffnesses a scan for the first unstable K_e evaluates (then bisects)


def first_unstable_stiffness(spec: Spec, start: float, stop: float, dampings: Sequence[float], *,
                             spectral_limit: float = 1.0, rel_tol: float = 1e-9,
                             points: int = MARGIN_SCAN_POINTS) -> tuple[float, float] | None:
    """The first K_e in [start, stop] where ρ(A) >= ``spectral_limit`` at any of ``dampings`` (each
    fixed), bracketed: ``(k_ok, k_bad)`` with k_bad / k_ok <= 1 + ``rel_tol`` (k_ok = k_bad = start
    if ``start`` itself is unstable), or None where a scan of ``points`` log-spaced stiffnesses finds
    none. Sampled, not proved: an unstable window narrower than the scan's spacing can be missed
    (the range certificate is the proof, :func:`fuzzimp.verify.checks.check_stiffness_margin`).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> first_unstable_stiffness(Spec(), 100.0, 10_000.0, [0.1]) is None  # the seed's loop
    True
    """
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=stop)

    def unstable(k: np.ndarray) -> np.ndarray:
        radii = [spectral_radii(transition_matrices(spec, k, np.full(k.size, b), structure=structure))
                 for b in dampings]
        return np.max(radii, axis=0) >= spectral_limit

    grid = np.geomspace(start, stop, points)
    bad = np.flatnonzero(unstable(grid))
    if bad.size == 0:
        return None
    i = int(bad[0])
    if i == 0:
        return float(grid[0]), float(grid[0])
    ok, no = float(grid[i - 1]), float(grid[i])
    while no / ok > 1.0 + rel_tol:
        mid = math.sqrt(ok * no)
        if unstable(np.array([mid]))[0]:
            no = mid
        else:
            ok = mid
    return ok, no


def stiffness_margin(spec: Spec, *, spectral_limit: float = 1.0, damping: float | None = None,
                     rel_tol: float = 1e-3) -> float:
    """Largest K_e [N m/rad] keeping ρ(A) < ``spectral_limit`` from the range's lower end, by a
    dense scan upward (:func:`first_unstable_stiffness`; sampled, not proved).

    Returns 0 if the loop is unstable already at the lower end of the range, and ``inf`` if the
    scan finds no instability below ``STIFFNESS_SEARCH_LIMIT × K_e,max``.

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> stiffness_margin(Spec())  # the seed's loop: no instability up to 100 x the range's end
    inf
    """
    lo_range, hi_range = spec.environment.stiffness_range
    b = spec.impedance.damping if damping is None else damping
    found = first_unstable_stiffness(spec, lo_range, hi_range * STIFFNESS_SEARCH_LIMIT, [b],
                                     spectral_limit=spectral_limit, rel_tol=rel_tol)
    if found is None:
        return math.inf
    k_ok, k_bad = found
    return 0.0 if k_bad <= lo_range else k_ok


def minimal_coordinates(matrices: np.ndarray, tol: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop pure-output states and balance the rest with one diagonal similarity.

    A state whose column is zero in every matrix feeds nothing back (a stored previous value
    that the chosen structure never reads); removing it leaves the other eigenvalues and any
    common Lyapunov function of the rest unchanged. A diagonal similarity T (from
    ``scipy.linalg.matrix_balance`` of the summed magnitudes) keeps spectra and CQLF
    feasibility (P' = Tᵀ P T) but conditions the LMI far better across states in rad, A, V.

    Returns
    -------
    reduced : ndarray (n_points, m, m)
        T⁻¹ A[kept][:, kept] T for every matrix.
    kept : ndarray (m,)
        Indices (into :data:`LINEAR_STATES`) of the states kept.
    scaling : ndarray (m,)
        Diagonal of T.
    """
    from scipy.linalg import matrix_balance

    keep = np.arange(matrices.shape[1])
    while True:
        sub = matrices[:, keep][:, :, keep]
        alive = np.max(np.abs(sub), axis=(0, 1)) > tol
        if alive.all():
            break
        keep = keep[alive]
    sub = matrices[:, keep][:, :, keep]
    _, (scale, _) = matrix_balance(np.sum(np.abs(sub), axis=0), permute=False, separate=True)
    reduced = sub * (1.0 / scale)[None, :, None] * scale[None, None, :]
    return reduced, keep, scale


# ----------------------------------------------------------------------------- the inner loop

INNER_LOOP_CASES = ("free space", "contact K_e,max")
_MEASURED = ("position", "speed")  # the inner loop feeds back the encoder; the force path stays open
BODE_POINTS = 400  # frequencies of the recorded inner-loop response, log-spaced up to Nyquist


@functools.lru_cache(maxsize=16)
def _inner_loop_functions(structure: LoopStructure) -> tuple[ca.Function, ca.Function]:
    """Jacobians of the plant step and of the controller step, for :func:`inner_loop`."""
    plant = plant_step(structure)
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u")
    surface = ca.SX.sym("surface")
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    x_next = plant(x, u, surface, p)
    plant_jac = ca.Function("plant_jacobians", [x, u, surface, p], [ca.jacobian(x_next, x), ca.jacobian(x_next, u)])
    ctrl = controller_step(structure)
    c = ca.SX.sym("c", len(structure.controller_state_names))
    m = ca.SX.sym("m", len(MEASUREMENT_NAMES))
    r = ca.SX.sym("r", len(CONTROLLER_REFERENCE_NAMES))
    pc = ca.SX.sym("p", len(PARAMETER_NAMES))
    q = ca.SX.sym("q", structure.damping_law.n_parameters)
    c_next, command, _ = ctrl(c, m, r, pc, q)
    ctrl_jac = ca.Function("controller_jacobians", [c, m, r, pc, q],
                           [ca.jacobian(c_next, c), ca.jacobian(c_next, m), ca.jacobian(command, c),
                            ca.jacobian(command, m)])
    return plant_jac, ctrl_jac


def inner_loop(spec: Spec, env_stiffness: float):
    """:func:`inner_loop_realisation` as a ``control.StateSpace`` (python-control, for its tools).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> loop = inner_loop(Spec(), 0.0)  # the seed's PID in free space
    >>> loop.nstates, loop.dt
    (6, 0.001)
    """
    import control

    L = inner_loop_realisation(spec, env_stiffness)
    return control.ss(L.A, L.B, L.C, L.D, L.dt)


def inner_loop_realisation(spec: Spec, env_stiffness: float):
    """The inner position loop L(z) = −K(z) P(z), linearised from the graph itself.

    P(z) is :func:`~fuzzimp.design.model.loop.plant_step` (the RK4-integrated plant the
    simulation runs, command held over the sample) from the command to the encoder's position
    and speed, pressing on ``env_stiffness`` (0: free space); K(z) is
    :func:`~fuzzimp.design.model.loop.controller_step` from those measurements to the applied
    command (PID with its filtered derivative, the optional one-sample delay), with the force
    measurement held: the outer admittance loop is open. Both come from ``ca.jacobian`` of the
    graphs the simulation and the generated C run; nothing is re-derived by hand.

    Returns
    -------
    design.model.margins.DiscreteLoop
        Discrete, sample time ``controller.sample_time``; the loop closes with negative feedback.
        Its state is the plant's then the controller's kept states (the series connection
        written out; tests/design/model/test_margins.py holds it to python-control's).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> loop = inner_loop_realisation(Spec(), 0.0)  # the seed's PID in free space
    >>> loop.A.shape, loop.dt
    ((6, 6), 0.001)
    >>> round(inner_margins(Spec()).phase_margin_deg["free space"], 1)
    39.6
    """
    from fuzzimp.design.model.margins import DiscreteLoop

    (A_p, B_p, C_p), (A_k, B_k, C_k, D_c) = _inner_loop_parts(spec, env_stiffness)
    n_p, n_k = A_p.shape[0], A_k.shape[0]
    A = np.block([[A_p, np.zeros((n_p, n_k))], [B_k @ C_p, A_k]])  # the plant's measurements drive K
    B = np.vstack([B_p, np.zeros((n_k, 1))])
    C = -np.hstack([D_c @ C_p, C_k])  # L = -K P: the command K makes, fed back with negative sign
    return DiscreteLoop(A, B, C, np.zeros((1, 1)), spec.controller.sample_time)


def _inner_loop_parts(spec: Spec, env_stiffness: float):
    """((A_p, B_p, C_p), (A_k, B_k, C_k, D_k)): the plant step from the command to the encoder's
    position and speed, and the controller's position path in its kept states
    (:func:`_structural_minimal`), linearised at :func:`inner_loop_realisation`'s operating point."""
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=max(env_stiffness, 0.0))
    plant_jac, ctrl_jac = _inner_loop_functions(structure)
    p = loop_parameters(spec).copy()
    p[PARAMETERS["env_stiffness"]] = env_stiffness
    surface = spec.environment.position
    # In contact: pressing at T_d (the contact branch of eq. 21); in free space: off the surface.
    position = surface + (max(spec.scenario.desired_torque, 1e-6) / env_stiffness if env_stiffness > 0 else -1.0)
    A_p, B_p = (np.array(M, float) for M in plant_jac([position, 0.0, 0.0], 0.0, surface, p))
    c = np.zeros(len(structure.controller_state_names))
    c[CONTROLLER_STATES["engaged"]] = 1.0
    m = np.array([position, 0.0, 0.0])
    r = np.array([position, 0.0, 0.0])
    q = np.zeros(structure.damping_law.n_parameters)
    A_c, B_c, C_c, D_c = (np.array(M, float) for M in ctrl_jac(c, m, r, p, q))
    rows = MEASUREMENTS.indices(_MEASURED)
    B_c, D_c = B_c[:, rows], D_c[:, rows]
    keep = _structural_minimal(A_c, B_c, C_c)
    C_p = np.eye(3)[STATES.indices(_MEASURED)]
    return (A_p, B_p, C_p), (A_c[np.ix_(keep, keep)], B_c[keep], C_c[:, keep], D_c)


def _structural_minimal(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """States reachable from the inputs and seen by the outputs, by the Jacobians' exact zeros.

    The controller memory holds states the position path neither drives nor reads (the
    admittance, driven by the force measurement alone; the latch; stored previous values): they
    do not change the transfer function, but their poles on the unit circle confuse the margin
    search. CasADi's structural zeros are exact, so this is an exact minimal realisation of the
    position-to-command path (no tolerance; python-control's minreal needs slycot).
    """
    n = A.shape[0]
    reach = set(np.flatnonzero(np.any(B != 0, axis=1)))
    seen = set(np.flatnonzero(np.any(C != 0, axis=0)))
    for _ in range(n):
        reach |= {j for j in range(n) for i in reach if A[j, i] != 0}
        seen |= {i for i in range(n) for j in seen if A[j, i] != 0}
    return np.array(sorted(reach & seen), dtype=int)


@dataclass(frozen=True, slots=True)
class InnerMargins:
    """Gain and phase margins of the inner loop in free space and pressing on the range's surfaces.

    ``gain_margin_db`` and ``phase_margin_deg`` map each case of :data:`INNER_LOOP_CASES` to its
    margin (inf: the loop never crosses), plus ``"contact K_e = ..."`` where a stiffness inside
    the range is worse than both; ``bode`` holds those cases' frequency responses; ``contact``
    the margins at every stiffness of the verification's grid (:func:`inner_margins`).
    """

    gain_margin_db: dict[str, float]
    phase_margin_deg: dict[str, float]
    bode: dict[str, dict[str, np.ndarray]]
    contact: dict[str, list[float]] = field(default_factory=dict)

    @property
    def worst_gain(self) -> tuple[str, float]:
        case = min(self.gain_margin_db, key=self.gain_margin_db.get)
        return case, self.gain_margin_db[case]

    @property
    def worst_phase(self) -> tuple[str, float]:
        case = min(self.phase_margin_deg, key=self.phase_margin_deg.get)
        return case, self.phase_margin_deg[case]


def inner_margins(spec: Spec) -> InnerMargins:
    """Gain and phase margins of :func:`inner_loop` (:func:`~fuzzimp.design.model.margins.loop_margins`,
    the realisation evaluated exactly at each crossing; the tests hold it to python-control): free,
    and pressing on every stiffness of the grid every other check reads
    (:func:`~fuzzimp.design.requirements.stiffness_grid` with ``verify.grid_points``; its last point
    is the case ``"contact K_e,max"``). The worst contact margin need not be at either end of the
    range: a direct-drive axis's inner loop resonates with surfaces in between (docs/examples.md)."""
    from fuzzimp.design.model.margins import loop_margins

    grid = stiffness_grid(spec, spec.verify.grid_points)
    h = spec.controller.sample_time
    omega = np.logspace(-2, math.log10(math.pi / h * 0.999), BODE_POINTS)

    def margins(k: float):
        loop = inner_loop_realisation(spec, k)
        gm, phase = loop_margins(loop)
        gm = 20 * math.log10(gm) if np.isfinite(gm) and gm > 0 else math.inf
        return loop, gm, float(phase) if np.isfinite(phase) else math.inf

    def response(loop):
        r = np.asarray(loop(np.exp(1j * omega * h))).reshape(-1)
        return {"frequency": omega, "magnitude_db": 20 * np.log10(np.abs(r)),
                "phase_deg": np.degrees(np.unwrap(np.angle(r)))}

    gm_db, pm, bode = {}, {}, {}
    for label, k in zip(INNER_LOOP_CASES, (0.0, float(grid[-1]))):
        loop, gm_db[label], pm[label] = margins(k)
        bode[label] = response(loop)
    sweep = [margins(float(k)) for k in grid[:-1]]  # the last is K_e,max, done above
    gains = [g for _, g, _ in sweep] + [gm_db["contact K_e,max"]]
    phases = [p for _, _, p in sweep] + [pm["contact K_e,max"]]
    for values, out in ((gains, gm_db), (phases, pm)):
        k = int(np.argmin(values))
        if k < len(sweep) and values[k] < min(out.values()):  # worse inside the range than at its ends
            label = f"contact K_e = {grid[k]:.4g}"
            loop, gm_db[label], pm[label] = sweep[k]
            bode.setdefault(label, response(loop))
    contact = {"env_stiffness": grid.tolist(), "gain_margin_db": gains, "phase_margin_deg": phases}
    return InnerMargins(gm_db, pm, bode, contact)
