"""The example axes of specs/examples/: valid specs whose stated facts hold.

Each example runs through the whole sign-off in benchmarks/bench_examples.py (minutes); here,
cheaply, the spec loads, its reduction is modelled physically (the motor-shaft inertia J_m +
n² J_link, not the seed's n J_m), and the starting inner loop its comment calls stable is: the
loop's own linearisation keeps the stated gain margin pressing on the stiffest surface, and
the sampled closed loop at the start is exactly stable over the stiffness grid.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fuzzimp.design.model.linear import inner_margins, loop_radii
from fuzzimp.design.model.plant import equation_inertia
from fuzzimp.design.requirements import stiffness_grid
from fuzzimp.specs import load_spec

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "specs" / "examples").glob("*.toml"))


def test_there_are_examples():
    assert [p.stem for p in EXAMPLES] == ["harmonic_drive"]


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_an_example_loads_and_models_its_reduction_physically(path):
    spec = load_spec(path)
    t, m = spec.transmission, spec.motor
    assert t.convention == "physical" and t.speed_ratio < 1
    n = t.speed_ratio
    assert equation_inertia(spec) * n == pytest.approx(m.inertia + n * n * t.link_inertia, rel=1e-12)


def test_the_harmonic_drives_starting_inner_loop_is_as_its_comment_says():
    spec = load_spec(EXAMPLES[0])
    assert "12 dB of gain margin" in EXAMPLES[0].read_text()
    case, margin = inner_margins(spec).worst_gain
    assert margin >= 11.5 and case == "contact K_e,max"
    radii, _ = loop_radii(spec, stiffness_grid(spec, 9))
    assert np.all(radii < 1.0)
