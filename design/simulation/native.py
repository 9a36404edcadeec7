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
building one entry at once each compile to a private temporary file and rename it into place
(the rename is atomic and both files are identical), so a reader never loads a half-written
library. The compiler is ``$CC``, else ``cc``, else ``gcc``; with none (or a failing build),
``backend = "auto"`` falls back to the VM with one line on stderr, and ``"compiled"`` is an error.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from fuzzimp.design.codegen.controller import inline_min_max
from fuzzimp.design.model.loop import LoopStructure, closed_loop_step
from fuzzimp.errors import SpecError

__all__ = ["BACKENDS", "NativeRollout", "cache_dir", "native_rollout"]

BACKENDS = ("auto", "compiled", "vm")
CFLAGS = ("-std=c99", "-O3", "-fPIC", "-shared")
_STEP = "fimp_native_step"
_DRIVER = """
#include <stdlib.h>
#include <string.h>

/* Roll the step over n samples for each of `runs` runs sharing the reference R (NR x n,
   column-major). z0 and z_end are NZ x runs; Y is (NY, runs, n) row-major: each output's
   trajectory of each run is contiguous, the layout the callers keep. */
CASADI_SYMBOL_EXPORT int fimp_rollout(const casadi_real* z0, const casadi_real* R, casadi_int n,
                                      casadi_int runs, casadi_real* Y, casadi_real* z_end) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, run, k;
  const casadi_real** arg;
  casadi_real** res;
  casadi_int* iw;
  casadi_real *w, *buf, *z, *next, *swap, y[NY];
  int failed, j;
  STEP_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  arg = (const casadi_real**) malloc(sizeof(casadi_real*) * (size_t) sz_arg);
  res = (casadi_real**) malloc(sizeof(casadi_real*) * (size_t) sz_res);
  iw = (casadi_int*) malloc(sizeof(casadi_int) * (size_t) (sz_iw > 0 ? sz_iw : 1));
  w = (casadi_real*) malloc(sizeof(casadi_real) * (size_t) (sz_w > 0 ? sz_w : 1));
  buf = (casadi_real*) malloc(sizeof(casadi_real) * 2 * NZ);
  failed = !arg || !res || !iw || !w || !buf;
  for (run = 0; run < runs && !failed; ++run) {
    z = buf;
    next = buf + NZ;
    memcpy(z, z0 + run * NZ, sizeof(casadi_real) * NZ);
    for (k = 0; k < n && !failed; ++k) {
      arg[0] = z;
      arg[1] = R + k * NR;
      res[0] = next;
      res[1] = y;
      failed = STEP(arg, res, iw, w, 0);
      for (j = 0; j < NY; ++j) Y[(j * runs + run) * n + k] = y[j];
      swap = z; z = next; next = swap;
    }
    memcpy(z_end + run * NZ, z, sizeof(casadi_real) * NZ);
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


def _source(structure: LoopStructure) -> tuple[str, int, int, int]:
    step = closed_loop_step(structure)
    nx, nr, n_p, nq = (step.size1_in(k) for k in range(4))
    x, r, p, q = ca.SX.sym("x", nx), ca.SX.sym("r", nr), ca.SX.sym("p", n_p), ca.SX.sym("q", nq)
    x_next, y = step(x, r, p, q)
    one = ca.Function(_STEP, [ca.vertcat(x, p, q), r], [ca.vertcat(x_next, p, q), y])
    generator = ca.CodeGenerator("fimp_native.c", {"with_header": False, "casadi_real": "double",
                                                   "casadi_int": "long long int"})
    generator.add(one)
    nz, ny = nx + n_p + nq, one.size1_out(1)
    driver = (_DRIVER.replace("STEP_work", f"{_STEP}_work").replace("STEP(", f"{_STEP}(")
              .replace("NZ", str(nz)).replace("NR", str(nr)).replace("NY", str(ny)))
    return inline_min_max(generator.dump()) + driver, nz, nr, ny


class NativeRollout:
    """A compiled closed loop: ``rollout(z0, R) -> (Y, z_end)`` for many runs in one C call.

    ``z0`` is (n_z, runs) with ``z = [x; p; q]`` as in the VM rollout, ``R`` the shared reference
    (n_r, N); ``Y`` comes back as (n_y, runs, N) and ``z_end`` as (n_z, runs).
    """

    def __init__(self, library: Path, nz: int, nr: int, ny: int) -> None:
        self.library, self.nz, self.nr, self.ny = library, nz, nr, ny
        self._lib = ctypes.CDLL(str(library))
        self._fn = self._lib.fimp_rollout
        self._fn.restype = ctypes.c_int
        double_p = ctypes.POINTER(ctypes.c_double)
        self._fn.argtypes = [double_p, double_p, ctypes.c_longlong, ctypes.c_longlong, double_p, double_p]

    def __call__(self, z0: np.ndarray, signals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z0 = np.asfortranarray(z0, dtype=float).reshape(self.nz, -1, order="F")
        signals = np.asfortranarray(signals, dtype=float)
        runs, n = z0.shape[1], signals.shape[1]
        if signals.shape[0] != self.nr:
            raise ValueError(f"reference has {signals.shape[0]} rows, the loop {self.nr}")
        Y = np.empty((self.ny, runs, n))
        z_end = np.empty((self.nz, runs), order="F")
        double_p = ctypes.POINTER(ctypes.c_double)
        if self._fn(z0.ctypes.data_as(double_p), signals.ctypes.data_as(double_p), n, runs,
                    Y.ctypes.data_as(double_p), z_end.ctypes.data_as(double_p)):
            raise MemoryError("the compiled rollout could not allocate its work arrays")
        return Y, z_end


def _build(source: str, key: str, compiler: str, folder: Path) -> Path:
    library = folder / f"{key}.so"
    if library.is_file():
        return library
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
        c_file, so_file = Path(tmp) / "fimp_native.c", Path(tmp) / "fimp_native.so"
        c_file.write_text(source, encoding="utf-8")
        result = subprocess.run([compiler, *CFLAGS, str(c_file), "-o", str(so_file), "-lm"],
                                capture_output=True, text=True, timeout=600)
        if result.returncode != 0:
            raise OSError(f"{compiler} failed: {(result.stderr.strip().splitlines() or ['?'])[-1]}")
        os.replace(so_file, library)  # atomic: a concurrent builder's identical file may win, never half of one
    return library


_FALLBACK_SAID: list[str] = []


def _library(source: str, backend: str, what: str) -> Path | None:
    """The cached shared library of ``source`` (built on first use), or None for the VM."""
    if backend == "vm":
        return None
    if backend not in BACKENDS:
        raise SpecError("compute.backend", backend, "one of " + ", ".join(BACKENDS))
    found = _compiler(os.environ.get("CC"))
    try:
        if found is None:
            raise OSError("no C compiler found ($CC, cc or gcc)")
        compiler, version = found
        key = hashlib.sha256("\0".join([source, compiler, version, " ".join(CFLAGS), ca.__version__])
                             .encode()).hexdigest()[:32]
        folder = cache_dir() / "native"
        if not (folder / f"{key}.so").is_file():
            print(f"  ... compiling {what} (first use; cached in {folder})", file=sys.stderr, flush=True)
        return _build(source, key, compiler, folder)
    except OSError as exc:
        if backend == "compiled":
            raise SpecError("compute.backend", backend, "a working C compiler ($CC, cc or gcc)", str(exc)) from None
        if not _FALLBACK_SAID:
            _FALLBACK_SAID.append(str(exc))
            print(f"note: using CasADi's virtual machine for rollouts ({exc}); set compute.backend = \"vm\" "
                  "to choose it explicitly", file=sys.stderr, flush=True)
        return None


@functools.lru_cache(maxsize=64)
def native_rollout(structure: LoopStructure, backend: str = "auto") -> NativeRollout | None:
    """The compiled loop of ``structure`` for ``backend``, or None for the VM.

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
    source, nz, nr, ny = _source(structure)
    library = _library(source, backend, "the closed loop for this structure")
    return None if library is None else NativeRollout(library, nz, nr, ny)
