"""The examples in the docstrings run: every module of fuzzimp is doctested, and every function the
top-level API or a (sub)package's ``__all__`` lists has an Examples section."""

from __future__ import annotations

import doctest
import importlib
import inspect
import pkgutil

import pytest

# The installed packages (pyproject's list; tests/ and benchmarks/ are not part of fuzzimp).
SUBPACKAGES = ("design", "verify", "reports", "specs", "app")
FOUNDATION = ("errors", "interrupts", "limits", "textfile", "notices", "version")
MODULES = sorted(["fuzzimp", "fuzzimp.cli"] + [f"fuzzimp.{m}" for m in FOUNDATION] + [
    m.name for sub in SUBPACKAGES for m in pkgutil.walk_packages(
        importlib.import_module(f"fuzzimp.{sub}").__path__, f"fuzzimp.{sub}.")] + [f"fuzzimp.{s}" for s in SUBPACKAGES])


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


PACKAGES = [m for m in MODULES if hasattr(importlib.import_module(m), "__path__")]


@pytest.mark.parametrize("name", PACKAGES)
def test_every_exported_function_has_an_example(name):
    package = importlib.import_module(name)
    assert package.__all__, f"{name} exports nothing"
    missing = [n for n in package.__all__
               if inspect.isfunction(getattr(package, n)) and ">>>" not in (getattr(package, n).__doc__ or "")]
    assert not missing, f"functions {name} exports without an Examples section: {missing}"
