"""The design NLP's contact rows (``goals.max_contact_loss = 0``): the force's soft minimum from the
first impact's peak to the press end kept at or above ``contact_floor`` T_d.

* the rows against the re-simulated torque (the spec with the design applied, no NLP code): each
  chunk's KS value lies within log(chunk)/ρ above −min(T)/T_d of its samples;
* their Jacobian against central differences along random design directions;
* no rows when a positive limit is set (a count of samples has no gradient: judged, not constrained);
* the zero-limit goal in the objective's bookkeeping and in the spec's validation.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from fuzzimp.design.optimisation.objective import GoalValue, evaluate_cases
from fuzzimp.design.optimisation.settings import NlpSettings
from fuzzimp.design.optimisation.space import apply_design, design_space, design_values
from fuzzimp.design.optimisation.transcription import case_windows, nlp_spec, transcribe
from fuzzimp.design.requirements import PlantCase
from fuzzimp.design.simulation.metrics import first_impact_peak
from fuzzimp.design.simulation.simulate import simulate_batch
from fuzzimp.design.spec import Goals, Spec
from fuzzimp.errors import SpecError

HELD_DESIGN = {"impedance.damping": 0.443687389708582, "impedance.mass": 0.0010000338576988375,
               "impedance.stiffness": 0.03349321175370658, "pid.kp": 140.22635528854815,
               "pid.kd": 27.1305021083756, "pid.ki": 14.30337605165461}
HORIZON = 3.0  # [s] contact at 2.06 s; the first impact and its dip lie inside
CASES = [PlantCase(6.0), PlantCase(10.0)]  # in contact throughout, the force dipping to 25 % and 16 % of T_d


def _spec(**goals) -> Spec:
    goals = {"max_contact_loss": 0.0, **goals}  # a polishing user's limit (the embedded default admits 0.15 s)
    spec = apply_design(Spec(), HELD_DESIGN)
    return dataclasses.replace(spec, design=dataclasses.replace(spec.design, horizon=HORIZON),
                               goals=dataclasses.replace(spec.goals, **goals))


def _rows(tr, label: str) -> list[tuple[int, slice]]:
    out, k = [], 0
    for name, case, n in tr.row_blocks:
        if name == label:
            out.append((case, slice(k, k + n)))
        k += n
    return out


@pytest.fixture(scope="module")
def transcribed():
    spec = _spec()
    space = design_space(spec)
    samples = int(round(HORIZON / spec.controller.sample_time))
    tr = transcribe(nlp_spec(spec), space, CASES, case_windows(spec, CASES, samples))
    return spec, space, tr


def test_the_contact_rows_bound_the_resimulated_force_from_the_first_impact(transcribed):
    spec, space, tr = transcribed
    settings = NlpSettings()
    x0 = tr.start_point(space.to_unit(design_values(spec, space.names)))
    g = np.array(tr.nlp(x0)[1]).ravel()
    rows = _rows(tr, "contact_hold")
    assert [case for case, _ in rows] == [0, 1]
    batch = simulate_batch(spec, [c.env_stiffness for c in CASES], tails=False)
    T_d = spec.scenario.desired_torque
    chunk = settings.aggregate_chunk
    slack = math.log(chunk) / settings.ks_sharpness
    for (case, block), T, win in zip(rows, batch.torque, tr.windows):
        contact = int(np.flatnonzero(batch.in_contact[case] > 0.5)[0])
        assert win.hold_start == first_impact_peak(T, contact) > contact
        force = T[win.hold_start:win.phase_end] / T_d
        chunks = [force[a:a + chunk] for a in range(0, force.size, chunk)]
        assert len(chunks) == block.stop - block.start
        for value, part in zip(g[block], chunks):
            assert -part.min() - 1e-9 <= value <= -part.min() + slack + 1e-9
        assert np.all(g[block] <= -settings.contact_floor)  # these presses hold: the rows are met
        assert tr.lbg[block].tolist() == [-np.inf] * len(chunks)
        assert tr.ubg[block].tolist() == [-settings.contact_floor] * len(chunks)


def test_the_contact_rows_jacobian_matches_central_differences(transcribed):
    spec, space, tr = transcribed
    x0 = tr.start_point(space.to_unit(design_values(spec, space.names)))
    index = np.concatenate([np.arange(b.start, b.stop) for _, b in _rows(tr, "contact_hold")])
    X = ca.MX.sym("x", tr.n_x)
    J = np.array(ca.Function("jacobian_g", [X], [ca.jacobian(tr.nlp(X)[1], X)])(x0))[index]
    rng = np.random.default_rng(7)
    for _ in range(3):
        d = np.zeros(tr.n_x)
        d[tr.layout["u"]] = rng.normal(size=space.size)
        d /= np.linalg.norm(d)
        step = 1e-6
        fd = (np.array(tr.nlp(x0 + step * d)[1]).ravel()[index]
              - np.array(tr.nlp(x0 - step * d)[1]).ravel()[index]) / (2 * step)
        ad = J @ d
        assert np.abs(ad).max() > 1e-3  # the force's dip does depend on the design
        np.testing.assert_allclose(ad, fd, rtol=1e-4, atol=1e-4 * np.abs(ad).max())


def test_a_positive_limit_is_judged_not_constrained():
    spec = _spec(max_contact_loss=0.05)
    samples = int(round(HORIZON / spec.controller.sample_time))
    tr = transcribe(nlp_spec(spec), design_space(spec), CASES, case_windows(spec, CASES, samples))
    assert not _rows(tr, "contact_hold")


def test_a_zero_limit_is_met_only_by_zero():
    held, lost = GoalValue("max_contact_loss", 0.0, 0.0, 1.0), GoalValue("max_contact_loss", 0.001, 0.0, -math.inf)
    assert held.met and held.ratio == 0.0
    assert not lost.met and lost.ratio == math.inf
    bouncing = evaluate_cases(_spec(), [PlantCase(100.0)])[0].goal("max_contact_loss")
    assert bouncing.value > 0.1 and bouncing.margin == -math.inf and not bouncing.met


def test_the_spec_refuses_a_negative_limit_and_a_weight_on_a_zero_limit():
    # the embedded default admits the seed axis's rebound (docs/design.md); 0 is allowed and strict
    assert Goals().max_contact_loss == 0.15 and Goals(max_contact_loss=0.0).max_contact_loss == 0.0
    with pytest.raises(SpecError, match="max_contact_loss"):
        Goals(max_contact_loss=-0.01)
    with pytest.raises(SpecError, match="contact_loss_weight"):
        Goals(max_contact_loss=0.0, contact_loss_weight=1.0)
    assert Goals(max_contact_loss=0.01, contact_loss_weight=1.0).contact_loss_weight == 1.0
