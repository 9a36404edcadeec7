"""`report --run` and `signoff` through cli.main."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from fuzzimp import cli
from tests.test_cli_design import SMALL

SHIPPED = Path(__file__).resolve().parents[2] / "specs" / "default.design.json"

QUICK = ["--set", "verify.grid_points=5", "--set", "verify.monte_carlo_samples=4", "--set", "scenario.duration=5"]


@pytest.mark.slow
@pytest.mark.acceptance
def test_signoff_writes_everything_and_report_rerenders(tmp_path, capsys):
    out = tmp_path / "so"
    assert cli.main(["signoff", "--no-design", "--out", str(out), "--reproduce", *QUICK]) == 1  # the seed fails
    text = capsys.readouterr().out
    assert "NOT SIGNED OFF" in text and "\nREPRODUCED: " in text  # its recomputation: the same verdict
    for name in ("verdict.json", "junit.xml", "traces.npz", "report.html", "report.pdf"):
        assert (out / name).stat().st_size > 0
    # the report drawn inside the signoff's transaction names the manifest that transaction wrote
    html = (out / "report.html").read_text()
    manifest = json.loads((out / "manifest.json").read_text())
    assert "none: this folder" not in html and "written by `fimp signoff`" in html
    listed = ", ".join(sorted(n for n in manifest["files"] if not n.startswith("report.")))
    assert f"{listed} match their recorded SHA-256" in html
    assert json.loads((out / "verdict.json").read_text())["passed"] is False
    (out / "report.html").unlink()
    assert cli.main(["report", "--run", str(out)]) == 0
    assert "NOT SIGNED OFF" in (out / "report.html").read_text()


def test_report_on_a_missing_or_corrupt_folder_exits_2(tmp_path, capsys):
    assert cli.main(["report", "--run", str(tmp_path / "nope")]) == 2
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "verdict.json").write_text("{not json")
    assert cli.main(["report", "--run", str(bad)]) == 2
    assert "verdict.json" in capsys.readouterr().err
    assert not (bad / "report.html").exists()


@pytest.mark.slow
def test_signoff_of_the_shipped_design_is_signed_off(tmp_path, capsys):
    out = tmp_path / "ok"
    assert cli.main(["signoff", "--design", str(SHIPPED), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "SIGNED OFF" in text and "NOT SIGNED OFF" not in text
    verdict = json.loads((out / "verdict.json").read_text())
    assert verdict["passed"] is True
    assert json.loads((out / "design.json").read_text()) == json.loads(SHIPPED.read_text())
    html = (out / "report.html").read_text()
    assert "SIGNED OFF" in html and "NOT SIGNED OFF" not in html
    assert "Parameters from design.json" in html
    # The optimisation section shows design.json's own numbers (the report never recomputes).
    record = json.loads(SHIPPED.read_text())
    assert "Design optimisation" in html and record["solver"]["status"] in html
    for goal in record["goals"][0]["goals"].values():
        assert f'data-value="{goal["value"]!r}"' in html
    # ... and the page with its design sections renders in a real browser without console errors.
    from tests.reports.test_report import _chromium, _console_messages

    assert _console_messages(_chromium(out / "report.html", tmp_path / "shot.png", tmp_path / "profile")) == []


def test_signoff_design_stage_with_infeasible_goals_is_not_signed_off(tmp_path, capsys):
    out = tmp_path / "inf"
    out.mkdir()
    shutil.copyfile(SHIPPED, out / "design.json")  # an earlier run's design must not survive
    args = ["signoff", "--out", str(out), *SMALL, "--set", "goals.max_overshoot_pct=0.01",
            "--set", "verify.monte_carlo_samples=4"]
    assert cli.main(args) == 1
    text = capsys.readouterr().out
    assert "stage 1/3" in text or "INFEASIBLE" in text
    assert "NOT SIGNED OFF" in text
    assert (out / "design.infeasible.json").exists() and not (out / "design.json").exists()
    verdict = json.loads((out / "verdict.json").read_text())
    check = next(c for c in verdict["checks"] if c["name"] == "design_feasible")
    assert check["passed"] is False and "max_overshoot_pct" in check["reason"]
    assert "NOT SIGNED OFF" in (out / "report.html").read_text()


def test_signoff_rejects_design_and_no_design_together(tmp_path, capsys):
    assert cli.main(["signoff", "--no-design", "--design", str(SHIPPED), "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_fuzzy_run_records_its_fis_and_the_report_draws_it(tmp_path, capsys):
    import numpy as np

    from fuzzimp.design.model.damping import physical_fis
    from fuzzimp.design.fuzzy import evaluate
    from fuzzimp.design.spec import Spec

    out = tmp_path / "fz"
    # the seed fails eq. 22; the worst-case search (tests/verify/test_search.py) is not this test's subject
    assert cli.main(["verify", "--out", str(out), *QUICK, "--set", "fuzzy.enabled=true",
                     "--set", "verify.search_starts=0"]) == 1
    record = json.loads((out / "fuzzy.json").read_text())
    fis = physical_fis(Spec().fuzzy)
    # Figure 3 of the seed, rows E, columns EC, as the engine's rule base says
    names = [t.name for t in fis.outputs[0].terms]
    for rule in fis.rules:
        i, j = rule.antecedent
        assert record["rule_table"][i - 1][j - 1] == names[rule.consequent[0] - 1]
    x, y, z = (np.array(record["surface"][k]) for k in ("x", "y", "z"))
    probe = evaluate(fis, np.array([[x[3], y[30]], [x[20], y[20]]]), mode="matlab")[:, 0]
    np.testing.assert_allclose([z[30, 3], z[20, 20]], probe, rtol=0, atol=1e-12)
    assert cli.main(["report", "--run", str(out)]) == 0
    html = (out / "report.html").read_text()
    assert "Fuzzy control surface" in html and "recorded in fuzzy.json" in html and ">PB<" in html
    # Without the record (a folder from an older version) the report says what is missing.
    saved = (out / "fuzzy.json").read_text()
    (out / "fuzzy.json").unlink()
    (out / "manifest.json").unlink()  # an older version wrote no manifest either
    assert cli.main(["report", "--run", str(out)]) == 0
    assert "The verified spec enables fuzzy damping" in (out / "report.html").read_text()
    (out / "fuzzy.json").write_text(saved)
    # A fixed-damping run into the same folder drops the stale FIS and report, and the new
    # report says fixed.
    assert cli.main(["verify", "--out", str(out), *QUICK]) == 1
    assert not (out / "fuzzy.json").exists() and not (out / "report.html").exists()
    assert cli.main(["report", "--run", str(out)]) == 0
    assert "fuzzy.enabled = false" in (out / "report.html").read_text()
    # A corrupt fuzzy.json is a clear error, exit 2.
    (out / "fuzzy.json").write_text("[1, 2")
    assert cli.main(["report", "--run", str(out)]) == 2
    assert "fuzzy.json" in capsys.readouterr().err
