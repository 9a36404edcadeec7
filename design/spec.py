"""The whole specification (:class:`Spec`) and its TOML form: mapping, text, hash, overrides.

The sections, one frozen dataclass per physical concept with its units beside each field, are
in :mod:`fuzzimp.design.spec_sections` and importable from here as well. An invalid spec cannot
be constructed: every ``__post_init__`` raises :class:`~fuzzimp.errors.SpecError` naming
``section.field``, the value and what is allowed. Variants come from
:func:`dataclasses.replace` (or :func:`apply_overrides` on the mapping form).

The TOML contract (section and key names) is the sections' field names; :func:`spec_from_mapping`
rejects unknown sections and keys by name, and :func:`spec_to_toml` writes a file that reads
back to an equal spec.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from fuzzimp.errors import SpecError
from fuzzimp.design.spec_sections import (
    DESIGN_VARIABLES,
    FUZZY_WIDTHS,
    IDENTIFIABLE,
    SCENARIO_KINDS,
    STABILITY_CONSTRAINTS,
    Compute,
    Controller,
    DesignProblem,
    Environment,
    Fuzzy,
    Goals,
    Identification,
    ImpedanceTarget,
    Loads,
    Motor,
    Pid,
    Scenario,
    Transmission,
    Uncertainty,
    Verification,
    unit_of,
)

__all__ = [
    "Motor",
    "Transmission",
    "Loads",
    "ImpedanceTarget",
    "Environment",
    "Pid",
    "Controller",
    "Scenario",
    "Goals",
    "Uncertainty",
    "Verification",
    "Fuzzy",
    "DesignProblem",
    "Identification",
    "IDENTIFIABLE",
    "DESIGN_VARIABLES",
    "FUZZY_WIDTHS",
    "Spec",
    "SCENARIO_KINDS",
    "spec_from_mapping",
    "spec_to_mapping",
    "spec_to_toml",
    "spec_hash",
    "field_unit",
    "apply_overrides",
    "parse_override",
]


_SECTIONS: dict[str, type] = {
    "motor": Motor,
    "transmission": Transmission,
    "loads": Loads,
    "impedance": ImpedanceTarget,
    "environment": Environment,
    "pid": Pid,
    "controller": Controller,
    "scenario": Scenario,
    "goals": Goals,
    "uncertainty": Uncertainty,
    "verify": Verification,
    "fuzzy": Fuzzy,
    "design": DesignProblem,
    "compute": Compute,
    "identify": Identification,
}
# Sections that choose how a result is computed, not what it is: left out of the spec hash, so a
# verdict computed on the VM and one compiled (equal to 1e-12) belong to the same spec ([identify]
# only says how `fimp identify` estimates a new spec).
HASH_EXCLUDED = ("compute", "identify")


@dataclass(frozen=True, slots=True)
class Spec:
    """The whole specification: axis, loads, target impedance, environment, controller, scenario."""

    motor: Motor = field(default_factory=Motor)
    transmission: Transmission = field(default_factory=Transmission)
    loads: Loads = field(default_factory=Loads)
    impedance: ImpedanceTarget = field(default_factory=ImpedanceTarget)
    environment: Environment = field(default_factory=Environment)
    pid: Pid = field(default_factory=Pid)
    controller: Controller = field(default_factory=Controller)
    scenario: Scenario = field(default_factory=Scenario)
    goals: Goals = field(default_factory=Goals)
    uncertainty: Uncertainty = field(default_factory=Uncertainty)
    verify: Verification = field(default_factory=Verification)
    fuzzy: Fuzzy = field(default_factory=Fuzzy)
    design: DesignProblem = field(default_factory=DesignProblem)
    compute: Compute = field(default_factory=Compute)
    identify: Identification = field(default_factory=Identification)

    def __post_init__(self) -> None:
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise SpecError(name, getattr(self, name), f"a {cls.__name__}")
        for k, name in enumerate(self.design.variables):
            if name.startswith("fuzzy.") and not self.fuzzy.enabled:
                raise SpecError(f"design.variables[{k}]", name, "a non-fuzzy variable while fuzzy.enabled = false",
                                "enable [fuzzy] or drop the variable")
        for name in ("fuzzy_error_range", "fuzzy_change_range"):
            if getattr(self.uncertainty, name) > 0 and not self.fuzzy.enabled:
                raise SpecError(f"uncertainty.{name}", getattr(self.uncertainty, name),
                                "0 while fuzzy.enabled = false (it is a tolerance of the fuzzy law's "
                                "quantization range)", "enable [fuzzy] or set it to 0")
        if self.scenario.kind in ("retract", "moving_surface") and (
            self.scenario.retract_time >= self.scenario.duration
        ):
            raise SpecError(
                "scenario.retract_time", self.scenario.retract_time,
                f"< scenario.duration = {self.scenario.duration}",
            )
        _require_whole_samples(self.controller.sample_time, self.scenario.duration)

    def with_fixed_damping(self, design: "DesignProblem | None" = None) -> "Spec":
        """Copy with the fuzzy law off (B(k) = B_t), without the law's tolerances, and with
        ``design`` as its [design] section (default: the default one, as the fuzzy variables
        are invalid with the law off)."""
        u = dataclasses.replace(self.uncertainty, fuzzy_error_range=0.0, fuzzy_change_range=0.0)
        return dataclasses.replace(self, fuzzy=dataclasses.replace(self.fuzzy, enabled=False), uncertainty=u,
                                   design=DesignProblem() if design is None else design)

    def with_stiffness(self, env_stiffness: float) -> "Spec":
        """Copy with a different nominal environment stiffness K_e [N m/rad]."""
        return dataclasses.replace(
            self, environment=dataclasses.replace(self.environment, stiffness=float(env_stiffness))
        )


MIN_SAMPLES = 10  # samples per scenario: fewer cannot resolve a contact transient (nor fill the metrics' windows)
SAMPLE_RTOL = 1e-9  # duration / sample_time must be a whole number to this relative tolerance


def _require_whole_samples(sample_time: float, duration: float) -> None:
    """``duration`` is a whole number (at least :data:`MIN_SAMPLES`) of ``sample_time`` samples.

    The controller runs at T_s for the whole scenario: a fractional last sample would be dropped
    or added silently (every time-based goal shifts with it), and a T_s longer than the scenario
    leaves nothing to simulate.
    """
    count = duration / sample_time
    whole = round(count) if math.isfinite(count) else 0
    if whole >= MIN_SAMPLES and abs(whole * sample_time - duration) <= SAMPLE_RTOL * duration:
        return
    if not math.isfinite(count):
        advice = "more than can be counted: use a longer controller.sample_time"
    elif whole < MIN_SAMPLES:
        advice = f"too few: use controller.sample_time <= {duration / MIN_SAMPLES:g} s"
    else:
        advice = (f"not a whole number: use scenario.duration = {whole * sample_time:.10g} s "
                  f"or controller.sample_time = {duration / whole:.10g} s")
    raise SpecError(
        "controller.sample_time", sample_time,
        f"a divisor of scenario.duration = {duration:g} s giving at least {MIN_SAMPLES} samples",
        f"{duration:g} / {sample_time:g} = {count:.10g} samples, {advice}",
    )


# --------------------------------------------------------------------------- mapping / TOML


def _printable(value: Any) -> Any:
    """``value`` for an error message, or a placeholder when Python refuses to print it (an
    integer of more than ``sys.get_int_max_str_digits()`` digits)."""
    try:
        repr(value)
    except ValueError:
        return "<a number too long to print>"
    return value


def _key_text(key: Any) -> str:
    """A TOML key for a message: as written, or quoted when it holds a line break or other
    non-printable character (a quoted TOML key may), so the message stays one line."""
    return key if isinstance(key, str) and key.isprintable() else repr(key)


def _float(name: str, raw: Any, whole: Any) -> float:
    """``raw`` (an int or float) as a float; an integer beyond the float range is refused."""
    try:
        return float(raw)
    except OverflowError:
        raise SpecError(name, _printable(whole), "numbers within ±1.8e308 (a float)") from None


def _coerce(section: str, key: str, raw: Any, default: Any, element: type | None = None) -> Any:
    """Convert a TOML value to the type of the field's default, or raise SpecError.

    ``element`` marks a variable-length list field (``LIST_FIELDS`` of the dataclass) and gives
    the type of its items.
    """
    name = f"{section}.{key}"
    if element is not None:
        if not isinstance(raw, (list, tuple)):
            raise SpecError(name, _printable(raw), f"a list of {'strings' if element is str else 'numbers'}")
        out = []
        for item in raw:
            if element is str:
                if not isinstance(item, str):
                    raise SpecError(name, _printable(raw), "a list of strings")
                out.append(item)
            else:
                if isinstance(item, bool) or not isinstance(item, (int, float)):
                    raise SpecError(name, _printable(raw), "a list of numbers")
                out.append(_float(name, item, raw))
        return tuple(out)
    if isinstance(default, bool):
        if not isinstance(raw, bool):
            raise SpecError(name, _printable(raw), "true or false")
        return raw
    if isinstance(default, int):
        if isinstance(raw, bool) or not isinstance(raw, int):
            if isinstance(raw, float) and raw.is_integer():
                return int(raw)
            raise SpecError(name, _printable(raw), "an integer")
        if _printable(raw) is not raw:
            raise SpecError(name, _printable(raw), "an integer of at most 64 bits")
        return raw
    if isinstance(default, float):
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise SpecError(name, _printable(raw), "a number")
        return _float(name, raw, raw)
    if isinstance(default, str):
        if not isinstance(raw, str):
            raise SpecError(name, _printable(raw), "a string")
        return raw
    if isinstance(default, tuple):
        if not isinstance(raw, (list, tuple)) or len(raw) != len(default):
            raise SpecError(name, _printable(raw), f"a list of {len(default)} numbers")
        out = []
        for item in raw:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise SpecError(name, _printable(raw), f"a list of {len(default)} numbers")
            out.append(_float(name, item, raw))
        return tuple(out)
    raise SpecError(name, _printable(raw), "a supported value")  # pragma: no cover - every field is typed


def _section_from_mapping(cls: type, section: str, data: Any) -> Any:
    if not isinstance(data, Mapping):
        raise SpecError(section, _printable(data), "a table of keys")
    defaults = cls()
    known = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, raw in data.items():
        if key in getattr(cls, "REPLACED", {}):
            raise SpecError(f"{section}.{key}", _printable(raw), cls.REPLACED[key], "a key of earlier versions")
        if key not in known:
            raise SpecError(f"{section}.{_key_text(key)}", _printable(raw), "a known key: " + ", ".join(known),
                            "unknown key")
        kwargs[key] = _coerce(section, key, raw, getattr(defaults, key), getattr(cls, "LIST_FIELDS", {}).get(key))
    return cls(**kwargs)


def spec_from_mapping(data: Mapping[str, Any]) -> Spec:
    """Build a :class:`Spec` from a parsed TOML mapping; missing keys take the defaults.

    Raises
    ------
    SpecError
        Unknown section or key, wrong type, or a value outside what the field allows.

    Examples
    --------
    >>> spec = spec_from_mapping({"pid": {"kp": 200.0}})
    >>> spec.pid.kp, spec.pid.kd  # every key not given takes the default
    (200.0, 80.0)
    >>> spec_from_mapping({"pid": {"gain": 1.0}})
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: pid.gain = 1.0 is invalid: expected a known key: kp, ki, kd, ... (unknown key)
    """
    if not isinstance(data, Mapping):
        raise SpecError("<spec>", _printable(data), "a TOML table")
    sections = {}
    for section, content in data.items():
        if section not in _SECTIONS:
            raise SpecError(_key_text(section), "[...]", "a known section: " + ", ".join(_SECTIONS), "unknown section")
        sections[section] = _section_from_mapping(_SECTIONS[section], section, content)
    return Spec(**sections)


def spec_to_mapping(spec: Spec) -> dict[str, dict[str, Any]]:
    """Plain nested dict of a spec (tuples as lists), the inverse of :func:`spec_from_mapping`.

    Examples
    --------
    >>> mapping = spec_to_mapping(Spec())
    >>> mapping["motor"]["inertia"], spec_from_mapping(mapping) == Spec()
    (0.01, True)
    """
    out: dict[str, dict[str, Any]] = {}
    for section in _SECTIONS:
        obj = getattr(spec, section)
        out[section] = {
            f.name: (list(v) if isinstance(v := getattr(obj, f.name), tuple) else v)
            for f in dataclasses.fields(obj)
        }
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # shortest round-tripping form
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def spec_to_toml(spec: Spec) -> str:
    """TOML text of a spec; ``spec_from_mapping(tomllib.loads(text)) == spec``.

    Examples
    --------
    >>> import tomllib
    >>> text = spec_to_toml(Spec())
    >>> spec_from_mapping(tomllib.loads(text)) == Spec()  # reads back to an equal spec
    True
    """
    lines = []
    for section, content in spec_to_mapping(spec).items():
        lines.append(f"[{section}]")
        lines.extend(f"{key} = {_toml_value(value)}" for key, value in content.items())
        lines.append("")
    return "\n".join(lines)


def field_unit(path: str) -> str:
    """The unit of a spec field named ``section.key`` (or ``section.key[k]``, an item of a list
    field): "" for a dimensionless or non-numeric field, or a name that is not a spec field.

    Examples
    --------
    >>> field_unit("impedance.damping"), field_unit("pid.kp"), field_unit("fuzzy.widths[3]"), field_unit("x.y")
    ('N m s/rad', 'command units/rad', '', '')
    """
    section, _, key = path.partition(".")
    cls = _SECTIONS.get(section)
    try:
        return unit_of(cls, key.partition("[")[0]) if cls is not None else ""
    except KeyError:
        return ""


def spec_hash(spec: Spec) -> str:
    """SHA-256 of the canonical JSON of a spec (stable across key order and formatting).

    Examples
    --------
    >>> import dataclasses
    >>> a, b = Spec(), Spec()
    >>> spec_hash(a) == spec_hash(b), len(spec_hash(a))
    (True, 64)
    >>> spec_hash(dataclasses.replace(a, pid=dataclasses.replace(a.pid, kp=151.0))) == spec_hash(a)
    False
    >>> spec_hash(dataclasses.replace(a, compute=Compute(backend="vm"))) == spec_hash(a)  # how, not what
    True
    """
    mapping = {k: v for k, v in spec_to_mapping(spec).items() if k not in HASH_EXCLUDED}
    text = json.dumps(mapping, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def parse_override(text: str) -> tuple[str, str, Any]:
    """Split ``section.key=value`` (value in TOML syntax) into its parts.

    Raises
    ------
    SpecError
        The text is not a string, has no ``=`` or no ``section.key`` form, or the value is not
        one TOML value (a bare word is taken as a string).

    Examples
    --------
    >>> parse_override("pid.kp=200"), parse_override("impedance.mode=impedance")
    (('pid', 'kp', 200), ('impedance', 'mode', 'impedance'))
    >>> parse_override("pid.kp=1\\nki = 2")
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: pid.kp = '1\\nki = 2' is invalid: expected one TOML value (number, string, [list], true/false)
    """
    if not isinstance(text, str):
        raise SpecError("overrides", _printable(text), "section.key=value (a string)")
    if "=" not in text:
        raise SpecError("overrides", text, "section.key=value")
    path, _, value_text = text.partition("=")
    parts = path.strip().split(".")
    if len(parts) != 2 or not all(parts):
        raise SpecError("overrides", text, "section.key=value with exactly one dot in the name")
    value_text = value_text.strip()
    try:
        parsed = tomllib.loads(f"v = {value_text}")
    except (ValueError, RecursionError):  # TOMLDecodeError, an integer of too many digits, deep nesting
        parsed = None
    if parsed is not None and list(parsed) == ["v"]:
        value = parsed["v"]
    elif parsed is None and value_text and all(c.isalnum() or c in "_-" for c in value_text):
        value = value_text  # a bare word is a string, so that --set impedance.mode=impedance works
    else:  # not TOML, or TOML with more than the one value (a line break and another key)
        raise SpecError(_key_text(path.strip()), value_text, "one TOML value (number, string, [list], true/false)")
    return parts[0], parts[1], value


def apply_overrides(data: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Return a copy of a spec mapping with ``section.key=value`` overrides applied.

    Examples
    --------
    >>> apply_overrides({"pid": {"kp": 1.0}}, ["pid.kd=2", "environment.stiffness_range=[1, 30]"])
    {'pid': {'kp': 1.0, 'kd': 2}, 'environment': {'stiffness_range': [1, 30]}}
    """
    if not isinstance(data, Mapping):
        raise SpecError("<spec>", _printable(data), "a TOML table")
    if isinstance(overrides, str):
        raise SpecError("overrides", overrides, "a sequence of section.key=value strings, not one string")
    out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in data.items()}
    for text in overrides:
        if not isinstance(text, str):
            raise SpecError("overrides", _printable(text), "section.key=value (a string)")
        section, key, value = parse_override(text)
        table = out.setdefault(section, {})
        if not isinstance(table, dict):
            raise SpecError(_key_text(section), _printable(table), "a table of keys")
        table[key] = value
    return out
