"""Independent implementations used only as test oracles (scikit-fuzzy, simpful).

Neither library is imported by the toolkit; they re-derive the same 49-rule system from
its :class:`FuzzySystem` description so the comparison is spec-to-answer, not code-to-code.
"""

from __future__ import annotations

import numpy as np

from fuzzimp.design.fuzzy import FuzzySystem


def skfuzzy_simulation(fis: FuzzySystem, universe_points: int):
    """scikit-fuzzy ControlSystemSimulation of a two-input gaussmf system.

    scikit-fuzzy samples every membership function on its universe and interpolates
    linearly; implication is always min and aggregation max (per term, then over terms).
    """
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    def variable(cls, var, **kwargs):
        universe = np.linspace(var.range[0], var.range[1], universe_points)
        v = cls(universe, var.name, **kwargs)
        for term in var.terms:
            sigma, centre = term.params
            v[term.name] = fuzz.gaussmf(universe, centre, sigma)
        return v

    inputs = [variable(ctrl.Antecedent, v) for v in fis.inputs]
    output = variable(ctrl.Consequent, fis.outputs[0], defuzzify_method=fis.defuzzification)
    and_func = np.fmin if fis.and_method == "min" else np.multiply
    rules = []
    for rule in fis.rules:
        (i, j), (k,) = rule.antecedent, rule.consequent
        antecedent = inputs[0][fis.inputs[0].terms[i - 1].name] & inputs[1][fis.inputs[1].terms[j - 1].name]
        rules.append(ctrl.Rule(antecedent, output[fis.outputs[0].terms[k - 1].name], and_func=and_func))
    system = ctrl.ControlSystem(rules)
    return ctrl.ControlSystemSimulation(system, cache=False), [v.label for v in inputs], output.label


def skfuzzy_evaluate(fis: FuzzySystem, points: np.ndarray, universe_points: int) -> np.ndarray:
    """Outputs of the scikit-fuzzy oracle at ``points`` (N, 2), shape (N,)."""
    simulation, names, out = skfuzzy_simulation(fis, universe_points)
    values = []
    for row in points:
        for name, value in zip(names, row):
            simulation.input[name] = float(value)
        simulation.compute()
        values.append(simulation.output[out])
    return np.array(values)


def simpful_system(fis: FuzzySystem):
    """simpful Mamdani system of a two-input gaussmf AND system (min implication, max aggregation)."""
    import simpful as sf

    system = sf.FuzzySystem(show_banner=False, verbose=False, operators=["AND_PRODUCT"] if fis.and_method == "prod" else None)
    for var in fis.inputs + fis.outputs:
        sets = [sf.GaussianFuzzySet(mu=t.params[1], sigma=t.params[0], term=t.name) for t in var.terms]
        system.add_linguistic_variable(var.name, sf.LinguisticVariable(sets, universe_of_discourse=list(var.range)))
    a, b = fis.inputs
    out = fis.outputs[0]
    rules = [
        f"IF ({a.name} IS {a.terms[r.antecedent[0] - 1].name}) AND ({b.name} IS {b.terms[r.antecedent[1] - 1].name}) "
        f"THEN ({out.name} IS {out.terms[r.consequent[0] - 1].name})"
        for r in fis.rules
    ]
    system.add_rules(rules, verbose=False)
    return system


def simpful_evaluate(fis: FuzzySystem, points: np.ndarray, subdivisions: int = 101) -> np.ndarray:
    """simpful Mamdani outputs; with 101 subdivisions its centroid is MATLAB's discrete one."""
    system = simpful_system(fis)
    values = []
    for row in points:
        for var, value in zip(fis.inputs, row):
            system.set_variable(var.name, float(value), verbose=False)
        values.append(system.Mamdani_inference([fis.outputs[0].name], subdivisions=subdivisions, ignore_warnings=True)[fis.outputs[0].name])
    return np.array(values)
