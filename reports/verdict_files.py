"""``verdict.json``, ``junit.xml`` and ``traces.npz`` of a verification run, and the folder that holds them."""

from __future__ import annotations

import io
import json
import os
import struct
import time
import xml.etree.ElementTree as ET
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from fuzzimp.reports.design_file import write_design_record
from fuzzimp.reports.provenance import environment
from fuzzimp.reports.rundir import run_transaction
from fuzzimp.reports.signature import SigningKey, sign_folder
from fuzzimp.verify.audit import audit_verdict
from fuzzimp.verify.run import VerificationRun
from fuzzimp.verify.verdict import to_jsonable

__all__ = ["write_verification", "write_run_files", "write_verdict", "write_junit", "write_traces", "VERDICT_FILE", "JUNIT_FILE", "TRACES_FILE",
           "FUZZY_FILE", "write_npz"]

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
    write_npz(path, arrays)
    return path


def write_npz(path: Path, arrays: dict[str, np.ndarray], level: int = 1) -> None:
    """``arrays`` as an ``.npz`` (np.load reads it; float64, no pickles), each member deflated at
    ``level`` on its own thread.

    The format is np.savez_compressed's: a zip64 archive of ``<name>.npy`` members, deflated. Level 1
    (not savez_compressed's 6): measured on a 200-point fuzzy sweep, the same size in half the
    time (float trajectories compress by their zero bytes, not by the search a higher level buys).
    zlib's compressor and crc32 release the GIL, so the members (four 17 MB trajectories on a
    200-point sweep) deflate on every core at once; ``zipfile`` writes one member at a time, so the
    archive is laid out here (local headers, the central directory, the zip64 end records of
    APPNOTE 6.3) around the deflated bytes. tests/reports/test_verdict_files.py reads it back with
    np.load and ``zipfile.testzip`` and compares it with a ``zipfile``-written archive.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "t.npz"
    >>> write_npz(path, {"a": np.arange(3.0), "b": np.eye(2)})
    >>> with np.load(path) as data:
    ...     sorted(data.files), data["a"].tolist(), data["b"].tolist()
    (['a', 'b'], [0.0, 1.0, 2.0], [[1.0, 0.0], [0.0, 1.0]])
    """
    def deflated(item: tuple[str, np.ndarray]) -> tuple[bytes, int, int, int, bytes]:
        name, value = item
        buffer = io.BytesIO()
        np.lib.format.write_array(buffer, np.asarray(value, dtype=float), allow_pickle=False)
        raw = buffer.getbuffer()
        compressor = zlib.compressobj(level, zlib.DEFLATED, -15)
        data = compressor.compress(raw) + compressor.flush()
        return f"{name}.npy".encode(), zlib.crc32(raw), raw.nbytes, len(data), data

    items = list(arrays.items())
    with ThreadPoolExecutor(max(1, min(len(items), os.cpu_count() or 1))) as pool:
        members = list(pool.map(deflated, items))
    when = time.localtime()
    dos_time = (when.tm_hour << 11) | (when.tm_min << 5) | (when.tm_sec // 2)
    dos_date = ((when.tm_year - 1980) << 9) | (when.tm_mon << 5) | when.tm_mday
    directory, offset = [], 0
    with open(path, "wb") as out:
        for name, crc, size, packed, data in members:
            extra = struct.pack("<HHQQ", 1, 16, size, packed)  # zip64: sizes
            out.write(struct.pack("<IHHHHHIIIHH", 0x04034B50, 45, 0, 8, dos_time, dos_date, crc,
                                  0xFFFFFFFF, 0xFFFFFFFF, len(name), len(extra)) + name + extra)
            out.write(data)
            central_extra = struct.pack("<HHQQQ", 1, 24, size, packed, offset)  # zip64: sizes, offset
            directory.append(struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 45 | (3 << 8), 45, 0, 8, dos_time,
                                         dos_date, crc, 0xFFFFFFFF, 0xFFFFFFFF, len(name), len(central_extra),
                                         0, 0, 0, 0o644 << 16, 0xFFFFFFFF) + name + central_extra)
            offset += 30 + len(name) + len(extra) + packed
        central = b"".join(directory)
        out.write(central)
        count = len(members)
        end64 = offset + len(central)
        out.write(struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, 45 | (3 << 8), 45, 0, 0, count, count,
                              len(central), offset))
        out.write(struct.pack("<IIQI", 0x07064B50, 0, end64, 1))
        out.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, min(count, 0xFFFF), min(count, 0xFFFF),
                              min(len(central), 0xFFFFFFFF), 0xFFFFFFFF, 0))


def write_run_files(stage: Path, run: VerificationRun) -> None:
    """verdict.json (with this machine's provenance), junit.xml and traces.npz into ``stage``."""
    write_verdict(stage, run, environment())
    write_junit(stage, run)
    write_traces(stage, run)


def signer(key: SigningKey | None):
    """The transaction's ``sign`` step for ``key`` (None: an unsigned folder)."""
    return None if key is None else (lambda stage: sign_folder(stage, key))


def write_verification(folder: str | os.PathLike[str], run: VerificationRun, *,
                       carry: dict[str, Path] | None = None, records: dict[str, dict] | None = None,
                       sign: SigningKey | None = None) -> Path:
    """Write verdict.json, junit.xml and traces.npz (and fuzzy.json) into ``folder`` as one step.

    ``carry``: files copied in as they are (the design.json that was verified, under the name
    the folder gives it: the run holds the design its verdict is about); ``records``: JSON
    design records written under their names, as design.json is written (a design given as a
    record or a Design, not a file). ``sign``: a key
    (:func:`reports.signature.load_signing_key`) that signs the folder's manifest
    (``signature.json``).

    Examples
    --------
    >>> import tempfile
    >>> from fuzzimp.specs import load_spec
    >>> from fuzzimp.verify.run import verify
    >>> spec = load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5"])
    >>> folder = write_verification(tempfile.mkdtemp(), verify(spec))
    >>> sorted(p.name for p in folder.iterdir())
    ['junit.xml', 'manifest.json', 'traces.npz', 'verdict.json']
    """
    with run_transaction(folder, command="verify", carry=carry or {}, sign=signer(sign)) as stage:
        for name, record in (records or {}).items():
            write_design_record(stage / name, record)
        write_run_files(stage, run)
    return Path(folder)
