"""Every size charged before it is allocated: inputs asking for terabytes stop at once with exit 2,
naming the limit, the requested size and the allowed one.

The issue's command runs in a subprocess whose address space is capped at 2 GiB (RLIMIT_AS); the
others run in-process with the address space capped at 1 GiB above what the process already has.
Either way an allocation of the requested size would fail loudly (numpy's MemoryError, a
traceback) instead of being refused. The expected sizes are re-derived here from the inputs.
"""

from __future__ import annotations

import contextlib
import resource
import subprocess
import sys
import time

import pytest

from fuzzimp import cli
from fuzzimp.errors import CostLimitError
from fuzzimp.limits import Limits, applied, charge_array, require_samples

ADDRESS_SPACE = 2 * 2**30  # a process of this toolkit needs ~1.2 GiB of address space before any rollout
HEADROOM = 2**30  # in-process: address space allowed beyond what the test process already holds
PROMPT_S = 15.0  # interpreter start, imports, spec checks: no rollout, no allocation of the requested size
FIMP = "import sys; from fuzzimp.cli import main; sys.exit(main())"


def _capped() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


@contextlib.contextmanager
def _headroom():
    """RLIMIT_AS (soft) at the process's current size plus HEADROOM, restored afterwards."""
    with open("/proc/self/status") as status:
        size = next(int(line.split()[1]) * 1024 for line in status if line.startswith("VmSize:"))
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (size + HEADROOM, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _message(err: str) -> str:
    assert "Traceback" not in err and "Unable to allocate" not in err, err[-2000:]
    line = err.strip().splitlines()[-1]
    assert line.startswith("error: ") and "more than the limit memory_gib = " in line and "--limit memory_gib=N" in line
    return line


def _refused_in_a_process(tmp_path, *args: str) -> str:
    """Run ``fimp args`` in a capped process; it must exit 2 promptly with one line naming memory_gib."""
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", FIMP, *args], capture_output=True, text=True, cwd=tmp_path,
                          preexec_fn=_capped, timeout=60)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert time.monotonic() - started < PROMPT_S
    return _message(proc.stderr)


def _refused(capsys, *args: str) -> str:
    """``fimp args`` in-process, capped: exit 2 promptly with one line naming memory_gib."""
    started = time.monotonic()
    with _headroom():
        code = cli.main(list(args))
    assert time.monotonic() - started < PROMPT_S
    err = capsys.readouterr().err
    assert code == 2, err[-2000:]
    return _message(err)


def _gib(items: float, itemsize: float = 8) -> str:
    return f"{items * itemsize / 2**30:.3g} GiB"


@pytest.mark.parametrize("duration", ["1e9", "1e6"])
def test_a_huge_duration_is_refused_before_the_reference_is_allocated(tmp_path, capsys, duration):
    """The issue's commands: 1e9 s (a 7.28 TiB arange) in a fresh capped process, 1e6 s (15.6 GB
    resident, then killed) in this one."""
    samples = float(duration) / 1e-3  # the default controller.sample_time
    args = ("simulate", "--out", str(tmp_path / "s"), "--set", f"scenario.duration={duration}")
    err = _refused_in_a_process(tmp_path, *args) if duration == "1e9" else _refused(capsys, *args)
    assert f"the reference signal would hold {_gib(11 * samples)}" in err, err  # 11 float64 arrays of the samples
    assert f"{int(samples):,} samples" in err and "memory_gib = 4:" in err
    assert not (tmp_path / "s").exists()


def test_a_huge_monte_carlo_is_refused_before_its_draws(tmp_path, capsys):
    """Work raised out of the way: the million draws (4 kB each) are over a 2 GiB memory limit."""
    err = _refused(capsys, "verify", "--out", str(tmp_path / "v"), "--set", "verify.monte_carlo_samples=1000000",
                   "--limit", "work=1e15", "--limit", "memory_gib=2")
    assert f"the Monte Carlo draws would hold {_gib(1e6, 4096)}" in err and "1,000,000 draws" in err, err
    assert "memory_gib = 2:" in err


def test_a_huge_log_is_refused_by_its_size_before_it_is_read(tmp_path, capsys):
    """A 1 GiB log (sparse: a header, a row, then the file's length) at the default limits: its text
    and the reader's copies, 6 bytes per byte of the file, are over memory_gib = 4."""
    log = tmp_path / "huge.csv"
    with log.open("w") as f:
        f.write("time,torque,position\n0.0,0.0,0.0\n")
        f.truncate(2**30)
    err = _refused(capsys, "identify", "--data", str(log), "--out", str(tmp_path / "i"))
    assert f"reading log {log} would hold {_gib(2**30, 6)}" in err and f"{2**30:,} bytes of text" in err, err
    assert not (tmp_path / "i").exists()


def test_the_rows_of_a_log_are_counted_before_their_array(tmp_path, capsys):
    """A log of 300,000 lines: its rows' array (4 values a row: 3 columns and the line) is charged
    from the line count before any row is parsed into it; its text alone is within the limit."""
    log = tmp_path / "rows.csv"
    log.write_text("time,torque,position\n" + "\n" * 300_000)  # line ends count as rows before they are parsed
    limit = 0.005  # 5.4 MB: above 6 x the 300 kB file, below 300,002 x 4 x 8 bytes
    err = _refused(capsys, "identify", "--data", str(log), "--out", str(tmp_path / "i"), "--limit", f"memory_gib={limit}")
    assert f"the rows of log {log} would hold {_gib(300_002 * 4)}" in err and "300,002 rows" in err, err
    assert f"memory_gib = {limit:g}" in err


def test_a_fine_fis_table_is_refused_before_its_grid(tmp_path, capsys):
    """999 levels: (2 x 999 + 1)^2 = 3,996,001 table entries (under the table's own cap), each with
    its two level coordinates twice and one output, over a 0.1 GiB limit; without the charge it would
    be evaluated and compiled into the loop (minutes)."""
    err = _refused(capsys, "simulate", "--out", str(tmp_path / "s"), "--set", "fuzzy.enabled=true",
                   "--set", "fuzzy.controller=table", "--set", "fuzzy.levels=999", "--limit", "memory_gib=0.1")
    assert f"the quantized FIS table would hold {_gib(1999**2 * 5)}" in err and "3,996,001 entries" in err, err


def test_the_estimator_refuses_with_the_request_and_the_limit():
    with pytest.raises(CostLimitError) as raised:
        require_samples(1e9, 1e-3)
    assert f"{11e12 * 8 / 2**30:.3g} GiB" in str(raised.value) and "scenario.duration = 1e+09 s" in str(raised.value)
    assert require_samples(10.0, 1e-3) == 10_000
    with applied(Limits(memory_gib=1.0)):  # exactly at the limit is allowed, one byte over is not
        assert charge_array("a buffer", (2**27,)) == 1.0
        with pytest.raises(CostLimitError, match=r"a buffer would hold 1 GiB \(1,073,741,825 x 1 byte\)"):
            charge_array("a buffer", (2**30 + 1,), 1)
    with pytest.raises(CostLimitError, match="more memory than can be counted"):
        charge_array("a product past float", (1e200, 1e200))  # overflows to inf: refused, not wrapped
