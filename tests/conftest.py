"""Shared fixtures and tolerances."""

from __future__ import annotations

import dataclasses
import os

import pytest

from fuzzimp.design.spec import Spec

def _one_core_per_worker() -> None:
    """Each of the suite's worker processes on a core of its own (pytest-xdist's gw0, gw1, ...).

    The suite already keeps both cores busy with two workers; a command under test would also
    split its own batches over every core it may use (threads, forked sweep and Monte Carlo
    processes, the margins beside the LMI), four processes on two cores. Pinned, a test's
    commands see one usable core (``executor.usable_cores``, inherited by the ``fimp`` processes
    tests start) and keep to it. Tests of the split over processes ask for it explicitly
    (``compute.threads = 2``), which pinning does not change.
    """
    worker, count = os.environ.get("PYTEST_XDIST_WORKER", ""), int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if not worker.startswith("gw") or count < 2 or not hasattr(os, "sched_setaffinity"):
        return
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) >= count:
        os.sched_setaffinity(0, {cores[int(worker[2:]) % len(cores)]})


_one_core_per_worker()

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
