"""``fimp verify --reproduce RUN_DIR``: a recorded verification recomputed from its own spec and
design, and compared with what the folder records.

The audit (:mod:`fuzzimp.verify.audit`) refuses a verdict that contradicts itself; it cannot tell
a consistent forgery (a ``search_*`` value lowered under its limit, ``passed`` set, the manifest
re-hashed) from the truth. Recomputation can: the verified spec (``provenance.spec``) and the
design record beside it are verified again, and every check's ``passed``, value, limit, witness
(``worst_case``), marks and evidence are compared with the record, each difference named. Only
timings and dates are left out. Verdicts reproduce (the range certificate's cache is not used
unless ``compute.certificate_hints`` is set), so an honest folder gives no difference.
"""

from __future__ import annotations

import dataclasses

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fuzzimp.design.spec import spec_from_mapping
from fuzzimp.errors import RunFolderError, SpecError
from fuzzimp.textfile import read_json

__all__ = ["Reproduction", "reproduce", "verdict_differences", "identification_differences", "REPRODUCE_RTOL"]

REPRODUCE_RTOL = 1e-6  # numbers must agree to this (relative; 1e-12 absolute): solvers and BLAS round alike
REPRODUCE_ATOL = 1e-12
SHOWN_PER_CHECK = 8  # differences named per check (the count says how many more)
_TIMING_KEYS = frozenset({"timings_s", "date"})
_TIMING_SUFFIXES = ("wall_time", "solve_time", "wall_time_s")  # seconds a stage took: the machine's, not the claim's
_CHECK_FIELDS = ("passed", "value", "limit", "unit", "comparison", "worst_case", "reason", "value_is_lower_bound",
                 "marginal")


@dataclass(frozen=True)
class Reproduction:
    """The differences between a folder's verdict and its recomputation (empty: reproduced)."""

    differences: tuple[str, ...]
    recomputed: Any  # the VerificationRun
    checks: int
    identification: bool = False  # a commissioned folder: its identification re-derived too

    @property
    def reproduced(self) -> bool:
        return not self.differences


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=REPRODUCE_RTOL, abs_tol=REPRODUCE_ATOL)
    return a == b


def _walk(recorded: Any, recomputed: Any, where: str, out: list[str], skipped: frozenset = frozenset()) -> None:
    """Name every difference below ``where``; timings, and the keys ``skipped``, left out."""
    if isinstance(recorded, dict) and isinstance(recomputed, dict):
        for key in sorted(set(recorded) | set(recomputed)):
            if key in _TIMING_KEYS or key.endswith(_TIMING_SUFFIXES) or key in skipped:
                continue
            if key not in recomputed:
                out.append(f"{where}.{key}: recorded, but the recomputation has none")
            elif key not in recorded:
                out.append(f"{where}.{key}: missing from the record")
            else:
                _walk(recorded[key], recomputed[key], f"{where}.{key}", out, skipped)
    elif isinstance(recorded, list) and isinstance(recomputed, list):
        if len(recorded) != len(recomputed):
            out.append(f"{where}: {len(recorded)} entries recorded, {len(recomputed)} recomputed")
            return
        for k, (a, b) in enumerate(zip(recorded, recomputed)):
            _walk(a, b, f"{where}[{k}]", out, skipped)
    elif not _same(recorded, recomputed):
        out.append(f"{where}: recorded {_short(recorded)}, recomputed {_short(recomputed)}")


def _short(value: Any) -> str:
    text = json.dumps(value, allow_nan=False) if not isinstance(value, str) else repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def verdict_differences(recorded: dict, recomputed: dict) -> list[str]:
    """Every difference between two verdicts (parsed verdict.json), timings and dates aside."""
    out: list[str] = []
    if recorded.get("passed") is not recomputed.get("passed"):
        out.append(f"passed: recorded {recorded.get('passed')}, recomputed {recomputed.get('passed')}")
    mine = {c.get("name"): c for c in recorded.get("checks", []) if isinstance(c, dict)}
    theirs = {c["name"]: c for c in recomputed["checks"]}
    for name in [n for n in theirs if n not in mine]:
        out.append(f"{name}: recomputed, but not recorded")
    for name, check in mine.items():
        if name not in theirs:
            out.append(f"{name}: recorded, but the verification of this spec has no such check")
            continue
        found: list[str] = []
        for key in _CHECK_FIELDS:
            _walk(check.get(key), theirs[name].get(key), f"{name}.{key}", found)
        _walk(check.get("evidence"), theirs[name].get("evidence"), f"{name}.evidence", found)
        out += found[:SHOWN_PER_CHECK]
        if len(found) > SHOWN_PER_CHECK:
            out.append(f"{name}: {len(found) - SHOWN_PER_CHECK} more differences in its evidence")
    spec_recorded = (recorded.get("provenance") or {}).get("spec_hash")
    spec_recomputed = recomputed["provenance"].get("spec_hash")
    if spec_recorded != spec_recomputed:
        out.append(f"provenance.spec_hash: recorded {spec_recorded!r}, recomputed {spec_recomputed!r}")
    return out


def _recorded_design(folder: Path) -> dict:
    from fuzzimp.reports.design_file import read_design

    for name in ("design.json", "design.infeasible.json"):
        if (folder / name).is_file():
            return read_design(folder / name, require_feasible=False)
    raise RunFolderError(f"{folder}: the verdict says a design was verified (provenance.design_verified), but "
                         "the folder holds no design.json: it cannot be recomputed")


def reproduce(run_dir: str | Path, progress=None, scheduler: str = "") -> Reproduction:
    """Recompute a run folder's verification from its own spec and design and compare.

    The folder must be as its run wrote it (its manifest, where it has one) and its verdict
    consistent (the audit); then :func:`fuzzimp.verify.verify` runs on ``provenance.spec`` with
    the folder's design record, and :func:`verdict_differences` names what differs. Where it
    runs is this machine's choice, not the record's: ``compute.scheduler`` (a cluster address
    or ``local:N`` of the machine that wrote the folder, never part of the result or the spec
    hash) is replaced by ``scheduler`` ("" for this process).

    Raises
    ------
    RunFolderError
        Not a run folder, edited since its run, or a verdict that cannot be parsed or audited.
    """
    from fuzzimp.reports.run_inputs import read_run_folder, require_as_written
    from fuzzimp.verify import verify

    folder = Path(run_dir)
    if not folder.is_dir():
        raise RunFolderError(f"{folder}: not a folder; expected a run folder written by `fimp verify`")
    require_as_written(folder)
    read_run_folder(folder)  # parses and audits the verdict (a malformed or inconsistent one is refused here)
    recorded = read_json(folder / "verdict.json")  # the bounded reader, as read_run_folder read it
    provenance = recorded["provenance"]
    try:
        spec = spec_from_mapping(provenance["spec"])
    except (SpecError, TypeError, ValueError, KeyError) as exc:
        raise RunFolderError(f"{folder / 'verdict.json'}: provenance.spec is not a spec this fimp reads ({exc})") \
            from None
    design = _recorded_design(folder) if provenance.get("design_verified") else None
    spec = dataclasses.replace(spec, compute=dataclasses.replace(spec.compute, scheduler=scheduler))
    run = verify(spec, progress=progress, design=design)
    recomputed = json.loads(json.dumps(run.verdict.to_dict(), allow_nan=False))
    differences = verdict_differences(recorded, recomputed)
    commissioned = (folder / "commission.json").is_file()
    if commissioned:
        differences += identification_differences(folder, spec, progress)
    return Reproduction(tuple(differences), run, len(recomputed["checks"]), commissioned)


_IDENTIFY_SKIPPED = frozenset({"environment", "path"})  # the machine's, and where the log was read from


def identification_differences(folder: Path, verified, progress=None) -> list[str]:
    """A commissioned folder's identification recomputed from its own logs and start spec
    (``logs/``, ``start.toml``) and compared with identify.json and identified.toml; and the
    verified spec (``verified``: provenance.spec, the design applied) checked to be the
    identified one in everything the identification decides (motor, loads, box, environment)."""
    from fuzzimp.design.identify import identify_contact, identify_motor, read_log
    from fuzzimp.design.spec import spec_hash
    from fuzzimp.reports.identify import START_SPEC, commission_identification, commissioned_spec
    from fuzzimp.specs import load_spec

    try:
        record = read_json(folder / "commission.json")
        recorded = read_json(folder / "identify.json")
        start = load_spec(folder / START_SPEC, [])
        identified = load_spec(folder / "identified.toml", [])
        source, rounds = recorded["start_spec"]["source"], int(recorded["design_rounds_budget"])
    except (OSError, KeyError, TypeError, ValueError, SpecError) as exc:
        raise RunFolderError(f"{folder}: a commissioned folder whose identification cannot be read ({exc})") from None
    out = []
    if record.get("design_rounds_budget") != rounds:
        out.append(f"identification: commission.json's design_rounds_budget {record.get('design_rounds_budget')!r} "
                   f"is not identify.json's {rounds}")
    say = progress or (lambda _text: None)
    say("the identification recomputed from the folder's logs and start spec")
    free = read_log(folder / "logs" / "free_space.csv", start, kind="free_space")
    motor = identify_motor(free, start)
    contact = read_log(folder / "logs" / "contact.csv", motor.spec, kind="contact")
    surface = identify_contact(contact, motor.spec)
    spec = commissioned_spec(surface.spec, rounds)
    data, _ = commission_identification(motor, free, surface, contact, start, source, rounds, spec=spec)
    _walk(recorded, json.loads(json.dumps(data, allow_nan=False)), "identification", out, _IDENTIFY_SKIPPED)
    if spec_hash(identified) != spec_hash(spec):
        out.append("identification: identified.toml is not the spec its logs give (hash "
                   f"{spec_hash(identified)[:12]}, recomputed {spec_hash(spec)[:12]})")
    for section in ("motor", "loads", "uncertainty", "environment", "transmission"):
        if getattr(verified, section) != getattr(identified, section):
            out.append(f"identification: the verified spec's [{section}] is not identified.toml's")
    return out
