"""The examples in the docstrings run: every module of fuzzimp is doctested, and every function the
top-level API lists has an Examples section."""

from __future__ import annotations

import doctest
import importlib
import inspect
import pkgutil

import pytest

import fuzzimp

# The installed packages (pyproject's list; tests/ and benchmarks/ are not part of fuzzimp).
SUBPACKAGES = ("design", "verify", "reports", "specs")
MODULES = sorted(["fuzzimp", "fuzzimp.cli"] + [
    m.name for sub in SUBPACKAGES for m in pkgutil.walk_packages(
        importlib.import_module(f"fuzzimp.{sub}").__path__, f"fuzzimp.{sub}.")] + [f"fuzzimp.{s}" for s in SUBPACKAGES])


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


def test_every_api_function_has_an_example():
    missing = []
    for name in fuzzimp.__all__:
        value = getattr(fuzzimp, name)
        if inspect.isfunction(value) and ">>>" not in (value.__doc__ or ""):
            missing.append(name)
    assert not missing, f"API functions without an Examples section: {missing}"
