"""``fimp design --pareto A,B``'s run folder: the fronts as data, a table and a plot.

Layout of the folder (written as one transaction, :func:`fuzzimp.app.optimising.write_pareto_run`)::

    pareto.json                  # schema fuzzimp.pareto/1, below
    front.csv                    # one row per point: law, point, role, ε, worst A, worst B, feasible, ...
    points/<law>-<k>/design.json # each point's design (design.infeasible.json when it is not feasible):
                                 # sign one off with `fimp signoff --design DIR/points/fuzzy-2`
    report.html, report.pdf      # the trade-off study, rendered from pareto.json only
    manifest.json

``pareto.json``::

    {"schema": "fuzzimp.pareto/1", "tool_version": "...", "date": "...Z",
     "spec_hash": "<the spec given>", "spec": {...},
     "objective": {"name": "iae", "unit": "N m s", "title": "...", "limit": 0.05},     # A, minimised
     "constrained": {"name": "max_overshoot_pct", ...},                                 # B, bounded by ε
     "fronts": [{"law": "fuzzy", "note": "", "points": [
         {"point": 0, "role": "anchor A", "epsilon": 20.0, "objective_value": 0.021,
          "constrained_value": 19.1, "feasible": true, "violated": [], "dominated": false,
          "repaired": false, "status": "Solve_Succeeded", "design": "points/fuzzy-0/design.json",
          "parameters": {...}}, ...]}],
     "environment": {...}}

Values are each design's worst over its sample set and worst-case scenario (inf and NaN as null).
The report never recomputes a value: every number shown is pareto.json's, formatted once by
:func:`~fuzzimp.reports.formatting.format_number`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from pathlib import Path
from typing import Any

from fuzzimp.version import __version__ as TOOL_VERSION
from fuzzimp.design.optimisation.pareto import Front
from fuzzimp.design.requirements import goal
from fuzzimp.design.spec import Spec, spec_hash, spec_to_mapping
from fuzzimp.errors import RunFolderError
from fuzzimp.reports.design_file import finite_or_none
from fuzzimp.reports.document import FAIL, PASS, WARN, Cell, Document, Figure, Paragraph, Section, Table
from fuzzimp.reports.formatting import format_number
from fuzzimp.reports.provenance import environment
from fuzzimp.textfile import UnreadableFile, read_json

__all__ = ["PARETO_FILE", "FRONT_CSV", "PARETO_SCHEMA", "pareto_to_dict", "read_pareto",
           "build_pareto_document", "plot_fronts", "pareto_csv"]

PARETO_FILE, FRONT_CSV, PARETO_SCHEMA = "pareto.json", "front.csv", "fuzzimp.pareto/1"
LAW_COLOURS = {"fixed": "#1f5fa8", "fuzzy": "#c0561b"}


def _goal_entry(name: str, spec: Spec) -> dict[str, Any]:
    g = goal(name)
    return {"name": name, "unit": g.unit, "title": g.title, "limit": g.limit(spec.goals)}


def point_folder(law: str, index: int) -> str:
    """``points/fuzzy-2``: where a point's design record is written, relative to the run folder."""
    return f"points/{law}-{index}"


def pareto_to_dict(fronts: list[Front], spec: Spec, designs: dict[tuple[str, int], str] | None = None
                   ) -> dict[str, Any]:
    """The JSON record of ``fronts`` traced on ``spec``; ``designs`` maps (law, point) to its file."""
    designs = designs or {}
    out = []
    for front in fronts:
        points = []
        for k, p in enumerate(front.points):
            d = p.design
            points.append({"point": k, "role": p.role, "epsilon": p.epsilon,
                           "objective_value": p.objective_value,
                           "constrained_value": p.constrained_value, "feasible": p.feasible,
                           "violated": list(d.violated) if d else ["solver"], "dominated": p.dominated,
                           "repaired": p.repaired, "status": p.status, "design": designs.get((front.law, k)),
                           "parameters": dict(d.parameters) if d else {}})
        out.append({"law": front.law, "note": front.note, "points": points})
    first = fronts[0]
    return finite_or_none({
        "schema": PARETO_SCHEMA, "tool_version": TOOL_VERSION, "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "spec_hash": spec_hash(spec), "spec": spec_to_mapping(spec),
        "objective": _goal_entry(first.objective, spec), "constrained": _goal_entry(first.constrained, spec),
        "fronts": out, "environment": environment()})


def pareto_csv(record: dict[str, Any]) -> str:
    buffer = io.StringIO()
    a, b = record["objective"]["name"], record["constrained"]["name"]
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["law", "point", "role", f"epsilon_{b}", f"worst_{a}", f"worst_{b}", "feasible", "dominated",
                     "repaired", "status", "design"])
    for front in record["fronts"]:
        for p in front["points"]:
            writer.writerow([front["law"], p["point"], p["role"], _text(p["epsilon"]), _text(p["objective_value"]),
                             _text(p["constrained_value"]), p["feasible"], p["dominated"], p["repaired"],
                             p["status"], p["design"] or ""])
    return buffer.getvalue()


def _text(value: float | None) -> str:
    return "" if value is None else repr(float(value))


# ----------------------------------------------------------------------------- reading


def _bad(path: Path, what: str) -> RunFolderError:
    return RunFolderError(f"{path}: {what}; re-run `fimp design --pareto`")


def _is_number(value: Any) -> bool:
    return value is None or (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value))


def read_pareto(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """pareto.json of a run folder, validated (RunFolderError naming the file and the problem)."""
    path = Path(folder) / PARETO_FILE
    try:
        record = read_json(path)  # bounded: nesting, number sizes, NaN, the file's size
    except UnreadableFile as exc:
        raise _bad(path, exc.reason) from None
    if not isinstance(record, dict) or record.get("schema") != PARETO_SCHEMA:
        raise _bad(path, f"schema is {record.get('schema') if isinstance(record, dict) else None!r}, "
                         f"expected {PARETO_SCHEMA!r}")
    for key in ("objective", "constrained"):
        entry = record.get(key)
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str) or not _is_number(entry.get("limit")):
            raise _bad(path, f"{key} must name a goal with its limit")
    fronts = record.get("fronts")
    if not isinstance(fronts, list) or not fronts:
        raise _bad(path, "fronts must be a non-empty list")
    for i, front in enumerate(fronts):
        if not isinstance(front, dict) or front.get("law") not in LAW_COLOURS or not isinstance(front.get("points"), list):
            raise _bad(path, f"fronts[{i}] must have a law (fixed or fuzzy) and a list of points")
        for j, p in enumerate(front["points"]):
            where = f"fronts[{i}].points[{j}]"
            if not isinstance(p, dict):
                raise _bad(path, f"{where} must be an object")
            for key in ("epsilon", "objective_value", "constrained_value"):
                if key not in p or not _is_number(p[key]):
                    raise _bad(path, f"{where}.{key} must be a finite number or null")
            for key in ("feasible", "dominated", "repaired"):
                if not isinstance(p.get(key), bool):
                    raise _bad(path, f"{where}.{key} must be true or false")
    return record


# ----------------------------------------------------------------------------- the document


def plot_fronts(record: dict[str, Any]):
    """Worst A against worst B, one series per law; the limits as lines (a :class:`Plot`)."""
    from fuzzimp.reports.plots import LIMIT_COLOUR, Plot, _layout, _png, plt

    a, b = record["objective"], record["constrained"]
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    _layout(fig, top=0.2)
    for front in record["fronts"]:
        colour = LAW_COLOURS[front["law"]]
        good = sorted((p for p in front["points"] if p["feasible"] and p["objective_value"] is not None
                       and p["constrained_value"] is not None), key=lambda p: p["constrained_value"])
        front_points = [p for p in good if not p["dominated"]]
        if front_points:
            ax.plot([p["constrained_value"] for p in front_points], [p["objective_value"] for p in front_points],
                    "o-", color=colour, label=f"{front['law']} damping")
        labels: dict[tuple[float, float], list[str]] = {}  # coincident points share one label
        for p in good:
            labels.setdefault((p["constrained_value"], p["objective_value"]), []).append(str(p["point"]))
        for xy, names in labels.items():
            ax.annotate(",".join(names), xy, textcoords="offset points", xytext=(4, 4), fontsize=8, color=colour)
        dominated = [p for p in good if p["dominated"]]
        if dominated:
            ax.plot([p["constrained_value"] for p in dominated], [p["objective_value"] for p in dominated], "o",
                    mfc="none", color=colour, label=f"{front['law']}: dominated (local optimum)")
        bad = [p for p in front["points"] if not p["feasible"] and p["objective_value"] is not None
               and p["constrained_value"] is not None]
        if bad:
            ax.plot([p["constrained_value"] for p in bad], [p["objective_value"] for p in bad], "x", color=colour,
                    label=f"{front['law']}: infeasible")
    for value, horizontal in ((a["limit"], True), (b["limit"], False)):
        (ax.axhline if horizontal else ax.axvline)(value, color=LIMIT_COLOUR, lw=1, ls="--")
    ax.set_xlabel(f"worst {b['name']} [{b['unit']}]")
    ax.set_ylabel(f"worst {a['name']} [{a['unit']}]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    caption = (f"Each point is a full design: least worst-case {a['name']} with worst-case {b['name']} at most ε "
               f"(ε-constraint), every other goal at its limit. Dashed lines: the spec's limits. Hollow markers: "
               "a point another one dominates (IPOPT's local optimum); crosses: an infeasible point at its worst "
               "values. Numbers are the points of the table.")
    return Plot("pareto_front", f"Trade-off: {a['name']} against {b['name']}", caption, _png(fig))


def _cell(value: float | None, key: str = "") -> Cell:
    return Cell(format_number(value), data=((key, json.dumps(value)),) if key else ())


def _front_table(record: dict[str, Any], front: dict[str, Any]) -> Table:
    a, b = record["objective"]["name"], record["constrained"]["name"]
    rows, status = [], []
    for p in front["points"]:
        result = "feasible" if p["feasible"] else "infeasible: " + ", ".join(p.get("violated") or [])
        flags = ", ".join(f for f, on in (("dominated", p["dominated"]), ("re-solved", p["repaired"])) if on)
        rows.append((Cell(str(p["point"])), Cell(p["role"]), _cell(p["epsilon"], "epsilon"),
                     _cell(p["objective_value"], "objective"), _cell(p["constrained_value"], "constrained"),
                     Cell(result, PASS if p["feasible"] else FAIL), Cell(flags or "—", WARN if flags else ""),
                     Cell(p.get("design") or "—")))
        status.append(PASS if p["feasible"] and not p["dominated"] else FAIL if not p["feasible"] else "")
    return Table(f"front_{front['law']}", ("point", "role", f"ε on {b}", f"worst {a}", f"worst {b}", "result",
                                            "flags", "design record"), tuple(rows), (0.6, 1.1, 1.2, 1.3, 1.3, 2.2, 1.3, 2.6),
                 tuple(status))


def _parameter_table(front: dict[str, Any]) -> Table | None:
    names: list[str] = []
    for p in front["points"]:
        names += [n for n in p.get("parameters") or {} if n not in names]
    if not names:
        return None
    points = front["points"]
    rows = tuple((Cell(n), *(_cell((p.get("parameters") or {}).get(n)) for p in points)) for n in names)
    return Table(f"parameters_{front['law']}", ("parameter", *(f"point {p['point']}" for p in points)), rows,
                 (2.6,) + (1.0,) * len(points))


def build_pareto_document(record: dict[str, Any]) -> Document:
    """The trade-off study of a validated pareto.json (:func:`read_pareto`)."""
    a, b = record["objective"], record["constrained"]
    intro = (f"{a['name']} ({a['title']}, limit {format_number(a['limit'])} {a['unit']}) minimised with "
             f"{b['name']} ({b['title']}) bounded by ε, from the design of least {a['name']} (anchor A, ε at "
             f"{b['name']}'s limit {format_number(b['limit'])} {b['unit']}) to the design of least {b['name']} "
             f"(anchor B, {a['name']} at its limit); every other goal at its spec limit. Each point is a full "
             "`fimp design` run (rounds, worst-case search, post-checks), warm-started from the previous one; a "
             "point another point beats on its own problem was solved again from there (re-solved). Values are "
             "each design's worst over its sample set and worst-case scenario, re-simulated with the spec's own "
             "operators.")
    blocks: list[Any] = [Paragraph(intro), Figure(plot_fronts(record))]
    for front in record["fronts"]:
        sub: list[Any] = []
        if front.get("note"):
            sub.append(Paragraph(front["note"], WARN))
        sub.append(_front_table(record, front))
        params = _parameter_table(front)
        if params is not None:
            sub.append(params)
        blocks.append(Section(f"front-{front['law']}", f"{front['law'].capitalize()} damping", tuple(sub)))
    caveat = Paragraph("A trade-off study decides nothing: no point is signed off here. Each design is what the "
                       "optimiser found on its samples and its worst-case search; sign a chosen point off with "
                       "`fimp signoff --design DIR/points/<law>-<k>` (its goal limits, tighter than or equal to "
                       "the spec's, and its weights are the method's; the verification re-checks the spec's).", WARN)
    n = sum(len(f["points"]) for f in record["fronts"])
    feasible = sum(p["feasible"] for f in record["fronts"] for p in f["points"])
    laws = " and ".join(f"{f['law']}" for f in record["fronts"])
    return Document(
        title=f"Trade-off study: {a['name']} against {b['name']}",
        subtitle=f"spec {str(record.get('spec_hash', ''))[:12]} · {record.get('date', '')} · fuzzimp "
                 f"{record.get('tool_version', '')}",
        signed_off=False, verdict_text="TRADE-OFF STUDY",
        verdict_detail=f"not a sign-off · {laws} damping · {feasible} of {n} designs feasible",
        sections=(Section("front", "Front", tuple(blocks)), Section("signing-off", "Signing off a point", (caveat,))),
        study=True)
