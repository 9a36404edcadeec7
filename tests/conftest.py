"""Shared fixtures and tolerances."""

from __future__ import annotations

import dataclasses
import os

import pytest

from fuzzimp.design.spec import Spec

# A first use builds each compiled loop once, optimised, in the run (design.simulation.native):
# no background build outlives a test or races the next one's cache. The tiers' own tests
# (tests/design/simulation/test_native_cache.py) turn them on in their children.
os.environ["FIMP_BACKGROUND_BUILDS"] = "0"
# The suite's compiled loops and range-certificate hints live in a cache of its own, shared by
# its workers and runs, never the user's: a hint left by a test under changed settings or constants
# is not replayed by the user's next verify, which would then refine its certificate from scratch.
os.environ["FIMP_CACHE_DIR"] = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"),
                                            "fuzzimp-tests")

MODEL_RTOL = 1e-9  # model views (TF / state space / CasADi ODE) must agree to this
CROSS_INTEGRATOR_RTOL = 1e-6  # RK4 at 1 ms against solve_ivp at rtol 1e-11


@pytest.fixture
def spec() -> Spec:
    """The embedded default spec (seed parameters)."""
    return Spec()


@pytest.fixture
def step_spec() -> Spec:
    """Force step on the surface: 2 s, K_e = 10."""
    base = Spec()
    return dataclasses.replace(base, scenario=dataclasses.replace(base.scenario, kind="step", duration=2.0,
                                                                  step_time=0.1))


def pytest_collection_modifyitems(items):
    """The tests marked slow run first, so that the two workers start them early and the many
    short tests fill in behind them, instead of one slow test running alone at the end."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable: file order otherwise


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """Say, when the acceptance runs were left out (``make test``), where they run."""
    if "not acceptance" in (config.getoption("markexpr", "") or ""):
        terminalreporter.write_line("the acceptance runs (the README's tour, the notebook, the whole sweeps) were not "
                                    "run here: `make acceptance` runs them, and CI runs both")
