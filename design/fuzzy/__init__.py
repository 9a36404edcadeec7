"""Fuzzy inference engine of the toolkit: Mamdani systems, evaluation, CasADi, .fis files.

Public API
----------
Specs (frozen, validated dataclasses)
    :class:`MembershipFunction`, :class:`LinguisticVariable`, :class:`Rule`,
    :class:`FuzzySystem`; :func:`default_fis` (the seed's damping controller, rule table
    :data:`DAMPING_RULE_TABLE` with rows = force error E, columns = change of error EC).
Membership functions (NumPy or CasADi, MATLAB parameter order)
    :func:`gaussmf`, :func:`trimf`, :func:`trapmf`, :func:`gbellmf`, :func:`gauss2mf`,
    :func:`sigmf`, :func:`smf`, :func:`zmf`, :func:`pimf`.
Evaluation (NumPy, vectorised)
    :func:`evaluate` with ``mode="matlab"`` (evalfis, 101-point output grid) or
    ``mode="exact"`` (continuous defuzzification); :class:`FisEvaluator` for repeated calls.
CasADi
    :func:`fis_function` (``method="smooth"`` closed form or ``"matlab"`` grid,
    optional symbolic ``widths`` input), :func:`fis_expression`.
MATLAB .fis files
    :func:`parse_fis` (text), :func:`read_fis` (text or path object), :func:`write_fis`.
Quantized table controller (eqs. 23-30 of the seed)
    :class:`QuantizerSpec`, :func:`build_table_controller` -> :class:`TableController`,
    :func:`table_output` (NumPy), :func:`table_function` (CasADi),
    :func:`quantization_levels`, :func:`approximation_error`.

Semantics (orientation of the rule table, the two evaluation modes, error bounds) are
documented in ``docs/fuzzy.md``.
"""

from fuzzimp.design.fuzzy.exact import EXACT_FALLBACK_POINTS
from fuzzimp.design.fuzzy.inference import EVALUATION_MODES, FisEvaluator, aggregated_membership, evaluate, firing_strengths
from fuzzimp.design.fuzzy.plan import MATLAB_POINTS, output_grid
from fuzzimp.design.fuzzy.membership import (
    MEMBERSHIP_SHAPES,
    gauss2mf,
    gaussmf,
    gbellmf,
    membership_value,
    pimf,
    sigmf,
    smf,
    trapmf,
    trimf,
    zmf,
)
from fuzzimp.design.fuzzy.fisfile import parse_fis, read_fis, write_fis
from fuzzimp.design.fuzzy.quantization import (
    ApproximationError,
    QuantizerSpec,
    TableController,
    approximation_error,
    build_table_controller,
    level_coordinates,
    quantization_levels,
    quantize,
    table_function,
    table_output,
)
from fuzzimp.design.fuzzy.symbolic import FIS_METHODS, fis_expression, fis_function, require_smooth
from fuzzimp.design.fuzzy.system import (
    AGGREGATION_METHODS,
    AND_METHODS,
    CONNECTIVES,
    DAMPING_RULE_TABLE,
    DEFUZZIFICATION_METHODS,
    IMPLICATION_METHODS,
    OR_METHODS,
    SEVEN_TERMS,
    FuzzySystem,
    LinguisticVariable,
    MembershipFunction,
    Rule,
    default_fis,
    gaussian_sigma_for_spacing,
    membership_widths,
    rule_table,
    with_membership_widths,
    with_smooth_operators,
)

__all__ = [
    # specs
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
    "SEVEN_TERMS",
    "DAMPING_RULE_TABLE",
    "AND_METHODS",
    "OR_METHODS",
    "IMPLICATION_METHODS",
    "AGGREGATION_METHODS",
    "DEFUZZIFICATION_METHODS",
    "CONNECTIVES",
    # membership functions
    "MEMBERSHIP_SHAPES",
    "membership_value",
    "gaussmf",
    "trimf",
    "trapmf",
    "gbellmf",
    "gauss2mf",
    "sigmf",
    "smf",
    "zmf",
    "pimf",
    # numpy evaluation
    "EVALUATION_MODES",
    "MATLAB_POINTS",
    "EXACT_FALLBACK_POINTS",
    "FisEvaluator",
    "evaluate",
    "firing_strengths",
    "aggregated_membership",
    "output_grid",
    # casadi
    "FIS_METHODS",
    "fis_function",
    "fis_expression",
    "require_smooth",
    # .fis files
    "parse_fis",
    "read_fis",
    "write_fis",
    # quantized table controller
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
