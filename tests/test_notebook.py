"""docs/examples/signoff.ipynb runs, top to bottom, as a notebook would run it: each code cell in
one namespace, the value of a cell's last expression displayed (its ``_repr_html_`` and ``repr``
taken, as Jupyter takes them). It ends signed off and re-checked, and nothing it displays is a
wall of text."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "docs" / "examples" / "signoff.ipynb"
MAX_REPR = 2000  # characters: what a notebook shows of a result must be a summary

_RUNNER = r"""
import ast, json, sys
import matplotlib
matplotlib.use("Agg")
cells = json.loads(sys.argv[1])
namespace = {"__name__": "__main__"}
for k, source in enumerate(cells):
    tree = ast.parse(source)
    last = tree.body.pop() if tree.body and isinstance(tree.body[-1], ast.Expr) else None
    exec(compile(tree, f"<cell {k}>", "exec"), namespace)
    if last is not None:
        value = eval(compile(ast.Expression(last.value), f"<cell {k}>", "eval"), namespace)
        if value is not None:
            html = getattr(value, "_repr_html_", None)
            print(json.dumps({"cell": k, "repr": repr(value), "type": type(value).__name__,
                              "html": html() if callable(html) else None}))
"""


def _code_cells() -> list[str]:
    notebook = json.loads(NOTEBOOK.read_text(encoding="utf-8"))
    assert notebook["nbformat"] == 4
    cells = ["".join(c["source"]) for c in notebook["cells"] if c["cell_type"] == "code"]
    assert all(not c["outputs"] for c in notebook["cells"] if c["cell_type"] == "code"), \
        "the notebook is committed without outputs (generated output is not committed)"
    return cells


def test_every_cell_parses():
    for source in _code_cells():
        ast.parse(source)


def test_the_readme_snippet_is_the_notebook_s_code():
    """The README's library snippet signs off what it designs: each of its statements is one of
    the notebook's (which the slow test below runs), its closing expression aside."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    snippet = readme.split("## As a library", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    statements = [ast.dump(node) for node in ast.parse(snippet).body if not isinstance(node, ast.Expr)]
    notebook = {ast.dump(node) for source in _code_cells() for node in ast.parse(source).body}
    assert len(statements) >= 6
    missing = [s for s in statements if s not in notebook]
    assert not missing, missing


@pytest.mark.slow
@pytest.mark.acceptance
def test_the_notebook_signs_off_what_it_designs(tmp_path):
    cells = _code_cells()
    proc = subprocess.run([sys.executable, "-c", _RUNNER, json.dumps(cells)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=3600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    shown = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith('{"cell"')]
    assert len(shown) >= 5, proc.stdout[-2000:]
    for item in shown:
        assert len(item["repr"]) < MAX_REPR, (item["type"], len(item["repr"]), item["repr"][:300])
        if item["html"] is not None:
            assert len(item["html"]) < 40 * MAX_REPR and "<table" in item["html"], item["type"]
    types = {item["type"] for item in shown}
    assert {"Design", "SignoffResult", "Verdict", "CertificateCheck"} <= types, types
    assert "SIGNED OFF" in next(i["repr"] for i in shown if i["type"] == "SignoffResult")
    folder = tmp_path / "runs" / "notebook"
    assert {"report.html", "report.pdf", "verdict.json", "design.json", "signature.json"} <= \
        {p.name for p in folder.iterdir()}
    assert proc.stderr.strip() == "", "the library printed without being asked: " + proc.stderr[-2000:]
