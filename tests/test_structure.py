"""The tree keeps the shape docs/architecture.md describes: imports point one way, each rule of
the domain is defined once, functions stay short enough to read."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("design", "verify", "reports", "app")  # then cli.py; each may import only the layers before it
MAX_FUNCTION_LINES = 80  # of code, docstring excluded; a longer one says why ("long because")
# Below every layer: exceptions, the process's signal handling, run cost limits, reading a text file,
# where progress goes, the version.
FOUNDATION = ("errors.py", "interrupts.py", "limits.py", "textfile.py", "notices.py", "version.py")
SOURCES = (sorted(p for layer in LAYERS for p in (ROOT / layer).rglob("*.py"))
           + [ROOT / name for name in FOUNDATION] + [ROOT / "cli.py", ROOT / "__init__.py"])


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


@pytest.mark.parametrize("layer", LAYERS)
def test_imports_point_one_way(layer):
    """design <- verify <- reports <- app <- cli.py: no layer imports a later one (lazily either)."""
    later = LAYERS[LAYERS.index(layer) + 1:] + ("cli",)
    offenders = {}
    for path in (ROOT / layer).rglob("*.py"):
        bad = sorted(m for m in _imports(path) if any(m == f"fuzzimp.{x}" or m.startswith(f"fuzzimp.{x}.")
                                                      for x in later))
        if bad:
            offenders[str(path.relative_to(ROOT))] = bad
    assert not offenders, offenders


@pytest.mark.parametrize("name", FOUNDATION)
def test_the_foundation_imports_no_layer(name):
    """errors, interrupts, limits, textfile, notices and version serve every layer, so they import none of them."""
    bad = sorted(m for m in _imports(ROOT / name) if any(m == f"fuzzimp.{x}" or m.startswith(f"fuzzimp.{x}.")
                                                          for x in (*LAYERS, "cli", "specs")))
    assert not bad, bad


def test_nothing_imports_the_generic_top_level_names():
    """Every import is ``fuzzimp.*``: a top-level ``design`` or ``verify`` would be another copy."""
    offenders = {str(p.relative_to(ROOT)): sorted(m for m in _imports(p) if m.split(".")[0] in
                                                   ("design", "verify", "reports", "specs", "cli"))
                 for p in SOURCES + sorted((ROOT / "tests").rglob("*.py")) + sorted((ROOT / "benchmarks").rglob("*.py"))}
    assert not {k: v for k, v in offenders.items() if v}


# Each rule of the domain, and where its one definition lives (docs/architecture.md).
RULES = {
    "eq22_required_damping": "design/requirements.py",
    "eq22_required_damping_smooth": "design/requirements.py",
    "stiffness_grid": "design/requirements.py",
    "plant_draws": "design/requirements.py",
    "tolerance_vertices": "design/requirements.py",
    "lowest_damping": "design/requirements.py",
    "goal_value": "design/requirements.py",
    "requirements": "design/requirements.py",
    "min_integral_gain": "design/requirements.py",
    "decay_limit": "design/requirements.py",
    "force_metrics": "design/simulation/metrics.py",
    "controller_step": "design/model/loop.py",
    "plant_step": "design/model/loop.py",
    "inner_loop": "design/model/linear.py",
    "transition_matrices": "design/model/linear.py",
}


def test_every_rule_is_defined_once_where_the_architecture_says():
    defined: dict[str, list[str]] = {}
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and node.name in RULES:
                defined.setdefault(node.name, []).append(str(path.relative_to(ROOT)))
    assert {name: files for name, files in defined.items()} == {name: [home] for name, home in RULES.items()}
    for name in ("GOALS", "PLANT_TOLERANCES"):  # tables, assigned once
        homes = [str(p.relative_to(ROOT)) for p in SOURCES
                 if any(isinstance(n, ast.Assign) and any(getattr(t, "id", None) == name for t in n.targets)
                        for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))))]
        assert homes == ["design/requirements.py"], (name, homes)


def test_functions_are_short_or_say_why():
    long = []
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            doc = ast.get_docstring(node) or ""
            first = node.body[0]
            start = first.end_lineno + 1 if doc and isinstance(first, ast.Expr) else node.lineno
            if node.end_lineno - start + 1 > MAX_FUNCTION_LINES and "long because" not in doc:
                long.append(f"{path.relative_to(ROOT)}:{node.name} ({node.end_lineno - start + 1} lines)")
    assert not long, long
