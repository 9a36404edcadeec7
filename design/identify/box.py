r"""The ``[uncertainty]`` box a free-space fit supports: what is known about the motor, as a box.

The fit's linearised estimate says the truth lies, at ``identify.confidence_sigma`` = c standard
errors, in the ellipsoid

.. math:: E = \{\delta : \delta^T \Sigma^{-1} \delta \le c^2\},\qquad \delta_k = \log p_k - \log \hat p_k,

Σ the covariance of the relative (log) parameters (:attr:`MotorFit.covariance`, the data's
information inverted on the directions it sees, the initial state marginalised). The smallest
axis-aligned box holding E has half-widths w_k = c √Σ_kk — the marginal standard errors, which
carry every correlation (J, b and K_T moving together on the seed's motor widen all three). A box
from the conditional errors 1/√H_kk, or from the identified parameters' errors alone, would
cut E. The spec's box is symmetric in the parameter itself, ``p̂ (1 ± u_k)``; it holds
``p̂ exp(±w_k)`` for u_k = exp(w_k) − 1.

Under the linearised Gaussian estimate the truth lies in E with probability χ²_m(c²), m the
number of box parameters estimated (0.89 for m = 5 at c = 3, 0.97 at m = 3): the box holds at
least that. It is an approximation of the estimate's distribution, as the standard errors are
(docs/identify.md), and holds only where the model fits the log.

A box cannot be built — and :attr:`IdentifiedBox.refused` says why, naming the experiment that
would resolve it — when the model does not fit the log, when a box parameter lies along a
combination the signals do not see at all (structural: no finite spread), or when its tolerance
would be 100 % or more (a practical combination, or a parameter the log barely excites). The
parameters the spec keeps (not estimated) keep the input spec's tolerance, said per row; the
estimated parameters the box has no field for (the link's, the loads') are verified at their
estimate, also said.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from fuzzimp.design.spec import Spec

__all__ = ["BOX_FIELDS", "ToleranceRow", "IdentifiedBox", "identified_box", "with_box"]

# [uncertainty] field -> the spec parameter its factor scales (K_em follows K_T: factor_parameters)
BOX_FIELDS = {"inertia": "motor.inertia", "damping": "motor.damping", "torque_constant": "motor.torque_constant",
              "resistance": "motor.resistance", "inductance": "motor.inductance"}
BLIND = 1e-6  # a parameter's component along a structural direction above this: not resolved at all
MAX_TOLERANCE = 1.0  # [uncertainty] fractions are in [0, 1)


@dataclass(frozen=True)
class ToleranceRow:
    """One ``[uncertainty]`` field: its tolerance and where it came from."""

    field: str  # the [uncertainty] field
    parameter: str  # the spec parameter it scales
    value: float  # the parameter's value in the identified spec
    tolerance: float  # the fraction written (u)
    source: str  # "estimate" (from the fit at confidence_sigma) or "spec" (the input spec's, not estimated)
    standard_error_log: float | None = None  # √Σ_kk (relative), for "estimate"
    half_width_log: float | None = None  # w = c √Σ_kk

    def text(self, sigma: float) -> str:
        if self.source == "spec":
            return (f"uncertainty.{self.field} = {self.tolerance:.4g}: the input spec's ({self.parameter} was not "
                    "estimated)")
        return (f"uncertainty.{self.field} = {self.tolerance:.4g}: {self.parameter}'s marginal standard error "
                f"{100 * self.standard_error_log:.3g} % x {sigma:g} = +/-{100 * self.half_width_log:.3g} % in log "
                f"terms, exp({self.half_width_log:.4g}) - 1")


@dataclass(frozen=True)
class IdentifiedBox:
    """The box :func:`identified_box` built (or why it could not)."""

    sigma: float
    rows: tuple[ToleranceRow, ...]
    refused: str = ""  # why no box was built ("" when it was)
    coverage: float | None = None  # χ²_m(c²): the probability the linearised estimate gives the box at least
    estimated_outside: tuple[str, ...] = ()  # estimated parameters the box has no field for

    @property
    def built(self) -> bool:
        return not self.refused

    def record(self) -> dict:
        return {"built": self.built, "refused": self.refused or None, "confidence_sigma": self.sigma,
                "coverage_at_least": self.coverage,
                "method": "the smallest box holding the linearised estimate's confidence ellipsoid "
                          "(marginal standard errors x confidence_sigma, in log terms), made symmetric",
                "fields": [{"field": r.field, "parameter": r.parameter, "value": r.value, "tolerance": r.tolerance,
                            "source": r.source, "standard_error_log": r.standard_error_log,
                            "half_width_log": r.half_width_log} for r in self.rows],
                "estimated_outside_the_box": list(self.estimated_outside)}


def _experiment(signals: tuple[str, ...]) -> str:
    """The experiment most likely to resolve what this log did not."""
    if "current" not in signals:
        return "log the motor current too (it separates the electrical from the mechanical parameters)"
    if "speed" not in signals and "position" not in signals:
        return "log the speed or the position too"
    return ("a longer log or a richer command (more switching of the PRBS, a larger amplitude within the "
            "command limit, holds as long as the mechanical time constant)")


def identified_box(names: tuple[str, ...], values: np.ndarray, covariance: np.ndarray, blind: np.ndarray,
                   spec: Spec, signals: tuple[str, ...], model_fits: bool) -> IdentifiedBox:
    """The ``[uncertainty]`` box of a free-space fit (module docstring).

    ``names``/``values``: the estimated parameters and their estimates; ``covariance``: Σ of their
    log values; ``blind``: each one's component along the structural directions; ``spec``: the
    input spec (its tolerances for what was not estimated, ``identify.confidence_sigma``).

    Examples
    --------
    Two parameters known to 1 % each but correlated by 0.9: the box is the marginal 3 %, wider
    than either conditional error (0.44 %) would give.

    >>> from fuzzimp.design.spec import Spec
    >>> cov = 1e-4 * np.array([[1.0, 0.9], [0.9, 1.0]])
    >>> box = identified_box(("motor.inertia", "motor.damping"), np.array([1.0, 1.0]), cov, np.zeros(2),
    ...                      Spec(), ("speed", "current"), True)
    >>> [(r.field, round(r.tolerance, 5), r.source) for r in box.rows][:3]
    [('inertia', 0.03045, 'estimate'), ('damping', 0.03045, 'estimate'), ('torque_constant', 0.025, 'spec')]
    """
    sigma = float(spec.identify.confidence_sigma)
    index = {name: k for k, name in enumerate(names)}
    rows: list[ToleranceRow] = []
    problems: list[str] = []
    estimated_in_box = 0
    for field, parameter in BOX_FIELDS.items():
        value = float(values[index[parameter]]) if parameter in index else _spec_value(spec, parameter)
        if parameter not in index:
            rows.append(ToleranceRow(field, parameter, value, float(getattr(spec.uncertainty, field)), "spec"))
            continue
        k = index[parameter]
        estimated_in_box += 1
        if blind[k] >= BLIND:
            problems.append(f"{parameter} lies along a combination the measured signals do not see at all "
                            "(structural): no spread bounds it")
            continue
        error = math.sqrt(max(float(covariance[k, k]), 0.0))
        width = sigma * error
        tolerance = math.expm1(width)
        if not tolerance < MAX_TOLERANCE:
            problems.append(f"{parameter}'s tolerance at {sigma:g} standard errors would be +/-{100 * tolerance:.3g} % "
                            f"(marginal standard error {100 * error:.3g} % in log terms), beyond the box's 100 %")
            continue
        rows.append(ToleranceRow(field, parameter, value, tolerance, "estimate", error, width))
    outside = tuple(n for n in names if n not in BOX_FIELDS.values() and n != "motor.emf_constant")
    if not model_fits:
        problems.insert(0, "the model does not fit the log (identify.json fit_quality), so its standard errors "
                           "do not hold")
    if problems:
        why = "; ".join(problems)
        if model_fits:
            why += f". To resolve it: {_experiment(signals)}"
        return IdentifiedBox(sigma, tuple(rows), refused=why, estimated_outside=outside)
    coverage = float(chi2.cdf(sigma * sigma, estimated_in_box)) if estimated_in_box else None
    return IdentifiedBox(sigma, tuple(rows), coverage=coverage, estimated_outside=outside)


def _spec_value(spec: Spec, parameter: str) -> float:
    section, field = parameter.split(".", 1)
    return float(getattr(getattr(spec, section), field))


def with_box(spec: Spec, box: IdentifiedBox) -> Spec:
    """``spec`` with the box's tolerances as its ``[uncertainty]`` (the law's tolerances kept);
    ``spec`` unchanged when no box was built."""
    if not box.built:
        return spec
    return dataclasses.replace(spec, uncertainty=dataclasses.replace(
        spec.uncertainty, **{r.field: float(r.tolerance) for r in box.rows}))
