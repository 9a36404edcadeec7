"""What the design optimisation works on: the variables and their scaling.

The transcription into an NLP (:mod:`~fuzzimp.design.optimisation.transcription`) and the solve
loop (:mod:`~fuzzimp.design.optimisation.optimise`) are built from the pieces here; nothing in this
module knows about CasADi's solvers. The rules shared with the verification (eq. 22, the
stiffness grid, the plant cases, the goals) are in :mod:`fuzzimp.design.requirements`.

* :class:`DesignSpace` — the ``[design]`` variables, each mapped to an entry of the loop's
  parameter vector ``p`` (:data:`design.model.loop.PARAMETER_NAMES`) or of the damping-law vector
  ``q`` (:func:`design.model.damping.law_parameters_for`), and scaled to O(1) by its bounds:
  ``v = lo + (hi − lo) u`` or, for positive bounds spanning at least
  :data:`LOG_SCALE_RATIO`, ``v = lo (hi/lo)^u``, so ``u ∈ [0, 1]`` either way.
* :func:`apply_design` — the spec with design values written into it.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fuzzimp.design.model.damping import LAW_PARAMETERS, law_parameters_for
from fuzzimp.errors import SpecError
from fuzzimp.design.model.loop import PARAMETERS
from fuzzimp.design.spec import DESIGN_VARIABLES, Spec

__all__ = [
    "LOG_SCALE_RATIO",
    "DesignSpace",
    "apply_design",
    "design_space",
    "design_values",
]

LOG_SCALE_RATIO = 10.0  # bounds 0 < lo with hi/lo at least this are scaled logarithmically
_DIRECT = {  # design variable -> loop parameter of the same quantity
    "impedance.mass": "impedance_mass",
    "impedance.damping": "impedance_damping",
    "impedance.stiffness": "impedance_stiffness",
    "pid.kp": "kp",
    "pid.ki": "ki",
    "pid.kd": "kd",
    "fuzzy.damping_min": "damping_min",
    "fuzzy.damping_max": "damping_max",
}
_WIDTH = re.compile(r"^fuzzy\.widths\[(\d+)\]$")


def _target(name: str) -> tuple[str, int]:
    """Where a design variable enters the graph: ("p", index) or ("q", index)."""
    if name in _DIRECT:
        return "p", PARAMETERS[_DIRECT[name]]
    field = name.removeprefix("fuzzy.")
    if field in LAW_PARAMETERS:
        return "q", LAW_PARAMETERS.index(field)
    match = _WIDTH.match(name)
    if match:
        return "q", len(LAW_PARAMETERS) + int(match.group(1))
    raise SpecError("design.variables", name, "one of " + ", ".join(DESIGN_VARIABLES[:11]) + ", fuzzy.widths[k]")


@dataclass(frozen=True, slots=True)
class DesignSpace:
    """Design variables, their bounds and their scaling to ``u ∈ [0, 1]``.

    Attributes
    ----------
    names : tuple of str
        Spec fields (:data:`design.spec.DESIGN_VARIABLES`), in ``[design] variables`` order.
    lower, upper : ndarray (n,)
        Bounds in the variables' own units.
    logarithmic : ndarray of bool (n,)
        Whether ``u`` maps logarithmically (positive bounds spanning a ratio >= LOG_SCALE_RATIO).
    targets : tuple of (str, int)
        ``("p", k)`` or ``("q", k)``: the graph entry each variable sets.
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    logarithmic: np.ndarray
    targets: tuple[tuple[str, int], ...]

    @property
    def size(self) -> int:
        return len(self.names)

    def to_unit(self, values: Sequence[float]) -> np.ndarray:
        """Scaled coordinates ``u`` (0 at the lower bound, 1 at the upper) of design values."""
        v = np.asarray(values, float)
        span = self.upper - self.lower
        linear = np.divide(v - self.lower, span, out=np.zeros_like(v), where=span > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            logs = np.log(np.where(self.logarithmic, v / self.lower, 1.0)) / np.log(
                np.where(self.logarithmic, self.upper / self.lower, math.e))
        return np.where(self.logarithmic, logs, linear)

    def from_unit(self, u, exp=np.exp):
        """Design values of scaled coordinates (numbers, or CasADi expressions with ``exp=ca.exp``)."""
        lo, hi = self.lower, self.upper
        out = []
        for k in range(self.size):
            if self.logarithmic[k]:
                out.append(lo[k] * exp(u[k] * math.log(hi[k] / lo[k])))
            else:
                out.append(lo[k] + (hi[k] - lo[k]) * u[k])
        return out


def design_space(spec: Spec) -> DesignSpace:
    """The spec's ``[design]`` variables as a :class:`DesignSpace`.

    Raises
    ------
    SpecError
        A fuzzy membership width is a variable while the table controller is selected (the
        table is precomputed from the spec's widths, so they do not enter the graph).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> space = design_space(Spec())
    >>> space.names[:2], space.logarithmic.tolist()[:2]  # B_t and M_t span decades: log-scaled
    (('impedance.damping', 'impedance.mass'), [True, True])
    """
    d = spec.design
    lower, upper = np.array(d.lower, float), np.array(d.upper, float)
    logarithmic = (lower > 0) & (upper >= LOG_SCALE_RATIO * lower)
    targets = []
    for k, name in enumerate(d.variables):
        if _WIDTH.match(name) and spec.fuzzy.controller == "table":
            raise SpecError(f"design.variables[{k}]", name, "no membership widths with fuzzy.controller = \"table\"",
                            "the table is precomputed from fuzzy.widths; design with controller = \"continuous\"")
        targets.append(_target(name))
    return DesignSpace(tuple(d.variables), lower, upper, logarithmic, tuple(targets))


def _base_widths(spec: Spec) -> np.ndarray:
    return law_parameters_for(spec)[len(LAW_PARAMETERS):]


def design_values(spec: Spec, names: Sequence[str]) -> np.ndarray:
    """Current values of design variables in a spec.

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> design_values(Spec(), ["impedance.damping", "pid.kp"]).tolist()
    [0.1, 150.0]
    """
    widths = _base_widths(spec) if spec.fuzzy.enabled else np.zeros(0)
    out = []
    for name in names:
        match = _WIDTH.match(name)
        if match:
            out.append(float(widths[int(match.group(1))]))
        else:
            section, _, field = name.partition(".")
            out.append(float(getattr(getattr(spec, section), field)))
    return np.array(out)


def apply_design(spec: Spec, parameters: Mapping[str, float]) -> Spec:
    """The spec with design values applied (``dataclasses.replace`` section by section).

    Parameters
    ----------
    spec : Spec
    parameters : mapping
        ``{"impedance.damping": 0.45, "fuzzy.widths[3]": 0.2, ...}``; names from
        :data:`design.spec.DESIGN_VARIABLES`.

    Raises
    ------
    SpecError
        An unknown name, a non-finite value, or a value the spec section rejects.

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> spec = apply_design(Spec(), {"impedance.damping": 0.45, "pid.ki": 14.0})
    >>> spec.impedance.damping, spec.pid.ki, spec.pid.kp
    (0.45, 14.0, 150.0)
    """
    changes: dict[str, dict[str, object]] = {}
    widths: np.ndarray | None = None
    for name, value in parameters.items():
        if name not in DESIGN_VARIABLES:
            raise SpecError("design parameter", name, "one of " + ", ".join(DESIGN_VARIABLES[:11]) + ", fuzzy.widths[k]")
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not math.isfinite(value):
            raise SpecError(name, value, "a finite number")
        match = _WIDTH.match(name)
        if match:
            if not spec.fuzzy.enabled:
                raise SpecError(name, value, "a width of an enabled [fuzzy] controller", "set fuzzy.enabled = true")
            if widths is None:
                widths = _base_widths(spec).copy()
            widths[int(match.group(1))] = float(value)
            continue
        section, _, field = name.partition(".")
        changes.setdefault(section, {})[field] = float(value)
    if widths is not None:
        changes.setdefault("fuzzy", {})["widths"] = tuple(float(w) for w in widths)
    sections = {section: dataclasses.replace(getattr(spec, section), **fields) for section, fields in changes.items()}
    return dataclasses.replace(spec, **sections)
