"""A damaged compiled-loop cache is rebuilt, never a crash.

Each case copies one shared, clean cache (two small loops, built once per module), damages loop
a's entry the way the issue found it damaged, and runs loop a in a child process: a file that
crashes whoever loads it shows there as a signal exit code (-7 SIGBUS, -11 SIGSEGV, -6 abort),
which fails the test by name. The child's results must equal the clean run's bit for bit. The
children of a test run at once (about 0.5 s of CPU each).

The compiler is a wrapper of the real one (``cc``), so that a case can make it fail (``$FIMP_TEST_CC_FAIL``:
every compile and link exits 1, ``--version`` and ``-dM -E`` still answer) without changing the
cache key: that is a rebuild that fails.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from fuzzimp.design.simulation import native

_CHILD = textwrap.dedent("""
    import hashlib, os, sys
    import casadi as ca
    import numpy as np
    from fuzzimp.design.simulation import native
    from fuzzimp.errors import SpecError

    which, backend = sys.argv[1], sys.argv[2]
    r, c = ca.SX.sym("r"), ca.SX.sym("c")
    if which == "a":
        x = ca.SX.sym("x", 2)
        x_next, y = ca.vertcat(x[1], x[0] * x[1] * c + r), ca.vertcat(x[0] + x[1], x[0] - c)
    else:  # another loop, of other sizes: its library used as a's reads and writes past a's arrays
        x = ca.SX.sym("x", 64)
        x_next, y = x * c + r, ca.vertcat(x, x, x)
    z0 = np.linspace(0.1, 2.0, x.numel() + 1)[:, None] * np.linspace(0.5, 1.5, 11)[None, :]
    R = np.linspace(0.0, 1.0, 7)[None, :]
    try:
        loop = native.compile_loop(x, r, c, x_next, y, backend, "loop " + which)
    except SpecError as exc:  # as the CLI does: the message, exit 2
        print(exc, file=sys.stderr)
        sys.exit(2)
    if loop is None:  # the VM: the same step, one sample at a time
        step = ca.Function("step", [x, r, c], [x_next, y])
        Y = np.empty((y.numel(), z0.shape[1], R.shape[1]))
        for run in range(z0.shape[1]):
            xk = z0[:-1, run]
            for k in range(R.shape[1]):
                xk, yk = step(xk, R[0, k], z0[-1, run])
                Y[:, run, k] = np.asarray(yk).ravel()
        print("vm")
    else:
        Y, _ = loop(z0, R)
        print(loop.library.name)
    print(hashlib.sha256(np.ascontiguousarray(Y).tobytes()).hexdigest())
""")

_WRAPPER = """#!/bin/sh
if [ -n "$FIMP_TEST_CC_FAIL" ]; then
  for arg in "$@"; do
    if [ "$arg" = "-o" ]; then echo "the test made this compiler fail" >&2; exit 1; fi
  done
fi
for arg in "$@"; do  # the optimised (background) build's compiles only: fail, or hang until killed
  if [ "$arg" = "-O3" ] || [ "$arg" = "-O2" ]; then
    if [ -n "$FIMP_TEST_CC_FAIL_OPTIMISED" ]; then echo "the test made the optimised build fail" >&2; exit 1; fi
    if [ -n "$FIMP_TEST_CC_HANG_OPTIMISED" ]; then exec sleep 600; fi
  fi
done
exec {compiler} "$@"
"""


@dataclasses.dataclass
class Built:
    wrapper: Path
    cache: Path  # the clean cache: a's entry and b's
    a: str  # the file name of a's library, b's
    b: str
    clean: str  # the digest of a's results on the clean cache


def _start(wrapper: Path, cache: Path, which: str = "a", backend: str = "auto", fail: bool = False,
           drop_root: bool = False, **switches: str) -> subprocess.Popen:
    env = {**os.environ, "FIMP_CACHE_DIR": str(cache), "CC": str(wrapper)}
    for name in ("FIMP_TEST_CC_FAIL", "FIMP_TEST_CC_FAIL_OPTIMISED", "FIMP_TEST_CC_HANG_OPTIMISED"):
        env.pop(name, None)
    env["FIMP_BACKGROUND_BUILDS"] = switches.pop("background", "0")  # the tiers' own tests turn them on
    if fail:
        env["FIMP_TEST_CC_FAIL"] = "1"
    env.update({f"FIMP_TEST_{name.upper()}": value for name, value in switches.items()})
    command = [sys.executable, "-c", _CHILD, which, backend]
    if drop_root:  # root writes through mode bits by CAP_DAC_OVERRIDE: without it, as its owner
        command = ["setpriv", "--bounding-set=-dac_override", *command]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(child: subprocess.Popen, timeout: float = 120) -> tuple[int, list[str], str]:
    try:
        out, err = child.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:  # a damaged library can also hang its caller
        child.kill()
        out, err = child.communicate()
        err = f"(hung: killed after {timeout} s) {err}"
    return child.returncode, out.split(), err


def _crash(code: int, err: str) -> str:
    """"" for a child that exited normally, else what killed it."""
    if code >= 0:
        return ""
    try:
        name = signal.Signals(-code).name
    except ValueError:
        name = f"signal {-code}"
    return f"the child was killed by {name} (exit {128 - code}): {err}"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        pytest.skip("no C compiler")
    root = tmp_path_factory.mktemp("native-cache")
    wrapper = root / "cc"
    wrapper.write_text(_WRAPPER.format(compiler=compiler))
    wrapper.chmod(0o755)
    cache = root / "clean"
    results = {which: _finish(_start(wrapper, cache, which, "compiled")) for which in ("a", "b")}
    for code, out, err in results.values():
        assert not _crash(code, err) and code == 0, err
    return Built(wrapper, cache, results["a"][1][0], results["b"][1][0], results["a"][1][1])


def _copy(built: Built, name: str) -> Path:
    cache = built.cache.with_name(name)
    shutil.copytree(built.cache, cache)
    return cache


def _digest_is_right(library: Path) -> bool:
    recorded, name = library.with_name(library.name + ".sha256").read_text().split()
    return name == library.name and hashlib.sha256(library.read_bytes()).hexdigest() == recorded


def _truncate(a: Path, b: Path) -> None:
    a.write_bytes(a.read_bytes()[: a.stat().st_size // 2])


def _flip(a: Path, b: Path) -> None:
    data = bytearray(a.read_bytes())
    for offset in range(len(data) // 3, len(data) // 3 + 4096, 512):  # into the code
        data[offset] ^= 0xFF
    a.write_bytes(bytes(data))


def _foreign(a: Path, b: Path) -> None:  # another loop's library and its digest, copied under a's key
    shutil.copyfile(b, a)
    if b.with_name(b.name + ".sha256").exists():  # (absent only before there were digests)
        shutil.copyfile(b.with_name(b.name + ".sha256"), a.with_name(a.name + ".sha256"))


def _forged(a: Path, b: Path) -> None:  # ... its digest rewritten to name a: the library's own key tells
    shutil.copyfile(b, a)
    digest = hashlib.sha256(b.read_bytes()).hexdigest()
    a.with_name(a.name + ".sha256").write_text(f"{digest}  {a.name}\n")


def _empty(a: Path, b: Path) -> None:
    a.write_bytes(b"")


def _random(a: Path, b: Path) -> None:
    a.write_bytes(os.urandom(a.stat().st_size))


def _no_digest(a: Path, b: Path) -> None:
    a.with_name(a.name + ".sha256").unlink(missing_ok=True)  # (absent only before there were digests)


def _fifo(a: Path, b: Path) -> None:  # a FIFO under the key's name: reading it would block for ever
    a.unlink()
    os.mkfifo(a)


def _link_to_a_device(a: Path, b: Path) -> None:  # hashing it would never end
    a.unlink()
    os.symlink("/dev/zero", a)


def _fifo_digest(a: Path, b: Path) -> None:
    record = a.with_name(a.name + ".sha256")
    record.unlink()
    os.mkfifo(record)


DAMAGE = {"truncated": _truncate, "flipped-bytes": _flip, "another-loops-library": _foreign,
          "another-loops-library-forged-digest": _forged, "empty": _empty, "random-bytes": _random,
          "missing-digest": _no_digest, "a-fifo": _fifo, "a-link-to-a-device": _link_to_a_device,
          "a-fifo-digest": _fifo_digest}
# every damage under auto; under compiled one (the same path: the backends differ when the rebuild fails)
CASES = [(damage, "auto") for damage in DAMAGE] + [("truncated", "compiled")]


def test_a_damaged_entry_is_rebuilt_with_one_line_and_the_same_results(built):
    children = {}
    for damage, backend in CASES:
        cache = _copy(built, f"{damage}-{backend}")
        DAMAGE[damage](cache / "native" / built.a, cache / "native" / built.b)
        children[damage, backend] = cache, _start(built.wrapper, cache, "a", backend)
    failures = {}
    for (damage, backend), (cache, child) in children.items():
        code, out, err = _finish(child)
        library = cache / "native" / built.a
        if _crash(code, err):
            failures[damage, backend] = _crash(code, err)
        elif code != 0:
            failures[damage, backend] = f"exit {code}: {err}"
        elif len(out) != 2 or out[1] != built.clean or not out[0].startswith(built.a[:-3]):
            failures[damage, backend] = f"not the clean run's results from a's library: {out} {err}"
        elif err.count("\n") != 1 or f"the cached library {library} was bad" not in err:
            failures[damage, backend] = f"not the one line naming the file: {err!r}"
        elif not _digest_is_right(library):
            failures[damage, backend] = "the rebuilt library and its digest differ"
    assert not failures, failures
    # a rebuilt entry is then a plain hit, nothing said; so is the clean one. (With the forged
    # digest the library opened in the child said it was b's, and the rebuilt one was opened from
    # a private copy: dlopen would have returned b's again for the same name.)
    hits = [_start(built.wrapper, cache) for cache in
            (built.cache, built.cache.with_name("another-loops-library-forged-digest-auto"))]
    for child in hits:
        result = _finish(child)
        assert result == (0, [built.a, built.clean], ""), result


def test_a_damaged_entry_whose_rebuild_fails_falls_back_to_the_vm_with_one_line_or_is_an_error(built):
    cache = _copy(built, "rebuild-fails")
    library = cache / "native" / built.a
    _truncate(library, library)
    auto = _start(built.wrapper, cache, "a", "auto", fail=True)
    compiled = _start(built.wrapper, cache, "a", "compiled", fail=True)
    code, out, err = _finish(auto)
    assert not _crash(code, err) and code == 0, err
    assert out == ["vm", built.clean]  # the VM's results are the compiled loop's, bit for bit
    assert err.count("\n") == 1 and err.startswith("note: using CasADi's virtual machine"), err
    assert f"the cached library {library} is bad (its SHA-256 is" in err and "rebuilding it failed" in err
    code, out, err = _finish(compiled)
    assert not _crash(code, err) and code == 2 and out == [], err
    assert err.startswith("compute.backend = 'compiled' is invalid: expected a working C compiler"), err
    assert f"the cached library {library} is bad" in err and "the test made this compiler fail" in err


def test_a_read_only_cache_folder_is_named_and_the_loop_still_compiled(built):
    drop_root = os.geteuid() == 0
    if drop_root and shutil.which("setpriv") is None:
        pytest.skip("root, and no setpriv to run the child without CAP_DAC_OVERRIDE")
    children = {}
    for entry in ("absent", "truncated"):
        cache = _copy(built, f"read-only-{entry}")
        folder = cache / "native"
        library = folder / built.a
        if entry == "absent":
            library.unlink()
            library.with_name(library.name + ".sha256").unlink(missing_ok=True)
        else:
            _truncate(library, library)
        before = sorted((p.name, p.stat().st_size) for p in folder.iterdir())
        for path in [cache, folder, folder / ".locks"]:
            path.chmod(0o555)
        children[entry] = folder, before, _start(built.wrapper, cache, "a", "auto", drop_root=drop_root)
    try:
        for entry, (folder, before, child) in children.items():
            code, out, err = _finish(child)
            assert not _crash(code, err) and code == 0, err
            assert out[1] == built.clean and out[0] == built.a, (entry, out, err)  # compiled all the same
            notes = [line for line in err.splitlines() if line.startswith("note:")]
            assert len(notes) == 1 and f"the cache folder {folder} is not writable (Permission denied)" in notes[0], err
            assert "C compiler" not in err
            assert sorted((p.name, p.stat().st_size) for p in folder.iterdir()) == before  # nothing written
    finally:
        for folder, _, _ in children.values():
            for path in [folder.parent, folder, folder / ".locks"]:
                path.chmod(0o755)


def test_the_cache_truncated_while_a_run_has_the_library_mapped_is_no_sigbus(built, tmp_path):
    """The hostile re-check truncated the cached libraries 6 s into a verify: SIGBUS (135). What is
    opened is a verified private copy, so the cache file changing under a run never reaches it."""
    cache = _copy(built, "truncated-while-mapped")
    script = tmp_path / "child.py"
    run_twice = _CHILD.replace(
        'else:\n    Y, _ = loop(z0, R)',
        'else:\n    Y, _ = loop(z0, R)\n'
        '    for f in (Path(sys.argv[3]) / "native").glob("*.so"):\n'
        '        f.write_bytes(b"")  # the cache emptied under the mapped library\n'
        '    Y, _ = loop(z0, R)').replace("import hashlib, os, sys", "import hashlib, os, sys\nfrom pathlib import Path")
    assert run_twice.count("loop(z0, R)") == 2  # (the edit took)
    script.write_text(run_twice)
    env = {**os.environ, "FIMP_CACHE_DIR": str(cache), "CC": str(built.wrapper)}
    child = subprocess.Popen([sys.executable, str(script), "a", "compiled", str(cache)], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    code, out, err = _finish(child)
    assert not _crash(code, err), _crash(code, err)
    assert code == 0 and out == [built.a, built.clean], (code, out, err)


# The tiers: a first use builds the loop at -O1 for the run and the optimised library in a
# detached background process for the next run (native._entry). Their children run with
# FIMP_BACKGROUND_BUILDS=1; every other test here builds the optimised entry alone, in the run.


def _libraries(cache: Path) -> set[str]:
    return {p.name for p in (cache / "native").glob("*.so")}


def _jobs(cache: Path) -> list[Path]:
    return list((cache / "native").glob(".job-*"))


def _wait_for_jobs(cache: Path, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while _jobs(cache) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _jobs(cache), f"the background build did not end in {timeout} s"


def test_a_first_use_runs_on_a_quick_build_and_the_next_run_on_the_optimised_one_with_the_same_bits(built,
                                                                                                   tmp_path):
    cache = tmp_path / "cache"
    code, out, err = _finish(_start(built.wrapper, cache, "a", "compiled", background="1"))
    assert not _crash(code, err) and code == 0 and err == "", err
    quick = out[0]
    assert out[1] == built.clean and quick != built.a  # another entry (-O1), the optimised build's bits
    _wait_for_jobs(cache)
    assert _libraries(cache) == {quick, built.a}  # the optimised entry built in the background, as in the run
    assert _digest_is_right(cache / "native" / built.a) and not list((cache / "native").glob("*.failed"))
    code, out, err = _finish(_start(built.wrapper, cache, "a", "compiled", background="1"))
    assert (code, out, err) == (0, [built.a, built.clean], ""), (code, out, err)
    assert not _jobs(cache)  # nothing more to build


def test_a_failed_background_build_leaves_no_library_that_loads_and_is_not_retried(built, tmp_path):
    cache = tmp_path / "cache"
    code, out, err = _finish(_start(built.wrapper, cache, "a", "compiled", background="1", cc_fail_optimised="1"))
    assert not _crash(code, err) and code == 0 and out[1] == built.clean, err
    quick = out[0]
    _wait_for_jobs(cache)
    assert _libraries(cache) == {quick}  # nothing under the optimised key
    failed = (cache / "native" / f"{built.a[:-3]}.failed").read_text()
    assert "the test made the optimised build fail" in failed
    code, out, err = _finish(_start(built.wrapper, cache, "a", "compiled", background="1"))
    assert (code, out, err) == (0, [quick, built.clean], ""), (code, out, err)
    assert not _jobs(cache)  # not started again: the .failed record says why


def test_an_interrupted_background_build_never_blocks_a_run_and_leaves_no_library_that_loads(built, tmp_path):
    cache = tmp_path / "cache"
    started = time.monotonic()
    code, out, err = _finish(_start(built.wrapper, cache, "a", "compiled", background="1", cc_hang_optimised="1"))
    assert not _crash(code, err) and code == 0 and out[1] == built.clean, err
    quick = out[0]
    (job,) = _jobs(cache)  # the background build, its compilers hanging
    key = built.a[:-3]
    deadline = time.monotonic() + 120
    while not native._building(cache / "native", key) and time.monotonic() < deadline:
        time.sleep(0.1)  # (until the builder holds the entry's lock)
    assert native._building(cache / "native", key)
    # a second run while it builds: the quick entry, nothing waits on the build's lock, nothing more started
    code, out, err = _finish(_start(built.wrapper, cache, "a", "compiled", background="1"))
    assert (code, out, err) == (0, [quick, built.clean], "") and _jobs(cache) == [job], (code, out, err)
    assert time.monotonic() - started < 300  # far below the hanging compile's 600 s
    builder = int((job / "pid").read_text())
    os.killpg(builder, signal.SIGKILL)  # its session: the builder and the compilers it started
    deadline = time.monotonic() + 30
    while native._building(cache / "native", key) and time.monotonic() < deadline:
        time.sleep(0.1)  # (a killed process's lock is released with its files)
    assert _libraries(cache) == {quick}  # killed mid-build: no library under the optimised key
    assert job.exists()  # the killed builder's job folder is left behind
    # the next run clears it, starts the optimised build again and it completes: the same bits
    code, out, err = _finish(_start(built.wrapper, cache, "a", "compiled", background="1"))
    assert (code, out, err) == (0, [quick, built.clean], ""), (code, out, err)
    assert job not in _jobs(cache)
    _wait_for_jobs(cache)
    code, out, err = _finish(_start(built.wrapper, cache, "a", "compiled", background="1"))
    assert (code, out, err) == (0, [built.a, built.clean], ""), (code, out, err)
