"""The recorded verdict's structure: what the checker reads of verdict.json, by type (:mod:`fuzzimp.certificate`).

Each value the re-check converts (a float, an int, a list of rows of numbers) is of that type, or the
verdict is refused before anything is checked (:func:`verdict_structure` raises RunFolderError naming
the file, the field's path, the value shortened and what is allowed: exit 2, the verdict cannot be
read). Sizes, shapes and values are claims, checked as findings (exit 1) by the point and range
re-checks. Also here: the names of the two checks the verdict records (``CHECK``, ``RANGE_CHECK``).
"""

from __future__ import annotations

import sys

from fuzzimp.errors import RunFolderError
from fuzzimp.textfile import shortened

CHECK = "lmi_common_lyapunov"
RANGE_CHECK = "lmi_range_certificate"


class _Kind:
    """A type of a verdict value: ``allowed`` for the message; a leaf's ``test``, a list's ``items``, an
    object's ``fields`` (key -> (kind, required)) or a mapping's ``values`` (every value of any key)."""

    def __init__(self, allowed: str, test=None, items=None, fields=None, values=None, nullable=False):
        self.allowed, self.test, self.items, self.fields, self.values = allowed, test, items, fields, values
        self.nullable = nullable

    def check(self, name: str, where: str, value) -> None:
        if value is None and self.nullable:
            return
        if self.items is not None:
            if not isinstance(value, list):
                raise _malformed(name, where, value, self.allowed)
            if self.items.test is not None and all(map(self.items.test, value)):
                return  # a row of numbers at C speed; the walk below only finds which entry is wrong
            for i, item in enumerate(value):
                self.items.check(name, f"{where}[{i}]", item)
        elif self.fields is not None or self.values is not None:
            if not isinstance(value, dict):
                raise _malformed(name, where, value, self.allowed)
            for key, (kind, required) in (self.fields or {}).items():
                if key in value:
                    kind.check(name, _field(where, key), value[key])
                elif required:
                    raise RunFolderError(f"{name}: {where or 'the verdict'} has no {key!r}; expected {kind.allowed} "
                                         "there, so the verdict cannot be re-checked")
            if self.values is not None:
                for key, item in value.items():
                    self.values.check(name, _field(where, key), item)
        elif not self.test(value):
            raise _malformed(name, where, value, self.allowed)


def _field(where: str, key: str) -> str:
    key = key if len(key) <= 40 else key[:39] + "…"
    return f"{where}.{key}" if where else key


def _malformed(name: str, where: str, value, allowed: str) -> RunFolderError:
    return RunFolderError(f"{name}: {where} = {shortened(value)} is not {allowed}, so the verdict cannot be "
                          "re-checked; re-run `fimp verify` to rewrite it")


def _is_number(value) -> bool:  # a float, or an int float() takes (the reader refuses larger ones in a file)
    return isinstance(value, float) or (isinstance(value, int) and not isinstance(value, bool)
                                        and abs(value) <= sys.float_info.max)


def _is_whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _leaf(allowed: str, test, nullable: bool = False) -> _Kind:
    return _Kind(allowed, test=test, nullable=nullable)


def _list(items: _Kind, allowed: str, nullable: bool = False) -> _Kind:
    return _Kind(allowed, items=items, nullable=nullable)


def _object(allowed: str, nullable: bool = False, values: _Kind | None = None, **fields) -> _Kind:
    return _Kind(allowed, fields=fields, values=values, nullable=nullable)


_NUMBER = _leaf("a number", _is_number)
_WHOLE = _leaf("a whole number", _is_whole)
_TRUTH = _leaf("true or false", lambda v: isinstance(v, bool))
_TEXT = _leaf("a string", lambda v: isinstance(v, str))
_ANY_OBJECT = _object("an object")
_NUMBERS = _list(_NUMBER, "a list of numbers")
_TEXTS = _list(_TEXT, "a list of strings")
_MATRIX = _list(_NUMBERS, "a matrix (a list of rows of numbers)")
_MATRICES = _list(_MATRIX, "a list of matrices (lists of rows of numbers)")
_BOX = _object("an object of plant factor -> [low, high] numbers", values=_NUMBERS)
_POLYNOMIAL = _object("a polynomial (an object with 'shape' and 'terms')", shape=(_list(_WHOLE, "a list of whole numbers"), True),
                      terms=(_list(_NUMBERS, "a list of [index, value] terms"), True))
_CERTIFICATE = dict(states=(_TEXTS, True), P=(_MATRIX, True), decay_rate=(_NUMBER, True), margin=(_NUMBER, True),
                    state_scaling=(_NUMBERS, True))
_POINT = _object("a point (an object)", env_stiffness=(_NUMBER, True), feasible=(_TRUTH, True))
_CERTIFIED_POINT = _object("a certified point (an object)", vertex_matrices=(_MATRICES, True),
                           vertex_damping=(_NUMBERS, True), **_CERTIFICATE)
_CELL = _object("a cell (an object)", stiffness=(_NUMBERS, True), plant_box=(_object(_BOX.allowed, nullable=True,
                values=_NUMBERS), False), dampings=(_NUMBERS, True), piece=(_WHOLE, True), lifted=(_TRUTH, False),
                **_CERTIFICATE)
_LIFTED_CELL = _object("a lifted cell (an object)", Q=(_MATRICES, True), input_scaling=(_NUMBER, True))
_PIECE = _object("a piece (an object)", polynomials=(_list(_POLYNOMIAL, "a list of polynomials"), True),
                 stiffness=(_NUMBERS, True), plant_box=(_BOX, True), substep=(_POLYNOMIAL, False))
_LIFTED_PIECE = _object("a lifted piece (an object)", substeps=(_WHOLE, True))
_CHECK_FIELDS = dict(passed=(_TRUTH, True), value=(_leaf("a number or null", _is_number, nullable=True), False))
_POINTS_CHECK = _object(f"the {CHECK} check (an object)", **_CHECK_FIELDS, evidence=(_object(
    "an object of the certificate's evidence", points=(_list(_POINT, "a list of points (objects)"), True)), True))
_RANGE_EVIDENCE = _object(
    "an object of the certificate's evidence", cells=(_list(_CELL, "a list of cells (objects)"), True),
    failed_cells=(_list(_ANY_OBJECT, "a list of objects", nullable=True), False),
    axes=(_list(_object("an axis (an object with 'name' and 'map')", name=(_TEXT, True), map=(_TEXT, True)),
                "a list of axes"), True),
    states=(_TEXTS, True), rate=(_NUMBER, True), decay_share=(_NUMBER, True),
    substeps=(_leaf("a whole number or null", _is_whole, nullable=True), False), lifted=(_TRUTH, False),
    stiffness_range=(_NUMBERS, False), dampings=(_NUMBERS, False), plant_box=(_object(_BOX.allowed, nullable=True,
                                                                                   values=_NUMBERS), False),
    pieces=(_list(_PIECE, "a list of pieces (objects)", nullable=True), False))
_RANGE_CHECK = _object(f"the {RANGE_CHECK} check (an object)", **_CHECK_FIELDS, evidence=(_RANGE_EVIDENCE, True))


def _counts(low: int, high: int) -> _Kind:
    return _leaf(f"a whole number from {low} to {high}", lambda v: _is_whole(v) and low <= v <= high)


# The spec's values the checker reads itself (sampled_loop reads the rest, and names what it refuses):
# the ranges of design.spec.VerifyConfig, 1 stiffness point allowed (a degenerate range's one point).
_SPEC = _object("the verified spec (an object)", environment=(_object(
    "an object", stiffness_range=(_list(_NUMBER, "a list of two numbers [low, high]"), True)), True),
    verify=(_object("an object", lmi_stiffness_points=(_counts(1, 200), True), lmi_damping_points=(_counts(1, 50), True),
                    min_decay_rate=(_leaf("a number >= 0", lambda v: _is_number(v) and v >= 0), False),
                    box_certificate=(_TRUTH, False)), True))
_RANGE_SPEC = _object("the verified spec (an object)", verify=(_object(
    "an object", min_decay_rate=(_leaf("a number >= 0", lambda v: _is_number(v) and v >= 0), True)), True),
    controller=(_object("an object", sample_time=(_leaf("a number > 0", lambda v: _is_number(v) and v > 0), True)),
                True))
_CHECKS = _object("a verdict (a JSON object)", checks=(_list(_object(
    "a check (an object with a 'name')", name=(_TEXT, True)), "a list of checks (objects)"), True))
_PROVENANCE = _object("a verdict (a JSON object)", provenance=(_object("an object", spec=(_SPEC, True)), True))


def verdict_structure(verdict, name: str = "verdict.json") -> None:
    """Raise RunFolderError unless every value the checker reads of ``verdict`` has the type it is read
    as (``name``, the file, for the message: the field's path, the value shortened, what is allowed).

    Examples
    --------
    >>> verdict_structure({"checks": {"a": 1}, "provenance": {}}, "run/verdict.json")
    Traceback (most recent call last):
    ...
    fuzzimp.errors.RunFolderError: run/verdict.json: checks = {"a": 1} is not a list of checks (objects), so the verdict cannot be re-checked; re-run `fimp verify` to rewrite it
    """
    if not isinstance(verdict, dict):
        raise RunFolderError(f"{name}: holds a JSON {type(verdict).__name__}, expected an object (a verdict)")
    _CHECKS.check(name, "", verdict)
    if not any(check["name"] == CHECK for check in verdict["checks"]):
        raise RunFolderError(f"{name}: has no {CHECK} check: there is no certificate to re-check")
    _PROVENANCE.check(name, "", verdict)
    for i, check in enumerate(verdict["checks"]):
        where = f"checks[{i}]"
        if check["name"] == CHECK:
            _POINTS_CHECK.check(name, where, check)
            for k, point in enumerate(check["evidence"]["points"]):
                if point["feasible"]:
                    _CERTIFIED_POINT.check(name, f"{where}.evidence.points[{k}]", point)
        elif check["name"] == RANGE_CHECK:
            _RANGE_CHECK.check(name, where, check)
            _RANGE_SPEC.check(name, "provenance.spec", verdict["provenance"]["spec"])
            for k, cell in enumerate(check["evidence"]["cells"]):
                if cell.get("lifted"):
                    _LIFTED_CELL.check(name, f"{where}.evidence.cells[{k}]", cell)
            for k, piece in enumerate(check["evidence"].get("pieces") or []):
                if "substep" in piece:
                    _LIFTED_PIECE.check(name, f"{where}.evidence.pieces[{k}]", piece)
