"""High-precision quantized (lookup-table) fuzzy controller, eqs. (23)-(30) of the seed.

A table controller replaces on-line inference by a table of the FIS evaluated at the
quantization levels, as on an embedded controller with A/D converters.

Quantization (eqs. 23-25). Each input has a universe ``[c - T_m, c + T_m]`` (its FIS
range) and ``n`` positive levels. The quantization factor is ``K = n / T_m`` (eq. 23) and
the level ``L_1 = <K (x - c) + 0.5>`` (``<.>`` = floor, so ties round half up),
saturated to ``[-n, n]`` (eqs. 24-25). Inputs are first clipped to the universe, as an A/D
converter saturates, so every residual below stays within half a level.

Table (eq. 26). ``B_1* = F(x_{L_1})`` is the FIS at the level's representative point,
precomputed for all ``(2n + 1)^d`` level combinations; ``B_1 = K_B0 B_1*``.

Multi-stage refinement (eqs. 27-30). The residual ``r_1 = K (x - c) - L_1`` (in level
units, within [-0.5, 0.5)) is amplified by the stage gain ``K_1`` and quantized again,
``L_2 = <K_1 r_1 + 0.5>``, and so on: ``r_j = K_{j-1} r_{j-1} - L_j``. Stage ``j >= 2``
reads the same table centred at the origin, ``B_j* = F(x_{L_j}) - F(0)``, and the output
is ``B = sum_j K_Bj B_j*``. Defaults (chosen here, the paper leaves them open):

* ``K_j = 2n``: each stage rescales the half-level residual to the full universe, so
  every stage uses all ``2n + 1`` table rows;
* ``K_B0 = 1`` (the table holds the output in its own units) and
  ``K_Bj = 1 / (K_1 ... K_j)``, which maps a stage's reading back to input scale: if
  ``F`` were linear, ``K_Bj B_j*`` would be exactly the correction for the residual.

The refinement is therefore a first-order correction with the table's *global* shape
``F(v) - F(0)``. It improves precision where ``F`` is close to linear in the inputs and
makes it worse where ``F`` saturates or bends (there the local slope differs from the
mean slope over the universe); the measured table in ``docs/fuzzy.md`` shows both.

Self-adjusting (non-linear) quantization. With ``companding = mu > 0`` the level
coordinate is ``v = n sign(u) ln(1 + mu |u|) / ln(1 + mu)`` with ``u = (x - c)/T_m``,
the mu-law of telephone companding: the effective quantization factor
``K(x) = dv/dx = K mu / ((1 + mu |u|) ln(1 + mu))`` is ``1 + mu`` times larger at zero
error than at the edge of the universe, i.e. fine steps for small errors and coarse ones
for large errors. mu-law was chosen because it is monotone, has a finite slope at zero
(the zero level keeps a finite width), is exactly invertible (needed to place the table
points) and has one parameter. Representative points are ``x_L = c + T_m psi(L/n)`` with
``psi`` the inverse law; ``mu = 0`` is the linear quantizer of eq. (23).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from fuzzimp.errors import SpecError
from fuzzimp.limits import charge_array
from fuzzimp.design.fuzzy.inference import EVALUATION_MODES, evaluate
from fuzzimp.design.fuzzy.system import FuzzySystem

__all__ = [
    "QuantizerSpec",
    "TableController",
    "ApproximationError",
    "build_table_controller",
    "level_coordinates",
    "quantize",
    "quantization_levels",
    "table_output",
    "table_function",
    "approximation_error",
]

_MAX_LEVELS = 1000
_MAX_STAGES = 8
_MAX_TABLE_ENTRIES = 4_000_000  # ~32 MB of float64: beyond that a table is not "embedded"


@dataclass(frozen=True, slots=True)
class QuantizerSpec:
    """Quantization levels, stages and gains of a table controller.

    Parameters
    ----------
    levels : int, optional
        ``n``, positive levels per input (eq. 23); levels run over ``-n..n``.
    stages : int, optional
        Number of table stages (1 = eqs. 24-26, 2 = eqs. 27-30, ...).
    companding : float, optional
        mu >= 0 of the self-adjusting mu-law quantizer; 0 = linear (eq. 23).
    stage_gains : tuple of float, optional
        ``K_1 .. K_{stages-1}`` (> 0), residual amplification per stage. Empty = the
        default ``2 n`` each (see :attr:`residual_gains`).
    output_gains : tuple of float, optional
        ``K_B0 .. K_B{stages-1}``. Empty = the default ``1, 1/K_1, 1/(K_1 K_2), ...``
        (see :attr:`table_gains`).
    """

    levels: int = 6
    stages: int = 1
    companding: float = 0.0
    stage_gains: tuple[float, ...] = ()
    output_gains: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for name, upper in (("levels", _MAX_LEVELS), ("stages", _MAX_STAGES)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= upper:
                raise SpecError(f"quantizer.{name}", value, f"an integer in 1..{upper}")
        mu = float(self.companding)
        if not (math.isfinite(mu) and mu >= 0.0):
            raise SpecError("quantizer.companding", self.companding, "a finite number >= 0 (0 = linear)")
        object.__setattr__(self, "companding", mu)
        for name, length in (("stage_gains", self.stages - 1), ("output_gains", self.stages)):
            gains = tuple(float(g) for g in getattr(self, name))
            if gains and len(gains) != length:
                raise SpecError(f"quantizer.{name}", gains, f"{length} gains for {self.stages} stages, or () for the defaults")
            if any(not (math.isfinite(g) and g > 0.0) for g in gains):
                raise SpecError(f"quantizer.{name}", gains, "finite gains > 0")
            object.__setattr__(self, name, gains)

    @property
    def residual_gains(self) -> tuple[float, ...]:
        """``K_1 .. K_{stages-1}``: the given stage gains, else ``2 n`` each."""
        return self.stage_gains or (2.0 * self.levels,) * (self.stages - 1)

    @property
    def table_gains(self) -> tuple[float, ...]:
        """``K_B0 .. K_B{stages-1}``: the given output gains, else ``1, 1/K_1, 1/(K_1 K_2), ...``."""
        if self.output_gains:
            return self.output_gains
        gains, scale = [1.0], 1.0
        for k in self.residual_gains:
            scale /= k
            gains.append(scale)
        return tuple(gains)


@dataclass(frozen=True, eq=False)
class TableController:
    """A FIS compiled into quantization tables (build with :func:`build_table_controller`).

    Attributes
    ----------
    fis : FuzzySystem
        The system the table was computed from.
    spec : QuantizerSpec
    mode : str
        Evaluation mode used for the table entries (``"matlab"`` or ``"exact"``).
    centres, half_widths : ndarray of shape (d,)
        Universe centre ``c`` and half-width ``T_m`` per input [units of each input].
    level_points : ndarray of shape (d, 2n + 1)
        Representative input value of every level.
    table : ndarray of shape (2n + 1,) * d + (n_outputs,)
        ``F`` at the level points, indexed by ``level + n``; read-only.
    """

    fis: FuzzySystem
    spec: QuantizerSpec
    mode: str
    centres: np.ndarray
    half_widths: np.ndarray
    level_points: np.ndarray
    table: np.ndarray

    @property
    def origin_value(self) -> np.ndarray:
        """``F(0)``, subtracted from the refinement stages' readings, shape (n_outputs,)."""
        n = self.spec.levels
        return self.table[(n,) * len(self.centres)]


@dataclass(frozen=True, slots=True)
class ApproximationError:
    """Table controller versus the continuous FIS on a dense grid.

    Attributes
    ----------
    max_abs : float
        Largest absolute output difference [output units].
    rms : float
        Root mean square difference [output units].
    points : int
        Grid points compared.
    region : float
        Fraction of each universe's half-width the grid covered (1 = whole domain).
    """

    max_abs: float
    rms: float
    points: int
    region: float


def _expand(mu: float, v: np.ndarray) -> np.ndarray:
    """Inverse mu-law on level fractions ``v`` in [-1, 1]."""
    if mu == 0.0:
        return v
    return np.sign(v) * np.expm1(np.abs(v) * math.log1p(mu)) / mu


def build_table_controller(fis: FuzzySystem, spec: QuantizerSpec | None = None, *, mode: str = "matlab") -> TableController:
    """Precompute the control table of ``fis`` over the integer level grid.

    Parameters
    ----------
    fis : FuzzySystem
        Any number of inputs; the table has ``(2n + 1)^d`` rows.
    spec : QuantizerSpec, optional
        Default ``QuantizerSpec()`` (n = 6, one stage, linear).
    mode : {"matlab", "exact"}, optional
        How the table entries are computed.

    Returns
    -------
    TableController

    Examples
    --------
    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> table = build_table_controller(default_fis(), QuantizerSpec(levels=6))
    >>> table.table.shape  # 2n + 1 = 13 levels per input (eq. 23), one output
    (13, 13, 1)
    """
    spec = QuantizerSpec() if spec is None else spec
    if mode not in EVALUATION_MODES:
        raise SpecError("mode", mode, "one of " + ", ".join(EVALUATION_MODES))
    n, d = spec.levels, len(fis.inputs)
    if (2 * n + 1) ** d * len(fis.outputs) > _MAX_TABLE_ENTRIES:
        raise SpecError("quantizer.levels", n, f"(2n+1)^{d} table entries <= {_MAX_TABLE_ENTRIES}", "use fewer levels")
    entries = (2 * n + 1) ** d
    # the level grid (meshgrid's d arrays and their stack) and the outputs at it, charged first
    charge_array("the quantized FIS table", (entries, 2 * d + len(fis.outputs)),
                 sizes=f"{entries:,} entries ((2 x fuzzy.levels + 1)^{d} = (2 x {n} + 1)^{d}) x {2 * d + len(fis.outputs)} "
                       f"values each (the level grid twice and the outputs)", advice="use fewer levels (fuzzy.levels)")
    centres = np.array([0.5 * (v.range[0] + v.range[1]) for v in fis.inputs])
    half_widths = np.array([0.5 * (v.range[1] - v.range[0]) for v in fis.inputs])
    fractions = _expand(spec.companding, np.arange(-n, n + 1) / n)
    level_points = centres[:, None] + half_widths[:, None] * fractions[None, :]
    grid = np.stack(np.meshgrid(*level_points, indexing="ij"), axis=-1).reshape(-1, d)
    table = evaluate(fis, grid, mode).reshape((2 * n + 1,) * d + (len(fis.outputs),))
    for array in (centres, half_widths, level_points, table):
        array.flags.writeable = False
    return TableController(fis, spec, mode, centres, half_widths, level_points, table)


def level_coordinates(controller: TableController, inputs: ArrayLike) -> np.ndarray:
    """Continuous level coordinate ``v`` of every input, before rounding.

    Linear: ``v = K (x - c)`` with ``K = n / T_m`` (eq. 23), clipped to [-n, n].
    mu-law: ``v = n sign(u) ln(1 + mu |u|) / ln(1 + mu)``, ``u = (x - c)/T_m`` clipped to [-1, 1].

    Parameters
    ----------
    controller : TableController
    inputs : array_like of shape (N, d)
        [units of each input]; NaN is rejected.

    Returns
    -------
    ndarray of shape (N, d)
        Level units, within [-n, n].

    Examples
    --------
    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> table = build_table_controller(default_fis(), QuantizerSpec(levels=6))
    >>> level_coordinates(table, [[0.5, -1.0]]).tolist()  # K = n / T_m (eq. 23): 0.5 -> 3 of ±6
    [[3.0, -6.0]]
    """
    x = np.asarray(inputs, dtype=float)
    d = len(controller.centres)
    if x.ndim != 2 or x.shape[1] != d:
        raise SpecError("inputs", x.shape, f"an array of shape (N, {d})")
    if np.isnan(x).any():
        raise SpecError("inputs", "NaN", "numbers (an A/D converter never reads NaN)")
    n, mu = controller.spec.levels, controller.spec.companding
    if mu == 0.0:
        gain = n / controller.half_widths  # eq. (23)
        return np.clip(gain * (x - controller.centres), -n, n)
    u = np.clip((x - controller.centres) / controller.half_widths, -1.0, 1.0)
    return n * (np.sign(u) * (np.log1p(mu * np.abs(u)) / math.log1p(mu)))


def quantize(coordinates: ArrayLike, spec: QuantizerSpec) -> np.ndarray:
    """Multi-stage levels of level coordinates (eqs. 24-25, 27-28).

    Parameters
    ----------
    coordinates : array_like
        Level coordinates ``v`` [level units], any shape ``S``; infinities saturate.
    spec : QuantizerSpec

    Returns
    -------
    ndarray of int, shape ``S + (stages,)``
        ``L_1 = sat(floor(v + 0.5))``, ``L_j = sat(floor(K_{j-1} r_{j-1} + 0.5))``,
        every entry within ``[-n, n]``.

    Examples
    --------
    Eqs. (24)-(25): ⟨K x + 0.5⟩, rounding half up, saturated at ±n (one stage here):

    >>> quantize([2.5, -2.5, 9.0], QuantizerSpec(levels=6)).tolist()
    [[3], [-2], [6]]
    """
    n = spec.levels
    residual = np.asarray(coordinates, dtype=float)
    levels = []
    gains = (1.0,) + spec.residual_gains
    for gain in gains:
        # Huge or infinite coordinates overflow or stay infinite and simply saturate again.
        with np.errstate(over="ignore", invalid="ignore"):
            scaled = gain * residual if gain != 1.0 else residual
            level = np.clip(np.floor(scaled + 0.5), -n, n)
            residual = scaled - level
        levels.append(level)
    return np.stack(levels, axis=-1).astype(np.int64)


def quantization_levels(controller: TableController, inputs: ArrayLike) -> np.ndarray:
    """Levels of every input at every stage.

    Parameters
    ----------
    controller : TableController
    inputs : array_like of shape (N, d)

    Returns
    -------
    ndarray of int, shape (N, d, stages)

    Examples
    --------
    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> table = build_table_controller(default_fis(), QuantizerSpec(levels=6, stages=2))
    >>> quantization_levels(table, [[0.5, 0.0]]).shape  # (points, inputs, stages)
    (1, 2, 2)
    """
    return quantize(level_coordinates(controller, inputs), controller.spec)


def table_output(controller: TableController, inputs: ArrayLike) -> np.ndarray:
    """Output of the table controller, ``B = sum_j K_Bj B_j*`` (eqs. 26, 29-30).

    Parameters
    ----------
    controller : TableController
    inputs : array_like of shape (N, d)
        [units of each input].

    Returns
    -------
    ndarray of shape (N, n_outputs)
        [units of each output].

    Examples
    --------
    At a level point the table holds the FIS itself:

    >>> from fuzzimp.design.fuzzy.inference import evaluate
    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> fis = default_fis()
    >>> table = build_table_controller(fis, QuantizerSpec(levels=6))
    >>> x = [[0.5, -1.0 / 3.0]]
    >>> bool(abs(table_output(table, x)[0, 0] - evaluate(fis, x, "matlab")[0, 0]) < 1e-12)
    True
    """
    levels = quantization_levels(controller, inputs) + controller.spec.levels
    d = len(controller.centres)
    result = None
    for stage, gain in enumerate(controller.spec.table_gains):
        index = tuple(levels[:, i, stage] for i in range(d))
        reading = controller.table[index] if stage == 0 else controller.table[index] - controller.origin_value
        term = gain * reading
        result = term if result is None else result + term
    return result


def _lookup(table: np.ndarray, onehots: list[ca.SX]) -> ca.SX:
    """Exact table read by one-hot contraction: sums of exact zeros and one entry."""
    if len(onehots) == 1:
        return ca.dot(onehots[0], ca.DM(table))
    return sum((onehots[0][k] * _lookup(table[k], onehots[1:]) for k in range(table.shape[0])), ca.SX(0.0))


def table_function(controller: TableController, *, name: str = "fuzzy_table") -> ca.Function:
    """The table controller as a CasADi Function, identical to :func:`table_output`.

    Levels use ``floor`` and saturation exactly as the NumPy path; the table read is a
    one-hot contraction, so the output is bit-for-bit the stored entries times the gains.

    Parameters
    ----------
    controller : TableController
    name : str, optional

    Returns
    -------
    casadi.Function
        Input ``x`` (d x 1); outputs ``y`` (n_outputs x 1) and ``levels`` (d x stages).

    Examples
    --------
    >>> import numpy as np
    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> table = build_table_controller(default_fis(), QuantizerSpec(levels=6))
    >>> f = table_function(table)
    >>> x = np.array([0.41, -0.77])
    >>> bool(float(f(x)[0]) == table_output(table, [x])[0, 0])
    True
    """
    spec = controller.spec
    n, mu = spec.levels, spec.companding
    d = len(controller.centres)
    x = ca.SX.sym("x", d)
    coordinates = []
    for i in range(d):
        c, half = float(controller.centres[i]), float(controller.half_widths[i])
        if mu == 0.0:
            coordinates.append(ca.fmin(ca.fmax((n / half) * (x[i] - c), -n), n))
        else:
            u = ca.fmin(ca.fmax((x[i] - c) / half, -1.0), 1.0)
            coordinates.append(n * (ca.sign(u) * (ca.log1p(mu * ca.fabs(u)) / math.log1p(mu))))
    levels = [[None] * spec.stages for _ in range(d)]
    for i in range(d):
        residual = coordinates[i]
        for stage, gain in enumerate((1.0,) + spec.residual_gains):
            scaled = gain * residual if gain != 1.0 else residual
            level = ca.fmin(ca.fmax(ca.floor(scaled + 0.5), -n), n)
            residual = scaled - level
            levels[i][stage] = level
    codes = np.arange(-n, n + 1, dtype=float)
    outputs = []
    for o in range(controller.table.shape[-1]):
        table = np.ascontiguousarray(controller.table[..., o])
        centred = table - controller.origin_value[o]
        result = None
        for stage, gain in enumerate(spec.table_gains):
            onehots = [ca.vertcat(*[levels[i][stage] == k for k in codes]) for i in range(d)]
            term = gain * _lookup(table if stage == 0 else centred, onehots)
            result = term if result is None else result + term
        outputs.append(result)
    level_matrix = ca.vertcat(*[ca.horzcat(*row) for row in levels])
    return ca.Function(name, [x], [ca.vertcat(*outputs), level_matrix], ["x"], ["y", "levels"])


def approximation_error(controller: TableController, *, points_per_axis: int = 201, region: float = 1.0) -> ApproximationError:
    """Compare the table controller with the continuous FIS on a dense grid.

    Parameters
    ----------
    controller : TableController
    points_per_axis : int, optional
        Grid points per input over ``c +- region * T_m`` (endpoints included).
    region : float, optional
        Fraction (0, 1] of each universe to cover; e.g. 0.25 for "small errors".

    Returns
    -------
    ApproximationError
        Against ``evaluate(fis, x, mode=controller.mode)``.

    Examples
    --------
    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> coarse, fine = (approximation_error(build_table_controller(default_fis(), QuantizerSpec(levels=n)))
    ...                 for n in (6, 12))
    >>> fine.rms < coarse.rms  # more levels, a closer table
    True
    """
    if not (0.0 < region <= 1.0):
        raise SpecError("region", region, "a fraction in (0, 1]")
    if int(points_per_axis) != points_per_axis or points_per_axis < 2:
        raise SpecError("points_per_axis", points_per_axis, "an integer >= 2")
    d, points = len(controller.centres), int(points_per_axis)
    charge_array("the approximation error's grid", (float(points) ** d, 2 * d + 2 * len(controller.fis.outputs)),
                 sizes=f"{points:,}^{d} points x {2 * d + 2 * len(controller.fis.outputs)} values each (the grid twice, "
                       "the table's and the FIS's outputs)", advice="use fewer points_per_axis")
    axes = [np.linspace(c - region * h, c + region * h, points) for c, h in zip(controller.centres, controller.half_widths)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))
    difference = table_output(controller, grid) - evaluate(controller.fis, grid, controller.mode)
    return ApproximationError(float(np.abs(difference).max()), float(np.sqrt(np.mean(difference**2))), len(grid), float(region))
