"""The lockstep search against the serial one, and its memo against columns that differ.

* every climb of the lockstep search (its rollouts batched, memoised) ends where the same climb
  run alone (:func:`adversarial._climb_task`, the cluster's task) ends, bit for bit, and the
  judged values are equal: on a fixed-damping spec with the lane step and on a fuzzy one;
* the batched rollout of several columns gives each the bits of its rollout alone;
* a memoised value is served only for the column it was computed for: columns one ulp apart are
  evaluated apart, and equal ones once;
* a failing evaluation or procedure is raised in the caller, and no thread is left waiting.
"""

from __future__ import annotations

import numpy as np
import pytest

from fuzzimp.design.optimisation import adversarial
from fuzzimp.design.optimisation.adversarial import SearchBox, _climb_task, _Loop, worst_case_search
from fuzzimp.design.optimisation.lockstep import run_in_lockstep
from fuzzimp.design.requirements import GOALS, PlantCase
from fuzzimp.design.spec import spec_to_mapping
from fuzzimp.specs import load_spec

SHORT = ["scenario.kind=\"step\"", "scenario.step_time=0.1", "scenario.duration=2.0",
         "environment.stiffness_range=[1.0, 30.0]"]


def _starts(spec):
    box = SearchBox.of(spec)
    points = [np.full(box.size, 0.5), np.r_[0.9, np.zeros(box.size - 1)], np.r_[0.2, np.ones(box.size - 1)]]
    cases = [box.case(z, "test") for z in points]
    # Overshoot and peak from the same starts: their first rollouts are one column
    return {g.name: cases if g.name in ("max_overshoot_pct", "peak_torque") else cases[k % 3:k % 3 + 2]
            for k, g in enumerate(GOALS)}


@pytest.mark.parametrize("extra", [[], ["fuzzy.enabled=true"]], ids=["fixed damping", "fuzzy"])
def test_the_lockstep_search_takes_every_climbs_own_points(extra):
    spec = load_spec(None, [*SHORT, *extra])
    starts = _starts(spec)
    results = worst_case_search(spec, starts)
    mapping = spec_to_mapping(spec)
    box = SearchBox.of(spec)
    cost = results[GOALS[0].name].cost
    requests = 0
    for g in GOALS:
        r = results[g.name]
        assert len(r.starts) == len(starts[g.name])
        rollouts = 0
        for record, start in zip(r.starts, starts[g.name]):
            z, surrogate, count = _climb_task(mapping, g.name, start)  # alone, serially
            alone = box.case(z, f"search of {g.name}")
            assert record["end"] == alone.to_dict(), g.name  # the same floats, not close ones
            assert record["end_surrogate"] == surrogate, g.name
            rollouts += count
        assert r.evaluations == rollouts, g.name
        requests += rollouts
    assert cost["requests"] == requests
    assert cost["rollouts"] < requests  # the goals' shared first columns rolled out once
    assert cost["batches"] < cost["rollouts"]


def test_a_batched_rollout_gives_each_column_its_own_bits():
    spec = load_spec(None, SHORT)
    loop, box = _Loop(spec), SearchBox.of(spec)
    cases = [box.case(z, "test") for z in np.random.default_rng(3).uniform(0, 1, (19, box.size))]
    Z = np.column_stack([loop.column(c.parameter_column(spec), c.law_column(spec)) for c in cases])
    together = loop.torques(Z, threads=2)
    for k, case in enumerate(cases):
        T, dT = loop.torque(case.parameter_column(spec), case.law_column(spec))
        assert np.array_equal(together[k][0], T) and np.array_equal(together[k][1], dT)


def test_a_memoised_value_is_served_only_for_its_own_column():
    seen = []

    def evaluate(Z):  # each value names the exact column it was computed for
        seen.extend(col.tobytes() for col in Z.T)
        return [col.tobytes() for col in Z.T]

    a = np.array([1.0, 2.0, 0.0])
    b = a.copy()
    b[1] = np.nextafter(b[1], np.inf)  # one ulp away
    c = a.copy()
    c[2] = -0.0  # equal as a float, another column

    def ask(columns):
        return lambda request: [request(col) for col in columns]

    orders = [[a, b, a, c], [a, c, b, b], [b, a, c, a]]
    results, stats = run_in_lockstep([ask(o) for o in orders], evaluate, memo_size=8)
    assert results == [[col.tobytes() for col in o] for o in orders]
    assert stats.requests == 12 and stats.evaluations == len(seen) == 3  # a, b and c once each
    assert sorted(seen) == sorted(col.tobytes() for col in (a, b, c))
    # With no room kept, a column asked again after its batch is evaluated again, never guessed
    seen.clear()
    again, stats = run_in_lockstep([ask([a, b, a])], evaluate, memo_size=0)
    assert again == [[a.tobytes(), b.tobytes(), a.tobytes()]] and stats.evaluations == len(seen) == 3


def test_a_failure_is_raised_and_no_procedure_waits_for_ever():
    def evaluate(Z):
        if np.any(Z > 1.0):
            raise MemoryError("no room")
        return list(Z[0])

    ok = lambda request: [request(np.array([0.5])) for _ in range(3)]  # noqa: E731
    bad = lambda request: request(np.array([2.0]))  # noqa: E731
    with pytest.raises(MemoryError, match="no room"):
        run_in_lockstep([ok, bad, ok], evaluate)

    def broken(request):
        request(np.array([0.1]))
        raise ValueError("the procedure's own")

    with pytest.raises(ValueError, match="own"):
        run_in_lockstep([ok, broken], evaluate)


def test_the_cost_limits_hold_inside_the_climbs(monkeypatch):
    """The climbs' threads charge the caller's budget (a context variable): an exhausted budget
    stops the search there as it stops a serial one."""
    from fuzzimp.errors import CostLimitError
    from fuzzimp.limits import Limits, applied

    spec = load_spec(None, SHORT)
    starts = {g.name: [PlantCase(3.0)] for g in GOALS}
    with applied(Limits(work=1.0)), pytest.raises(CostLimitError):
        worst_case_search(spec, starts)
    monkeypatch.setattr(adversarial, "LOCKSTEP_MEMO", 0)  # the memo bounds nothing the answer needs
    assert worst_case_search(spec, starts)["iae"].value > 0
