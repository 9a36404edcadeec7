"""``verdict.json``, ``junit.xml`` and ``traces.npz`` of a verification run."""

from __future__ import annotations

import json
import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from fuzzimp.verify.audit import audit_verdict
from fuzzimp.verify.run import VerificationRun
from fuzzimp.verify.verdict import to_jsonable

__all__ = ["write_verdict", "write_junit", "write_traces", "VERDICT_FILE", "JUNIT_FILE", "TRACES_FILE",
           "FUZZY_FILE"]

VERDICT_FILE, JUNIT_FILE, TRACES_FILE, FUZZY_FILE = "verdict.json", "junit.xml", "traces.npz", "fuzzy.json"


def write_verdict(folder: Path, run: VerificationRun, extra_provenance: dict | None = None) -> Path:
    """Write ``verdict.json``; refuses (ValueError) a verdict the audit finds inconsistent."""
    data = run.verdict.to_dict()
    data["provenance"].update(to_jsonable(extra_provenance or {}))
    problems = audit_verdict(json.loads(json.dumps(data, allow_nan=False)))
    if problems:
        raise ValueError("refusing to write an inconsistent verdict: " + "; ".join(problems))
    path = folder / VERDICT_FILE
    path.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    return path


_NEGATION = {"<=": ">", ">=": "<", "<": ">=", ">": "<="}


def _outcome(c) -> str:
    """``0.0712 < required 1 × required (at K_e = 100 N m/rad)``: what happened, then what was required."""
    unit = f" {c.unit}" if c.unit else ""
    where = f" (at {c.worst_case})" if c.worst_case else ""
    if c.passed:
        return f"{c.value_text} {c.comparison} required {c.limit:.6g}{unit}{where}"
    if c.value != c.value or c.value in (float("inf"), float("-inf")):
        return f"no finite value (required {c.comparison} {c.limit:.6g}{unit}): {c.reason}"
    return f"{c.value_text} {_NEGATION[c.comparison]} required {c.limit:.6g}{unit}{where}"


def write_junit(folder: Path, run: VerificationRun) -> Path:
    """One testcase per check; a failed check is a <failure> carrying its reason."""
    checks = run.verdict.checks
    suite = ET.Element("testsuite", name="fimp.verify", tests=str(len(checks)),
                       failures=str(sum(not c.passed for c in checks)), errors="0")
    for c in checks:
        case = ET.SubElement(suite, "testcase", classname="fimp.verify", name=c.name)
        ET.SubElement(case, "system-out").text = f"{c.title}: {_outcome(c)}"
        if not c.passed:
            ET.SubElement(case, "failure", message=_outcome(c)).text = c.reason
    path = folder / JUNIT_FILE
    ET.ElementTree(ET.Element("testsuites", name="fimp")).getroot().append(suite)
    tree = ET.ElementTree(suite)
    ET.indent(tree)
    tree.write(path, encoding="utf-8", xml_declaration=True)
    return path


def write_traces(folder: Path, run: VerificationRun) -> Path:
    """Sweep time responses for the report's plots (plain arrays, no pickles); with the fuzzy
    law on, also ``fuzzy.json`` (its membership functions, rule table and control surface)."""
    if run.fuzzy is not None:
        (folder / FUZZY_FILE).write_text(json.dumps(to_jsonable(run.fuzzy), indent=1, allow_nan=False) + "\n")
    t = run.traces
    arrays = {"time": t["time"], "grid": t["grid"], "torque": t["torque"], "position": t["position"],
              "damping": t["damping"]}
    if "torque_fixed" in t:
        arrays["torque_fixed"] = t["torque_fixed"]
    arrays.update({f"metric_{k}": v for k, v in t.get("metrics", {}).items()})
    path = folder / TRACES_FILE
    # np.savez_compressed's zip at deflate level 1: the same format and (measured on a 200-point
    # fuzzy sweep) the same size as its default level 6, in half the time: float trajectories
    # compress by their zero bytes, not by the search a higher level buys.
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, value in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asarray(value, dtype=float), allow_pickle=False)
    return path
