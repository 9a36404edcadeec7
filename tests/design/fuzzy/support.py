"""Tolerances, hypothesis settings and fixture texts shared by the fuzzy tests."""

from __future__ import annotations

from hypothesis import HealthCheck, settings

from fuzzimp.design.fuzzy import FuzzySystem, LinguisticVariable, MembershipFunction, Rule

#: CasADi transcriptions against the NumPy engine (brief: 1e-9; we see ~1e-15).
CASADI_ATOL = 1e-9
#: Closed-form exact mode against an independent 1,000,001-point trapezoid reference:
#: the reference's own error is (b - a) h^2 max|mu"| / 12 ~ 3e-11 for h = 2e-6.
EXACT_CENTROID_ATOL = 1e-9
#: MATLAB's documentation prints evalfis results to 4 decimals.
MATLAB_DOC_ATOL = 5e-5

#: Property tests: reproducible (derandomize) and free of wall-clock deadlines.
PROPERTY = settings(derandomize=True, max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])

#: MATLAB's shipped tipper.fis, written with the liberties MATLAB's reader accepts:
#: comments, spaces around '=', no Version key, float-formatted counts and indices,
#: MFs out of order and an extra [System] key.
TIPPER_FIS = """\
% Tipping problem from the Fuzzy Logic Toolbox examples
[System]
Name = 'tipper'
Type='mamdani'
NumInputs=2.0
NumOutputs=1
NumRules=3
AndMethod='min'
OrMethod='max'
ImpMethod='min'
AggMethod='max'
DefuzzMethod='centroid'
DisableStructuralChecks=0   # unknown to this engine; carries no inference semantics

[Input1]
Name='service'
Range=[0 10]
NumMFs=3
MF3='excellent':'gaussmf',[1.5 10]
MF1='poor':'gaussmf',[1.5 0]
MF2='good':'gaussmf',[1.5 5]

[Input2]
Name='food'
Range=[0 10]
NumMFs=2
MF1='rancid':'trapmf',[0 0 1 3]
MF2='delicious':'trapmf',[7 9 10 10]

[Output1]
Name='tip'
Range=[0 30]
NumMFs=3
MF1='cheap':'trimf',[0 5 10]
MF2='average':'trimf',[10 15 20]
MF3='generous':'trimf',[20 25 30]

[Rules]
1 1, 1 (1) : 2
2 0, 2 (1) : 1
3 2.0, 3 (1) : 2
"""

#: evalfis(readfis('tipper'), [2 1; 4 5; 7 8]) from MathWorks' evalfis reference page.
TIPPER_MATLAB = (((2.0, 1.0), 7.0169), ((4.0, 5.0), 14.4585), ((7.0, 8.0), 20.3414))


def feature_rich_fis() -> FuzzySystem:
    """Every shape, NOT and don't-care terms, weights, OR, two outputs, non-default operators."""
    shapes = [
        MembershipFunction("g", "gaussmf", (0.3, -0.2)),
        MembershipFunction("t", "trimf", (-1.0, 0.0, 1.0)),
        MembershipFunction("p", "trapmf", (-1.0, -0.5, 0.5, 1.0)),
        MembershipFunction("b", "gbellmf", (0.4, 2.5, 0.1)),
        MembershipFunction("g2", "gauss2mf", (0.2, -0.3, 0.25, 0.3)),
        MembershipFunction("s", "sigmf", (7.5, 0.1)),
        MembershipFunction("sm", "smf", (-0.8, 0.6)),
        MembershipFunction("z", "zmf", (-0.6, 0.8)),
        MembershipFunction("pi", "pimf", (-1.0, -0.2, 0.2, 1.0)),
    ]
    inputs = (LinguisticVariable("u", (-1.0, 1.0), tuple(shapes)), LinguisticVariable("v", (-2.5, 0.125), tuple(shapes[:3])))
    outputs = (LinguisticVariable("y", (-1.0, 1.0), tuple(shapes[:2])), LinguisticVariable("w", (0.0, 1e-3), (shapes[1],)))
    rules = (Rule((1, -3), (2, 0), 0.25, "or"), Rule((0, 2), (-1, 1), 1.0, "and"), Rule((9, 0), (0, 1), 0.1 + 0.2))
    return FuzzySystem("all_features", inputs, outputs, rules, "prod", "probor", "prod", "probor", "bisector")
