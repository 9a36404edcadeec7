"""``fimp identify``: motor parameters and contact stiffness recovered from independently simulated logs.

The logs come from tests/log_oracles.py (exact matrix-exponential integration of a separately
derived motor-shaft balance, and an analytic spring-damper press), never from the toolkit's
graph. What the issue asks is checked as stated: every identifiable parameter within 3 % with
standard errors covering the truth, unidentifiable combinations named (and checked against
their closed form), bad logs refused with exit 2 and nothing written.
"""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from fuzzimp.cli import main
from fuzzimp.design.spec import spec_from_mapping
from fuzzimp.specs import load_spec
from tests.log_oracles import (read_columns, simulate_free_space, speed_tf_coefficients, write_columns,
                               write_contact_log, write_free_space_log)

HARMONIC = "specs/examples/harmonic_drive.toml"
HD_LINK = (0.05, 0.2)  # the example's link_inertia, link_damping
HD_START = (1.81e-5, 1.86e-5, 0.0404, 0.573, 0.301e-3)  # the example's motor values (the fit's start)
HD_TRUTH = (1.81e-5 * 1.08, 1.86e-5 * 0.85, 0.0404 * 1.04, 0.573 * 0.93, 0.301e-3 * 1.07)
TEXTBOOK_TRUTH = (0.012, 0.085, 0.0105, 1.1, 0.45)  # the default spec starts from 0.01, 0.1, 0.01, 1, 0.5
NAMES = ("motor.inertia", "motor.damping", "motor.torque_constant", "motor.resistance", "motor.inductance")


def _identify(tmp_path, log, *args):
    out = tmp_path / "out"
    code = main(["identify", "--data", str(log), "--out", str(out), *args])
    return code, out


def _parameters(out):
    data = json.loads((out / "identify.json").read_text())
    return data, {p["name"]: p for p in data["free_space"]["parameters"]}


@pytest.fixture(scope="module")
def harmonic_fit(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hd")
    log = write_free_space_log(tmp / "hd.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=2500, amplitude=3.0,
                               hold=40, noise=5e-4, jitter=0.2, seed=2)
    code, out = _identify(tmp, log, "--spec", HARMONIC)
    assert code == 0
    return out


def test_a_harmonic_drive_motor_is_recovered_within_3_percent_and_its_errors_cover_the_truth(harmonic_fit):
    """Speed and current of a 100:1 joint, unevenly sampled (±20 % jitter): every parameter identified."""
    data, params = _parameters(harmonic_fit)
    for name, truth in zip(NAMES, HD_TRUTH):
        p = params[name]
        assert p["identified"], (name, p["reason"])
        assert abs(p["value"] / truth - 1) < 0.03, (name, p["value"], truth)
        assert abs(p["value"] - truth) <= 3 * p["standard_error"], (name, p["value"], truth, p["standard_error"])
        assert p["start"] == pytest.approx(HD_START[NAMES.index(name)])
    assert data["free_space"]["unidentified"] == []
    assert data["free_space"]["prior_shift_in_standard_errors"] < 0.01
    assert data["free_space"]["model_fits"] is True
    assert all(q["explained"] and q["input_correlation"] < 5 for q in data["free_space"]["fit_quality"].values())
    # The fitted speed transfer function is the physical formula evaluated at the truth (within the errors).
    num, den = speed_tf_coefficients(HD_TRUTH, n=0.01, link=HD_LINK)
    tf = data["free_space"]["fitted_speed_tf"]
    assert np.array(tf["num"]) / tf["den"][0] == pytest.approx(num, rel=0.01)
    assert np.array(tf["den"]) / tf["den"][0] == pytest.approx(den, rel=0.01)


def test_identified_toml_is_the_spec_with_the_estimates(harmonic_fit):
    data, params = _parameters(harmonic_fit)
    text = (harmonic_fit / "identified.toml").read_text()
    identified = spec_from_mapping(tomllib.loads(text))
    start = load_spec(HARMONIC, [])
    for name in NAMES:
        assert getattr(identified.motor, name.split(".")[1]) == params[name]["value"]
    assert identified.motor.emf_constant == identified.motor.torque_constant  # tied, as identify says
    assert identified.transmission == start.transmission and identified.pid == start.pid
    assert "(identified)" in text and text.startswith("# Identified by fimp identify")
    from fuzzimp.design.spec import spec_hash

    assert data["identified_spec"]["hash"] == spec_hash(identified)
    assert (harmonic_fit / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in harmonic_fit.iterdir()) == ["fit.png", "identified.toml", "identify.json",
                                                             "manifest.json"]
    assert main(["report", "--run", str(harmonic_fit)]) == 2  # no report of an identification, said so
    assert sorted(p.name for p in harmonic_fit.iterdir())[0] == "fit.png" and len(list(harmonic_fit.iterdir())) == 4


def test_coulomb_friction_is_estimated_beside_the_motor(tmp_path):
    """The joint with 0.4 N m of output-side Coulomb friction (T_c tanh(ω/ω_s), integrated by
    DOP853 in the oracle): listed in identify.parameters from a start of 0.3, it comes back within
    3 %, as do the motor's five, and the estimate lands in identified.toml's [loads]."""
    log = write_free_space_log(tmp_path / "f.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=2500,
                               amplitude=3.0, hold=40, noise=5e-4, seed=5, coulomb=(0.4, 0.01))
    names = [*NAMES, "loads.coulomb_friction"]
    code, out = _identify(tmp_path, log, "--spec", HARMONIC, "--set", "loads.coulomb_friction=0.3",
                          "--set", "identify.multistart=1", "--set", f"identify.parameters={json.dumps(names)}")
    assert code == 0
    _, params = _parameters(out)
    for name, truth in zip(names, (*HD_TRUTH, 0.4)):
        p = params[name]
        assert p["identified"] and abs(p["value"] / truth - 1) < 0.01, (name, p)
        assert abs(p["value"] - truth) <= 3 * p["standard_error"], (name, p)
    assert params["loads.coulomb_friction"]["symbol"] == "T_c"
    identified = spec_from_mapping(tomllib.loads((out / "identified.toml").read_text()))
    assert identified.loads.coulomb_friction == params["loads.coulomb_friction"]["value"]


def test_a_delayed_command_is_caught_as_a_misfit_and_fitted_when_the_delay_is_given(tmp_path, capsys):
    """The drive applies each command one row after the log records it. Fitted as if it did not,
    the residual is far above the log's noise: exit 1, nothing reported as identified. Told the
    delay (identify.command_delay_samples = 1), the motor comes back within 3 %."""
    log = write_free_space_log(tmp_path / "d.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=2500,
                               amplitude=3.0, hold=40, noise=5e-4, seed=6, delay=1)
    code, out = _identify(tmp_path, log, "--spec", HARMONIC, "--set", "identify.multistart=1")
    assert code == 1 and "MODEL DOES NOT FIT" in capsys.readouterr().err
    data, params = _parameters(out)
    assert data["free_space"]["model_fits"] is False and not any(p["identified"] for p in params.values())
    assert "does not explain the log" in params["motor.inductance"]["reason"]
    assert "THE MODEL DOES NOT FIT" in (out / "identified.toml").read_text()
    code, out = _identify(tmp_path, log, "--spec", HARMONIC, "--set", "identify.multistart=1",
                          "--set", "identify.command_delay_samples=1")
    assert code == 0
    _, params = _parameters(out)
    for name, truth in zip(NAMES, HD_TRUTH):
        assert params[name]["identified"] and abs(params[name]["value"] / truth - 1) < 0.03, name


def _rewrite(log, column, change):
    """The log with one column replaced by ``change(values)`` (full precision)."""
    columns = read_columns(log)
    columns[column] = change(columns[column])
    return write_columns(log, columns)


def test_quantised_and_filtered_signals_are_not_taken_for_a_misfit(tmp_path):
    """A 14-bit encoder (position in whole counts, no other noise) and a drive's filtered speed
    estimate (first-order, a = 0.9 at 10 kHz): the model is exact, so neither may be reported as
    not fitting, and the motor comes back within 3 %."""
    from scipy.signal import lfilter

    count = 2 * np.pi / 2**14
    log = write_free_space_log(tmp_path / "q.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=2500,
                               amplitude=3.0, hold=40, noise=0.0, seed=12, signals=("position",))
    _rewrite(log, "position", lambda x: np.round(x / count) * count)
    code, out = _identify(tmp_path, log, "--spec", HARMONIC, "--set", "identify.multistart=1")
    assert code == 0 and _parameters(out)[0]["free_space"]["model_fits"] is True
    rng = np.random.default_rng(13)
    log = write_free_space_log(tmp_path / "f.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=2500,
                               amplitude=3.0, hold=40, noise=0.0, seed=13)
    _rewrite(log, "speed", lambda x: x + lfilter([0.1], [1.0, -0.9], rng.normal(0.0, 0.01 * np.std(x), x.size)))
    code, out = _identify(tmp_path, log, "--spec", HARMONIC, "--set", "identify.multistart=1")
    data, params = _parameters(out)
    assert code == 0 and data["free_space"]["model_fits"] is True
    for name, truth in zip(NAMES, HD_TRUTH):
        if params[name]["identified"]:
            assert abs(params[name]["value"] / truth - 1) < 0.03, name


def test_a_log_that_starts_in_motion_passes_the_sign_check(tmp_path):
    """The seed's motor logged from the middle of a move (position only, 0.5 rad/s and 5 A at the
    first row, not logged): its start is fitted, not taken for a column of the other sign."""
    log = write_free_space_log(tmp_path / "m.csv", TEXTBOOK_TRUTH, rows=2000, seed=14, signals=("position",),
                               noise=1e-3)
    columns = read_columns(log)
    moving = simulate_free_space(TEXTBOOK_TRUTH, columns["time"], columns["command"],
                                 initial=(0.0, -0.5, -5.0))["position"]
    _rewrite(log, "position", lambda _: moving + np.random.default_rng(15).normal(0.0, 1e-3 * np.std(moving),
                                                                                   moving.size))
    code, out = _identify(tmp_path, log, "--set", "identify.multistart=1")
    assert code == 0, out
    assert _parameters(out)[0]["free_space"]["initial_state"]["speed"] == pytest.approx(-0.5, rel=0.05)


def test_cosine_gravity_makes_the_start_position_an_unknown(tmp_path):
    """5 N m of cosine gravity at the output, the axis starting at 2 rad, position not logged:
    the start position is estimated (gravity makes the motion depend on it) and the motor comes
    back within 3 %, its errors covering the truth."""
    log = write_free_space_log(tmp_path / "g.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=2500,
                               amplitude=3.0, hold=40, noise=5e-4, seed=9, gravity=5.0, start_position=2.0)
    code, out = _identify(tmp_path, log, "--spec", HARMONIC, "--set", "identify.multistart=1",
                          "--set", 'loads.gravity_mode="cosine"', "--set", "loads.gravity_torque=5.0")
    assert code == 0
    data, params = _parameters(out)
    for name, truth in zip(NAMES, HD_TRUTH):
        assert params[name]["identified"] and abs(params[name]["value"] / truth - 1) < 0.03, name
        assert abs(params[name]["value"] - truth) <= 3 * params[name]["standard_error"], name
    # 2 rad, not its mirror -2 (cos agrees there; a fit from one start settled at it)
    assert data["free_space"]["initial_state"]["position"] == pytest.approx(2.0, abs=0.01)


def test_the_textbook_motor_names_the_combination_its_weak_back_emf_hides(tmp_path):
    """K² is 0.1 % of b R on the seed's motor: scaling J, b and K together barely changes the
    response, so they are reported as one weak combination (exponents 1, 1, 1), while R and L are
    recovered within 3 %."""
    log = write_free_space_log(tmp_path / "tb.csv", TEXTBOOK_TRUTH, signals=("position", "speed", "current"),
                               rows=2000, seed=1)
    code, out = _identify(tmp_path, log, "--set", "identify.multistart=1")
    assert code == 0
    data, params = _parameters(out)
    for name, truth in zip(NAMES, TEXTBOOK_TRUTH):
        if name in ("motor.resistance", "motor.inductance"):
            assert params[name]["identified"] and abs(params[name]["value"] / truth - 1) < 0.03
            assert abs(params[name]["value"] - truth) <= 3 * params[name]["standard_error"]
        else:
            assert not params[name]["identified"] and params[name]["standard_error"] is None
            assert "above identify.max_relative_error" in params[name]["reason"]
    (direction,) = data["free_space"]["unidentified"]
    assert direction["kind"] == "practical"
    exponents = direction["exponents"]
    assert [exponents[n] for n in NAMES] == pytest.approx([1.0, 1.0, 1.0, 0.0, 0.0], abs=0.05)
    # Its "one standard error" is what it says: moving the motor that far along the combination
    # raises the log's chi-square (weights 1 / each signal's residual RMS, as identify.json states
    # them) by about 1 in the independent simulator, the initial state re-fitted (the profile).
    fs = data["free_space"]
    columns = np.loadtxt(log, delimiter=",", skiprows=1)
    header = log.read_text().splitlines()[0].split(",")
    col = {name: columns[:, k] for k, name in enumerate(header)}
    start = (fs["initial_state"]["position"], fs["initial_state"]["speed"], fs["initial_state"]["current"])

    def residuals(values, initial):
        sim = simulate_free_space(values, col["time"], col["command"], initial=initial)
        return np.concatenate([(sim[s] - col[s]) / fs["residual_rms"][s]["value"]
                               for s in ("position", "speed", "current")])

    def chi2(scale):
        from scipy.optimize import least_squares

        values = [params[n]["value"] * np.exp(scale * exponents[n]) for n in NAMES]
        best = least_squares(lambda x0: residuals(values, x0), start, x_scale=[1e-3, 1e-2, 1e-2], ftol=1e-12,
                             xtol=1e-12)
        return float(best.fun @ best.fun)

    base, spread = chi2(0.0), direction["spread_log"]
    # ±0.3 standard errors, where chi-square is still a parabola (±1 is a ±38 % change of J, b, K):
    # the curvature, (Δ+ + Δ-) / 2 / 0.3², is 1 for a correct standard error (√3 off was the old bug)
    curvature = (chi2(0.3 * spread) + chi2(-0.3 * spread) - 2 * base) / 2 / 0.3**2
    assert curvature == pytest.approx(1.0, rel=0.15), (curvature, spread)


def test_from_position_alone_nothing_is_identified_but_the_transfer_function_is(tmp_path):
    """Command and position reach the five parameters only through ω_n/U_c's three coefficients:
    two unresolved combinations, no parameter returned as identified, and the fitted transfer
    function equal to the truth's."""
    log = write_free_space_log(tmp_path / "pos.csv", TEXTBOOK_TRUTH, signals=("position",), rows=2000, seed=4)
    code, out = _identify(tmp_path, log, "--set", "identify.multistart=1")
    assert code == 0
    data, params = _parameters(out)
    assert not any(p["identified"] for p in params.values())
    kinds = [d["kind"] for d in data["free_space"]["unidentified"]]
    assert kinds.count("structural") == 2
    num, den = speed_tf_coefficients(TEXTBOOK_TRUTH)
    tf = data["free_space"]["fitted_speed_tf"]
    assert np.array(tf["num"]) / tf["den"][0] == pytest.approx(num, rel=0.01)
    assert np.array(tf["den"]) / tf["den"][0] == pytest.approx(den, rel=0.01)
    assert "NOT identified" in (out / "identified.toml").read_text()
    # Each named combination is (to the back-emf's 0.1 %) invisible in the closed-form coefficients
    # of ω_n/U_c, while moving any single parameter alone is not.
    fitted = [params[n]["value"] for n in NAMES]

    def coefficients(values):
        num, den = speed_tf_coefficients(values)
        return np.log(np.r_[num, den[1:]])

    def change(exponents):
        step = 1e-4
        moved = [v * np.exp(step * exponents.get(n, 0.0)) for n, v in zip(NAMES, fitted)]
        return np.linalg.norm(coefficients(moved) - coefficients(fitted)) / step

    alone = min(change({n: 1.0}) for n in NAMES)
    for direction in data["free_space"]["unidentified"]:
        assert change(direction["exponents"]) < 0.01 * alone, direction


def test_a_contact_log_gives_the_stiffness_with_an_interval_that_holds_the_truth(tmp_path):
    log = write_contact_log(tmp_path / "c.csv", [50.0], 0.3, [0.1], surface_column=True)
    code, out = _identify(tmp_path, log)
    assert code == 0
    data = json.loads((out / "identify.json").read_text())["contact"]
    lo, hi = data["stiffness"]["interval"]
    assert lo < 50.0 < hi and abs(data["stiffness"]["value"] / 50 - 1) < 0.01
    dlo, dhi = data["damping"]["interval"]
    assert dlo < 0.3 < dhi and data["damping"]["written"] == data["damping"]["value"]
    low, high = data["suggested_stiffness_range"]
    assert low < 50.0 < high and data["presses_consistent"] is True
    spec = spec_from_mapping(tomllib.loads((out / "identified.toml").read_text()))
    assert spec.environment.stiffness_range == (low, high)
    assert spec.environment.stiffness == data["stiffness"]["value"]


def test_presses_on_spots_of_different_stiffness_widen_the_suggested_range(tmp_path):
    """Three spots (40, 60 and 50 N m/rad, surfaces at three heights, none given): each press is
    fitted with its own surface and the suggested range covers all three spots."""
    log = write_contact_log(tmp_path / "c3.csv", [40.0, 60.0, 50.0], 0.3, [0.1, 0.12, 0.095])
    code, out = _identify(tmp_path, log, "--set", "identify.stiffness_margin=1.0")
    assert code == 0
    data = json.loads((out / "identify.json").read_text())["contact"]
    low, high = data["suggested_stiffness_range"]
    assert low < 40.0 and high > 60.0
    stiffnesses = sorted(p["stiffness"] for p in data["presses"])
    assert stiffnesses[0] == pytest.approx(40.0, rel=0.02) and stiffnesses[-1] == pytest.approx(60.0, rel=0.02)
    assert not data["surface"]["known"]
    assert data["presses_consistent"] is False  # 40, 60, 50 are not one stiffness


def test_a_contact_log_with_speed_and_unused_columns(tmp_path):
    """A contact log that also logged command and current: they are named as not used; the motor
    speed column (times the speed ratio) replaces differentiating position."""
    log = write_contact_log(tmp_path / "c.csv", [50.0], 0.3, [0.1], surface_column=True)
    lines = log.read_text().splitlines()
    t = np.array([float(line.split(",")[0]) for line in lines[1:]])
    speed = 0.01 * np.pi * np.sin(np.pi * t) + 0.006 * np.pi * np.cos(6 * np.pi * t)  # the press's ω, n = 1
    log.write_text("\n".join([lines[0] + ",speed,command,current"]
                             + [f"{line},{float(w)!r},0.0,0.0" for line, w in zip(lines[1:], speed)]) + "\n")
    code, out = _identify(tmp_path, log)
    assert code == 0
    data = json.loads((out / "identify.json").read_text())
    assert data["log"]["ignored_columns"] == ["command", "current"]
    assert data["contact"]["speed_source"].startswith("speed column")
    lo, hi = data["contact"]["damping"]["interval"]
    assert lo < 0.3 < hi


def _rows(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def _good_rows(count=400, command=lambda k: 5.0 if (k // 40) % 2 else -5.0):
    return [(k * 1e-3, command(k), 0.01 * np.sin(k / 30)) for k in range(count)]


BAD_LOGS = {
    "too short": ("time,command,speed", _good_rows(50), "at least 140 rows"),
    "constant command": ("time,command,speed", _good_rows(command=lambda k: 2.0), "a command that varies"),
    "nan": ("time,command,speed", _good_rows()[:10] + [(0.01, "nan", 0.0)] + _good_rows()[11:],
            "line 12"),
    "time goes back": ("time,command,speed", _good_rows()[:20] + [(0.0, 1.0, 0.0)] + _good_rows()[21:],
                       "line 22"),
    "unknown column": ("time,command,speed,voltage", [r + (1.0,) for r in _good_rows()], "unknown 'voltage'"),
    "saturated command": ("time,command,speed", _good_rows(command=lambda k: 24.0 if (k // 40) % 2 else -5.0),
                          "saturation"),
    "no measured signal": ("time,command", [r[:2] for r in _good_rows()], "at least one of position, speed"),
    "no contact": ("time,torque,position", [(k * 1e-3, 0.0, 0.01 * k) for k in range(100)], "rows in contact"),
    "constant measured signal": ("time,command,speed", [r[:2] + (0.25,) for r in _good_rows()], "a speed that varies"),
    "torque without position": ("time,torque,command", [(k * 1e-3, 0.1, 1.0) for k in range(100)],
                                "torque and position columns"),
    "a gap in the log": ("time,command,speed", _good_rows()[:200] + [(r[0] + 0.5,) + r[1:] for r in _good_rows()[200:]],
                         "split the log at the gap"),
    "never out of contact": ("time,torque,position", [(k * 1e-3, 0.5 + 0.01 * k, 0.01 * k) for k in range(100)],
                             "rows out of contact"),
    "torque falling with penetration": ("time,torque,position",
                                        [(k * 1e-3, max(0.0, 0.9 - 0.01 * k) if k > 30 else 0.0, 0.01 * k)
                                         for k in range(100)], "torque rising with penetration"),
    "negative torque": ("time,torque,position", [(k * 1e-3, -0.1 if k > 30 else 0.0, 0.01 * k) for k in range(100)],
                        "pressing must read positive torque"),
}


@pytest.mark.parametrize("case", sorted(BAD_LOGS))
def test_a_bad_log_exits_2_names_the_problem_and_writes_nothing(tmp_path, capsys, case):
    header, rows, expected = BAD_LOGS[case]
    log = _rows(tmp_path / "log.csv", header, rows)
    out = tmp_path / "out"
    assert main(["identify", "--data", str(log), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert expected in err and str(log) in err, err
    assert "np.float64(" not in err and "np.int64(" not in err, err  # numbers as written, not numpy reprs
    assert not out.exists()


def test_a_free_space_log_with_a_torque_column_is_read_as_told(tmp_path, capsys):
    """A torque column makes a log a contact log unless --kind free-space says otherwise; then the
    torque is named as not used and the motor is fitted."""
    log = write_free_space_log(tmp_path / "t.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=800,
                               amplitude=3.0, hold=40, noise=5e-4, signals=("position", "speed", "current"))
    lines = log.read_text().splitlines()
    log.write_text("\n".join([lines[0] + ",torque"] + [line + ",0.0" for line in lines[1:]]) + "\n")
    code, out = _identify(tmp_path, log, "--spec", HARMONIC)
    assert code == 2 and "--kind free-space" in capsys.readouterr().err and not out.exists()
    code, out = _identify(tmp_path, log, "--spec", HARMONIC, "--kind", "free-space", "--set", "identify.multistart=1")
    assert code == 0
    data = json.loads((out / "identify.json").read_text())
    assert data["kind"] == "free_space" and data["log"]["ignored_columns"] == ["torque"]


def test_a_log_in_milliseconds_is_refused_by_the_cost_limits_before_any_fit(tmp_path, capsys):
    """Time logged in ms makes every interval a thousand times too long: the RK4 would need about
    700 substeps per interval, whose derivatives exceed memory_gib; refused with the hint, exit 2,
    nothing written. With the substep limit lowered, the substep refusal names the log's line."""
    log = write_free_space_log(tmp_path / "ms.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=3000,
                               amplitude=3.0, hold=40, noise=5e-4)
    _rewrite(log, "time", lambda t: t * 1000.0)
    code, out = _identify(tmp_path, log, "--spec", HARMONIC)
    err = capsys.readouterr().err
    assert code == 2 and "memory_gib = 4" in err and "is time in seconds?" in err, err
    assert not out.exists()
    code, out = _identify(tmp_path, log, "--spec", HARMONIC, "--limit", "substeps=100")
    err = capsys.readouterr().err
    assert code == 2 and "the limit is substeps = 100" in err and f"of {log}" in err, err
    assert not out.exists()


def test_a_speed_of_the_other_sign_is_refused_by_name(tmp_path, capsys):
    """A drive that counts speed the other way: refused naming the column, before any fit (which
    would otherwise end in negative parameters)."""
    log = write_free_space_log(tmp_path / "s.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=800,
                               amplitude=3.0, hold=40, noise=5e-4)
    _rewrite(log, "speed", lambda speed: -speed)
    code, out = _identify(tmp_path, log, "--spec", HARMONIC)
    err = capsys.readouterr().err
    assert code == 2 and "column speed" in err and "negate the column" in err, err
    assert not out.exists()


def test_a_surface_column_that_is_off_is_refused(tmp_path, capsys):
    """The logged surface 2 mrad above the real one: many rows press without being past it."""
    log = write_contact_log(tmp_path / "c.csv", [50.0], 0.3, [0.1], surface_column=True)
    _rewrite(log, "surface", lambda surface: surface + 0.002)
    code, out = _identify(tmp_path, log)
    err = capsys.readouterr().err
    assert code == 2 and "not past the surface" in err and "columns torque, position, surface" in err, err
    assert not out.exists()


def test_noise_dips_do_not_split_a_press_and_short_touches_are_listed(tmp_path):
    """Torque noise of 20 mN m (ten times the contact threshold) on a 50 N m/rad press, and a
    15-row touch elsewhere: the noise does not make fragments that ruin the range (every press
    used has an interval above 0, the range holds 50 and stays within a factor of 2 of it), and the
    short touch is named as not used."""
    log = write_contact_log(tmp_path / "c.csv", [50.0], 0.3, [0.1], noise=0.02, seed=11)
    lines = log.read_text().splitlines()
    t_end = float(lines[-1].split(",")[0])
    touch = [f"{t_end + 0.1 + k * 1e-3!r},{0.5!r},{0.2 + 1e-4 * k!r}" for k in range(15)]
    rest = [f"{t_end + 0.2 + k * 1e-3!r},0.0,0.0" for k in range(40)]
    log.write_text("\n".join(lines + touch + rest) + "\n")
    code, out = _identify(tmp_path, log)
    assert code == 0
    data = json.loads((out / "identify.json").read_text())["contact"]
    low, high = data["suggested_stiffness_range"]
    assert 25.0 < low < 50.0 < high < 100.0, (low, high)
    assert all(p["stiffness_interval"][0] > 0 for p in data["presses"] if p["usable"])
    # the touch (with any noise rows just before it that exceed the lower hysteresis level)
    assert any(15 <= d["rows"] < 20 and t_end - 0.01 <= d["start_time"] <= t_end + 0.1 + 1e-9
               for d in data["dropped_presses"]), data["dropped_presses"]


def test_a_press_at_constant_speed_fits_the_stiffness_without_the_damping(tmp_path):
    """Into the surface at a constant 10 mrad/s: D_e cannot be told from the surface position, so
    it is left out, K_e comes back, and identified.toml keeps the spec's damping, saying why."""
    t = np.arange(0.0, 2.0, 1e-3)
    theta = 0.09 + 0.01 * t
    torque = np.where(theta > 0.1, 50.0 * (theta - 0.1) + 0.3 * 0.01, 0.0)
    log = _rows(tmp_path / "ramp.csv", "time,torque,position", zip(t, torque, theta))
    code, out = _identify(tmp_path, log)
    assert code == 0
    data = json.loads((out / "identify.json").read_text())["contact"]
    assert data["stiffness"]["value"] == pytest.approx(50.0, rel=1e-6)
    assert data["damping"]["value"] is None and "constant speed" in data["damping"]["note"]
    spec = spec_from_mapping(tomllib.loads((out / "identified.toml").read_text()))
    assert spec.environment.damping == load_spec(None, []).environment.damping


def test_an_unreadable_log_and_an_earlier_run_left_as_it_was(tmp_path, capsys):
    out = tmp_path / "out"
    log = write_contact_log(tmp_path / "c.csv", [50.0], 0.3, [0.1], surface_column=True)
    assert main(["identify", "--data", str(log), "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["identify", "--data", str(tmp_path / "missing.csv"), "--out", str(out)]) == 2
    assert "a readable UTF-8 CSV file" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.parametrize("setting, expected", [
    ("identify.parameters=[\"motor.mass\"]", "identify.parameters[0] = 'motor.mass'"),
    ("identify.parameters=[\"motor.emf_constant\"]", "emf_equals_torque_constant"),
    ("identify.confidence=1.0", "identify.confidence"),
    ("motor.damping=0.0", "motor.damping = 0.0 is invalid: expected a positive start"),
    ("identify.parameters=[\"loads.coulomb_friction\"]", "loads.coulomb_friction = 0.0 is invalid: expected a positive"),
])
def test_bad_identify_settings_are_refused_by_name(tmp_path, capsys, setting, expected):
    log = write_free_space_log(tmp_path / "tb.csv", TEXTBOOK_TRUTH, rows=400)
    assert main(["identify", "--data", str(log), "--out", str(tmp_path / "o"), "--set", setting]) == 2
    assert expected in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_log_only_a_negative_parameter_explains_is_a_failed_run(tmp_path, capsys):
    """A joint whose motor damping would have to be negative (b_m = -3e-5, the link's damping
    keeping the axis stable): the fit ends at b_m < 0, which is not an estimate: the run fails with
    exit 2 naming the parameter and its value, and writes nothing."""
    truth = (HD_TRUTH[0], -3e-5, *HD_TRUTH[2:])
    log = write_free_space_log(tmp_path / "neg.csv", truth, n=0.01, link=HD_LINK, dt=1e-4, rows=1500,
                               amplitude=3.0, hold=40, noise=5e-4, seed=16)
    code = main(["identify", "--data", str(log), "--out", str(tmp_path / "o"), "--spec", HARMONIC,
                 "--set", "identify.multistart=2"])
    err = capsys.readouterr().err
    assert code == 2 and "needs motor.damping = -3" in err and "not a physical value" in err, err
    assert not (tmp_path / "o").exists()


def test_a_fit_that_converges_from_no_start_is_a_failed_run(tmp_path, capsys):
    log = write_free_space_log(tmp_path / "tb.csv", TEXTBOOK_TRUTH, rows=400)
    code = main(["identify", "--data", str(log), "--out", str(tmp_path / "o"), "--set", "identify.max_iterations=1",
                 "--set", "identify.multistart=2"])
    assert code == 2
    assert "converged from none of the 2 starts" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # (the log's own squares: the point)
def test_a_log_near_overflow_and_a_very_wide_row_are_clean_errors(tmp_path, capsys):
    """From the hostile re-check: position = 1e300 x command was a LinAlgError traceback; a row of
    10 million fields was echoed whole into the message (50 MB on stderr)."""
    t = np.arange(0.0, 2.0, 0.001)
    huge = tmp_path / "huge.csv"
    huge.write_text("time,command,position\n" + "".join(f"{a},{np.sin(3 * a)},{1e300 * np.sin(3 * a)}\n" for a in t))
    assert main(["identify", "--data", str(huge), "--out", str(tmp_path / "h")]) == 2
    err = capsys.readouterr().err
    assert "a log whose values a least-squares fit can take" in err and "Traceback" not in err
    wide = tmp_path / "wide.csv"
    wide.write_text("time,command,position\n" + ",".join(["1"] * 200_000) + "\n")
    assert main(["identify", "--data", str(wide), "--out", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err
    assert "line 2" in err and "characters) is invalid" in err and len(err) < 2_000, len(err)
