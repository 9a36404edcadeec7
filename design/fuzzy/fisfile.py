"""MATLAB ``.fis`` files: parse to a :class:`FuzzySystem` and write one back.

The format is line-based: sections ``[System]``, ``[Input1..N]``, ``[Output1..M]`` and
``[Rules]``; ``Key=value`` lines; membership functions ``MF1='NB':'gaussmf',[0.14 -1]``;
rules ``1 1, 1 (1) : 1`` (antecedent term per input, comma, consequent per output,
weight in parentheses, connective 1 = AND / 2 = OR; 0 = don't care, negative = NOT).

Accepted leniently, as MATLAB does: comments from ``%`` or ``#`` to the end of a line
(outside quotes), blank lines, spaces around ``=``, keys in any letter case, quoted or bare
values, a missing ``Version`` key, integer fields written as floats (``1.0``), ``MFk`` and
``[InputN]`` blocks in any order, and unknown keys in ``[System]`` (ignored; MATLAB writes
several that carry no inference semantics). Rejected with :class:`FisFormatError` naming
the line and what was expected: everything malformed, and every feature this engine does
not implement (Sugeno/type-2 systems, custom or unsupported membership functions,
unknown operator or defuzzification methods, unknown keys in variable sections); nothing
is silently dropped.

:func:`parse_fis` is pure; :func:`read_fis` additionally reads a file when given a path
object (the one file access in ``design``; pass text to stay pure).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from types import MappingProxyType

from fuzzimp.errors import FisFormatError, SpecError
from fuzzimp.design.fuzzy.membership import MEMBERSHIP_SHAPES
from fuzzimp.design.fuzzy.system import (
    AGGREGATION_METHODS,
    AND_METHODS,
    DEFUZZIFICATION_METHODS,
    IMPLICATION_METHODS,
    OR_METHODS,
    FuzzySystem,
    LinguisticVariable,
    MembershipFunction,
    Rule,
)

__all__ = ["parse_fis", "read_fis", "write_fis"]

# MATLAB shapes this engine does not implement: named in the error rather than "unknown".
_MATLAB_ONLY_SHAPES = ("dsigmf", "psigmf", "linsmf", "linzmf", "constant", "linear")
_METHOD_KEYS = MappingProxyType({
    "andmethod": ("AndMethod", AND_METHODS, "and_method"),
    "ormethod": ("OrMethod", OR_METHODS, "or_method"),
    "impmethod": ("ImpMethod", IMPLICATION_METHODS, "implication"),
    "aggmethod": ("AggMethod", AGGREGATION_METHODS, "aggregation"),
    "defuzzmethod": ("DefuzzMethod", DEFUZZIFICATION_METHODS, "defuzzification"),
})
_VARIABLE_KEYS = ("name", "range", "nummfs")
_SECTION = re.compile(r"^\[\s*([A-Za-z]+)\s*(\d*)\s*\]$")
_KEY_VALUE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)\s*=\s*(.*)$")
_MF_KEY = re.compile(r"^mf(\d+)$")
_MF_VALUE = re.compile(r"^'([^']*)'\s*:\s*'([^']*)'\s*,\s*\[([^\]]*)\]$")
_RULE = re.compile(r"^([^,]*),([^(]*)\(([^)]*)\)\s*:\s*(\S+)$")


@dataclass
class _Section:
    """Raw lines of one section while parsing (local to one parse call)."""

    line: int
    keys: dict[str, tuple[str, str, int]] = field(default_factory=dict)
    rows: list[tuple[str, int]] = field(default_factory=list)


def _strip_comment(raw: str) -> str:
    quoted = False
    for position, char in enumerate(raw):
        if char == "'":
            quoted = not quoted
        elif char in "%#" and not quoted:
            return raw[:position]
    return raw


def _unquote(value: str) -> str:
    value = value.strip()
    if len(value) >= 2 and value[0] == value[-1] == "'":
        return value[1:-1]
    return value


def _number(text: str, what: str, line: int, fail: Callable[..., FisFormatError]) -> float:
    try:
        value = float(text)
    except ValueError:
        raise fail(f"{what}: expected a number, got {text!r}", line) from None
    if not math.isfinite(value):
        raise fail(f"{what}: expected a finite number, got {text!r}", line)
    return value


def _integer(text: str, what: str, line: int, fail: Callable[..., FisFormatError]) -> int:
    value = _number(text, what, line, fail)
    if not value.is_integer():
        raise fail(f"{what}: expected an integer (1 or 1.0), got {text!r}", line)
    return int(value)


def _numbers(text: str, what: str, line: int, fail: Callable[..., FisFormatError]) -> list[float]:
    return [_number(t, what, line, fail) for t in re.split(r"[\s,]+", text.strip()) if t]


def _split_sections(text: str, fail: Callable[..., FisFormatError]) -> dict[str, _Section]:
    sections: dict[str, _Section] = {}
    current: _Section | None = None
    current_name = ""
    for number, raw in enumerate(text.lstrip("\ufeff").splitlines(), start=1):
        line = _strip_comment(raw).strip()
        if not line:
            continue
        header = _SECTION.match(line)
        if header:
            kind, index = header.group(1).lower(), header.group(2)
            if kind in ("input", "output") and index:
                current_name = f"{kind}{int(index)}"
            elif kind in ("system", "rules") and not index:
                current_name = kind
            else:
                raise fail(f"unknown section {line}: expected [System], [InputN], [OutputN] or [Rules]", number)
            if current_name in sections:
                raise fail(f"duplicate section {line} (first at line {sections[current_name].line})", number)
            current = sections[current_name] = _Section(number)
            continue
        if current is None:
            raise fail(f"expected a section header such as [System], got {line!r}", number)
        if current_name == "rules":
            current.rows.append((line, number))
            continue
        pair = _KEY_VALUE.match(line)
        if not pair:
            raise fail(f"expected 'Key=value' in [{current_name}], got {line!r}", number)
        key = pair.group(1).lower()
        if key in current.keys:
            raise fail(f"duplicate key {pair.group(1)} (first at line {current.keys[key][2]})", number)
        current.keys[key] = (pair.group(1), pair.group(2).strip(), number)
    return sections


def _required(section: _Section, key: str, label: str, where: str, fail: Callable[..., FisFormatError]) -> tuple[str, int]:
    if key not in section.keys:
        raise fail(f"missing key {label} in {where}", section.line)
    _, value, line = section.keys[key]
    return value, line


def _parse_variable(section: _Section, where: str, fail: Callable[..., FisFormatError]) -> LinguisticVariable:
    for key, (original, _, line) in section.keys.items():
        if key not in _VARIABLE_KEYS and not _MF_KEY.match(key):
            raise fail(f"unsupported key {original} in {where}: expected Name, Range, NumMFs or MFk", line)
    name_text, name_line = _required(section, "name", "Name", where, fail)
    name = _unquote(name_text)
    range_text, range_line = _required(section, "range", "Range", where, fail)
    bracket = re.fullmatch(r"\[(.*)\]", range_text.strip())
    bounds = _numbers(bracket.group(1), "Range", range_line, fail) if bracket else []
    if len(bounds) != 2 or not bounds[0] < bounds[1]:
        raise fail(f"Range: expected [min max] with min < max, got {range_text!r}", range_line)
    count_text, count_line = _required(section, "nummfs", "NumMFs", where, fail)
    count = _integer(count_text, "NumMFs", count_line, fail)
    if count < 1:
        raise fail(f"NumMFs: expected at least 1, got {count_text!r}", count_line)
    terms: dict[int, MembershipFunction] = {}
    for key, (original, value, line) in section.keys.items():
        match = _MF_KEY.match(key)
        if not match:
            continue
        index = int(match.group(1))
        if not 1 <= index <= count:
            raise fail(f"{original}: index outside 1..NumMFs={count}", line)
        mf = _MF_VALUE.match(value)
        if not mf:
            raise fail(f"{original}: expected 'label':'type',[p1 p2 ...], got {value!r}", line)
        label, shape, params_text = mf.groups()
        if shape not in MEMBERSHIP_SHAPES:
            kind = "MATLAB membership function" if shape in _MATLAB_ONLY_SHAPES else "custom membership function"
            raise fail(f"{original}: {kind} {shape!r} is not supported (supported: {', '.join(MEMBERSHIP_SHAPES)})", line)
        params = _numbers(params_text, f"{original} parameters", line, fail)
        try:
            terms[index] = MembershipFunction(label, shape, tuple(params))
        except SpecError as exc:
            raise fail(f"{original}: {exc}", line) from None
    if len(terms) != count:  # every index is in 1..count, so some index is missing: name the first
        first = next(k for k in range(1, len(terms) + 2) if k not in terms)
        raise fail(f"missing MF{first} in {where} (NumMFs={count})", section.line)
    try:
        return LinguisticVariable(name, (bounds[0], bounds[1]), tuple(terms[k] for k in range(1, count + 1)))
    except SpecError as exc:
        raise fail(f"{where}: {exc}", name_line) from None


def _parse_rule(text: str, line: int, fis_inputs: list[LinguisticVariable], fis_outputs: list[LinguisticVariable], fail: Callable[..., FisFormatError]) -> Rule:
    match = _RULE.match(text)
    if not match:
        raise fail(f"expected a rule like '1 2, 3 (1) : 1', got {text!r}", line)
    ante_text, cons_text, weight_text, connective_text = match.groups()
    parts = []
    for label, chunk, variables in (("antecedent", ante_text, fis_inputs), ("consequent", cons_text, fis_outputs)):
        tokens = chunk.split()
        if len(tokens) != len(variables):
            raise fail(f"rule {label}: expected {len(variables)} term indices, got {len(tokens)} in {text!r}", line)
        indices = [_integer(t, f"rule {label} index", line, fail) for t in tokens]
        for index, variable in zip(indices, variables):
            if abs(index) > len(variable.terms):
                raise fail(f"rule {label}: index {index} outside +-{len(variable.terms)} for {variable.name!r}", line)
        if all(i == 0 for i in indices):
            raise fail(f"rule {label}: at least one non-zero term index expected in {text!r}", line)
        parts.append(tuple(indices))
    weight = _number(weight_text.strip(), "rule weight", line, fail)
    if not 0.0 <= weight <= 1.0:
        raise fail(f"rule weight: expected a number in [0, 1], got {weight_text.strip()!r}", line)
    connective = _integer(connective_text, "rule connective", line, fail)
    if connective not in (1, 2):
        raise fail(f"rule connective: expected 1 (AND) or 2 (OR), got {connective_text!r}", line)
    return Rule(parts[0], parts[1], weight, "and" if connective == 1 else "or")


def parse_fis(text: str, *, path: str = "") -> FuzzySystem:
    """Parse the text of a MATLAB ``.fis`` file.

    Parameters
    ----------
    text : str
        File contents.
    path : str, optional
        File name used in error messages.

    Returns
    -------
    FuzzySystem

    Raises
    ------
    FisFormatError
        Malformed or unsupported content, with the 1-based line number.

    Examples
    --------
    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> parse_fis(write_fis(default_fis())) == default_fis()
    True
    >>> parse_fis("[System]\\nType='sugeno'\\n", path="x.fis")
    Traceback (most recent call last):
    ...
    fuzzimp.errors.FisFormatError: x.fis:2: ...
    """

    def fail(message: str, line: int | None = None) -> FisFormatError:
        return FisFormatError(message, line, path)

    sections = _split_sections(text, fail)
    if "system" not in sections:
        raise fail("missing [System] section")
    system = sections["system"]
    type_text, type_line = _required(system, "type", "Type", "[System]", fail)
    if _unquote(type_text).lower() != "mamdani":
        raise fail(f"unsupported FIS type {_unquote(type_text)!r}: only 'mamdani' is supported", type_line)
    name = _unquote(system.keys["name"][1]) if "name" in system.keys else "fis"
    counts = {}
    for key, label in (("numinputs", "NumInputs"), ("numoutputs", "NumOutputs")):
        value, line = _required(system, key, label, "[System]", fail)
        counts[key] = _integer(value, label, line, fail)
        if counts[key] < 1:
            raise fail(f"{label}: expected at least 1, got {value!r}", line)
    methods = {}
    for key, (label, allowed, attribute) in _METHOD_KEYS.items():
        value, line = _required(system, key, label, "[System]", fail)
        method = _unquote(value)
        if method not in allowed:
            raise fail(f"unsupported {label} {method!r}: expected one of {', '.join(allowed)}", line)
        methods[attribute] = method
    variables: dict[str, list[LinguisticVariable]] = {}
    for kind, key in (("input", "numinputs"), ("output", "numoutputs")):
        for section_name, section in sections.items():
            if section_name.startswith(kind) and not 1 <= int(section_name[len(kind) :]) <= counts[key]:
                label = f"Num{kind.title()}s"
                raise fail(f"unexpected section [{kind.title()}{section_name[len(kind):]}]: {label}={counts[key]}", section.line)
        found = []
        for index in range(1, counts[key] + 1):
            where = f"[{kind.title()}{index}]"
            if f"{kind}{index}" not in sections:
                raise fail(f"missing section {where} (Num{kind.title()}s={counts[key]})", system.line)
            found.append(_parse_variable(sections[f"{kind}{index}"], where, fail))
        variables[kind] = found
    rows = sections["rules"].rows if "rules" in sections else []
    rules = [_parse_rule(row, line, variables["input"], variables["output"], fail) for row, line in rows]
    if "numrules" in system.keys:
        _, value, line = system.keys["numrules"]
        if _integer(value, "NumRules", line, fail) != len(rules):
            raise fail(f"NumRules={value} but [Rules] holds {len(rules)} rules", line)
    try:
        return FuzzySystem(name, tuple(variables["input"]), tuple(variables["output"]), tuple(rules), **methods)
    except SpecError as exc:
        raise fail(str(exc), system.line) from None


def read_fis(source: str | os.PathLike[str] | None = None, *, text: str | None = None) -> FuzzySystem:
    """Read a ``.fis`` system from a file, or from its text given as ``text=``.

    Parameters
    ----------
    source : str or os.PathLike
        The file's path (a ``str`` is always a path, never contents: the rule by type, as
        :func:`fuzzimp.load_spec`'s), read as UTF-8.
    text : str, optional
        The file's contents instead (:func:`parse_fis`); not with ``source``.

    Returns
    -------
    FuzzySystem

    Raises
    ------
    FisFormatError
        Malformed or unsupported content (message names the file and line), or a file that
        cannot be read as UTF-8 text (missing, a folder, unreadable, not UTF-8).

    Examples
    --------
    >>> from fuzzimp.design.fuzzy import default_fis
    >>> fis = read_fis(text=write_fis(default_fis()))
    >>> fis == default_fis(), len(fis.rules), [v.name for v in fis.inputs]
    (True, 49, ['force_error', 'change_of_error'])
    >>> read_fis("ctl.fis")
    Traceback (most recent call last):
    ...
    fuzzimp.errors.FisFormatError: ctl.fis: no such file
    """
    from fuzzimp.textfile import UnreadableFile, read_text

    if text is not None:
        if source is not None:
            raise FisFormatError("give a .fis file's path or its text (text=), not both")
        if not isinstance(text, str):
            raise FisFormatError(f"text= takes the .fis contents as a str, got {type(text).__name__}")
        return parse_fis(text)
    if not isinstance(source, (str, os.PathLike)):
        raise FisFormatError(f"expected the path of a .fis file (str or os.PathLike; its contents go in text=), "
                             f"got {type(source).__name__}")
    if isinstance(source, str) and "\n" in source:  # never guessed: said
        raise FisFormatError("read_fis takes a file's path; this str has line breaks, as .fis contents do: "
                             "pass them as read_fis(text=...)")
    try:
        contents = read_text(source)
    except UnreadableFile as exc:
        raise FisFormatError(exc.reason, path=exc.path) from None
    return parse_fis(contents, path=os.fspath(source))


def _format_number(value: float) -> str:
    # Integers as MATLAB writes them; anything else as the shortest round-trip repr.
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def write_fis(fis: FuzzySystem) -> str:
    """Render ``fis`` as MATLAB ``.fis`` text (Version 2.0 layout).

    Numbers are written with the shortest representation that reads back to the same
    double, so ``parse_fis(write_fis(fis)) == fis``.

    Parameters
    ----------
    fis : FuzzySystem

    Returns
    -------
    str
        File contents, ``\\n`` line endings.

    Examples
    --------
    >>> from fuzzimp.design.fuzzy import default_fis
    >>> write_fis(default_fis()).splitlines()[0]
    '[System]'
    """
    lines = [
        "[System]",
        f"Name='{fis.name}'",
        "Type='mamdani'",
        "Version=2.0",
        f"NumInputs={len(fis.inputs)}",
        f"NumOutputs={len(fis.outputs)}",
        f"NumRules={len(fis.rules)}",
        f"AndMethod='{fis.and_method}'",
        f"OrMethod='{fis.or_method}'",
        f"ImpMethod='{fis.implication}'",
        f"AggMethod='{fis.aggregation}'",
        f"DefuzzMethod='{fis.defuzzification}'",
    ]
    for kind, variables in (("Input", fis.inputs), ("Output", fis.outputs)):
        for index, variable in enumerate(variables, start=1):
            lines += ["", f"[{kind}{index}]", f"Name='{variable.name}'"]
            lines.append(f"Range=[{_format_number(variable.range[0])} {_format_number(variable.range[1])}]")
            lines.append(f"NumMFs={len(variable.terms)}")
            for k, term in enumerate(variable.terms, start=1):
                params = " ".join(_format_number(p) for p in term.params)
                lines.append(f"MF{k}='{term.name}':'{term.shape}',[{params}]")
    lines += ["", "[Rules]"]
    for rule in fis.rules:
        antecedent = " ".join(str(i) for i in rule.antecedent)
        consequent = " ".join(str(i) for i in rule.consequent)
        connective = 1 if rule.connective == "and" else 2
        lines.append(f"{antecedent}, {consequent} ({_format_number(rule.weight)}) : {connective}")
    return "\n".join(lines) + "\n"
