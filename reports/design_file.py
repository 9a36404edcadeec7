"""``design.json``: the result of ``fimp design``, written and read back with validation.

Schema ``fuzzimp.design/2`` (one JSON object; NaN and ±inf are written as ``null``)::

    {
      "schema": "fuzzimp.design/2",
      "tool_version": "0.1.0",
      "spec_hash": "<sha256 of the spec that was optimised, design.spec.spec_hash>",
      "design_spec_hash": "<sha256 of that spec with the design applied>",
      "spec": {"motor": {...}, ...},          # that spec itself (design applied): what the design is for
      "feasible": true,                       # every goal met on every sample, search set and eq. 22
      "violated": [],                         # goal names ("iae", ..., "eq22") not met
      "objective": 0.64,                      # worst-case weighted goal value / limit (samples)
      "eq22_ratio": 1.0001,                   # min B_low / B_required over the sampled K_e
      "parameters": {"impedance.damping": 0.447, "pid.kp": 134.7, ...},   # every design variable
      "goals": [                              # one entry per sample scenario
        {"label": "K_e=1", "origin": "sample", "env_stiffness": 1.0, "plant_scale": {},
         "contact_time": 2.07,
         "goals": {"max_overshoot_pct": {"value": 0.07, "limit": 20.0, "margin": 0.996}, ...}}
      ],
      "worst_case": {same layout as one "goals" entry: the worst scenario of the search},
      "postchecks": [{"name": "exact_spectral_radius", "value": 0.99989, "limit": 0.9999,
                      "comparison": "<=", "where": "K_e = 100 N m/rad", "passed": true}, ...],
      "solver": {"solver": "ipopt", "status": "Solved_To_Acceptable_Level", "iterations": 98,
                 "wall_time": 34.2, "solve_time": 31.8, "rounds": 1, "multistart_runs": 1,
                 "simulations": 152, "hessian": "limited-memory", "horizon": 6.0,
                 "round_log": [{"round": 1, "scenarios": 5, "status": "...", ...}]},
      "restart": {"samples": [...], "windows": [...], "x": [...], "lam_x": [...], "lam_g": [...]}
    }

``restart`` (optional) is the final NLP's primal-dual point with its sample set and sample
windows: ``optimise(spec, warm_start=read_design(path))`` restarts that NLP exactly.

``margin = 1 − value/limit``: > 0 met with that fraction to spare, < 0 violated. Goal values
are over the whole press (:mod:`design.simulation.metrics`). Version 2 added ``spec`` and judges steady
state and settling over the whole press; version 1 files are refused (re-run ``fimp design``).

A design that is not feasible is never written as ``design.json``: :func:`write_design` names
it ``design.infeasible.json`` (same schema, ``"feasible": false``), so a folder holding a
``design.json`` always holds a design that met its goals when it was found, and the report
(which reads ``design.json``) never shows an infeasible one as the design.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from fuzzimp.version import __version__ as TOOL_VERSION
from fuzzimp.errors import RunFolderError
from fuzzimp.textfile import UnreadableFile, read_json, shortened
from fuzzimp.design.optimisation.objective import CaseResult
from fuzzimp.design.optimisation.optimise import Design
from fuzzimp.design.spec import Spec, spec_hash, spec_to_mapping
from fuzzimp.reports.rundir import run_transaction

__all__ = [
    "DESIGN_FILE",
    "DESIGN_SCHEMA",
    "INFEASIBLE_DESIGN_FILE",
    "TOOL_VERSION",
    "design_to_dict",
    "read_design",
    "validate_design",
    "write_design",
    "write_design_run",
    "write_design_record",
    "require_feasible_design",
]

DESIGN_FILE = "design.json"
INFEASIBLE_DESIGN_FILE = "design.infeasible.json"
DESIGN_SCHEMA = "fuzzimp.design/2"
_HASH = re.compile(r"^[0-9a-f]{64}$")
_SOLVER_FIELDS = {"solver": str, "status": str, "iterations": int, "wall_time": (int, float), "rounds": int}


def finite_or_none(value: Any) -> Any:
    """``value`` with every non-finite float (at any depth of dicts and lists) replaced by None: JSON's null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(v) for v in value]
    return value


def _scenario_entry(result: CaseResult) -> dict[str, Any]:
    s = result.case
    return {
        "label": s.label, "origin": s.origin, "env_stiffness": s.env_stiffness, "plant_scale": dict(s.plant_scale),
        "contact_time": result.contact_time,
        "goals": {g.goal: {"value": g.value, "limit": g.limit, "margin": g.margin} for g in result.goals},
    }


def design_to_dict(design: Design, spec: Spec) -> dict[str, Any]:
    """The ``design.json`` object of a design found for ``spec`` (NaN/inf as None)."""
    data = {
        "schema": DESIGN_SCHEMA,
        "tool_version": TOOL_VERSION,
        "spec_hash": spec_hash(spec),
        "design_spec_hash": spec_hash(design.spec),
        "spec": spec_to_mapping(design.spec),
        "feasible": bool(design.feasible),
        "violated": list(design.violated),
        "objective": float(design.objective),
        "eq22_ratio": float(design.eq22_ratio),
        "parameters": {name: float(value) for name, value in design.parameters.items()},
        "goals": [_scenario_entry(r) for r in design.goals],
        "worst_case": _scenario_entry(design.worst_case),
        "solver": design.stats.to_dict(),
        "postchecks": [c.to_dict() for c in design.postchecks],
    }
    if design.warm is not None:
        data["restart"] = design.warm.to_dict()
    return finite_or_none(data)


def write_design(folder: str | os.PathLike[str], design: Design, spec: Spec) -> Path:
    """Write ``design.json`` (or ``design.infeasible.json``) into ``folder``; returns its path.

    Parameters
    ----------
    folder : path
        Output folder, created if needed.
    design : Design
        Result of :func:`design.optimisation.optimise.optimise`.
    spec : Spec
        The spec that was optimised (its hash is recorded).

    Examples
    --------
    >>> import tempfile
    >>> from fuzzimp.design.optimisation.optimise import optimise
    >>> from fuzzimp.specs import load_spec
    >>> from importlib import resources
    >>> spec = load_spec(resources.files("fuzzimp.specs") / "quick.toml")  # a 1 s design problem
    >>> path = write_design(tempfile.mkdtemp(), optimise(spec), spec)
    >>> path.name, read_design(path)["schema"]
    ('design.json', 'fuzzimp.design/2')
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / (DESIGN_FILE if design.feasible else INFEASIBLE_DESIGN_FILE)
    text = _design_text(design_to_dict(design, spec))
    handle, staging = tempfile.mkstemp(prefix=f".{path.name}.", dir=folder)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(staging, 0o666 & ~umask)  # mkstemp's 0600 would make the design unreadable to a team
    try:
        with os.fdopen(handle, "w") as stream:
            stream.write(text)
        os.replace(staging, path)
        # The other name of an earlier run in this folder would contradict this one.
        other = folder / (INFEASIBLE_DESIGN_FILE if design.feasible else DESIGN_FILE)
        if other.is_file():
            other.unlink()
    finally:
        if os.path.exists(staging):
            os.unlink(staging)
    return path


def _fail(path: Path, problem: str) -> RunFolderError:
    return RunFolderError(f"{path}: {problem}; rewrite it with `fimp design`")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _key(name: str, limit: int = 40) -> str:
    """A key of the record for a field path, shortened."""
    return name if len(name) <= limit else name[: limit - 1] + "…"


def _finite(value: Any) -> bool:
    """A number (not a bool) that is a finite float: an int of 400 digits (possible in a record built
    in memory; :func:`read_design` refuses it on reading) is not."""
    if not _number(value):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # int too large to convert to float
        return False


def _check_goal_entry(path: Path, where: str, entry: Any) -> None:
    if not isinstance(entry, dict) or not isinstance(entry.get("goals"), dict):
        raise _fail(path, f"{where} must be an object with a 'goals' object")
    for name, goal in entry["goals"].items():
        if not isinstance(goal, dict) or not all(k in goal for k in ("value", "limit", "margin")):
            raise _fail(path, f"{where}.goals.{_key(name)} must hold value, limit and margin")
        for key in ("value", "limit", "margin"):
            if goal[key] is not None and not _finite(goal[key]):
                raise _fail(path, f"{where}.goals.{_key(name)}.{key} = {shortened(goal[key])} is not a "
                                  "finite number or null")


def read_design(path: str | os.PathLike[str], *, require_feasible: bool = True) -> dict[str, Any]:
    """Read and validate a design file.

    Parameters
    ----------
    path : path
        The file, or a folder holding ``design.json``.
    require_feasible : bool
        Refuse a design whose ``feasible`` flag is false (default).

    Returns
    -------
    dict
        The parsed object (``None`` where NaN/inf was written).

    Raises
    ------
    RunFolderError
        Missing, unreadable, not JSON, wrong schema, a required field missing or of the wrong
        type, or (with ``require_feasible``) an infeasible design; the message names the file.

    Examples
    --------
    >>> from importlib import resources
    >>> record = read_design(resources.files("fuzzimp.specs") / "default.design.json")
    >>> record["feasible"], sorted(record["parameters"])[0]
    (True, 'impedance.damping')
    """
    path = Path(path)
    if path.is_dir():
        path = path / DESIGN_FILE
    if not path.exists():
        raise RunFolderError(f"{path}: no such design file; run `fimp design --out {path.parent}` first")
    try:
        data = read_json(path)  # bounded: nesting, number sizes, NaN, the file's size
    except UnreadableFile as exc:
        raise _fail(path, exc.reason) from None
    validate_design(path, data)
    if require_feasible:
        require_feasible_design(path, data)
    return data


def require_feasible_design(path: str | os.PathLike[str], data: dict[str, Any]) -> None:
    """Raise RunFolderError (naming ``path``) unless the validated record ``data`` is feasible."""
    if not data["feasible"]:
        raise _fail(Path(path), "records an infeasible design (violated: " + ", ".join(data.get("violated") or ["?"])
                    + "), not one to use")


def validate_design(path: str | os.PathLike[str], data: Any) -> None:
    """Raise RunFolderError (naming ``path`` and the field) unless ``data`` is a design record."""
    path = Path(path)
    if not isinstance(data, dict):
        raise _fail(path, f"holds a JSON {type(data).__name__}, expected an object")
    if data.get("schema") != DESIGN_SCHEMA:
        raise _fail(path, f"schema = {shortened(data.get('schema'))}, expected {DESIGN_SCHEMA!r}")
    if not isinstance(data.get("tool_version"), str):
        raise _fail(path, "'tool_version' must be a string")
    if not isinstance(data.get("spec_hash"), str) or not _HASH.match(data["spec_hash"]):
        raise _fail(path, f"spec_hash = {shortened(data.get('spec_hash'))} is not a SHA-256 hex digest")
    if not isinstance(data.get("feasible"), bool):
        raise _fail(path, "'feasible' must be true or false")
    violated = data.get("violated", [])
    if not isinstance(violated, list) or not all(isinstance(v, str) for v in violated):
        raise _fail(path, f"violated = {shortened(violated)} is not a list of goal names (strings)")
    if not isinstance(data.get("spec"), dict):
        raise _fail(path, "'spec' must be an object: the spec the design was found for")
    params = data.get("parameters")
    if not isinstance(params, dict) or not params:
        raise _fail(path, "'parameters' must be a non-empty object of name -> number")
    for name, value in params.items():
        if not _finite(value):
            raise _fail(path, f"parameters.{_key(name)} = {shortened(value)} is not a finite number "
                              f"(a design variable's value, at most {sys.float_info.max:.6g} in magnitude)")
    goals = data.get("goals")
    if not isinstance(goals, list) or not goals:
        raise _fail(path, "'goals' must be a non-empty list of scenarios")
    for k, entry in enumerate(goals):
        _check_goal_entry(path, f"goals[{k}]", entry)
    _check_goal_entry(path, "worst_case", data.get("worst_case"))
    solver = data.get("solver")
    if not isinstance(solver, dict):
        raise _fail(path, "'solver' must be an object")
    for key, kind in _SOLVER_FIELDS.items():
        if not isinstance(solver.get(key), kind) or isinstance(solver.get(key), bool):
            raise _fail(path, f"solver.{key} = {shortened(solver.get(key))} has the wrong type")


def _design_text(record: dict[str, Any]) -> str:
    return json.dumps(record, indent=1, allow_nan=False) + "\n"


def write_design_record(path: str | os.PathLike[str], record: dict[str, Any]) -> Path:
    """A design record (as :func:`read_design` returns it) written byte for byte as
    :func:`write_design` writes the design it came from."""
    path = Path(path)
    path.write_text(_design_text(record), encoding="utf-8")
    return path


def write_design_run(folder: str | os.PathLike[str], design: Design, spec: Spec) -> Path:
    """``fimp design``'s folder as one step: design.json (or design.infeasible.json); returns its path.

    Examples
    --------
    >>> import tempfile
    >>> from importlib import resources
    >>> from fuzzimp.design.optimisation.optimise import optimise
    >>> from fuzzimp.specs import load_spec
    >>> spec = load_spec(resources.files("fuzzimp.specs") / "quick.toml")  # a 1 s design problem
    >>> path = write_design_run(tempfile.mkdtemp(), optimise(spec), spec)
    >>> sorted(p.name for p in path.parent.iterdir())
    ['design.json', 'manifest.json']
    """
    with run_transaction(folder, command="design") as stage:
        name = write_design(stage, design, spec).name
    return Path(folder) / name

