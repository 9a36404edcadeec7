"""The closed-loop step as native code: generated from the same CasADi graph, compiled once per
loop structure, cached on disk, and rolled over samples and runs by a small C driver.

The VM path (:func:`design.simulation.simulate.rollout_function`) rolls ``closed_loop_step``
with ``mapaccum`` on CasADi's virtual machine and copies every output through a ``DM``. Here the
same step Function is emitted with ``CodeGenerator`` (fmin/fmax inlined as the C controller
export does), a driver loops over samples and runs inside C, and numpy buffers are passed
directly (ctypes), so no ``DM`` is built on either side. The arithmetic is the step's own, in the
same order: tests/design/simulation/test_native.py holds the two paths equal to 1e-12.

The shared library is cached under ``$FIMP_CACHE_DIR`` (default ``~/.cache/fuzzimp``) in
``native/<key>.so``, the key a SHA-256 of everything that determines the code: the generated C,
the driver, the compiler (path and ``--version``), the flags and the CasADi version. Two processes
building one entry at once take turns on a lock file: the first compiles, the others wait and
load its library; it is compiled to a private temporary file and renamed into place (atomic), so
a reader never loads a half-written library. The compiler is ``$CC``, else ``cc``, else ``gcc``; with none (or a failing build),
``backend = "auto"`` falls back to the VM with one note (:func:`fuzzimp.notices.note`: the command's
progress callback, else a logged warning), and ``"compiled"`` is an error. Compiling says so
through :func:`fuzzimp.notices.progress`; nothing here prints.

A cached file is not trusted: beside each library, ``<key>.so.sha256`` holds its SHA-256 and
its name (``sha256sum`` format), written only after the new library loaded cleanly in a child
process (a probe: it opens the file and checks the library's ``fimp_cache_key()``, the key it
was built as) and was renamed into place. Before a library is opened in this process its bytes
must have the digest recorded for its key, and once open it must say it is that key. A
truncated, altered, emptied or foreign file (another loop's library copied under this key, with
or without its digest), or a missing or unreadable digest, is an entry to rebuild: rebuilt under
the lock, probed, and the rebuilt file opened, said in one line. If the rebuild fails, ``"auto"``
falls back to the VM with one line naming the file and both reasons, ``"compiled"`` is a
SpecError naming them. A cache folder that cannot be written is said once, and the loops are
built in a temporary folder of the process's own instead (still compiled). On a warm cache the
checks cost a SHA-256 and a copy of each library opened (1.4 ms for 1.1 MB); the child probe
(~0.1 s) runs only when a library is built. What is hashed is a private copy of the library, in a folder
of this process's own, and that copy is what is opened: a cache file changed after the check,
or truncated while a run has it mapped (a SIGBUS), is never the one loaded; a link, FIFO or
device under the key's name is never read. The digest guards against damage and mix-ups, not
against someone who can write the cache folder: they could put any code there (and a matching
digest beside it), as they could in any compiler's or package manager's cache.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import functools
import hashlib
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np

from fuzzimp.design.codegen.controller import inline_min_max
from fuzzimp.design.model.loop import LoopStructure, closed_loop_step
from fuzzimp.design.simulation.emit import SCALAR_HEAD, UnsupportedStep, step_source
from fuzzimp.design.simulation.lanes import LANE_CFLAGS, lane_units
from fuzzimp import notices
from fuzzimp.errors import SpecError
from fuzzimp.textfile import UnreadableFile, read_text

__all__ = ["BACKENDS", "NativeRollout", "batch_threads", "cache_dir", "compile_loop", "compiles", "group_ranges",
           "native_rollout"]

BACKENDS = ("auto", "compiled", "vm")
CFLAGS = ("-std=c99", "-O3", "-fPIC", "-fno-semantic-interposition", "-shared")
# A loop's first build: every unit at -O1 (the MATLAB-mode loop with its sensitivities, lanes
# included, in ~8 s of CPU against ~14 s optimised; the same bits at any level, -std=c99 fusing
# no multiply-add), while its optimised build (CFLAGS, LANE_CFLAGS) runs in the background for
# the next run. False, or FIMP_BACKGROUND_BUILDS=0 in the environment (a CI job that must leave
# no process behind; the test suite): every entry is built optimised, here, before it is used.
QUICK_OPT = "-O1"
BACKGROUND_BUILDS = True
# Lines of lane units (about one an instruction) up to which the first build has lanes too. The
# MATLAB-mode loop's 3,200 cost ~0.7 s of CPU at -O1 and make its 200-run sweep 4x faster; its
# sensitivities' 14,800 cost ~5.6 s against ~3.8 s for their scalar units, and the search that
# builds them rolls one run at a time: they come with the optimised build, for the next run.
QUICK_LANE_LINES = 6_000
_DRIVER = """
#include <stdlib.h>
#include <string.h>

/* Roll runs r0 <= run < r1 of `runs` over n samples sharing the reference R (NR x n, column-major).
   z = [x; c]: x (NX) is carried from sample to sample, c (NC) is constant over a run. PRE(c) gives
   the NW values of the step that depend on c alone (hoisted out of the sample loop); STEP(x, r,
   c, w) gives the next x and the NY outputs. z0 and z_end are NZ x runs; Y is (NY, runs, n)
   row-major: each output's trajectory of each run is contiguous, the layout the callers keep.
   Threads may roll disjoint run ranges of one call at once: nothing here is shared. */
#ifdef FIMP_NO_LANES
CASADI_SYMBOL_EXPORT int fimp_lane_count(void) { return 0; }
static int fimp_lane_group(const casadi_real* z0, const casadi_real* R, casadi_int n, casadi_int first,
                           casadi_int count, casadi_int runs, casadi_real* Y, casadi_real* z_end) {
  (void) z0; (void) R; (void) n; (void) first; (void) count; (void) runs; (void) Y; (void) z_end;
  return 1;
}
#else
int fimp_lane_count(void);
int fimp_lane_group(const casadi_real* z0, const casadi_real* R, casadi_int n, casadi_int first,
                    casadi_int count, casadi_int runs, casadi_real* Y, casadi_real* z_end);
#endif

CASADI_SYMBOL_EXPORT int fimp_rollout(const casadi_real* z0, const casadi_real* R, casadi_int n,
                                      casadi_int r0, casadi_int r1, casadi_int runs,
                                      casadi_real* Y, casadi_real* z_end, int use_lanes) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, a2, r2, i2, w2, run, k, count;
  int lanes = use_lanes ? fimp_lane_count() : 0;
  const casadi_real** arg;
  casadi_real** res;
  casadi_int* iw;
  casadi_real *w, *buf, *x, *next, *swap, *hoisted, y[FIMP_NY];
  const casadi_real* c;
  int failed, j;
  FIMP_STEP_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  FIMP_PRE_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2;
  if (r2 > sz_res) sz_res = r2;
  if (i2 > sz_iw) sz_iw = i2;
  if (w2 > sz_w) sz_w = w2;
  arg = (const casadi_real**) malloc(sizeof(casadi_real*) * (size_t) sz_arg);
  res = (casadi_real**) malloc(sizeof(casadi_real*) * (size_t) sz_res);
  iw = (casadi_int*) malloc(sizeof(casadi_int) * (size_t) (sz_iw > 0 ? sz_iw : 1));
  w = (casadi_real*) malloc(sizeof(casadi_real) * (size_t) (sz_w > 0 ? sz_w : 1));
  buf = (casadi_real*) malloc(sizeof(casadi_real) * (2 * FIMP_NX + FIMP_NW + 1));
  failed = !arg || !res || !iw || !w || !buf;
  /* Whole groups of runs in lockstep on the lane step (lanes.py), and a last group of at least
     half the lanes padded; what is left, and everything where there are no lanes, one by one. */
  for (run = r0; lanes > 0 && run < r1 && !failed; run += count) {
    count = r1 - run < lanes ? r1 - run : lanes;
    if (2 * count < lanes) break;
    failed = fimp_lane_group(z0, R, n, run, count, runs, Y, z_end);
  }
  for (; run < r1 && !failed; ++run) {
    x = buf;
    next = buf + FIMP_NX;
    hoisted = buf + 2 * FIMP_NX;
    c = z0 + run * FIMP_NZ + FIMP_NX;
    memcpy(x, z0 + run * FIMP_NZ, sizeof(casadi_real) * FIMP_NX);
    arg[0] = c;
    res[0] = hoisted;
    failed = FIMP_PRE(arg, res, iw, w, 0);
    for (k = 0; k < n && !failed; ++k) {
      arg[0] = x;
      arg[1] = R + k * FIMP_NR;
      arg[2] = c;
      arg[3] = hoisted;
      res[0] = next;
      res[1] = y;
      failed = FIMP_STEP(arg, res, iw, w, 0);
      for (j = 0; j < FIMP_NY; ++j) Y[(j * runs + run) * n + k] = y[j];
      swap = x; x = next; next = swap;
    }
    memcpy(z_end + run * FIMP_NZ, x, sizeof(casadi_real) * FIMP_NX);
    memcpy(z_end + run * FIMP_NZ + FIMP_NX, c, sizeof(casadi_real) * FIMP_NC);
  }
  free((void*) arg); free(res); free(iw); free(w); free(buf);
  return failed;
}
"""


def cache_dir() -> Path:
    """Where compiled loops are kept: ``$FIMP_CACHE_DIR``, else ``$XDG_CACHE_HOME/fuzzimp``, else
    ``~/.cache/fuzzimp``.

    Examples
    --------
    >>> cache_dir().name in ("fuzzimp",) or "FIMP_CACHE_DIR" in os.environ
    True
    """
    explicit = os.environ.get("FIMP_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "fuzzimp"


def batch_threads(requested: int) -> int:
    """Threads for a compiled batch: ``compute.threads``, or 0 for one per core this process may use.

    Examples
    --------
    >>> batch_threads(3), batch_threads(0) >= 1
    (3, True)
    """
    if requested > 0:
        return requested
    from fuzzimp.executor import usable_cores

    return usable_cores()


@functools.lru_cache(maxsize=8)
def _compiler(name: str | None) -> tuple[str, str] | None:
    """(path, first line of --version) of the C compiler, or None."""
    for candidate in ([name] if name else ["cc", "gcc"]):
        path = shutil.which(candidate)
        if path:
            try:
                version = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30).stdout
            except (OSError, subprocess.SubprocessError):
                continue
            return path, (version.splitlines() or [""])[0]
    return None


Unit = tuple[str, tuple[str, ...]]  # a translation unit: (C source, compiler flags)

_STEP_WRAPPER = """
/* The step in CasADi's calling convention (the driver calls it as it would CasADi's own), its
   instructions in the part functions above (design/simulation/emit.py). */
static int fimp_native_step(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const casadi_real *i0 = arg[0], *i1 = arg[1], *i2 = arg[2], *i3 = arg[3];
  casadi_real *o0 = res[0], *o1 = res[1];
  (void) iw; (void) mem;
%s  return 0;
}
static int fimp_native_step_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
  *sz_arg = 4; *sz_res = 2; *sz_iw = 0; *sz_w = %d;
  return 0;
}
"""


def _source(x: ca.SX, r: ca.SX, c: ca.SX, x_next: ca.SX, y: ca.SX) -> tuple[list[Unit], list[Unit] | None,
                                                                            tuple[int, ...]]:
    """The translation units of the step ``(x, r, c) -> (x_next, y)`` with its c-only parts
    hoisted and the driver, the lanes' units (None where the emitter does not apply), and the sizes.

    ``casadi.extract_parametric`` splits the step into ``PRE(c) -> w``, evaluated once per run,
    and ``STEP(x, r, c, w)``: the operations are the same, only where they run changes (the
    MATLAB-mode law's 101-point output terms depend on its widths alone and leave the loop).
    PRE is CasADi's C; STEP is written from its instructions in parts (:mod:`design.simulation.emit`)
    twice, for one run at a time and for several runs at once (:mod:`design.simulation.lanes`),
    each part unit compiled at once with the others. A step the emitter cannot write is CasADi's
    C in the main unit, without lanes.
    """
    stacked, symbols, parametric = ca.extract_parametric(ca.vertcat(x_next, y), c)
    w = ca.vertcat(*symbols) if symbols else ca.SX(0, 1)
    nx, nr, nc, nw, ny = x.numel(), r.numel(), c.numel(), w.numel(), y.numel()
    pre = ca.Function("fimp_native_pre", [c], [ca.vertcat(*parametric) if parametric else ca.SX(0, 1)])
    step = ca.Function("fimp_native_step", [x, r, c, w], [stacked[:nx], stacked[nx:]])
    generator = ca.CodeGenerator("fimp_native.c", {"with_header": False, "casadi_real": "double",
                                                   "casadi_int": "long long int"})
    generator.add(pre)
    sizes = {"NX": nx, "NR": nr, "NC": nc, "NZ": nx + nc, "NW": nw, "NY": ny}
    defines = "".join(f"#define FIMP_{k} {v}\n" for k, v in sizes.items())
    defines += ("#define FIMP_PRE fimp_native_pre\n#define FIMP_PRE_work fimp_native_pre_work\n"
                "#define FIMP_STEP fimp_native_step\n#define FIMP_STEP_work fimp_native_step_work\n")
    shape = (nx + nc, nr, ny, nx, nw)
    try:
        written = step_source(step, "fimp_native", vector=False)
        lane_main, lane_parts = lane_units(step)
    except UnsupportedStep:
        generator.add(step)
        return [(inline_min_max(generator.dump()) + defines + _DRIVER, CFLAGS)], None, shape
    main = (inline_min_max(generator.dump()) + SCALAR_HEAD + written.declarations
            + _STEP_WRAPPER % (written.calls, written.work) + defines + _DRIVER)
    scalar_units = [(main, CFLAGS)] + [(SCALAR_HEAD + unit, CFLAGS) for unit in written.units]
    lane_units_ = [(defines + lane_main, LANE_CFLAGS)] + [(unit, LANE_CFLAGS) for unit in lane_parts]
    return scalar_units, lane_units_, shape


class NativeRollout:
    """A compiled closed loop: ``rollout(z0, R) -> (Y, z_end)`` for many runs in one C call.

    ``z0`` is (n_z, runs) with ``z = [x; c]`` (the carried state, then what stays constant over
    a run: ``[p; q]`` for the loop), ``R`` the shared reference (n_r, N); ``Y`` comes back as
    (n_y, runs, N) and ``z_end`` as (n_z, runs). ``hoisted`` counts the step's values computed
    once per run instead of once per sample.
    """

    def __init__(self, library: Path, nz: int, nr: int, ny: int, nx: int, hoisted: int) -> None:
        self.library, self.nz, self.nr, self.ny, self.nx, self.hoisted = library, nz, nr, ny, nx, hoisted
        self._lib = ctypes.CDLL(str(library))
        self._fn = self._lib.fimp_rollout
        self._fn.restype = ctypes.c_int
        double_p = ctypes.POINTER(ctypes.c_double)
        self._fn.argtypes = [double_p, double_p, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_longlong,
                             ctypes.c_longlong, double_p, double_p, ctypes.c_int]
        self.lanes = int(self._lib.fimp_lane_count())  # runs stepped at once; 0: one run at a time

    def __call__(self, z0: np.ndarray, signals: np.ndarray, threads: int = 1,
                 lanes: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Roll every column of ``z0``; ``threads`` > 1 splits the runs over that many threads
        (ctypes releases the GIL for the call; each run is computed exactly as serially).
        ``lanes = False`` rolls every run on the scalar step (the same bits, for tests and
        benchmarks)."""
        z0 = np.asfortranarray(z0, dtype=float).reshape(self.nz, -1, order="F")
        signals = np.asfortranarray(signals, dtype=float)
        runs, n = z0.shape[1], signals.shape[1]
        if signals.shape[0] != self.nr:
            raise ValueError(f"reference has {signals.shape[0]} rows, the loop {self.nr}")
        Y = np.empty((self.ny, runs, n))
        z_end = np.empty((self.nz, runs), order="F")
        double_p = ctypes.POINTER(ctypes.c_double)
        pointers = (z0.ctypes.data_as(double_p), signals.ctypes.data_as(double_p))
        outputs = (Y.ctypes.data_as(double_p), z_end.ctypes.data_as(double_p))

        def roll(bounds: tuple[int, int]) -> int:
            return self._fn(*pointers, n, bounds[0], bounds[1], runs, *outputs, int(lanes))

        ranges = group_ranges(runs, int(threads), self.lanes if lanes else 0)
        parts = len(ranges)
        if parts == 1:
            failed = [roll(ranges[0])]
        else:
            head = _pool(parts - 1).map(roll, ranges[1:])  # this thread rolls the first range itself
            failed = [roll(ranges[0]), *head]
        if any(failed):
            raise MemoryError("the compiled rollout could not allocate its work arrays")
        return Y, z_end


def group_ranges(runs: int, parts: int, group: int) -> list[tuple[int, int]]:
    """``runs`` split into at most ``parts`` contiguous ranges, their edges on whole groups of
    ``group`` runs (0 or 1: any edge): a batch's threads here, a sweep's chunks in verify.checks.

    Examples
    --------
    >>> group_ranges(20, 2, 8), group_ranges(20, 2, 0), group_ranges(3, 4, 8)
    ([(0, 8), (8, 20)], [(0, 10), (10, 20)], [(0, 3)])
    """
    unit = max(group, 1)
    groups = -(-runs // unit)
    parts = max(1, min(parts, groups))
    edges = [min(runs, unit * (groups * k // parts)) for k in range(parts + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a] or [(0, runs)]


_POOLS: dict[int, ThreadPoolExecutor] = {}
if hasattr(os, "register_at_fork"):  # a forked child has none of its parent's threads: start afresh
    os.register_at_fork(after_in_child=_POOLS.clear)


def _pool(workers: int) -> ThreadPoolExecutor:
    """A process-wide pool of ``workers`` threads, kept between calls (the NLP calls the loop
    hundreds of times; starting threads each time cost ~5 % of a design)."""
    pool = _POOLS.get(workers)
    if pool is None:
        pool = _POOLS[workers] = ThreadPoolExecutor(workers, thread_name_prefix="fimp-native")
    return pool


class _BuildFailed(OSError):
    """The build of an entry failed: the compiler, the linker, or the new library's load probe."""


class _LaneBuildFailed(_BuildFailed):
    """The scalar unit compiled but the rest (the lanes' unit, or the link) did not: the scalar
    unit alone may still build."""


_DIGEST = ".sha256"
_ABSENT = "absent"
# Run by the builder on a new library in a child process (the same Python, no site): a file
# that kills whoever loads it kills only that child. It opens the library, asks it which entry
# it is and calls the driver's one argument-free function.
_PROBE = (
    "import ctypes, sys\n"
    "lib = ctypes.CDLL(sys.argv[1])\n"
    "lib.fimp_cache_key.restype = ctypes.c_char_p\n"
    "key = lib.fimp_cache_key().decode('ascii', 'replace')\n"
    "lib.fimp_lane_count()\n"
    "sys.exit(0 if key == sys.argv[2] else 'it says it is the entry ' + key)\n"
)


def _key_function(key: str) -> str:
    """C of ``fimp_cache_key``: the library says which entry it was built as (appended to the
    first unit at build time; the key itself is taken over the units without it)."""
    return f'\nCASADI_SYMBOL_EXPORT const char* fimp_cache_key(void) {{ return "{key}"; }}\n'


def _sha256(path: Path) -> str:
    with open(path, "rb") as handle:
        return hashlib.file_digest(handle, "sha256").hexdigest()


def _verified_copy(library: Path) -> tuple[str, Path | None]:
    """Why ``library`` is not to be loaded ("" when it may be, :data:`_ABSENT` when there is none,
    else the reason: no digest, another entry's digest, a digest the file does not have, a file
    that cannot be read), and the library's bytes copied into this process's own folder when
    they are the recorded ones: the copy is what is hashed and what is opened, so a cache file
    changed after the check (or while this process runs: a truncated mapped file is a SIGBUS) is
    never the one loaded. A link, FIFO or device is never read.

    The digest file ``<key>.so.sha256`` holds ``<sha256>  <key>.so`` (the ``sha256sum`` format)
    and is written only after the library passed its load probe (:func:`_probe`) and was renamed
    into place: a library whose bytes have the recorded digest is one that loaded cleanly.
    """
    try:
        info = os.lstat(library)
    except FileNotFoundError:
        return _ABSENT, None
    except OSError as exc:
        return f"it cannot be read ({exc})", None
    if not stat.S_ISREG(info.st_mode):
        return "it is not a regular file (a link, FIFO or device)", None
    record = library.with_name(library.name + _DIGEST)
    try:
        fields = read_text(record, encoding="ascii", max_bytes=4096).split()
    except UnreadableFile as exc:
        return (f"it has no digest file {record.name}" if exc.reason == "no such file" else
                f"its digest file {record.name} cannot be read ({exc.reason})"), None
    if len(fields) != 2 or len(fields[0]) != 64:
        return f"its digest file {record.name} is not '<sha256>  {library.name}'", None
    if fields[1] != library.name:
        return f"its digest file {record.name} is that of {fields[1]} (another loop's library)", None
    copy = _private_folder() / fields[0][:16] / library.name  # its own name, one folder per content
    if copy.is_file():  # copied and verified earlier in this process
        return "", copy
    digest = hashlib.sha256()
    partial = copy.with_suffix(".partial")
    try:
        copy.parent.mkdir(exist_ok=True)
        fd = os.open(library, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0))
        with os.fdopen(fd, "rb") as source, open(partial, "wb") as target:
            if not stat.S_ISREG(os.fstat(source.fileno()).st_mode):
                return "it is not a regular file (a link, FIFO or device)", None
            for block in iter(lambda: source.read(1 << 20), b""):
                digest.update(block)
                target.write(block)
    except OSError as exc:
        partial.unlink(missing_ok=True)
        return f"it cannot be read ({exc})", None
    if digest.hexdigest() != fields[0]:
        partial.unlink(missing_ok=True)
        return f"its SHA-256 is {digest.hexdigest()[:16]}..., {record.name} records {fields[0][:16]}...", None
    os.replace(partial, copy)
    return "", copy


def _probe(library: Path, key: str) -> str:
    """"" when ``library`` loads in a child process and says it is entry ``key``, else why not
    (a signal is reported by name: a bad file ends the child, never this process)."""
    if not sys.executable:
        return ""  # no interpreter to start (embedded): the digest check alone
    try:
        result = subprocess.run([sys.executable, "-I", "-S", "-c", _PROBE, str(library), key],
                                capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        return "loading it in the probe process did not end in 120 s"
    except OSError:  # no child can be started here: that says nothing of the file (our own build)
        return ""
    if result.returncode < 0:
        try:
            name = signal.Signals(-result.returncode).name
        except ValueError:
            name = f"signal {-result.returncode}"
        return f"loading it killed the probe process ({name})"
    if result.returncode != 0:
        return f"loading it failed: {(result.stderr.strip().splitlines() or ['?'])[-1]}"
    return ""


_LOADED: dict[str, ctypes.CDLL] = {}  # path -> handle: the libraries this process opened and found right
_FOREIGN: set[str] = set()  # paths opened here that were another entry (dlopen would return it again)


def _load(library: Path, key: str) -> Path:
    """Open ``library`` in this process and check it says it is entry ``key``; the path opened
    (a private copy where this path's name already stands for another library here).

    Raises
    ------
    OSError
        It does not open, or it is another entry (the caller names the file).
    """
    name = str(library)
    if name in _LOADED:
        return library
    if name in _FOREIGN:  # dlopen matches loaded libraries by name: open the new file under another
        copy = _private_folder() / f"{key}-{len(_FOREIGN)}.so"
        shutil.copyfile(library, copy)
        library, name = copy, str(copy)
    try:
        handle = ctypes.CDLL(name)
    except OSError as exc:
        raise OSError(f"it does not load ({exc})") from None
    try:
        function = handle.fimp_cache_key
        function.restype = ctypes.c_char_p
        found = function().decode("ascii", "replace")
    except AttributeError:
        found = None
    if found != key:
        _FOREIGN.add(name)
        raise OSError("it has no fimp_cache_key" if found is None else f"it says it is the entry {found}")
    _LOADED[name] = handle
    return library


def _load_copy(copy: Path, library: Path, key: str) -> Path:
    """:func:`_load` of the verified private copy; the cache's own file where a private copy cannot
    be mapped (a temporary folder mounted noexec)."""
    try:
        return _load(copy, key)
    except OSError as exc:
        if "map" not in str(exc) and "not permitted" not in str(exc).lower():
            raise
        return _load(library, key)


_PRIVATE: list[Path] = []


def _private_folder() -> Path:
    """A folder of this process's own (removed at exit), for libraries that cannot be cached."""
    if not _PRIVATE:
        _PRIVATE.append(Path(tempfile.mkdtemp(prefix="fimp-native-")))
        atexit.register(_remove_private, _PRIVATE[0], os.getpid())
    return _PRIVATE[0]


def _remove_private(folder: Path, owner: int) -> None:
    if os.getpid() == owner:  # not a forked child's exit: its parent still uses the folder
        shutil.rmtree(folder, True)


_UNWRITABLE_SAID: list[str] = []


def _build(units: list[tuple[str, tuple[str, ...]]], key: str, compiler: str, folder: Path, what: str,
           private: bool = False, reason: str = "first use") -> Path:
    """The entry ``key`` (translation units ``(source, flags)`` linked into one shared library),
    checked and opened in this process; compiled here when absent or bad, unless another process
    compiled it meanwhile. Returns the path opened.

    A cached library is opened only when its bytes have the SHA-256 its digest file records for
    this key (:func:`_verified_copy`): a truncated, altered or replaced file, or a missing digest, is an
    entry to rebuild, and a library that opens but names another entry (:func:`_load`) too. A
    rebuild says one line (the file and what was wrong with it).

    Builders of one entry take turns on a lock file (``native/.locks/<key>``, where ``fcntl``
    exists): the first compiles, the others wait and find the library made (one compile per
    machine and structure, not one per process started at once). The library is compiled to a
    private temporary file, probed in a child process (:func:`_probe`), renamed into place, and
    only then is its digest written (also renamed into place; the old digest is removed first):
    a reader, locking or not, sees a library without a digest (it waits on the lock and checks
    again) or one with its own. The units compile at once (one compiler process each), then link. Where the
    cache folder cannot be written the entry is built in a folder of this process's own instead
    (said once).
    """
    library = folder / f"{key}.so"
    problem, copy = _verified_copy(library)
    if not problem:
        try:
            return _load_copy(copy, library, key)
        except OSError as exc:
            problem = str(exc)
    with contextlib.ExitStack() as stack:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            stack.enter_context(_build_lock(folder, key))
            tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(dir=folder, prefix=".build-")))
        except OSError as exc:
            if private:
                raise
            stack.close()
            where = _private_folder()
            if not _UNWRITABLE_SAID:
                _UNWRITABLE_SAID.append(str(folder))
                notices.note(f"the cache folder {folder} is not writable ({exc.strerror or exc}); compiled loops "
                             f"are built in {where} for this process only")
            return _build(units, key, compiler, where, what, private=True, reason=reason)
        problem, copy = _verified_copy(library)  # again: another process may have built it meanwhile
        if not problem:
            try:
                return _load_copy(copy, library, key)
            except OSError as exc:
                problem = str(exc)
        t0 = time.perf_counter()
        if problem == _ABSENT:
            notices.progress(f"compiling {what} to C ({reason}; cached in {folder})")
        try:
            so_file = _compile(units, key, compiler, tmp)
            found = _probe(so_file, key)
            if found:
                raise _BuildFailed(f"the library built in {so_file} failed its load probe: {found}")
            digest = _sha256(so_file)
            record = library.with_name(library.name + _DIGEST)
            record.unlink(missing_ok=True)  # no moment with the new library and the old digest
            os.replace(so_file, library)  # atomic: never half a file
            (tmp / record.name).write_text(f"{digest}  {library.name}\n", encoding="ascii")
            os.replace(tmp / record.name, record)
            problem_now, copy = _verified_copy(library)
            if problem_now:
                raise _BuildFailed(f"the library just built in {library} does not check: {problem_now}")
            loaded = _load_copy(copy, library, key)
        except OSError as exc:
            if problem == _ABSENT:
                raise
            raise (type(exc) if isinstance(exc, _BuildFailed) else _BuildFailed)(
                f"the cached library {library} is bad ({problem}) and rebuilding it failed: {exc}") from None
        if problem == _ABSENT:
            notices.progress(f"compiled {what} in {time.perf_counter() - t0:.1f} s")
        else:
            notices.note(f"the cached library {library} was bad ({problem}): rebuilt {what} in "
                         f"{time.perf_counter() - t0:.1f} s")
    return loaded


def _is_lane_unit(flags: tuple[str, ...]) -> bool:
    return "-march=native" in flags


def _compile(units: list[Unit], key: str, compiler: str, tmp: Path) -> Path:
    """``units`` compiled (the first with :func:`_key_function`), as many at once as this process
    has cores, and linked in ``tmp``."""
    from fuzzimp.executor import usable_cores

    objects, commands = [], []
    for k, (source, flags) in enumerate(units):
        c_file, o_file = tmp / f"fimp_native_{k}.c", tmp / f"fimp_native_{k}.o"
        c_file.write_text(source + (_key_function(key) if k == 0 else ""), encoding="utf-8")
        objects.append(str(o_file))
        commands.append([compiler, *(f for f in flags if f != "-shared"), "-c", str(c_file), "-o", str(o_file)])
    order = sorted(range(len(units)), key=lambda k: -len(units[k][0]))  # the longest first: they end last
    running: list[tuple[int, subprocess.Popen]] = []
    errors = []
    deadline = time.monotonic() + 600
    try:
        while order or running:
            while order and len(running) < max(1, usable_cores()):
                k = order.pop(0)
                running.append((k, subprocess.Popen(commands[k], stdout=subprocess.DEVNULL,
                                                    stderr=subprocess.PIPE, text=True)))
            k, job = running.pop(0)
            try:
                _, stderr = job.communicate(timeout=max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                job.kill()
                job.communicate()
                stderr, job.returncode = "timed out after 600 s", -1
            if job.returncode != 0:
                errors.append((k, (stderr.strip().splitlines() or ["?"])[-1]))
    finally:
        for _, job in running:  # an interrupt: no compiler left running
            job.kill()
            job.communicate()
    if errors:
        lanes_only = all(_is_lane_unit(units[k][1]) for k, _ in errors)
        raise (_LaneBuildFailed if lanes_only else _BuildFailed)(f"{compiler} failed: {min(errors)[1]}")
    so_file = tmp / "fimp_native.so"
    result = subprocess.run([compiler, "-shared", *objects, "-o", str(so_file), "-lm"],
                            capture_output=True, text=True, timeout=600)
    if result.returncode != 0:
        failed = _LaneBuildFailed if any(_is_lane_unit(flags) for _, flags in units) else _BuildFailed
        raise failed(f"{compiler} failed to link: {(result.stderr.strip().splitlines() or ['?'])[-1]}")
    return so_file


@contextlib.contextmanager
def _build_lock(folder: Path, key: str):
    try:
        import fcntl
    except ImportError:  # no advisory locks here: concurrent builders each compile (still safe)
        yield
        return
    locks = folder / ".locks"
    locks.mkdir(exist_ok=True)
    with open(locks / key, "a") as handle:  # the lock files stay: removing one races its next user
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


_FALLBACK_SAID: list[str] = []


def _key(units: list[tuple[str, tuple[str, ...]]], compiler: str, version: str) -> str:
    parts = [compiler, version, ca.__version__]
    for source, flags in units:
        parts += [source, " ".join(flags)]
        if "-march=native" in flags:  # what "native" means on this machine decides the code
            parts.append(_target_identity(compiler) or "")
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:32]


def _entry(units: list[tuple[str, tuple[str, ...]]], what: str, quick: list[Unit] | None = None) -> Path:
    """The library of ``units``, cached, checked and opened (:func:`_build`); OSError when
    there is no compiler or the build fails.

    On first use (no entry of ``units`` at all) the run does not wait for it: ``quick`` (default:
    the same units at :data:`QUICK_OPT`; the same bits, built in a fraction of the time) is built
    and opened instead, and ``units`` themselves are built in the background
    (:func:`_start_background`), for the next run to open. An entry that is there but bad is
    rebuilt here, as :func:`_build` says.
    """
    found = _compiler(os.environ.get("CC"))
    if found is None:
        raise OSError("no C compiler found ($CC, cc or gcc)")
    compiler, version = found
    folder = cache_dir() / "native"
    key = _key(units, compiler, version)
    quick = _quick(units) if quick is None else quick
    if not _background_builds() or quick == units or _UNWRITABLE_SAID:
        return _build(units, key, compiler, folder, what)
    problem, _ = _verified_copy(folder / f"{key}.so")
    if problem != _ABSENT and not (problem.startswith("it has no digest file") and _building(folder, key)):
        return _build(units, key, compiler, folder, what)  # there (or bad: rebuilt here, said)
    lanes = any(_is_lane_unit(flags) for _, flags in units)
    first = ("" if not lanes or any(_is_lane_unit(flags) for _, flags in quick)
             else ", one run at a time (its lockstep step comes with the optimised build)")
    loaded = _build(quick, _key(quick, compiler, version), compiler, folder, what,
                    reason=f"first use of this loop structure: at {QUICK_OPT} for this run{first}; the optimised "
                           "build follows in the background, for the next run")
    if not _UNWRITABLE_SAID:
        _start_background(units, key, compiler, folder, what)
    return loaded


def _background_builds() -> bool:
    """Whether a first use builds quick and leaves the optimised build to the background
    (:data:`BACKGROUND_BUILDS`, and ``$FIMP_BACKGROUND_BUILDS`` is not ``0``)."""
    return BACKGROUND_BUILDS and os.environ.get("FIMP_BACKGROUND_BUILDS", "1").strip() != "0"


def _quick(units: list[Unit]) -> list[Unit]:
    """``units`` at :data:`QUICK_OPT`."""
    return [(source, tuple(QUICK_OPT if flag.startswith("-O") else flag for flag in flags)) for source, flags in units]


def _building(folder: Path, key: str) -> bool:
    """Whether a process holds the build lock of entry ``key`` now (it is being built)."""
    try:
        import fcntl
    except ImportError:
        return False
    try:
        with open(folder / ".locks" / key, "a") as handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                return True
            fcntl.flock(handle, fcntl.LOCK_UN)
    except OSError:
        return False
    return False


_JOB = "job.json"


def _start_background(units: list[Unit], key: str, compiler: str, folder: Path, what: str) -> None:
    """Build entry ``key`` in a detached child process (at low priority; it outlives this one):
    the units are written to a job folder in the cache and :func:`build_job` builds them there,
    under the entry's lock, as :func:`_build` does (compiled privately, probed, renamed into place,
    then its digest): killed or failed at any point, it leaves no library that loads. Nothing is
    started where the entry is being built already, or where its last background build failed
    (``<key>.failed`` says why; removing it allows another try)."""
    _clear_dead_jobs(folder)
    if not sys.executable or _building(folder, key) or (folder / f"{key}.failed").exists():
        return
    try:
        job = Path(tempfile.mkdtemp(dir=folder, prefix=".job-"))
        for k, (source, _) in enumerate(units):
            (job / f"unit_{k}.c").write_text(source, encoding="utf-8")
        (job / _JOB).write_text(json.dumps({"key": key, "compiler": compiler, "what": what,
                                             "flags": [list(flags) for _, flags in units]}), encoding="utf-8")
        builder = subprocess.Popen([sys.executable, "-c", _BACKGROUND, str(job)], stdin=subprocess.DEVNULL,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                                   close_fds=True)
    except OSError as exc:  # the quick build serves this run; the next one tries again
        notices.note(f"the optimised build of {what} could not be started in the background ({exc})")
        return
    _BACKGROUND_JOBS.append(job)
    with contextlib.suppress(OSError):  # who builds it (the job may be done and gone already)
        (job / "pid").write_text(f"{builder.pid}\n", encoding="ascii")


def _clear_dead_jobs(folder: Path) -> None:
    """Remove the job folders whose builder is gone (killed: a finished one removes its own), and
    those that never got a builder (no pid after ten minutes)."""
    for job in folder.glob(".job-*"):
        try:
            pid = int((job / "pid").read_text(encoding="ascii"))
        except (OSError, ValueError):
            with contextlib.suppress(OSError):
                if time.time() - job.stat().st_mtime > 600:
                    shutil.rmtree(job, True)
            continue
        if not _alive(pid):
            shutil.rmtree(job, True)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, killed and not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # alive (another user's): not ours to ask
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text(encoding="ascii", errors="replace")
    except OSError:
        return True  # (no /proc here: taken as alive)
    return stat.rsplit(")", 1)[-1].split()[:1] not in (["Z"], ["X"])


_BACKGROUND_JOBS: list[Path] = []  # the job folders this process started (tests wait on them)
_BACKGROUND = ("import os, sys\n"
               "os.nice(19)\n"
               "from fuzzimp.design.simulation.native import build_job\n"
               "build_job(sys.argv[1])\n")


def build_job(job: str | os.PathLike) -> None:
    """Build the entry a background job folder (:func:`_start_background`) describes, then remove
    the folder; a failure is written to ``<key>.failed`` beside the entry, never raised.

    The key is computed again from the units: a job whose files do not make the entry it names
    builds nothing.

    Examples
    --------
    >>> build_job(tempfile.mkdtemp())  # no job there: nothing to build, the folder removed
    """
    job = Path(job)
    try:
        spec = json.loads((job / _JOB).read_text(encoding="utf-8"))
        units = [((job / f"unit_{k}.c").read_text(encoding="utf-8"), tuple(flags))
                 for k, flags in enumerate(spec["flags"])]
    except (OSError, ValueError, KeyError, TypeError):
        shutil.rmtree(job, True)
        return
    folder = job.parent
    found = _compiler(spec["compiler"])
    try:
        if found is None or found[0] != spec["compiler"] or _key(units, *found) != spec["key"]:
            raise OSError("the job's units do not make the entry it names")
        with notices.reporting_to(lambda text: None):
            _build(units, spec["key"], found[0], folder, spec["what"], private=True)
    except OSError as exc:
        try:
            (folder / f"{spec['key']}.failed").write_text(f"{exc}\n", encoding="utf-8")
        except OSError:
            pass
    finally:
        shutil.rmtree(job, True)


def _fallback(backend: str, exc: OSError) -> None:
    """No library: an error for ``"compiled"``; for ``"auto"`` the VM, said once."""
    if backend == "compiled":
        raise SpecError("compute.backend", backend, "a working C compiler ($CC, cc or gcc)", str(exc)) from None
    if not _FALLBACK_SAID:
        _FALLBACK_SAID.append(str(exc))
        notices.note(f"using CasADi's virtual machine for rollouts ({exc}); set compute.backend = \"vm\" "
                     "to choose it explicitly")
    return None


def _library(units: list[tuple[str, tuple[str, ...]]], backend: str, what: str) -> Path | None:
    """The cached shared library of ``units`` (built on first use, opened), or None for the VM."""
    if backend == "vm":
        return None
    if backend not in BACKENDS:
        raise SpecError("compute.backend", backend, "one of " + ", ".join(BACKENDS))
    try:
        return _entry(units, what)
    except OSError as exc:
        return _fallback(backend, exc)


@functools.lru_cache(maxsize=8)
def _target_identity(compiler: str) -> str | None:
    """A digest of the macros ``compiler -march=native`` predefines (the instruction sets it will
    use here), or None where it does not take ``-march=native``: then no lanes are built."""
    try:
        result = subprocess.run([compiler, "-march=native", "-dM", "-E", "-x", "c", os.devnull],
                                capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    if result.returncode != 0:
        return None
    return hashlib.sha256("".join(sorted(result.stdout.splitlines(keepends=True))).encode()).hexdigest()


_LANES_SAID: list[str] = []


def _loop_library(scalar: list[Unit], lane: list[Unit] | None, backend: str, what: str) -> Path | None:
    """The library of the loop: the scalar units with the lanes' where they apply, the compiler
    targets this machine and the build succeeds; else the scalar units alone (a failed lane build
    said once); else None for the VM (as :func:`_library` decides)."""
    if backend not in BACKENDS:
        raise SpecError("compute.backend", backend, "one of " + ", ".join(BACKENDS))
    found = _compiler(os.environ.get("CC"))
    if backend != "vm" and lane is not None and found is not None and _target_identity(found[0]) is not None:
        first = scalar + lane if sum(source.count("\n") for source, _ in lane) <= QUICK_LANE_LINES else \
            _without_lanes(scalar)
        try:
            return _entry(scalar + lane, what, _quick(first))
        except _LaneBuildFailed as exc:  # the scalar units compiled: they may build alone
            if not _LANES_SAID:
                _LANES_SAID.append(str(exc))
                notices.note(f"the lockstep (vector) step did not build ({exc}); runs are rolled one at a time")
        except OSError as exc:  # nothing to gain from the scalar units alone
            return _fallback(backend, exc)
    return _library(_without_lanes(scalar), backend, what)


def _without_lanes(scalar: list[Unit]) -> list[Unit]:
    """The scalar units built alone: the driver's lane dispatch compiled out."""
    (main, flags), *parts = scalar
    return [("#define FIMP_NO_LANES\n" + main, flags), *parts]


def compile_loop(x: ca.SX, r: ca.SX, c: ca.SX, x_next: ca.SX, y: ca.SX, backend: str,
                 what: str) -> NativeRollout | None:
    """The step ``(x, r, c) -> (x_next, y)`` compiled with the sample-and-run driver, or None for the VM.

    ``x`` is carried over the samples, ``r`` is a column of the shared reference and ``c`` is
    constant over a run; ``what`` names the loop in the one-line notice of a first-use compile.
    """
    if backend == "vm":
        return None
    scalar, lane, (nz, nr, ny, nx, nw) = _source(x, r, c, x_next, y)
    library = _loop_library(scalar, lane, backend, what)
    return None if library is None else NativeRollout(library, nz, nr, ny, nx, nw)


def compiles(backend: str) -> bool:
    """Whether ``backend`` evaluates rollouts compiled (not the VM): a C compiler is there to use.

    Examples
    --------
    >>> compiles("vm")
    False
    """
    return backend != "vm" and _compiler(os.environ.get("CC")) is not None


@functools.lru_cache(maxsize=64)
def native_rollout(structure: LoopStructure, backend: str = "auto") -> NativeRollout | None:
    """The compiled loop of ``structure`` for ``backend``, or None for the VM.

    ``z = [x; p; q]`` as in the VM rollout; the outputs are :data:`design.model.loop.OUTPUTS`.

    Raises
    ------
    SpecError
        ``backend = "compiled"`` and no C compiler works (the message names ``compute.backend``).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> from fuzzimp.design.model.loop import loop_structure
    >>> native_rollout(loop_structure(Spec()), "vm") is None
    True
    """
    if backend == "vm":
        return None
    step = closed_loop_step(structure)
    nx, nr, n_p, nq = (step.size1_in(k) for k in range(4))
    x, r, p, q = ca.SX.sym("x", nx), ca.SX.sym("r", nr), ca.SX.sym("p", n_p), ca.SX.sym("q", nq)
    x_next, y = step(x, r, p, q)
    return compile_loop(x, r, ca.vertcat(p, q), x_next, y, backend,
                        f"the closed loop ({structure.damping_law.name}, {structure.substeps} RK4 substeps)")
