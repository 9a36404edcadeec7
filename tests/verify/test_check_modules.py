"""verify/checks.py and its siblings: every check still imported from fuzzimp.verify.checks is the
one its sibling defines, and each module stays within the length the tree allows."""

from __future__ import annotations

import ast
from pathlib import Path

from fuzzimp.verify import checks, decision, design_record, stability_checks

VERIFY = Path(checks.__file__).resolve().parent
MAX_MODULE_LINES = 800


def test_every_name_the_run_imports_from_checks_is_there():
    tree = ast.parse((VERIFY / "run.py").read_text(encoding="utf-8"))
    names = [a.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
             and node.module == "fuzzimp.verify.checks" for a in node.names]
    assert "check_eq22" in names and "check_design_record" in names
    assert all(hasattr(checks, name) for name in names), [n for n in names if not hasattr(checks, n)]
    assert all(hasattr(checks, name) for name in checks.__all__)


def test_the_checks_re_exported_are_the_siblings_own():
    for module in (stability_checks, design_record):
        for name in module.__all__:
            if name.startswith("check_"):
                assert getattr(checks, name) is getattr(module, name), name
    assert checks.decide is decision.decide and stability_checks.decide is decision.decide


def test_no_module_of_the_checks_is_over_the_length_limit():
    for module in (checks, decision, design_record, stability_checks):
        lines = Path(module.__file__).read_text(encoding="utf-8").count("\n")
        assert lines <= MAX_MODULE_LINES, (module.__name__, lines)
