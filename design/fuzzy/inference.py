"""Vectorised NumPy evaluation of Mamdani systems, in MATLAB or exact semantics.

``mode="matlab"`` reproduces MATLAB ``evalfis``: each output range is sampled at
:data:`~design.fuzzy.plan.MATLAB_POINTS` = 101 evenly spaced points (endpoints included),
the implied sets are aggregated on that grid and defuzzified discretely (centroid =
sum(y mu)/sum(mu), bisector = first grid point where the running sum reaches half,
mom/som/lom over the grid points of maximal grade). When no rule fires an output is the
middle of its range.

``mode="exact"`` defuzzifies the continuous aggregated set over the output range, in
closed form where one exists (:mod:`design.fuzzy.exact`) and otherwise on a fine grid of
:data:`~design.fuzzy.exact.EXACT_FALLBACK_POINTS` points with trapezoid weights (error
bound documented there).

Rules sharing a consequent term are merged first (:mod:`design.fuzzy.plan`), so the
49-rule default system costs 7 implied curves per point instead of 49.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import ArrayLike

from fuzzimp.errors import SpecError
from fuzzimp.limits import charge_array
from fuzzimp.design.fuzzy.exact import EXACT_FALLBACK_POINTS, envelope_exact, exact_kind, group_moments, linear_exact
from fuzzimp.design.fuzzy.plan import MATLAB_POINTS, OutputPlan, output_grid, ratio_or_middle, rule_plan
from fuzzimp.design.fuzzy.system import FuzzySystem, LinguisticVariable

__all__ = [
    "EVALUATION_MODES",
    "FisEvaluator",
    "evaluate",
    "firing_strengths",
    "aggregated_membership",
]

EVALUATION_MODES = ("matlab", "exact")

# Working-set target per chunk (float64 elements): keeps temporaries in cache-sized
# blocks so a 10^6-point call neither allocates gigabytes nor thrashes memory.
_CHUNK_ELEMENTS = 1 << 17

AGGREGATE_ARRAYS = 3  # (N, points) arrays aggregated_membership holds at once: grades, implied sets, aggregate


def _gaussian_terms(variable: LinguisticVariable) -> tuple[np.ndarray, np.ndarray] | None:
    """(centres, 1 / (2 sigma^2)) when every term is a gaussmf, for one fused exp."""
    if not all(t.shape == "gaussmf" for t in variable.terms):
        return None
    sigma = np.array([t.params[0] for t in variable.terms])
    return np.array([t.params[1] for t in variable.terms]), 0.5 / sigma**2


def _input_grades(variable: LinguisticVariable, gaussian: tuple[np.ndarray, np.ndarray] | None, x: np.ndarray) -> np.ndarray:
    """Grades of every term at ``x`` (N,), shape (N, T)."""
    if gaussian is not None:
        centre, scale = gaussian
        with np.errstate(under="ignore"):
            return np.exp(-((x[:, None] - centre) ** 2) * scale)
    return np.stack([np.asarray(t(x), dtype=float) for t in variable.terms], axis=1)


def _group_grades(plan: OutputPlan, y: np.ndarray) -> np.ndarray:
    """Grade of every group's (possibly complemented) term on the grid ``y``, (G, M)."""
    if not plan.terms:
        return np.zeros((0, y.size))
    grades = np.stack([np.asarray(t(y), dtype=float) for t in plan.terms])
    return np.where(plan.negated[:, None], 1.0 - grades, grades)


class FisEvaluator:
    """A fuzzy system prepared for repeated vectorised evaluation.

    Building the evaluator precomputes the rule plan and output grids once; calling it is
    then pure array work. :func:`evaluate` is the one-shot convenience.

    Parameters
    ----------
    fis : FuzzySystem
    mode : {"matlab", "exact"}, optional
        Defuzzification semantics, see the module docstring.
    chunk_size : int, optional
        Points per internal block; default sized to keep temporaries near 1 MB.
    workers : int, optional
        Threads evaluating blocks concurrently (NumPy releases the GIL in its array
        loops); 1 = in the calling thread. Results do not depend on it.
    """

    __slots__ = ("fis", "mode", "plan", "workers", "_chunk", "_grids", "_exact", "_gaussians")

    def __init__(self, fis: FuzzySystem, mode: str = "matlab", *, chunk_size: int | None = None, workers: int = 1) -> None:
        if mode not in EVALUATION_MODES:
            raise SpecError("mode", mode, "one of " + ", ".join(EVALUATION_MODES))
        if chunk_size is not None and (int(chunk_size) != chunk_size or chunk_size < 1):
            raise SpecError("chunk_size", chunk_size, "a positive integer")
        if isinstance(workers, bool) or int(workers) != workers or workers < 1:
            raise SpecError("workers", workers, "a positive integer")
        self.workers = int(workers)
        self.fis = fis
        self.mode = mode
        self.plan = rule_plan(fis)
        self._gaussians = [_gaussian_terms(v) for v in fis.inputs]
        self._grids = []
        self._exact = []
        widest = 1
        for variable, out in zip(fis.outputs, self.plan.outputs):
            kind = exact_kind(fis, out) if mode == "exact" else "grid"
            points = MATLAB_POINTS if mode == "matlab" else EXACT_FALLBACK_POINTS
            if kind == "grid":
                y = output_grid(variable, points)
                weights = np.ones(points) if mode == "matlab" else _trapezoid_weights(y)
                self._grids.append((y, weights, _group_grades(out, y)))
                widest = max(widest, points)
            else:
                self._grids.append(None)
                widest = max(widest, 20 * len(out.terms) ** 2)
            self._exact.append((kind, group_moments(out) if kind == "linear" else None))
        default_chunk = max(1, min(8192, _CHUNK_ELEMENTS // widest))
        self._chunk = int(chunk_size) if chunk_size is not None else default_chunk

    def firing_strengths(self, inputs: ArrayLike) -> np.ndarray:
        """Weighted rule firing strengths, shape (N, n_rules), in [0, 1]."""
        x = _as_inputs(self.fis, inputs)
        blocks = [self._strengths(x[s : s + self._chunk]) for s in range(0, len(x), self._chunk)]
        return np.concatenate(blocks) if blocks else np.zeros((0, len(self.fis.rules)))

    def __call__(self, inputs: ArrayLike) -> np.ndarray:
        """Crisp outputs.

        Parameters
        ----------
        inputs : array_like of shape (N, n_inputs)
            One row per evaluation point [units of each input]. Values outside an
            input's range are used as they are (MATLAB does not clip). NaN rows give NaN.

        Returns
        -------
        ndarray of shape (N, n_outputs)
        """
        x = _as_inputs(self.fis, inputs)
        result = np.empty((len(x), len(self.fis.outputs)))

        def run(start: int) -> None:
            # Each block writes only its own rows of ``result``: safe to run concurrently.
            block = x[start : start + self._chunk]
            strengths = self._strengths(block)
            for o, out in enumerate(self.plan.outputs):
                result[start : start + len(block), o] = self._defuzzify(o, out, strengths)

        starts = range(0, len(x), self._chunk)
        if self.workers == 1 or len(starts) < 2:
            for start in starts:
                run(start)
        else:
            with ThreadPoolExecutor(max_workers=self.workers) as pool:
                list(pool.map(run, starts))
        result[np.isnan(x).any(axis=1)] = np.nan
        return result

    def _strengths(self, x: np.ndarray) -> np.ndarray:
        fis, plan = self.fis, self.plan
        n = len(x)
        gathered = []
        for i, variable in enumerate(fis.inputs):
            mu = _input_grades(variable, self._gaussians[i], x[:, i])
            count = mu.shape[1]
            extended = np.empty((n, 2 * count + 2))
            extended[:, :count] = mu
            np.subtract(1.0, mu, out=extended[:, count : 2 * count])
            extended[:, 2 * count] = 1.0
            extended[:, 2 * count + 1] = 0.0
            gathered.append(extended[:, plan.columns[i]])
        strength = _combine(gathered, fis.and_method)
        if plan.is_or.any():
            strength[:, plan.is_or] = _combine([g[:, plan.is_or] for g in gathered], fis.or_method)
        if np.all(plan.weights == 1.0):
            return strength  # unit weights are the common case; skip a full pass
        return strength * plan.weights

    def _defuzzify(self, o: int, out: OutputPlan, strengths: np.ndarray) -> np.ndarray:
        n = len(strengths)
        if out.rule_order.size == 0:
            return np.full(n, out.middle)
        ordered = strengths[:, out.rule_order]
        if out.merge == "max":
            group = np.maximum.reduceat(ordered, out.starts, axis=1)
        elif out.merge == "sum":
            group = np.add.reduceat(ordered, out.starts, axis=1)
        else:
            group = ordered
        kind, moments = self._exact[o]
        fis = self.fis
        if kind == "linear":
            return linear_exact(group, moments, out, fis.defuzzification)
        if kind == "envelope":
            return envelope_exact(group, out, fis.implication, fis.defuzzification)
        y, weights, grades = self._grids[o]
        if fis.defuzzification == "centroid" and fis.implication == "prod" and fis.aggregation == "sum":
            # sum_j y_j sum_g S_g m_gj = S . (m y): the 101-point sums collapse to dot products.
            numerator = group @ (grades @ (weights * y))
            total = group @ (grades @ weights)
            return ratio_or_middle(numerator, total, out.middle)
        aggregate = _aggregate(group, grades, fis.implication, fis.aggregation)
        return _defuzzify_grid(aggregate, y, weights, fis.defuzzification, out.middle, exact=self.mode == "exact")


def _as_inputs(fis: FuzzySystem, inputs: ArrayLike) -> np.ndarray:
    x = np.asarray(inputs, dtype=float)
    if x.ndim != 2 or x.shape[1] != len(fis.inputs):
        raise SpecError("inputs", x.shape, f"an array of shape (N, {len(fis.inputs)})")
    return x


def _combine(columns: list[np.ndarray], method: str) -> np.ndarray:
    result = columns[0].copy()
    for column in columns[1:]:
        if method == "min":
            np.minimum(result, column, out=result)
        elif method == "max":
            np.maximum(result, column, out=result)
        elif method == "prod":
            result *= column
        else:  # probor(a, b) = a + b - a b, applied left to right as MATLAB does
            result += column - result * column
    return result


def _aggregate(group: np.ndarray, grades: np.ndarray, implication: str, aggregation: str) -> np.ndarray:
    """Aggregated output set on the grid, shape (N, M)."""
    n, m = len(group), grades.shape[1]
    if aggregation == "sum" and implication == "prod":
        return group @ grades
    implied = np.empty((n, m))
    result = np.zeros((n, m)) if aggregation != "probor" else np.ones((n, m))
    for g in range(grades.shape[0]):
        if implication == "min":
            np.minimum(group[:, g : g + 1], grades[g], out=implied)
        else:
            np.multiply(group[:, g : g + 1], grades[g], out=implied)
        if aggregation == "max":
            np.maximum(result, implied, out=result)
        elif aggregation == "sum":
            result += implied
        else:  # probor over many sets = 1 - prod(1 - s); accumulate the product
            result *= 1.0 - implied
    if aggregation == "probor":
        np.subtract(1.0, result, out=result)
    return result


def _trapezoid_weights(y: np.ndarray) -> np.ndarray:
    weights = np.full(y.size, y[1] - y[0])
    weights[[0, -1]] *= 0.5
    return weights


def _defuzzify_grid(aggregate: np.ndarray, y: np.ndarray, weights: np.ndarray, method: str, middle: float, *, exact: bool) -> np.ndarray:
    """Defuzzify sampled sets (N, M); ``weights`` are quadrature weights (1 for MATLAB)."""
    total = aggregate @ weights
    empty = ~(total > 0.0)
    if method == "centroid":
        return ratio_or_middle(aggregate @ (weights * y), total, middle)
    if method == "bisector":
        if not exact:
            # MATLAB: first sample where the running sum reaches half the total.
            index = np.argmax(np.cumsum(aggregate, axis=1) >= 0.5 * total[:, None], axis=1)
            return np.where(empty, middle, y[index])
        h = y[1] - y[0]
        cumulative = np.concatenate([np.zeros((len(aggregate), 1)), np.cumsum(0.5 * h * (aggregate[:, 1:] + aggregate[:, :-1]), axis=1)], axis=1)
        half = 0.5 * cumulative[:, -1]
        index = np.clip(np.argmax(cumulative >= half[:, None], axis=1), 1, len(y) - 1)
        rows = np.arange(len(aggregate))
        before, after = cumulative[rows, index - 1], cumulative[rows, index]
        step = np.where(after > before, (half - before) / np.where(after > before, after - before, 1.0), 0.0)
        return np.where(empty, middle, y[index - 1] + h * step)
    peak = aggregate.max(axis=1, keepdims=True)
    at_peak = aggregate == peak
    if method == "mom":
        return np.where(empty, middle, (at_peak @ y) / at_peak.sum(axis=1))
    magnitude = np.abs(y)
    # MATLAB som/lom: among the maximisers, the one of smallest/largest |y|, first (leftmost) on ties.
    if method == "som":
        best = np.where(at_peak, magnitude, np.inf).min(axis=1, keepdims=True)
    else:
        best = np.where(at_peak, magnitude, -np.inf).max(axis=1, keepdims=True)
    index = np.argmax(at_peak & (magnitude == best), axis=1)
    return np.where(empty, middle, y[index])


# ----------------------------------------------------------------------------- public API


def evaluate(fis: FuzzySystem, inputs: ArrayLike, mode: str = "matlab", *, chunk_size: int | None = None, workers: int = 1) -> np.ndarray:
    """Evaluate a Mamdani system on a batch of input points.

    Parameters
    ----------
    fis : FuzzySystem
    inputs : array_like of shape (N, n_inputs)
        One row per point [units of each input]; N may be 10^6 or more (processed in
        blocks of ``chunk_size``).
    mode : {"matlab", "exact"}, optional
        ``"matlab"`` reproduces ``evalfis`` (101-point output grid); ``"exact"`` uses the
        continuous defuzzifier (see the module docstring for the methods and bounds).
    chunk_size : int, optional
        Points per internal block.
    workers : int, optional
        Threads evaluating blocks concurrently (1 = calling thread only).

    Returns
    -------
    ndarray of shape (N, n_outputs)
        Crisp outputs [units of each output].

    Examples
    --------
    The seed's table is odd-symmetric (E, EC) -> −(−E, −EC), and ZO at the origin:

    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> y = evaluate(default_fis(), [[0.3, -0.2], [-0.3, 0.2], [0.0, 0.0]])[:, 0]
    >>> bool(abs(y[0] + y[1]) < 1e-12), bool(abs(y[2]) < 1e-12)
    (True, True)
    """
    return FisEvaluator(fis, mode, chunk_size=chunk_size, workers=workers)(inputs)


def firing_strengths(fis: FuzzySystem, inputs: ArrayLike) -> np.ndarray:
    """Weighted firing strength of every rule.

    Parameters
    ----------
    fis : FuzzySystem
    inputs : array_like of shape (N, n_inputs)

    Returns
    -------
    ndarray of shape (N, n_rules)
        ``weight * AND/OR(antecedent grades)`` in [0, 1].

    Examples
    --------
    At the centre of a term on both inputs, the one rule of those two terms fires fully:

    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> w = firing_strengths(default_fis(), [[0.0, 0.0]])
    >>> w.shape, float(w.max()), int((w == 1.0).sum())
    ((1, 49), 1.0, 1)
    """
    return FisEvaluator(fis).firing_strengths(inputs)


def aggregated_membership(fis: FuzzySystem, inputs: ArrayLike, output_index: int = 0, points: int = MATLAB_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Aggregated output fuzzy set sampled on an evenly spaced grid.

    Parameters
    ----------
    fis : FuzzySystem
    inputs : array_like of shape (N, n_inputs)
    output_index : int, optional
    points : int, optional
        Grid size (101 = MATLAB).

    Returns
    -------
    y : ndarray of shape (points,)
        Grid over the output range.
    grades : ndarray of shape (N, points)
        Aggregated grade at every grid point, before defuzzification.

    Examples
    --------
    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> y, mu = aggregated_membership(default_fis(), [[0.0, 0.0]])
    >>> y.shape, mu.shape, float(y[0]), float(y[-1])  # MATLAB's 101-point output grid
    ((101,), (1, 101), -1.0, 1.0)
    """
    evaluator = FisEvaluator(fis)
    out = evaluator.plan.outputs[output_index]
    x = _as_inputs(fis, inputs)
    # the grades, their implied sets and the aggregate: three (N, points) arrays, charged first
    charge_array("the aggregated output sets", (AGGREGATE_ARRAYS, len(x), points),
                 sizes=f"{AGGREGATE_ARRAYS} arrays x {len(x):,} inputs x {points:,} output points", advice="use fewer points")
    y = output_grid(fis.outputs[output_index], points)
    strengths = evaluator.firing_strengths(x)
    if out.rule_order.size == 0:
        return y, np.zeros((len(strengths), points))
    ordered = strengths[:, out.rule_order]
    reducer = {"max": np.maximum.reduceat, "sum": np.add.reduceat}.get(out.merge)
    group = reducer(ordered, out.starts, axis=1) if reducer else ordered
    return y, _aggregate(group, _group_grades(out, y), fis.implication, fis.aggregation)
