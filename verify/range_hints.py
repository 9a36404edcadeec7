"""The range certificate's hints of an earlier run (:mod:`fuzzimp.verify.range_certificate`).

The SDPs only search for P; the proof is the numpy check of each P at every control point. So the
cells and P's of an earlier run of the same loop (:func:`certificate_key`) are kept on disk as
hints: a later run recomputes the polynomial, every cell's control points and every inequality,
and only if all of them hold on cells covering the box (they did when stored) takes them without
solving an SDP (:func:`_replayed`); otherwise it refines from scratch. The evidence says which
("hints_reused"). A fresh run's record is replayed as that run only under the same code and
settings (:func:`_method`: a digest of the ``verify/range_*`` modules' and the model's source,
their constants and the run's :class:`~fuzzimp.verify.range_settings.RangeCertificateSettings`);
with ``compute.certificate_hints`` a near loop's cells are the first cut (:func:`nearby`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fuzzimp.certificate import covered
from fuzzimp.design.model.linear import operating_point
from fuzzimp.design.model.loop import FIXED_DAMPING, loop_parameters, loop_structure
from fuzzimp.design.model.polynomial import NotPolynomial
from fuzzimp.design.requirements import damping_ends
from fuzzimp.design.spec import Spec
from fuzzimp.textfile import read_json
from fuzzimp.verify.range_control import ControlPoints
from fuzzimp.verify.range_pieces import (_all_hold, _Box, _cell, _lifted_holds, _piece, _record, certificate_rate,
                                         plant_box)
from fuzzimp.verify.range_result import RangeCertificate
from fuzzimp.verify.range_settings import DEFAULT_RANGE_SETTINGS, RangeCertificateSettings

__all__ = ["certificate_key", "nearby"]


HINT_VERSION = 1


def _hint_dir() -> Path:
    from fuzzimp.design.simulation.native import cache_dir

    return cache_dir() / "range-certificates"


def _hint_path(spec: Spec) -> Path:
    return _hint_dir() / f"{certificate_key(spec)}.json"


def certificate_key(spec: Spec) -> str:
    """A key of everything the certificate depends on: the loop's parameters and structure,
    its operating point, the ranges and the box (not the grid, the goals or the scenario's length:
    runs that differ only there share their hints). A key too coarse would only cost time: a hint
    is re-verified, never trusted."""
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=float(spec.environment.stiffness_range[1]))
    x, r = operating_point(spec, 1.0)
    what = json.dumps({"version": HINT_VERSION, "parameters": loop_parameters(spec).tolist(),
                       "structure": repr(structure), "operating_point": [x.tolist(), r.tolist()],
                       "dampings": list(damping_ends(spec)),
                       "range": list(spec.environment.stiffness_range), "rate": certificate_rate(spec),
                       "box": plant_box(spec) if spec.verify.box_certificate else []}, sort_keys=True)
    return hashlib.sha256(what.encode()).hexdigest()[:32]


def _method(settings: RangeCertificateSettings) -> str:
    """What a fresh run's record depends on besides its spec: the code that finds and records the
    cells, its modules' constants and the run's ``settings`` as they are now (a test may change
    one), so a hint of another version or setting is never replayed as this one's fresh record."""
    digest = hashlib.sha256(_source_digest().encode())
    for module in _method_modules():
        digest.update(repr(sorted((k, v) for k, v in vars(module).items()
                                  if k.isupper() and isinstance(v, (bool, int, float, str)))).encode())
    digest.update(settings.digest_text().encode())
    return digest.hexdigest()[:32]


def _method_modules() -> list:
    """Every ``verify/range_*`` module and every module of the checker (``certificate*.py``: the
    cells call its polynomial code), found, not listed, so a new one is covered too; then the
    stages' SDP, the LMI and the polynomial model."""
    import importlib
    import pkgutil

    import fuzzimp
    from fuzzimp import verify
    from fuzzimp.design.model import linear, polynomial
    from fuzzimp.verify import lifted, lmi

    rooms = sorted(m.name for m in pkgutil.iter_modules(verify.__path__) if m.name.startswith("range_"))
    checker = sorted(m.name for m in pkgutil.iter_modules(fuzzimp.__path__) if m.name.startswith("certificate"))
    return ([importlib.import_module(f"fuzzimp.verify.{name}") for name in rooms]
            + [lifted, lmi, linear, polynomial]
            + [importlib.import_module(f"fuzzimp.{name}") for name in checker])


@functools.cache
def _source_digest() -> str:
    """The version and the source of :func:`_method_modules` (read once: it does not change while
    the process runs)."""
    import inspect

    from fuzzimp.version import __version__

    digest = hashlib.sha256(__version__.encode())
    for module in _method_modules():
        digest.update(inspect.getsource(module).encode())
    return digest.hexdigest()


def _load_hint(spec: Spec) -> dict | None:
    try:
        hint = read_json(_hint_path(spec))  # bounded; any refusal (a ValueError) is a cache miss
        return hint if hint.get("version") == HINT_VERSION and isinstance(hint.get("cells"), list) else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _reset(out: RangeCertificate) -> None:
    """The certificate's search state as a fresh run starts it."""
    out.cells, out.failed, out.pieces, out.solves, out.inherited = [], [], [], 0, 0
    out.point_results, out.recent, out.active, out.failing = {}, {}, {}, {}
    out.control = ControlPoints()  # (its plant passes are of the pieces, by index)
    out.hints_reused, out.degree = False, None


def _hinted_boxes(out: RangeCertificate, cells: list, cover: bool = True) -> list[_Box] | None:
    """A hint's cells as boxes of this certificate's plant factors, if they cover its whole box (a
    hint is a file in a cache: it must still cover the box; ``cover=False``: any boxes); else None."""
    boxes = [_Box(float(c["stiffness"][0]), float(c["stiffness"][1]),
                  tuple((n, float(c["plant_box"][n][0]), float(c["plant_box"][n][1])) for n, _, _ in out.plant_box
                        if cover or n in c["plant_box"]))  # (a piece's home may be a nominal point's)
             for c in cells]
    whole = [out.stiffness_range] + [(lo, hi) for _, lo, hi in out.plant_box]
    if not cover:
        return boxes
    return boxes if covered([[(c.a, c.b)] + [(lo, hi) for _, lo, hi in c.factors] for c in boxes], whole)[0] else None


def _loop_signature(spec: Spec) -> list[float]:
    """What a hint's loop is compared by: the loop parameters and the damping ends."""
    return loop_parameters(spec).tolist() + list(damping_ends(spec))


def nearby(a: list[float], b: list[float], fraction: float = DEFAULT_RANGE_SETTINGS.nearby_loop) -> bool:
    """Whether every entry of two loop signatures differs by at most ``fraction`` of the larger.

    Examples
    --------
    >>> nearby([1.0, 0.0, 100.0], [1.2, 0.0, 90.0]), nearby([1.0, 0.0], [1.0, 0.01]), nearby([1.0], [1.0, 2.0])
    (True, False, False)
    """
    if len(a) != len(b):
        return False
    return all(abs(x - y) <= fraction * max(abs(x), abs(y)) for x, y in zip(a, b))


def _partition_of_another(out: RangeCertificate, signature: list[float]) -> list[_Box] | None:
    """The cells of the newest hint over exactly this range and box, left by a nearby loop
    (:func:`nearby`), as boxes."""
    try:
        files = sorted(_hint_dir().glob("*.json"), key=lambda f: f.stat().st_mtime)
        for path in reversed(files[-32:]):
            hint = read_json(path)
            if not nearby(hint.get("loop") or [], signature, out.settings.nearby_loop):
                continue
            if hint.get("range") == list(out.stiffness_range) and hint.get("box") == [list(b) for b in out.plant_box]:
                boxes = _hinted_boxes(out, hint["cells"])
                if boxes is not None:
                    return boxes
    except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError):
        pass
    return None


def _store_hint(spec: Spec, out: RangeCertificate, fresh: bool) -> None:
    """Keep the certified cells' bounds and P's, the homes of their pieces in order and what the run
    counted (written whole or not at all; a failure is ignored: a hint only saves time). ``fresh``:
    the run started from log-equal cells and no hint, so its record is the one any run writes."""
    cells = [{"stiffness": c["stiffness"], "plant_box": c["plant_box"], "states": c["states"],
              "P": np.asarray(c["P"]).tolist(), "decay_rate": c["decay_rate"], "margin": c["margin"],
              **({"Q": [np.asarray(q).tolist() for q in c["Q"]]} if c.get("lifted") else {})}
             for c in out.cells]
    try:
        path = _hint_path(spec)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"version": HINT_VERSION, "range": list(out.stiffness_range),
                                   "box": [list(b) for b in out.plant_box], "loop": _loop_signature(spec),
                                   "fresh": fresh, "method": _method(out.settings), "solves": out.solves,
                                   "inherited": out.inherited,
                                   "homes": [p["home"].record() for p in out.pieces],
                                   "cells": cells}), "utf-8")
        os.replace(tmp, path)
    except OSError:
        pass


@dataclass(frozen=True)
class _Hinted:
    """A P of an earlier run, re-verified here (what :func:`_record` reads of a certificate)."""

    P: np.ndarray
    decay_rate: float
    margin: float
    Q: tuple | None = None  # a lifted cell's stage forms


def _replayed(out: RangeCertificate, parameters, whole: dict) -> bool:
    """Whether every hinted cell is certified here by its hinted P (then they are ``out.cells``).
    A fresh run's hint is replayed as that run: its pieces' homes first, in its order (so every
    cell takes the piece it took), its P's recorded as it recorded them, its counts kept."""
    hint = whole["cells"]
    memo = whole.get("fresh") is True
    try:
        cells = _hinted_boxes(out, hint)
        if cells is None:
            return False
        if memo:
            spec, structure = out.context
            homes = _hinted_boxes(out, whole["homes"], cover=False)
            out.pieces = [_piece(spec, structure, parameters, home, out.lifted and bool(home.factors),
                                 end_rtol=out.settings.end_rtol)
                          for home in homes]
        certified = []
        for record, cell_box in zip(hint, cells):
            out.tell(f"range certificate: re-verifying an earlier run's cells, {len(certified)} of {len(cells)}")
            cell = _cell(out, parameters, cell_box)
            if [cell["states"][i] for i in cell["kept"]] != list(record["states"]):
                return False
            P = np.array(record["P"], float)
            rho, margin = float(record["decay_rate"]), float(record["margin"])
            if P.shape != (cell["kept"].size,) * 2 or not np.all(np.isfinite(P)) or not 0.0 <= rho < 1.0:
                return False
            as_recorded = P
            P = 0.5 * (P + P.T)
            eigs = np.linalg.eigvalsh(P)
            if not (eigs[-1] > 0 and eigs[0] / eigs[-1] > margin):
                return False
            P = P / eigs[-1]
            if cell.get("lifted"):
                Q = [np.array(q, float) / eigs[-1] for q in record["Q"]]
                if len(Q) != cell["substeps"] - 1 or any(q.shape != (P.shape[0] + 1,) * 2 or not np.all(np.isfinite(q))
                                                     for q in Q):
                    return False
                hinted = _Hinted(P, rho, margin, tuple(0.5 * (q + q.T) for q in Q))
                if not _lifted_holds(cell, hinted):
                    return False
                if memo:
                    hinted = _Hinted(as_recorded, rho, margin, tuple(np.array(q, float) for q in record["Q"]))
            elif not _all_hold(cell["vertices"], P, rho, margin, chunk=out.settings.hold_chunk):
                return False
            else:
                hinted = _Hinted(as_recorded if memo else P, rho, margin)
            certified.append(_record(cell, hinted))
    except (NotPolynomial, KeyError, TypeError, ValueError, IndexError):
        return False
    out.cells = certified
    if memo:
        out.solves, out.inherited = int(whole["solves"]), int(whole["inherited"])
    out.hints_reused = True
    out.degree = [int(d) for d in np.max([c["degree"] for c in certified], axis=0)]
    return True
