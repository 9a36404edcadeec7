"""The example axes of specs/examples/: valid specs whose stated facts hold.

Each example runs through the whole sign-off in benchmarks/bench_examples.py (minutes); here,
cheaply, the spec loads, its reduction is modelled physically (the motor-shaft inertia J_m +
n² J_link, not the seed's n J_m), and what each file's comments state about its starting loop
holds: the harmonic drive's is stable with the stated margin, the direct drive's satisfies
eq. 22 where its sampled loop is unstable.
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
    assert [p.stem for p in EXAMPLES] == ["direct_drive", "harmonic_drive"]


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_an_example_loads_and_models_its_reduction_physically(path):
    spec = load_spec(path)
    t, m = spec.transmission, spec.motor
    assert t.convention == "physical" and t.speed_ratio <= 1
    n = t.speed_ratio
    assert equation_inertia(spec) * n == pytest.approx(m.inertia + n * n * t.link_inertia, rel=1e-12)


def test_the_harmonic_drives_starting_inner_loop_is_as_its_comment_says():
    spec = load_spec(EXAMPLES[1])
    assert "12 dB of gain margin" in EXAMPLES[1].read_text()
    case, margin = inner_margins(spec).worst_gain
    assert margin >= 11.5 and case == "contact K_e,max"
    radii, _ = loop_radii(spec, stiffness_grid(spec, 9))
    assert np.all(radii < 1.0)


def test_on_the_direct_drive_eq22_holds_where_the_sampled_loop_is_unstable():
    """What its comment says: eq. 22 holds over the range at the start, the exact loop is not
    stable over it, and the inner loop's worst margin lies inside the range."""
    from fuzzimp.design.requirements import eq22_required_damping

    spec = load_spec(EXAMPLES[0])
    imp = spec.impedance
    grid = stiffness_grid(spec, 9)
    assert np.all(imp.damping >= eq22_required_damping(imp.mass, imp.stiffness, grid))
    radii, _ = loop_radii(spec, grid)
    assert radii.max() > 1.0 and radii[0] < 1.0  # stable on the softest surface, not above ~1,000 N m/rad
    margins = inner_margins(spec)
    case, margin = margins.worst_gain
    assert case.startswith("contact K_e = ") and margin < 0.0 < margins.gain_margin_db["free space"]
