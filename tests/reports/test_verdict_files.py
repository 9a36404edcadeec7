"""traces.npz's writer (reports/verdict_files.write_npz) against zipfile and np.load.

Oracles: the standard library's zipfile (it writes the same members at the same level, and
reads and CRC-checks ours), numpy's np.load, and Info-ZIP's ``unzip -t`` or bsdtar where installed.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
import zlib

import numpy as np
import pytest

from fuzzimp.reports.verdict_files import write_npz


def _arrays():
    rng = np.random.default_rng(7)
    return {"time": np.arange(0, 10.5, 1e-3), "grid": np.geomspace(1, 100, 41),
            "torque": np.cumsum(rng.normal(size=(41, 10_500)), axis=1) * 1e-3,
            "empty": np.zeros((0, 3)), "metric_peak": np.array([np.nan, np.inf, -0.0, 1e-300])}


def test_the_archive_holds_every_array_and_matches_what_zipfile_writes(tmp_path):
    arrays = _arrays()
    ours, theirs = tmp_path / "ours.npz", tmp_path / "theirs.npz"
    write_npz(ours, arrays)
    with zipfile.ZipFile(theirs, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, value in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asarray(value, dtype=float), allow_pickle=False)
    with zipfile.ZipFile(ours) as a, zipfile.ZipFile(theirs) as b:
        assert a.testzip() is None  # every member's CRC checked
        assert a.namelist() == b.namelist() == [f"{name}.npy" for name in arrays]
        for x, y in zip(a.infolist(), b.infolist(), strict=True):
            assert (x.compress_type, x.CRC, x.file_size, x.compress_size) == \
                (zipfile.ZIP_DEFLATED, y.CRC, y.file_size, y.compress_size)
            assert a.read(x) == b.read(y)
    with np.load(ours, allow_pickle=False) as data:
        for name, value in arrays.items():
            np.testing.assert_array_equal(data[name], value)
            assert data[name].dtype == np.float64 and data[name].shape == value.shape


@pytest.mark.parametrize("tool", ["unzip", "bsdtar"])
def test_another_reader_accepts_the_archive(tmp_path, tool):
    if shutil.which(tool) is None:
        pytest.skip(f"{tool} is not installed here")
    path = tmp_path / "t.npz"
    write_npz(path, _arrays())
    command = [tool, "-t", str(path)] if tool == "unzip" else [tool, "-tvf", str(path)]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_a_corrupted_member_is_caught_by_its_crc(tmp_path):
    path = tmp_path / "t.npz"
    write_npz(path, {"a": np.arange(50_000.0)})
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF  # a byte inside the deflated member
    path.write_bytes(bytes(data))
    with zipfile.ZipFile(path) as archive, pytest.raises((zipfile.BadZipFile, zlib.error)):
        archive.read("a.npy")
