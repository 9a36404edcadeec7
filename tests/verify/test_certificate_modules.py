"""The checker's modules (every ``certificate*.py`` at the root) stay independent of the toolkit.

``fimp certificate check`` is a second implementation: if it imported the design, the verification or
the simulation, it would re-check the toolkit with the toolkit. Each module is imported alone in a fresh
process with CasADi, cvxpy and SciPy unimportable, and its source is read for imports made later (inside
a function); both may reach only the checker's own modules and the foundation they name.
"""

from __future__ import annotations

import ast
import doctest
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHECKER = sorted(f"fuzzimp.{path.stem}" for path in ROOT.glob("certificate*.py"))
# what certificate.py imported before it was split, besides numpy and the standard library
FOUNDATION = {"fuzzimp", "fuzzimp.errors", "fuzzimp.textfile", "fuzzimp.version"}
BLOCKED = "import sys; sys.modules['casadi'] = None; sys.modules['cvxpy'] = None; sys.modules['scipy'] = None\n"


def test_the_checker_is_found_whole():
    # the glob is what the tests below cover: an empty or partial one would pass them vacuously
    assert {"fuzzimp.certificate", "fuzzimp.certificate_loop", "fuzzimp.certificate_records",
            "fuzzimp.certificate_claims", "fuzzimp.certificate_points", "fuzzimp.certificate_polynomials",
            "fuzzimp.certificate_pieces", "fuzzimp.certificate_cells"} <= set(CHECKER)


@pytest.mark.parametrize("name", CHECKER)
def test_a_checker_module_loads_none_of_the_toolkit(name):
    code = BLOCKED + f"import {name}\nprint(' '.join(m for m in sys.modules if m.split('.')[0] == 'fuzzimp'))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    loaded = set(result.stdout.split())
    assert name in loaded
    assert not [m for m in loaded if m.startswith(("fuzzimp.design", "fuzzimp.verify"))], sorted(loaded)
    assert loaded <= FOUNDATION | set(CHECKER), sorted(loaded - FOUNDATION - set(CHECKER))


@pytest.mark.parametrize("name", CHECKER)
def test_a_checker_module_names_none_of_the_toolkit(name):
    tree = ast.parse((ROOT / f"{name.split('.')[1]}.py").read_text(encoding="utf-8"))
    named = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    named |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    ours = {m for m in named if m.split(".")[0] == "fuzzimp"}
    assert ours <= FOUNDATION | set(CHECKER), sorted(ours - FOUNDATION - set(CHECKER))


@pytest.mark.parametrize("name", CHECKER)
def test_a_checker_modules_examples_run(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
