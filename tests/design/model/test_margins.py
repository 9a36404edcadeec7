"""design.model.margins against closed forms and against python-control's margin."""

from __future__ import annotations

import math
import warnings

import control
import numpy as np
import pytest

from fuzzimp.design.model.linear import inner_loop
from fuzzimp.design.model.margins import _Realisation, loop_crossings, loop_margins
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.requirements import stiffness_grid
from fuzzimp.reports.design_file import read_design
from fuzzimp.specs import load_spec

H = 0.001


def _delay_loop(k: float, a: float):
    """L(z) = k / (z (z - a)): its phase crosses -180 deg at cos(wh) = a/2 where L = -k (so the gain
    margin is 1/k), and |L| = 1 where |e^{jwh} - a| = k."""
    return control.ss(control.tf([k], [1.0, -a, 0.0], H))


@pytest.mark.parametrize("k, a", [(0.8, 0.5), (0.2, 0.9), (1.3, 0.3)])
def test_a_delayed_first_order_loop_has_its_closed_form_margins(k, a):
    gm, pm = loop_margins(_delay_loop(k, a))
    assert gm == pytest.approx(1.0 / k, rel=1e-10)
    c = (1.0 + a * a - k * k) / (2.0 * a)  # cos(wh) at the gain crossing, if |c| <= 1
    if abs(c) <= 1.0:
        theta = math.acos(c)
        phase = -theta - math.atan2(math.sin(theta), math.cos(theta) - a)  # angle of L there
        assert pm == pytest.approx(180.0 + math.degrees(phase), abs=1e-8)
    else:
        assert pm == math.inf


def test_a_loop_that_never_crosses_has_infinite_margins():
    assert loop_margins(control.ss(control.tf([0.5], [1.0, -0.5], H))) == (math.inf, math.inf)


def test_a_defective_realisation_is_solved_not_diagonalised():
    loop = control.ss(control.tf([0.6], [1.0, 0.0, 0.0], H))  # 0.6 / z^2: a double pole at 0
    assert _Realisation(*(np.asarray(m, float) for m in (loop.A, loop.B, loop.C)), 0.0).modal is None
    gm, pm = loop_margins(loop)
    assert gm == pytest.approx(1.0 / 0.6, rel=1e-10) and pm == math.inf  # L = -0.6 at wh = pi/2


def test_the_modal_and_the_solved_responses_agree():
    loop = _delay_loop(0.8, 0.5)
    real = _Realisation(*(np.asarray(m, float) for m in (loop.A, loop.B, loop.C)), 0.0)
    z = np.exp(1j * np.geomspace(1e-3, 3000.0, 50) * H)
    modal = real.many(z)
    real.modal = None
    np.testing.assert_allclose(modal, real.many(z), rtol=1e-10)
    np.testing.assert_allclose(modal, np.asarray(loop(z)).ravel(), rtol=1e-10)


def test_only_a_discrete_siso_loop_is_taken():
    with pytest.raises(ValueError, match="discrete"):
        loop_margins(control.ss(control.tf([1.0], [1.0, 1.0])))
    with pytest.raises(ValueError, match="SISO"):
        loop_margins(control.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), H))


SHIPPED = [
    (None, "specs/default.design.json"),
    ("specs/fuzzy.toml", "specs/fuzzy.design.json"),
    ("specs/fuzzy_widths.toml", "specs/fuzzy_widths.design.json"),
    ("specs/examples/harmonic_drive.toml", None),
    ("specs/examples/direct_drive.toml", None),
]


def _shipped_loops(spec_file, design_file):
    spec = load_spec(spec_file)
    if design_file is not None:
        spec = apply_design(spec, read_design(design_file)["parameters"])
    return [inner_loop(spec, float(k)) for k in (0.0, *stiffness_grid(spec, 7).tolist())]


@pytest.mark.parametrize("spec_file, design_file", SHIPPED)
def test_every_shipped_inner_loops_crossings_are_crossings_of_python_controls_response(spec_file, design_file):
    """At each crossing found, python-control's own evaluation of the loop is on the negative real
    axis (phase) or on the unit circle (gain), and the margins are its values there; and a grid
    of python-control's response finds no crossing these miss."""
    for loop in _shipped_loops(spec_file, design_file):
        h = loop.dt
        w180, wc = loop_crossings(loop)
        at = lambda w: np.asarray(loop(np.exp(1j * np.atleast_1d(w) * h))).ravel()  # noqa: E731
        if w180.size:
            L = at(w180)
            np.testing.assert_array_less(L.real, 0.0)
            np.testing.assert_allclose(L.imag / np.abs(L), 0.0, atol=1e-9)
        if wc.size:
            np.testing.assert_allclose(np.abs(at(wc)), 1.0, atol=1e-9)
        gm, pm = loop_margins(loop)
        gains = 1.0 / np.abs(at(w180)) if w180.size else np.array([])
        assert gm == (pytest.approx(gains[np.argmin(np.abs(np.log(gains)))], rel=1e-9) if gains.size else math.inf)
        phases = np.remainder(np.angle(at(wc), deg=True), 360.0) - 180.0 if wc.size else np.array([])
        assert pm == (pytest.approx(phases[np.argmin(np.abs(phases))], abs=1e-7) if phases.size else math.inf)
        omega = np.geomspace(1e-3, math.pi / h * 0.9999, 3000)
        L = at(omega)
        phase = np.sign(np.angle(-L))
        assert np.count_nonzero((phase[:-1] * phase[1:] < 0) & (L.real[:-1] <= 0) & (L.real[1:] <= 0)) <= w180.size
        gain = np.sign(np.abs(L) - 1.0)
        assert np.count_nonzero(gain[:-1] * gain[1:] < 0) <= wc.size


def _exactly_off(loop, frequencies, on_axis: bool) -> bool:
    """Whether python-control's exact response at each of its spline's crossings is clearly off
    the crossing (the negative real axis, or the unit circle)."""
    L = np.asarray(loop(np.exp(1j * np.asarray(frequencies) * loop.dt))).ravel()
    off = np.abs(L.imag) / np.abs(L) if on_axis else np.abs(np.abs(L) - 1.0)
    return bool(np.all(off > 1e-4))


@pytest.mark.parametrize("spec_file, design_file", SHIPPED)
def test_every_shipped_inner_loop_has_python_controls_margins_where_its_spline_is_right(spec_file, design_file):
    """python-control fits a smoothed spline to the response (its polynomial method is unsafe
    here) and finds the crossings on it: within 0.05 dB / deg of these on the smooth loops. Where
    the direct drive resonates the spline misplaces or misses crossings (module docstring): there
    python-control's own exact response at its crossing is off the axis, or it found none where
    the test above proved one."""
    disagree = 0
    for loop in _shipped_loops(spec_file, design_file):
        gm, pm = loop_margins(loop)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            gm_ref, pm_ref, _, w180_ref, wc_ref, _ = control.stability_margins(loop)
        for ours, theirs, frequency, on_axis, to_db in ((gm, gm_ref, w180_ref, True, True),
                                                        (pm, pm_ref, wc_ref, False, False)):
            a, b = (20 * math.log10(ours), 20 * math.log10(theirs)) if to_db else (ours, theirs)
            if math.isfinite(b) and math.isfinite(a) and abs(a - b) <= 0.05:
                continue
            if not math.isfinite(b) and not math.isfinite(a):
                continue
            disagree += 1
            assert "direct" in str(spec_file), (a, b)
            assert not math.isfinite(b) or _exactly_off(loop, [frequency], on_axis), (a, b, frequency)
    if "direct" in str(spec_file):
        assert disagree  # the resonant loop is where the spline fails: else this test tests nothing


@pytest.mark.parametrize("spec_file, design_file", SHIPPED)
def test_the_written_out_series_connection_is_python_controls(spec_file, design_file):
    """inner_loop_realisation writes L = -K P out as one realisation; python-control's own series
    connection of the same two parts (``-K * P``) has the same frequency response, to rounding,
    free and pressing across the range (a sign, a missing feedthrough or a swapped block would
    show here by orders of magnitude)."""
    from fuzzimp.design.model.linear import _inner_loop_parts, inner_loop_realisation

    spec = load_spec(spec_file)
    if design_file is not None:
        spec = apply_design(spec, read_design(design_file)["parameters"])
    h = spec.controller.sample_time
    z = np.exp(1j * np.geomspace(1e-2, math.pi / h * 0.999, 400) * h)
    for k in (0.0, *stiffness_grid(spec, 5).tolist()):
        (A_p, B_p, C_p), (A_k, B_k, C_k, D_k) = _inner_loop_parts(spec, float(k))
        peer = -control.ss(A_k, B_k, C_k, D_k, h) * control.ss(A_p, B_p, C_p, np.zeros((C_p.shape[0], 1)), h)
        ours = inner_loop_realisation(spec, float(k))
        np.testing.assert_allclose(ours(z), np.asarray(peer(z)).ravel(), rtol=1e-9, atol=1e-12)
