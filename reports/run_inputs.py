"""The files of a verification run folder, read and validated for the sign-off report.

:func:`read_run_folder` is the only place the report touches its inputs. It reads
``verdict.json`` (required), ``traces.npz`` (required) and ``design.json`` (optional) and
returns a :class:`RunInputs` bundle; anything missing or malformed raises
:class:`~fuzzimp.errors.RunFolderError` naming the file and what is wrong. Nothing here
computes a verdict number: values are carried exactly as they were written (JSON ``null``,
which stands for a non-finite value, becomes ``None``).
"""

from __future__ import annotations

import hashlib
import json
import math
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fuzzimp.errors import RunFolderError
from fuzzimp.textfile import MAX_JSON_BYTES, UnreadableFile, parse_json, read_text
from fuzzimp.reports.design_file import DESIGN_FILE, validate_design
from fuzzimp.reports.rundir import MANIFEST, evidence_problems, read_manifest
from fuzzimp.reports.verdict_files import FUZZY_FILE, TRACES_FILE, VERDICT_FILE
from fuzzimp.verify.audit import audit_verdict
from fuzzimp.verify.verdict import SCHEMA as VERDICT_SCHEMA

__all__ = ["CheckRecord", "RunInputs", "read_run_folder", "DESIGN_FILE", "FUZZY_FILE", "SUPPORTED_SCHEMA",
           "REQUIRED_TRACES"]

SUPPORTED_SCHEMA = VERDICT_SCHEMA
# The force-response plot needs these; other arrays (position, damping, metric_*) are optional.
REQUIRED_TRACES = ("time", "grid", "torque")
_COMPARISONS = ("<=", ">=", "<", ">")


@dataclass(frozen=True, slots=True)
class CheckRecord:
    """One check as written in ``verdict.json``.

    Attributes
    ----------
    name, title : str
        Stable identifier and one-line description.
    passed : bool
        The verdict file's own decision (never recomputed).
    value, limit : float or None
        Measured worst case and its bound; None where the file holds ``null`` (non-finite).
    unit, comparison, worst_case, reason : str
        As written; ``comparison`` is one of ``<=``, ``>=``, ``<``, ``>`` (or ``""``).
    evidence : dict
        The check's evidence mapping, untouched.
    """

    name: str
    title: str
    passed: bool
    value: float | None
    limit: float | None
    unit: str = ""
    comparison: str = ""
    worst_case: str = ""
    reason: str = ""
    evidence: dict[str, Any] = field(default_factory=dict)
    lower_bound: bool = False  # ``value`` is a lower bound (a search stopped at its limit)
    marginal: bool = False  # a goal passed within verify.verdict.MARGINAL_FRACTION of its limit


@dataclass(frozen=True, slots=True)
class RunInputs:
    """Everything the report shows, as read from the run folder.

    Attributes
    ----------
    run_dir : Path
        The run folder.
    passed : bool
        ``verdict.json``'s top-level ``passed`` (consistent with every check's ``passed``).
    checks : tuple of CheckRecord
        In file order.
    provenance : dict
        ``verdict.json``'s provenance mapping (``spec`` included).
    traces : dict of str to ndarray
        Arrays of ``traces.npz``: ``time`` (N,), ``grid`` (n,), ``torque`` (n, N), optionally
        ``position``/``damping`` (n, N) and ``metric_*`` (n,).
    design : dict or None
        ``design.json`` when present.
    fuzzy : dict or None
        ``fuzzy.json`` when present: the verified spec's damping FIS in physical units
        (:func:`design.model.damping.fuzzy_record`), written by the verification.
    verdict_sha256 : str
        SHA-256 of the ``verdict.json`` bytes, so a reader can tie the report to the file.
    manifest : dict or None
        ``manifest.json`` (the run's record of the files it wrote, every one checked against its
        SHA-256 on reading), or None for a folder without one.
    """

    run_dir: Path
    passed: bool
    checks: tuple[CheckRecord, ...]
    provenance: dict[str, Any]
    traces: dict[str, np.ndarray]
    design: dict[str, Any] | None
    verdict_sha256: str
    fuzzy: dict[str, Any] | None = None
    manifest: dict[str, Any] | None = None
    identification: dict[str, Any] | None = None  # fimp commission's identify.json (its figures beside it)

    @property
    def spec(self) -> dict[str, Any]:
        """The verified spec mapping (``provenance.spec``), empty if not recorded."""
        spec = self.provenance.get("spec")
        return spec if isinstance(spec, dict) else {}

    def check(self, name: str) -> CheckRecord | None:
        """The check called ``name``, or None if the verdict has none."""
        for record in self.checks:
            if record.name == name:
                return record
        return None


def _fail(path: Path, what: str) -> RunFolderError:
    return RunFolderError(f"{path}: {what}")


def _read(path: Path, purpose: str) -> str:
    if not path.exists():
        raise _fail(path, f"missing; {purpose}")
    try:
        return read_text(path, max_bytes=MAX_JSON_BYTES)
    except UnreadableFile as exc:
        raise _fail(path, exc.reason) from None


def _parse_json(path: Path, text: str) -> Any:
    """The JSON of a run file, through the toolkit's one bounded reader (:func:`fuzzimp.textfile.parse_json`:
    nesting, number sizes, NaN refused before anything here looks at the value)."""
    try:
        return parse_json(text, str(path))
    except UnreadableFile as exc:
        raise _fail(path, f"{exc.reason}; re-run `fimp verify` to rewrite it") from None


def _number(path: Path, where: str, raw: Any) -> float | None:
    if raw is None:
        return None
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise _fail(path, f"{where} = {_clipped(raw)} is not a number or null")
    value = float(raw)
    return value if math.isfinite(value) else None


def _text(path: Path, where: str, raw: Any, default: str = "") -> str:
    if raw is None:
        return default
    if not isinstance(raw, str):
        raise _fail(path, f"{where} = {_clipped(raw)} is not a string")
    return raw


def _is_number_or_null(item: Any) -> bool:
    return item is None or (isinstance(item, (int, float)) and not isinstance(item, bool))


# Evidence the report reads as structure (everything else it reads tolerantly, as numbers or
# text): (check, key) -> (what is allowed, test). Checked on reading, so a hand-edited verdict
# fails with the path of the bad value instead of deep inside a figure.
_EVIDENCE_SHAPES: dict[tuple[str, str], tuple[str, Callable[[Any], bool]]] = {
    ("lmi_common_lyapunov", "joint"): ("an object", lambda v: isinstance(v, dict)),
    ("lmi_common_lyapunov", "points"): ("a list of objects",
                                        lambda v: isinstance(v, list) and all(isinstance(p, dict) for p in v)),
    ("lmi_range_certificate", "cells"): ("a list of objects",
                                         lambda v: isinstance(v, list) and all(isinstance(c, dict) for c in v)),
    ("lmi_range_certificate", "failed_cells"): ("a list of objects",
                                                lambda v: isinstance(v, list) and all(isinstance(c, dict) for c in v)),
    ("lmi_range_certificate", "counterexample"): ("an object", lambda v: isinstance(v, dict)),
    ("monte_carlo", "values"): ("an object of lists of numbers or nulls", lambda v: isinstance(v, dict) and all(
        isinstance(draws, list) and all(_is_number_or_null(d) for d in draws) for draws in v.values())),
}


def _require_evidence_shapes(path: Path, where: str, name: str, evidence: dict[str, Any]) -> None:
    for (check, key), (allowed, holds) in _EVIDENCE_SHAPES.items():
        if check == name and evidence.get(key) is not None and not holds(evidence[key]):
            raise _fail(path, f"{where}.{key} = {_clipped(evidence[key])} is not {allowed}")


def _clipped(value: Any, limit: int = 80) -> str:
    text = json.dumps(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _check_record(path: Path, index: int, raw: Any) -> CheckRecord:
    where = f"checks[{index}]"
    if not isinstance(raw, dict):
        raise _fail(path, f"{where} is {type(raw).__name__}, expected an object")
    for key in ("name", "passed", "value", "limit"):
        if key not in raw:
            raise _fail(path, f"{where} has no {key!r} key (schema {SUPPORTED_SCHEMA})")
    name = _text(path, f"{where}.name", raw["name"])
    if not name:
        raise _fail(path, f"{where}.name is empty")
    if not isinstance(raw["passed"], bool):
        raise _fail(path, f"{where}.passed = {_clipped(raw['passed'])} is not true/false")
    comparison = _text(path, f"{where}.comparison", raw.get("comparison"))
    if comparison and comparison not in _COMPARISONS:
        raise _fail(path, f"{where}.comparison = {_clipped(comparison)}, expected one of {', '.join(_COMPARISONS)}")
    evidence = raw.get("evidence") or {}
    if not isinstance(evidence, dict):
        raise _fail(path, f"{where}.evidence is {type(evidence).__name__}, expected an object")
    _require_evidence_shapes(path, f"{where}.evidence", name, evidence)
    return CheckRecord(
        name=name, title=_text(path, f"{where}.title", raw.get("title"), name), passed=raw["passed"],
        value=_number(path, f"{where}.value", raw["value"]), limit=_number(path, f"{where}.limit", raw["limit"]),
        unit=_text(path, f"{where}.unit", raw.get("unit")), comparison=comparison,
        worst_case=_text(path, f"{where}.worst_case", raw.get("worst_case")),
        reason=_text(path, f"{where}.reason", raw.get("reason")), evidence=evidence,
        lower_bound=raw.get("value_is_lower_bound") is True, marginal=raw.get("marginal") is True,
    )


def _read_verdict(run_dir: Path) -> tuple[bool, tuple[CheckRecord, ...], dict[str, Any], str]:
    path = run_dir / VERDICT_FILE
    text = _read(path, "run `fimp verify --out <run folder>` first")
    data = _parse_json(path, text)
    if not isinstance(data, dict):
        raise _fail(path, f"holds a JSON {type(data).__name__}, expected an object")
    schema = data.get("schema")
    if schema != SUPPORTED_SCHEMA:
        raise _fail(path, f"schema = {_clipped(schema)}; this report reads {SUPPORTED_SCHEMA!r}")
    if not isinstance(data.get("passed"), bool):
        raise _fail(path, f"'passed' = {_clipped(data.get('passed'))} is not true/false")
    checks_raw = data.get("checks")
    if "checks" in data and not isinstance(checks_raw, list):
        raise _fail(path, f"checks = {_clipped(checks_raw)} is not a list of checks (objects)")
    if not checks_raw:
        raise _fail(path, "'checks' is missing or empty; a verdict needs at least one check")
    checks = tuple(_check_record(path, i, c) for i, c in enumerate(checks_raw))
    names = [c.name for c in checks]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise _fail(path, f"duplicate check names {duplicates}")
    all_passed = all(c.passed for c in checks)
    if data["passed"] != all_passed:
        raise _fail(path, f"'passed' = {str(data['passed']).lower()} contradicts its checks "
                          f"({sum(not c.passed for c in checks)} of {len(checks)} failed); the file was edited "
                          "inconsistently")
    provenance = data.get("provenance", {})
    if not isinstance(provenance, dict):
        raise _fail(path, f"'provenance' is {type(provenance).__name__}, expected an object")
    problems = audit_verdict(data)
    if problems:
        raise _fail(path, "is inconsistent, so it cannot be reported: " + "; ".join(problems)
                    + "; re-run `fimp verify` to rewrite it")
    return data["passed"], checks, provenance, hashlib.sha256(text.encode("utf-8")).hexdigest()  # the file's bytes: UTF-8 round-trips


def _read_traces(run_dir: Path) -> dict[str, np.ndarray]:
    path = run_dir / TRACES_FILE
    if not path.is_file():
        raise _fail(path, "missing; it is written by `fimp verify` beside verdict.json")
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {name: np.asarray(archive[name]) for name in archive.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise _fail(path, f"is not a readable .npz archive of plain arrays ({exc})") from None
    missing = [name for name in REQUIRED_TRACES if name not in arrays]
    if missing:
        raise _fail(path, f"lacks the arrays {missing} (has {sorted(arrays)})")
    for name, array in arrays.items():
        if not np.issubdtype(array.dtype, np.number):
            raise _fail(path, f"array {name!r} has dtype {array.dtype}, expected numbers")
    time, grid = arrays["time"], arrays["grid"]
    if time.ndim != 1 or grid.ndim != 1 or time.size == 0 or grid.size == 0:
        raise _fail(path, f"'time' and 'grid' must be non-empty 1-D arrays (shapes {time.shape}, {grid.shape})")
    expected = (grid.size, time.size)
    for name in ("torque", "position", "damping"):
        if name in arrays and arrays[name].shape != expected:
            raise _fail(path, f"{name!r} has shape {arrays[name].shape}, expected (grid, time) = {expected}")
    for name, array in arrays.items():
        if name.startswith("metric_") and array.shape != (grid.size,):
            raise _fail(path, f"{name!r} has shape {array.shape}, expected ({grid.size},)")
    return arrays


def _read_optional_object(run_dir: Path, name: str) -> dict[str, Any] | None:
    """An optional JSON-object file of the run folder (design.json, fuzzy.json), None if absent."""
    path = run_dir / name
    if not path.exists():
        return None
    data = _parse_json(path, _read(path, "optional, but present and unreadable"))
    if not isinstance(data, dict):
        raise _fail(path, f"holds a JSON {type(data).__name__}, expected an object")
    return data


def read_run_folder(run_dir: Path) -> RunInputs:
    """Read and validate the files of a run folder.

    Parameters
    ----------
    run_dir : Path
        Folder written by ``fimp verify --out``.

    Returns
    -------
    RunInputs
        The verdict, traces and optional design, exactly as written.

    Raises
    ------
    RunFolderError
        ``run_dir`` is not a folder; ``verdict.json`` or ``traces.npz`` is missing, unreadable
        or malformed; ``design.json`` is present but not a valid design record
        (:func:`fuzzimp.reports.design_file.validate_design`); ``fuzzy.json`` is present but not
        a JSON object; the folder has a ``manifest.json`` and its files (other than a report,
        which is output) are not the ones it lists.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunFolderError(f"{run_dir}: not a folder; pass the folder written by `fimp verify --out`")
    require_as_written(run_dir)
    passed, checks, provenance, digest = _read_verdict(run_dir)
    design = _read_optional_object(run_dir, DESIGN_FILE)
    if design is not None:
        validate_design(run_dir / DESIGN_FILE, design)
    return RunInputs(run_dir=run_dir, passed=passed, checks=checks, provenance=provenance,
                     traces=_read_traces(run_dir), design=design,
                     verdict_sha256=digest, fuzzy=_read_optional_object(run_dir, FUZZY_FILE),
                     manifest=read_manifest(run_dir), identification=_read_optional_object(run_dir, "identify.json"))


def require_as_written(run_dir: Path, command: str = "fimp verify --out") -> None:
    """A folder with a manifest holds exactly the files its run wrote (report files aside);
    ``command`` is the one the message suggests re-running."""
    problems = evidence_problems(run_dir)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise RunFolderError(
            f"{run_dir}: the folder is not as fimp wrote it: {problems[0]}{more}; re-run `{command} "
            f"{run_dir}`, or delete {MANIFEST} to report on the edited files (the report then says they are unchecked)")
