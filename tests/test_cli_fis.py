"""`fis export / eval / show` in-process."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from fuzzimp import cli
from fuzzimp.design.model.damping import damping_fis, physical_fis
from fuzzimp.design.fuzzy import evaluate, parse_fis
from fuzzimp.design.spec import Fuzzy


def test_physical_fis_is_the_scaled_normalised_fis():
    f = Fuzzy(enabled=True, error_range=0.04, change_range=0.3, output_gain=0.7)
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (50, 2))
    phys = evaluate(physical_fis(f), x * [0.04, 0.3], mode="matlab")[:, 0]
    norm = evaluate(damping_fis(f), x, mode="matlab")[:, 0]
    np.testing.assert_allclose(phys, 0.7 * norm, rtol=0, atol=1e-12)


def test_export_round_trips(tmp_path, capsys):
    out = tmp_path / "ctl.fis"
    assert cli.main(["fis", "export", str(out), "--set", "fuzzy.output_gain=0.3"]) == 0
    fis = parse_fis(out.read_text())
    assert fis == physical_fis(Fuzzy(output_gain=0.3))
    assert len(fis.rules) == 49


def test_eval_matches_the_engine(tmp_path, capsys):
    fis_path = tmp_path / "ctl.fis"
    cli.main(["fis", "export", str(fis_path)])
    capsys.readouterr()
    x = np.array([[0.01, 0.1], [-0.05, 0.5], [0.0, 0.0]])
    csv = tmp_path / "in.csv"
    csv.write_text("force_error,change_of_error\n" + "\n".join(f"{a},{b}" for a, b in x) + "\n")
    for mode in ("matlab", "exact"):
        assert cli.main(["fis", "eval", str(fis_path), "--csv", str(csv), "--mode", mode]) == 0
        lines = capsys.readouterr().out.strip().splitlines()
        assert lines[0] == "damping"
        got = np.array([float(v) for v in lines[1:]])
        np.testing.assert_allclose(got, evaluate(parse_fis(fis_path.read_text()), x, mode=mode)[:, 0], rtol=1e-15)


def test_eval_rejects_a_malformed_fis_with_its_line(tmp_path, capsys):
    bad = tmp_path / "bad.fis"
    bad.write_text("[System]\nName='x'\nType='sugeno'\n")
    csv = tmp_path / "in.csv"
    csv.write_text("a,b\n1,2\n")
    assert cli.main(["fis", "eval", str(bad), "--csv", str(csv)]) == 2
    err = capsys.readouterr().err
    assert "bad.fis:3" in err and "sugeno" in err


@pytest.mark.parametrize(("content", "fragment"), [
    ("x\n1\n", "missing force_error, change_of_error; unknown 'x'"),
    ("E,EC\n1,2\n", "unknown 'E', 'EC'"),
    ("force_error,force_error\n1,2\n", "missing change_of_error; repeated force_error"),
    ("force_error,change_of_error,extra\n1,2,3\n", "unknown 'extra'"),
    ("0.01,0.1\n0.02,0.2\n", "the first row is numbers"),
    ("force_error,change_of_error\n1,zz\n", "finite numbers"),
    ("force_error,change_of_error\n1,nan\n", "finite numbers"),
    ("force_error,change_of_error\n1\n", "2 finite numbers"),
    (b"force_error,change_of_error\n\xff,1\n", "UTF-8"),
])
def test_eval_rejects_bad_csv_naming_the_problem(tmp_path, capsys, content, fragment):
    fis_path = tmp_path / "ctl.fis"
    cli.main(["fis", "export", str(fis_path)])
    csv = tmp_path / "in.csv"
    (csv.write_bytes if isinstance(content, bytes) else csv.write_text)(content)
    assert cli.main(["fis", "eval", str(fis_path), "--csv", str(csv)]) == 2
    assert fragment in capsys.readouterr().err


def _rows(text: str) -> np.ndarray:
    return np.array([[float(v) for v in line.split(",")] for line in text.strip().splitlines()[1:]])


def test_eval_matches_columns_by_name_in_any_order(tmp_path, capsys):
    fis_path = tmp_path / "ctl.fis"
    cli.main(["fis", "export", str(fis_path)])
    x = np.array([[0.01, 0.1], [-0.03, 0.4], [0.02, -0.2]])
    in_order, swapped, headerless = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    in_order.write_text("force_error,change_of_error\n" + "\n".join(f"{a},{b}" for a, b in x) + "\n")
    swapped.write_text(" change_of_error , force_error\n" + "\n".join(f"{b},{a}" for a, b in x) + "\n")
    headerless.write_text("\n".join(f"{a},{b}" for a, b in x) + "\n")
    capsys.readouterr()
    results = []
    for path, extra in ((in_order, []), (swapped, []), (headerless, ["--no-header"])):
        assert cli.main(["fis", "eval", str(fis_path), "--csv", str(path), *extra]) == 0
        results.append(_rows(capsys.readouterr().out))
    expected = evaluate(parse_fis(fis_path.read_text()), x, mode="matlab")
    for got in results:
        np.testing.assert_array_equal(got, expected)


def test_eval_warns_about_inputs_outside_their_range_and_writes_to_a_file(tmp_path, capsys):
    fis_path = tmp_path / "ctl.fis"
    cli.main(["fis", "export", str(fis_path)])  # force_error on [-0.05, 0.05]
    csv, out = tmp_path / "in.csv", tmp_path / "out" / "result.csv"
    csv.write_text("force_error,change_of_error\n0.2,0.1\n-0.3,0.1\n0.0,0.0\n")
    capsys.readouterr()
    assert cli.main(["fis", "eval", str(fis_path), "--csv", str(csv), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "2 of 3 rows have force_error outside its range [-0.05, 0.05]" in captured.err
    assert captured.out == ""
    assert out.read_text().splitlines()[0] == "damping" and len(_rows(out.read_text())) == 3


def test_eval_help_says_what_the_csv_holds(capsys):
    assert cli.main(["fis", "eval", "--help"]) == 0
    text = capsys.readouterr().out
    assert "names the FIS inputs" in text and "--no-header" in text and "matlab (default)" in text
    assert "stdout" in text and "--out" in text


@pytest.mark.parametrize("command", [["fis", "eval", "{fis}", "--csv", "{csv}"], ["fis", "show", "{fis}"]])
def test_a_closed_pipe_ends_quietly(tmp_path, command):
    """``fimp fis eval … | head -2``: the reader goes away; no 'Broken pipe' error, exit 0."""
    fis_path, csv = tmp_path / "ctl.fis", tmp_path / "in.csv"
    cli.main(["fis", "export", str(fis_path)])
    csv.write_text("force_error,change_of_error\n" + "0.01,0.1\n" * 20000)
    args = [a.format(fis=fis_path, csv=csv) for a in command]
    proc = subprocess.run(f"{sys.executable} -m fuzzimp.cli {' '.join(args)} | head -1; exit ${{PIPESTATUS[0]}}",
                          shell=True, executable="/bin/bash", capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "Broken pipe" not in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stdout.splitlines()) == 1


def test_export_names_what_it_wrote(tmp_path, capsys):
    out = tmp_path / "ctl.fis"
    assert cli.main(["fis", "export", str(out)]) == 0
    message = capsys.readouterr().out
    fis = parse_fis(out.read_text())
    for v in (*fis.inputs, *fis.outputs):
        assert v.name in message  # the names the file uses: force_error, change_of_error, damping


def test_unreadable_fis_file(tmp_path, capsys):
    assert cli.main(["fis", "show", str(tmp_path / "missing.fis")]) == 2
    assert "missing.fis" in capsys.readouterr().err


def test_show_writes_plots(tmp_path, capsys):
    fis_path = tmp_path / "ctl.fis"
    cli.main(["fis", "export", str(fis_path)])
    out = tmp_path / "show"
    assert cli.main(["fis", "show", str(fis_path), "--out", str(out)]) == 0
    assert "49 rules" in capsys.readouterr().out
    assert (out / "memberships.png").stat().st_size > 10_000
    assert (out / "surface.png").stat().st_size > 10_000
