"""Mamdani fuzzy inference systems as frozen, validated dataclasses.

A :class:`FuzzySystem` holds linguistic variables (:class:`LinguisticVariable`, each a
range and a tuple of :class:`MembershipFunction` terms), a rule base (:class:`Rule`) and
the operator choices. Every object validates itself in ``__post_init__`` and raises
:class:`~fuzzimp.errors.SpecError` naming the offending field, so an invalid system cannot
exist. Variants come from :func:`dataclasses.replace`.

:func:`default_fis` builds the damping-adjustment controller of the seed paper: inputs
force error ``E`` and change of error ``EC``, output ``damping``, seven Gaussian terms
``NB NM NS ZO PS PM PB`` each, and the 7x7 rule table of its Figure 3
(:data:`DAMPING_RULE_TABLE`, rows = E, columns = EC).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fuzzimp.errors import SpecError
from fuzzimp.design.fuzzy.membership import membership_value, validate_membership_params

__all__ = [
    "AND_METHODS",
    "OR_METHODS",
    "IMPLICATION_METHODS",
    "AGGREGATION_METHODS",
    "DEFUZZIFICATION_METHODS",
    "CONNECTIVES",
    "SEVEN_TERMS",
    "DAMPING_RULE_TABLE",
    "MembershipFunction",
    "LinguisticVariable",
    "Rule",
    "FuzzySystem",
    "default_fis",
    "rule_table",
    "gaussian_sigma_for_spacing",
    "membership_widths",
    "with_membership_widths",
    "with_smooth_operators",
]

AND_METHODS = ("min", "prod")
OR_METHODS = ("max", "probor")
IMPLICATION_METHODS = ("min", "prod")
AGGREGATION_METHODS = ("max", "sum", "probor")
DEFUZZIFICATION_METHODS = ("centroid", "bisector", "mom", "som", "lom")
CONNECTIVES = ("and", "or")

#: The seven linguistic terms of the seed paper, negative big to positive big.
SEVEN_TERMS = ("NB", "NM", "NS", "ZO", "PS", "PM", "PB")

#: Figure 3 of the seed paper. ``DAMPING_RULE_TABLE[i][j]`` is the damping term for
#: force error E = ``SEVEN_TERMS[i]`` (row) and change of error EC = ``SEVEN_TERMS[j]``
#: (column); e.g. the E = ZO row reads NB NM NS ZO PS PM PB across EC.
DAMPING_RULE_TABLE: tuple[tuple[str, ...], ...] = (
    ("NB", "NM", "NS", "ZO", "ZO", "ZO", "ZO"),  # E = NB
    ("NB", "NM", "NS", "ZO", "ZO", "ZO", "PS"),  # E = NM
    ("NB", "NS", "NS", "ZO", "ZO", "PS", "PM"),  # E = NS
    ("NB", "NM", "NS", "ZO", "PS", "PM", "PB"),  # E = ZO
    ("NM", "NS", "ZO", "ZO", "PS", "PS", "PB"),  # E = PS
    ("NS", "ZO", "ZO", "ZO", "PS", "PM", "PB"),  # E = PM
    ("ZO", "ZO", "ZO", "ZO", "PS", "PM", "PB"),  # E = PB
)

# Full width at half maximum of a unit Gaussian, 2 sqrt(2 ln 2): MATLAB's default
# spacing rule puts neighbouring terms' half-height points on each other.
_FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))


def _require_name(owner: str, value: Any) -> None:
    # Quotes and line breaks would corrupt a .fis file; names are identifiers in reports.
    if not isinstance(value, str) or not value.strip() or any(ch in value for ch in "'\n\r%#"):
        raise SpecError(f"{owner}.name", value, "a non-empty string without quotes, line breaks, '%' or '#'")


def _require_choice(owner: str, name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise SpecError(f"{owner}.{name}", value, "one of " + ", ".join(allowed))


@dataclass(frozen=True, slots=True)
class MembershipFunction:
    """One linguistic term: a named membership function with MATLAB parameters.

    Parameters
    ----------
    name : str
        Term label, e.g. ``"NB"``.
    shape : str
        MATLAB function name, one of :data:`~design.fuzzy.membership.MEMBERSHIP_SHAPES`.
    params : tuple of float
        MATLAB-ordered parameters in the units of the variable, e.g. ``(sigma, c)``.
    """

    name: str
    shape: str
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        _require_name("membership function", self.name)
        values = validate_membership_params(self.shape, self.params, field=f"{self.name}.params")
        object.__setattr__(self, "params", values)

    def __call__(self, x: Any) -> Any:
        """Grades of ``x`` (array or CasADi expression), shape of ``x``."""
        return membership_value(self.shape, x, self.params)


@dataclass(frozen=True, slots=True)
class LinguisticVariable:
    """An input or output of a fuzzy system.

    Parameters
    ----------
    name : str
        Variable name, e.g. ``"force_error"``.
    range : tuple of 2 float
        Universe of discourse ``(min, max)`` with ``min < max`` [units of the variable].
        Outputs are defuzzified over exactly this interval.
    terms : tuple of MembershipFunction
        At least one term; names must be distinct. Rule indices are 1-based positions
        in this tuple.
    """

    name: str
    range: tuple[float, float]
    terms: tuple[MembershipFunction, ...]

    def __post_init__(self) -> None:
        _require_name("variable", self.name)
        try:
            low, high = (float(v) for v in self.range)
        except (TypeError, ValueError) as exc:
            raise SpecError(f"{self.name}.range", self.range, "two numbers (min, max)") from exc
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise SpecError(f"{self.name}.range", (low, high), "finite (min, max) with min < max")
        object.__setattr__(self, "range", (low, high))
        terms = tuple(self.terms)
        if not terms or not all(isinstance(t, MembershipFunction) for t in terms):
            raise SpecError(f"{self.name}.terms", self.terms, "a non-empty sequence of MembershipFunction")
        names = [t.name for t in terms]
        if len(set(names)) != len(names):
            raise SpecError(f"{self.name}.terms", names, "distinct term names")
        object.__setattr__(self, "terms", terms)

    def term_index(self, term_name: str) -> int:
        """1-based index of the term called ``term_name`` (the rule-base convention)."""
        for index, term in enumerate(self.terms, start=1):
            if term.name == term_name:
                return index
        raise SpecError(f"{self.name}.terms", term_name, "one of " + ", ".join(t.name for t in self.terms))


@dataclass(frozen=True, slots=True)
class Rule:
    """``IF x1 is A1 AND/OR x2 is A2 ... THEN y1 is B1 ...`` with a weight.

    Parameters
    ----------
    antecedent : tuple of int
        One entry per input: 1-based term index, 0 = don't care, negative = NOT term.
        At least one entry is non-zero.
    consequent : tuple of int
        One entry per output: 1-based term index, 0 = the rule says nothing about this
        output, negative = NOT term. At least one entry is non-zero.
    weight : float, optional
        Rule weight in [0, 1]; multiplies the firing strength.
    connective : {"and", "or"}, optional
        How the antecedent clauses combine.
    """

    antecedent: tuple[int, ...]
    consequent: tuple[int, ...]
    weight: float = 1.0
    connective: str = "and"

    def __post_init__(self) -> None:
        for name in ("antecedent", "consequent"):
            values = getattr(self, name)
            try:
                ints = tuple(int(v) for v in values)
            except (TypeError, ValueError) as exc:
                raise SpecError(f"rule.{name}", values, "a sequence of integers") from exc
            if any(i != v for i, v in zip(ints, values)):
                raise SpecError(f"rule.{name}", values, "integer term indices (0 = don't care, < 0 = NOT)")
            if not ints or all(i == 0 for i in ints):
                raise SpecError(f"rule.{name}", values, "at least one non-zero term index")
            object.__setattr__(self, name, ints)
        weight = float(self.weight)
        if not (0.0 <= weight <= 1.0):
            raise SpecError("rule.weight", self.weight, "a number in [0, 1]")
        object.__setattr__(self, "weight", weight)
        _require_choice("rule", "connective", self.connective, CONNECTIVES)


@dataclass(frozen=True, slots=True, repr=False)
class FuzzySystem:
    """A Mamdani fuzzy inference system.

    Parameters
    ----------
    name : str
        System name (``[System] Name`` in a .fis file).
    inputs, outputs : tuple of LinguisticVariable
        At least one of each.
    rules : tuple of Rule
        Rule base; each rule's antecedent has one entry per input and its consequent one
        per output, every index within the variable's term count. May be empty (every
        output is then the middle of its range, as in MATLAB).
    and_method : {"min", "prod"}
    or_method : {"max", "probor"}
    implication : {"min", "prod"}
        How a rule's firing strength shapes its output term.
    aggregation : {"max", "sum", "probor"}
        How the implied output sets of all rules combine (``sum`` is not clipped, as in MATLAB).
    defuzzification : {"centroid", "bisector", "mom", "som", "lom"}
        ``som``/``lom`` follow MATLAB: the maximiser of smallest/largest *absolute* value.
    """

    name: str
    inputs: tuple[LinguisticVariable, ...]
    outputs: tuple[LinguisticVariable, ...]
    rules: tuple[Rule, ...] = field(default=())
    and_method: str = "min"
    or_method: str = "max"
    implication: str = "min"
    aggregation: str = "max"
    defuzzification: str = "centroid"

    def __repr__(self) -> str:  # its variables and rule count; the terms and rules are its fields
        def variables(group) -> str:
            return ", ".join(f"{v.name} [{v.range[0]:g}, {v.range[1]:g}] ({len(v.terms)} terms)" for v in group)

        return (f"FuzzySystem({self.name!r}: {variables(self.inputs)} -> {variables(self.outputs)}; "
                f"{len(self.rules)} rules; {self.and_method}/{self.or_method}, implication {self.implication}, "
                f"aggregation {self.aggregation}, {self.defuzzification})")

    def __post_init__(self) -> None:
        _require_name("fis", self.name)
        for group in ("inputs", "outputs"):
            variables = tuple(getattr(self, group))
            if not variables or not all(isinstance(v, LinguisticVariable) for v in variables):
                raise SpecError(f"fis.{group}", getattr(self, group), "a non-empty sequence of LinguisticVariable")
            object.__setattr__(self, group, variables)
        names = [v.name for v in self.inputs + self.outputs]
        if len(set(names)) != len(names):
            raise SpecError("fis.variables", names, "distinct variable names")
        _require_choice("fis", "and_method", self.and_method, AND_METHODS)
        _require_choice("fis", "or_method", self.or_method, OR_METHODS)
        _require_choice("fis", "implication", self.implication, IMPLICATION_METHODS)
        _require_choice("fis", "aggregation", self.aggregation, AGGREGATION_METHODS)
        _require_choice("fis", "defuzzification", self.defuzzification, DEFUZZIFICATION_METHODS)
        rules = tuple(self.rules)
        for number, rule in enumerate(rules, start=1):
            if not isinstance(rule, Rule):
                raise SpecError(f"fis.rules[{number}]", rule, "a Rule")
            for part, variables in (("antecedent", self.inputs), ("consequent", self.outputs)):
                indices = getattr(rule, part)
                if len(indices) != len(variables):
                    raise SpecError(f"fis.rules[{number}].{part}", indices, f"{len(variables)} entries")
                for index, variable in zip(indices, variables):
                    if abs(index) > len(variable.terms):
                        raise SpecError(
                            f"fis.rules[{number}].{part}",
                            indices,
                            f"indices within +-{len(variable.terms)} for {variable.name!r}",
                        )
        object.__setattr__(self, "rules", rules)


def rule_table(fis: FuzzySystem, output_index: int = 0) -> tuple[tuple[str, ...], ...]:
    """Read a complete two-input AND rule base back as a table of term names.

    Parameters
    ----------
    fis : FuzzySystem
        A two-input system with exactly one rule per (input 1 term, input 2 term) pair.
    output_index : int, optional
        Which output's consequents to read.

    Returns
    -------
    tuple of tuple of str
        ``table[i][j]`` is the consequent term for input 1 = term ``i`` (rows) and input 2
        = term ``j`` (columns): for :func:`default_fis`, rows E and columns EC.

    Examples
    --------
    The seed's Figure 3, rows = force error E, columns = its change EC:

    >>> table = rule_table(default_fis())
    >>> table[0], table[3]
    (('NB', 'NM', 'NS', 'ZO', 'ZO', 'ZO', 'ZO'), ('NB', 'NM', 'NS', 'ZO', 'PS', 'PM', 'PB'))
    """
    if len(fis.inputs) != 2:
        raise SpecError("fis.inputs", len(fis.inputs), "exactly 2 inputs for a rule table")
    rows, cols = (len(v.terms) for v in fis.inputs)
    cells: dict[tuple[int, int], str] = {}
    terms = fis.outputs[output_index].terms
    for rule in fis.rules:
        i, j = rule.antecedent
        k = rule.consequent[output_index]
        if i > 0 and j > 0 and k > 0 and rule.connective == "and":
            cells[(i - 1, j - 1)] = terms[k - 1].name
    if len(cells) != rows * cols:
        raise SpecError("fis.rules", len(cells), f"one AND rule for each of the {rows}x{cols} term pairs")
    return tuple(tuple(cells[(i, j)] for j in range(cols)) for i in range(rows))


def gaussian_sigma_for_spacing(spacing: float) -> float:
    """Sigma whose half-height points sit ``spacing`` apart (MATLAB's default overlap).

    Parameters
    ----------
    spacing : float
        Distance between neighbouring term centres [units of the variable].

    Returns
    -------
    float
        ``spacing / (2 sqrt(2 ln 2))``; neighbouring terms cross at grade 0.5.

    Examples
    --------
    Neighbouring Gaussians spaced ``d`` apart cross at membership 0.5: σ = d / (2 √(2 ln 2)).

    >>> import math
    >>> round(gaussian_sigma_for_spacing(1 / 3), 6) == round((1 / 3) / (2 * math.sqrt(2 * math.log(2))), 6)
    True
    """
    return spacing / _FWHM_PER_SIGMA


def _even_gaussian_terms(low: float, high: float, sigmas: Sequence[float], offset: int) -> tuple[MembershipFunction, ...]:
    # centre_k = high * k / 3 for k = -3..3: exactly antisymmetric, unlike linspace, so
    # an antisymmetric rule table gives exactly 0 at the origin.
    half = (len(SEVEN_TERMS) - 1) // 2
    centres = [0.5 * (high - low) * k / half + 0.5 * (high + low) for k in range(-half, half + 1)]
    terms = []
    for k, (label, centre, sigma) in enumerate(zip(SEVEN_TERMS, centres, sigmas)):
        if not (math.isfinite(sigma) and sigma > 0.0):
            raise SpecError(f"widths[{offset + k}]", float(sigma), "a finite sigma > 0")
        terms.append(MembershipFunction(label, "gaussmf", (float(sigma), float(centre))))
    return tuple(terms)


def _symmetric_range(name: str, value: Sequence[float]) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise SpecError(name, value, "two numbers (min, max)") from exc
    if not (math.isfinite(low) and math.isfinite(high) and low < high and math.isclose(low, -high)):
        raise SpecError(name, value, "a finite symmetric range (-a, a) with a > 0")
    return low, high


def default_fis(
    error_range: Sequence[float] = (-1.0, 1.0),
    change_range: Sequence[float] = (-1.0, 1.0),
    output_range: Sequence[float] = (-1.0, 1.0),
    *,
    widths: ArrayLike | None = None,
    and_method: str = "min",
    or_method: str = "max",
    implication: str = "min",
    aggregation: str = "max",
    defuzzification: str = "centroid",
) -> FuzzySystem:
    """The seed paper's self-adjusting damping controller (Figure 3 rule base).

    Inputs ``force_error`` (E) and ``change_of_error`` (EC), output ``damping`` (a
    normalised damping adjustment); each has seven Gaussian terms NB..PB with centres
    evenly spaced over its symmetric range, endpoints included. The 49 rules are
    :data:`DAMPING_RULE_TABLE` with rows = E and columns = EC, e.g.
    ``IF E is NB AND EC is PB THEN damping is ZO``. Default operators are MATLAB's
    Mamdani defaults (the FIS Editor the paper used); see :func:`with_smooth_operators`
    for the differentiable set.

    Parameters
    ----------
    error_range, change_range, output_range : (float, float), optional
        Symmetric universes ``(-a, a)`` of E [N m], EC [N m/s] and damping [normalised].
    widths : array_like of shape (21,), optional
        Gaussian sigmas ordered variable-major then term (7 for E, 7 for EC, 7 for
        damping), the order of :func:`membership_widths`. Default: for every term
        ``gaussian_sigma_for_spacing(range width / 6)``, neighbours crossing at 0.5.
    and_method, or_method, implication, aggregation, defuzzification : str, optional
        Operator choices, see :class:`FuzzySystem`.

    Returns
    -------
    FuzzySystem
        Name ``"damping_adjustment"``.

    Examples
    --------
    >>> fis = default_fis()
    >>> len(fis.rules), [len(v.terms) for v in fis.inputs], fis.inputs[0].terms[3].name
    (49, [7, 7], 'ZO')
    """
    ranges = [
        _symmetric_range("error_range", error_range),
        _symmetric_range("change_range", change_range),
        _symmetric_range("output_range", output_range),
    ]
    count = len(SEVEN_TERMS)
    if widths is None:
        sigmas = np.concatenate([np.full(count, gaussian_sigma_for_spacing((hi - lo) / (count - 1))) for lo, hi in ranges])
    else:
        sigmas = np.asarray(widths, dtype=float).ravel()
        if sigmas.shape != (3 * count,):
            raise SpecError("widths", np.shape(widths), f"{3 * count} sigmas (E, EC, damping terms)")
    variables = [
        LinguisticVariable(name, r, _even_gaussian_terms(r[0], r[1], sigmas[count * v : count * (v + 1)], count * v))
        for v, (name, r) in enumerate(zip(("force_error", "change_of_error", "damping"), ranges))
    ]
    rules = tuple(
        Rule((i + 1, j + 1), (SEVEN_TERMS.index(DAMPING_RULE_TABLE[i][j]) + 1,))
        for i in range(count)
        for j in range(count)
    )
    return FuzzySystem(
        "damping_adjustment",
        tuple(variables[:2]),
        (variables[2],),
        rules,
        and_method=and_method,
        or_method=or_method,
        implication=implication,
        aggregation=aggregation,
        defuzzification=defuzzification,
    )


def _width_slots(fis: FuzzySystem) -> list[tuple[str, int, int]]:
    """(group, variable index, term index) of every gaussmf term, widths order."""
    slots = []
    for group in ("inputs", "outputs"):
        for v, variable in enumerate(getattr(fis, group)):
            slots.extend((group, v, t) for t, term in enumerate(variable.terms) if term.shape == "gaussmf")
    return slots


def membership_widths(fis: FuzzySystem) -> np.ndarray:
    """Sigmas of all ``gaussmf`` terms, the symbolic ``widths`` vector's order.

    Order: inputs then outputs, each variable's terms in order (variable-major, then
    term). Terms of other shapes carry no width and are skipped.

    Parameters
    ----------
    fis : FuzzySystem

    Returns
    -------
    ndarray of shape (n_widths,)
        Standard deviations [units of each variable].

    Examples
    --------
    >>> widths = membership_widths(default_fis())
    >>> widths.shape  # 7 terms x (E, EC, output)
    (21,)
    """
    return np.array([getattr(fis, g)[v].terms[t].params[0] for g, v, t in _width_slots(fis)], dtype=float)


def with_membership_widths(fis: FuzzySystem, widths: ArrayLike) -> FuzzySystem:
    """Copy of ``fis`` with the ``gaussmf`` sigmas replaced (inverse of :func:`membership_widths`).

    Parameters
    ----------
    fis : FuzzySystem
    widths : array_like of shape (n_widths,)
        New sigmas, > 0, in :func:`membership_widths` order.

    Returns
    -------
    FuzzySystem

    Examples
    --------
    >>> fis = default_fis()
    >>> wider = with_membership_widths(fis, 1.5 * membership_widths(fis))
    >>> bool(abs(membership_widths(wider)[0] / membership_widths(fis)[0] - 1.5) < 1e-12)
    True
    """
    slots = _width_slots(fis)
    values = np.asarray(widths, dtype=float).ravel()
    if values.shape != (len(slots),):
        raise SpecError("widths", np.shape(widths), f"{len(slots)} sigmas, one per gaussmf term")
    for index, sigma in enumerate(values):
        if not (math.isfinite(sigma) and sigma > 0.0):
            raise SpecError(f"widths[{index}]", float(sigma), "a finite sigma > 0")
    groups = {"inputs": [list(v.terms) for v in fis.inputs], "outputs": [list(v.terms) for v in fis.outputs]}
    for (group, v, t), sigma in zip(slots, values):
        term = groups[group][v][t]
        groups[group][v][t] = dataclasses.replace(term, params=(float(sigma), term.params[1]))
    return dataclasses.replace(
        fis,
        inputs=tuple(dataclasses.replace(var, terms=tuple(ts)) for var, ts in zip(fis.inputs, groups["inputs"])),
        outputs=tuple(dataclasses.replace(var, terms=tuple(ts)) for var, ts in zip(fis.outputs, groups["outputs"])),
    )


def with_smooth_operators(fis: FuzzySystem) -> FuzzySystem:
    """Copy of ``fis`` with the differentiable operator set.

    AND = prod, OR = probor, implication = prod, aggregation = sum, defuzzification =
    centroid: with Gaussian terms the output is then a smooth closed-form function of
    the inputs and widths (see :func:`design.fuzzy.symbolic.fis_function`).

    Parameters
    ----------
    fis : FuzzySystem

    Returns
    -------
    FuzzySystem

    Examples
    --------
    >>> smooth = with_smooth_operators(default_fis())
    >>> smooth.and_method, smooth.implication, smooth.aggregation
    ('prod', 'prod', 'sum')
    """
    return dataclasses.replace(
        fis, and_method="prod", or_method="probor", implication="prod", aggregation="sum", defuzzification="centroid"
    )
