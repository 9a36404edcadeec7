"""The sign-off report: rendered in real headless Chromium, PDF text read back with pdftotext.

One real run folder is built per session with ``cli.main(["verify", ...])`` on a reduced grid.
Chromium and poppler-utils are required: a missing tool FAILS the tests with an install hint
(CI installs them: ``apt-get install -y chromium poppler-utils``), it never skips them.
"""

from __future__ import annotations

import base64
import hashlib
import html
import io
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fuzzimp import cli
from fuzzimp.design.requirements import requirement
from fuzzimp.errors import RunFolderError
from fuzzimp.reports.content import WEIGHT_SUFFIX
from fuzzimp.reports.formatting import NOT_COMPUTABLE, format_margin, format_margin_percent, format_number
from fuzzimp.reports.html import CONTENT_SECURITY_POLICY
from fuzzimp.reports.report import REPORT_HTML, REPORT_PDF, render_report
from fuzzimp.reports.rundir import MANIFEST, manifest_problems, read_manifest
from fuzzimp.verify.verdict import Check

# Fuzzy damping over a wide range: exercises the B(k) and fixed-vs-fuzzy plots, and the LMI check
# fails at low stiffness, so the verdict holds a null (non-finite) value the report must render.
VERIFY_ARGS = ["--set", "verify.grid_points=9", "--set", "verify.monte_carlo_samples=8",
               "--set", "scenario.duration=5", "--set", "fuzzy.enabled=true", "--set", "fuzzy.operators=smooth"]
WINDOW = (1280, 2000)
MIN_SCREENSHOT_COLOURS = 64  # a blank or unstyled page has a handful
MIN_INK_FRACTION = 0.05  # share of non-white pixels in the first screen
MIN_PDF_IMAGES = 7  # force responses, goal sweeps, stability, poles, Bode, Monte Carlo, LMI
TOOL_TIMEOUT_S = 120
INSTALL_HINT = "install it with `apt-get install -y chromium poppler-utils` (CI does)"
SHIPPED_DESIGN = Path(__file__).resolve().parents[2] / "specs" / "default.design.json"


def _tool(*names: str) -> str:
    for name in names:
        path = shutil.which(name)
        if path:
            return path
    pytest.fail(f"{names[0]} is not installed: {INSTALL_HINT}")


# ---------------------------------------------------------------- fixtures


@pytest.fixture(scope="session")
def run_folder(tmp_path_factory) -> Path:
    """A real (failing) verification run folder, built once."""
    out = tmp_path_factory.mktemp("verify") / "run"
    assert cli.main(["verify", "--out", str(out), *VERIFY_ARGS]) == 1  # the seed's parameters fail checks
    return out


def _copy(run_folder: Path, target: Path, manifest: bool = False) -> Path:
    """A copy of the run folder without its report. Without its manifest by default: the tests
    edit files, and a manifest refuses any edit before the check under test sees it
    (test_a_folder_edited_after_its_run_is_refused covers that)."""
    ignored = ("report.*",) if manifest else ("report.*", MANIFEST)
    shutil.copytree(run_folder, target, ignore=shutil.ignore_patterns(*ignored))
    return target


@pytest.fixture(scope="session")
def rendered(run_folder, tmp_path_factory) -> tuple[Path, Path, dict, dict]:
    """report.html, report.pdf of the failing run, its verdict.json, and the input files' SHA-256."""
    folder = _copy(run_folder, tmp_path_factory.mktemp("failing") / "run", manifest=True)
    inputs = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir()}
    html_path, pdf_path = render_report(folder)
    return html_path, pdf_path, json.loads((folder / "verdict.json").read_text()), inputs


# Loose goals and a damping range above eq. 22's requirement: every check of a real verification
# passes (fuzzy B(k), so the B(k) and fixed-vs-fuzzy plots are drawn). The range certificate proves
# the nominal plant: over the tolerance box a fuzzy law takes minutes (docs/verify.md).
PASSING_ARGS = ["--set", "verify.box_certificate=false", "--set", "verify.grid_points=9", "--set", "verify.monte_carlo_samples=8",
                "--set", "scenario.duration=5", "--set", "fuzzy.enabled=true", "--set", "fuzzy.operators=smooth",
                "--set", "fuzzy.damping_min=1.5", "--set", "fuzzy.damping_max=2.0", "--set", "impedance.damping=1.6",
                "--set", "goals.max_overshoot_pct=1000", "--set", "goals.peak_torque=1",
                "--set", "goals.settling_time=100", "--set", "goals.steady_state_error=1", "--set", "goals.iae=10"]


@pytest.fixture(scope="session")
def passing(tmp_path_factory) -> tuple[Path, Path, dict]:
    """A real verification that passes every check; a check title and worst case carry markup
    (text fields the audit does not judge), which the report must escape."""
    folder = tmp_path_factory.mktemp("passing") / "run"
    assert cli.main(["verify", "--out", str(folder), *PASSING_ARGS]) == 0
    verdict = json.loads((folder / "verdict.json").read_text())
    verdict["checks"][0]["title"] = "A <b>bold</b> title & <script>alert(1)</script>"
    verdict["checks"][0]["worst_case"] = "<u>here</u>"
    (folder / "verdict.json").write_text(json.dumps(verdict))
    (folder / MANIFEST).unlink()  # edited by hand: no longer the run's own files
    html_path, pdf_path = render_report(folder)
    return html_path, pdf_path, verdict


def _pdf_text(pdf_path: Path) -> str:
    result = subprocess.run([_tool("pdftotext"), "-layout", str(pdf_path), "-"], capture_output=True, text=True,
                            timeout=TOOL_TIMEOUT_S, check=True)
    return result.stdout


def _chromium(page: Path, shot: Path, profile: Path) -> str:
    """Screenshot ``page``; return Chromium's stderr (console messages are logged there)."""
    result = subprocess.run(
        [_tool("chromium", "chromium-browser", "google-chrome"), "--headless", "--no-sandbox", "--disable-gpu",
         "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
         f"--screenshot={shot}", f"--window-size={WINDOW[0]},{WINDOW[1]}", page.resolve().as_uri()],
        capture_output=True, text=True, timeout=TOOL_TIMEOUT_S, check=False)
    assert shot.is_file(), f"chromium wrote no screenshot (exit {result.returncode}):\n{result.stderr[-3000:]}"
    return result.stderr


def _console_messages(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if ":CONSOLE" in line]


class _Collect(HTMLParser):
    """Elements carrying data-check attributes, the banner, images and every src/href."""

    def __init__(self) -> None:
        super().__init__()
        self.cells: list[dict] = []
        self.banner: dict | None = None
        self.images: list[str] = []
        self.links: list[str] = []
        self.scripts = 0
        self._open: dict | None = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "script":
            self.scripts += 1
        for key in ("src", "href"):
            if key in attrs:
                self.links.append(attrs[key])
        if tag == "img":
            self.images.append(attrs.get("src", ""))
        if attrs.get("id") == "banner":
            self.banner = attrs
        if "data-check" in attrs:
            self._open = {**attrs, "text": ""}

    def handle_data(self, data):
        if self._open is not None:
            self._open["text"] += data

    def handle_endtag(self, tag):
        if self._open is not None and tag in ("td", "th"):
            self.cells.append(self._open)
            self._open = None


def _parse(html_path: Path) -> _Collect:
    parser = _Collect()
    parser.feed(html_path.read_text(encoding="utf-8"))
    return parser


# ---------------------------------------------------------------- formatting rule


def test_number_format_rule():
    assert format_number(0.07121244586351119) == "0.0712124"
    assert format_number(10000.0) == "10000"
    assert format_number(None) == NOT_COMPUTABLE
    assert format_number(float("inf")) == NOT_COMPUTABLE
    assert format_margin(84.64, 20.0, "<=", "%") == "-64.64 %"
    assert format_margin(20.82, 6.0, ">=", "dB") == "+14.82 dB"
    assert format_margin_percent(1.5, 3.0, "<=") == "+50 %"
    assert format_margin(None, 1.0, "<") == "—"


# ---------------------------------------------------------------- HTML


def test_both_files_written_without_staging_leftovers(rendered):
    html_path, pdf_path, _, _ = rendered
    assert html_path.name == REPORT_HTML and pdf_path.name == REPORT_PDF
    assert html_path.stat().st_size > 10_000 and pdf_path.read_bytes().startswith(b"%PDF-")
    assert not [p for p in html_path.parent.iterdir() if p.name.startswith(".")]


def test_html_is_self_contained(rendered):
    html_path = rendered[0]
    page = _parse(html_path)
    assert page.scripts == 0
    assert all(link.startswith(("data:image/png;base64,", "#")) for link in page.links), page.links
    assert "url(" not in html_path.read_text(encoding="utf-8")
    assert CONTENT_SECURITY_POLICY in html_path.read_text(encoding="utf-8")
    assert len(page.images) >= MIN_PDF_IMAGES
    for src in page.images:
        with Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1]))) as image:
            image.verify()


def test_console_capture_sees_errors(tmp_path):
    """The harness itself: a page with a console error and a blocked fetch is caught."""
    canary = tmp_path / "canary.html"
    canary.write_text(f'<!DOCTYPE html><meta http-equiv="Content-Security-Policy" content="{CONTENT_SECURITY_POLICY}">'
                      '<img src="https://example.invalid/x.png"><p>canary</p>')
    assert _console_messages(_chromium(canary, tmp_path / "canary.png", tmp_path / "profile"))


def test_html_renders_in_chromium_without_console_errors(rendered, tmp_path):
    stderr = _chromium(rendered[0], tmp_path / "shot.png", tmp_path / "profile")
    assert _console_messages(stderr) == []
    with Image.open(tmp_path / "shot.png") as shot:
        rgb = np.asarray(shot.convert("RGB"))
    assert rgb.shape[:2] == (WINDOW[1], WINDOW[0])
    colours = np.unique(rgb.reshape(-1, 3), axis=0).shape[0]
    ink = np.mean(np.any(rgb < 245, axis=2))
    assert colours >= MIN_SCREENSHOT_COLOURS, f"only {colours} colours: blank page?"
    assert ink >= MIN_INK_FRACTION, f"only {ink:.1%} non-white pixels: blank page?"
    red = np.mean((rgb[..., 0] > 150) & (rgb[..., 1] < 80) & (rgb[..., 2] < 80))
    assert red > 0.001, "the NOT SIGNED OFF banner should be visible in the first screen"


def test_html_numbers_equal_verdict_json(rendered):
    html_path, _, verdict, _ = rendered
    by_name = {c["name"]: c for c in verdict["checks"]}
    cells = _parse(html_path).cells
    seen = set()
    for cell in cells:
        check, field = by_name[cell["data-check"]], cell["data-field"]
        if field in ("value", "limit"):
            assert json.loads(cell["data-json"]) == check[field]  # exact, from the data attribute
            shown = cell["text"].strip()
            if field == "value" and check["value_is_lower_bound"]:
                assert shown.startswith("≥ ")  # a search limit, marked as one
                shown = shown.removeprefix("≥ ")
            assert shown.startswith(format_number(check[field]))  # same rule in the visible text
            if check[field] is None:
                assert shown == NOT_COMPUTABLE
            else:
                assert float(shown.split()[0]) == pytest.approx(check[field], rel=1e-5)
            seen.add((check["name"], field))
        elif field == "passed":
            assert json.loads(cell["data-json"]) is check["passed"]
            assert cell["text"] == ("PASS" if check["passed"] else "FAIL")
        elif field.startswith("pass_rate."):
            rate = check["evidence"]["pass_rates"][field.removeprefix("pass_rate.")]
            assert json.loads(cell["data-json"]) == rate and cell["text"] == format_number(rate)
    assert seen >= {(name, f) for name in by_name for f in ("value", "limit")}
    assert any(c["value"] is None for c in verdict["checks"]), "fixture should exercise a null value"


def test_failing_verdict_is_not_signed_off_and_lists_failures_first(rendered):
    html_path, _, verdict, _ = rendered
    page = _parse(html_path)
    assert page.banner["data-verdict"] == "not-signed-off"
    text = html_path.read_text(encoding="utf-8")
    assert "NOT SIGNED OFF" in text
    results = [c["text"] for c in page.cells if c["data-field"] == "passed"]
    n_checks = len(verdict["checks"])
    table = results[:n_checks]  # the checks table comes first
    assert table == sorted(table, key=lambda r: r == "PASS"), "failing checks must come first"
    for check in verdict["checks"]:
        if not check["passed"]:
            assert check["reason"] and _html_escaped(check["reason"]) in text


def _html_escaped(text: str) -> str:
    return html.escape(text, quote=True)


def test_traceability_covers_every_goal(rendered):
    html_path, _, verdict, _ = rendered
    goals = [g for g in verdict["provenance"]["spec"]["goals"] if not g.endswith(WEIGHT_SUFFIX)]
    assert {f"sweep_{g}" for g in goals} == {c["name"] for c in verdict["checks"] if c["name"].startswith("sweep_")}
    cells = _parse(html_path).cells
    margins = {c["data-check"] for c in cells if c["data-field"] == "margin"}
    for goal in goals:
        assert f"sweep_{goal}" in margins
        assert any(c["data-field"] == f"pass_rate.{goal}" for c in cells)
    text = html_path.read_text(encoding="utf-8")
    for check in verdict["checks"]:
        if check["name"].startswith("sweep_"):
            expected = format_margin(check["value"], check["limit"], check["comparison"], check["unit"])
            assert _html_escaped(expected) in text
    for check in verdict["checks"]:  # each row names its requirement, from the one requirement table
        if not check["name"].startswith("sweep_"):
            assert _html_escaped(requirement(check["name"]).summary) in text
    for section in ("traceability", "parameters", "model", "plots", "fuzzy", "provenance"):
        assert f'<section id="{section}">' in text
    assert "Fuzzy damping controller of the verified spec" in text and "Fuzzy control surface" in text
    assert verdict["provenance"]["spec_hash"] in text
    assert "Objective weights of the design optimisation" in text


# ---------------------------------------------------------------- PDF


def test_pdf_text_holds_verdict_and_check_numbers(rendered):
    _, pdf_path, verdict, _ = rendered
    text = _pdf_text(pdf_path)
    assert "NOT SIGNED OFF" in text
    lines = text.splitlines()
    for check in verdict["checks"]:
        row = next((ln for ln in lines if re.match(rf"\s*(PASS|FAIL)\s+{check['name']}\s", ln)), None)
        assert row is not None, f"no checks-table row for {check['name']}"
        assert row.split()[0] == ("PASS" if check["passed"] else "FAIL")
        assert format_number(check["value"]) in row and format_number(check["limit"]) in row, row
    for heading in ("Traceability", "Design parameters", "Model equations", "Provenance"):
        assert heading in text
    assert verdict["provenance"]["spec_hash"] in text
    for check in verdict["checks"]:
        if check["name"].startswith("sweep_"):
            assert check["name"] in text and format_number(check["value"]) in text


def test_pdf_contains_the_plots(rendered):
    result = subprocess.run([_tool("pdfimages"), "-list", str(rendered[1])], capture_output=True, text=True,
                            timeout=TOOL_TIMEOUT_S, check=True)
    images = [ln for ln in result.stdout.splitlines()[2:] if ln.split() and ln.split()[2] == "image"]
    assert len(images) >= MIN_PDF_IMAGES


# ---------------------------------------------------------------- passing verdict, unknown checks


def test_all_passed_verdict_is_signed_off(passing, tmp_path):
    html_path, pdf_path, _ = passing
    page = _parse(html_path)
    assert page.banner["data-verdict"] == "signed-off"
    html_text = html_path.read_text(encoding="utf-8")
    pdf_text = _pdf_text(pdf_path)
    for text in (html_text, pdf_text):
        assert "SIGNED OFF" in text and "NOT SIGNED OFF" not in text
    assert _console_messages(_chromium(html_path, tmp_path / "shot.png", tmp_path / "profile")) == []
    assert "fixed damping B_t, for comparison" in html_text  # torque_fixed drawn: a fuzzy run stores it


def test_text_fields_are_escaped(passing):
    html_path, _, _ = passing
    html_text = html_path.read_text(encoding="utf-8")
    assert "<script>alert(1)</script>" not in html_text and "&lt;script&gt;alert(1)&lt;/script&gt;" in html_text
    assert "<b>bold</b>" not in html_text and "<u>here</u>" not in html_text


def test_a_lower_bound_is_shown_as_one(passing):
    """stiffness_margin is proved up to the certificate's end: "≥ 400", not a margin of 400."""
    html_path, pdf_path, verdict = passing
    margin = next(c for c in verdict["checks"] if c["name"] == "stiffness_margin")
    assert margin["value_is_lower_bound"] is True and margin["evidence"]["first_unstable"] is None
    cell = next(c for c in _parse(html_path).cells if c["data-check"] == "stiffness_margin" and c["data-field"] == "value")
    assert cell["text"].startswith("≥ ")
    row = next(ln for ln in _pdf_text(pdf_path).splitlines() if re.search(r"PASS\s+stiffness_margin\s", ln))
    assert "≥" in row


# ---------------------------------------------------------------- design.json


def test_design_json_parameters_and_fuzzy_controller(run_folder, tmp_path):
    """A real design record beside a verdict of other parameters: shown, and flagged as not the
    verified values; the FIS comes from the verification's fuzzy.json (a fuzzy run)."""
    folder = _copy(run_folder, tmp_path / "run")
    shutil.copyfile(SHIPPED_DESIGN, folder / "design.json")
    record = json.loads(SHIPPED_DESIGN.read_text())
    html_path, _ = render_report(folder)
    text = html_path.read_text(encoding="utf-8")
    assert 'id="fig-membership_functions"' in text and 'id="rule_table"' in text  # from fuzzy.json
    params = _params(html_path)
    assert params["impedance.damping"] == format_number(record["parameters"]["impedance.damping"])
    assert "differs from the verified spec in impedance.damping" in text  # the verdict is about the spec
    assert record["solver"]["status"] in text


def test_a_design_json_that_is_not_a_design_record_is_refused(run_folder, tmp_path):
    folder = _copy(run_folder, tmp_path / "run")
    (folder / "design.json").write_text(json.dumps({"parameters": {"impedance": {"damping": 0.35}}}))
    with pytest.raises(RunFolderError, match="design.json: schema"):
        render_report(folder)


def _params(html_path: Path) -> dict[str, str]:
    """Parameter table: spec key -> shown value (the data-param cells)."""
    return dict(re.findall(r'<td[^>]*data-param="([^"]+)"[^>]*>([^<]*)</td>', html_path.read_text(encoding="utf-8")))


# ---------------------------------------------------------------- bad run folders


def _edit_verdict(edit):
    def apply(folder: Path) -> None:
        data = json.loads((folder / "verdict.json").read_text())
        edit(data)
        (folder / "verdict.json").write_text(json.dumps(data))
    return apply


def _flip_all(data: dict) -> None:
    for check in data["checks"]:
        check["passed"], check["reason"] = True, ""
    data["passed"] = True


def _set(data: dict, name: str, **fields) -> None:
    next(c for c in data["checks"] if c["name"] == name).update(fields)
    data["passed"] = all(c["passed"] for c in data["checks"])


def _write(name: str, content: bytes):
    return lambda folder: (folder / name).write_bytes(content)


def _drop_trace(name: str):
    def apply(folder: Path) -> None:
        with np.load(folder / "traces.npz") as archive:
            arrays = {k: archive[k] for k in archive.files if k != name}
        np.savez(folder / "traces.npz", **arrays)
    return apply


BAD_FOLDERS = {
    "missing verdict": (lambda f: (f / "verdict.json").unlink(), "verdict.json: missing"),
    "not json": (_write("verdict.json", b'{"schema": "fimp.verdict/1", "passed": fal'), "not valid JSON"),
    "binary": (_write("verdict.json", b"\xff\xfe\x00garbage"), "not UTF-8"),
    "a list": (_write("verdict.json", b"[1, 2]"), "expected an object"),
    "wrong schema": (_edit_verdict(lambda d: d.update(schema="other/9")), "schema"),
    "no checks": (_edit_verdict(lambda d: d.update(checks=[])), "'checks' is missing or empty"),
    "check without value": (_edit_verdict(lambda d: d["checks"][0].pop("value")), "has no 'value' key"),
    "value not a number": (_edit_verdict(lambda d: d["checks"][1].update(value="big")), "not a number"),
    "passed contradicts checks": (_edit_verdict(lambda d: d.update(passed=True)), "contradicts its checks"),
    "failing checks flipped to passed": (_edit_verdict(_flip_all), "is marked passed but its value"),
    "a single check": (_edit_verdict(lambda d: d.update(checks=[dict(d["checks"][0], passed=True)], passed=True)),
                       "checks missing: "),
    "null value marked passed": (_edit_verdict(lambda d: _set(d, "sweep_peak_torque", value=None, passed=True)),
                                 "sweep_peak_torque is marked passed with no finite value"),
    "limit loosened": (_edit_verdict(lambda d: _set(d, "sweep_peak_torque", limit=1.0, passed=True)),
                       "sweep_peak_torque.limit = 1.0, but the verified spec sets 0.075"),
    "marginal mark forged": (_edit_verdict(lambda d: _set(d, "sweep_peak_torque", marginal=True)),
                             "sweep_peak_torque.marginal = true, but its value and limit make it false"),
    "marginal mark dropped": (_edit_verdict(lambda d: _set(d, "sweep_peak_torque", value=0.0745, passed=True,
                                                           marginal=False)),
                              "sweep_peak_torque.marginal = false, but its value and limit make it true"),
    "marginal mark on a stability check": (_edit_verdict(lambda d: _set(d, "lmi_range_certificate", marginal=True)),
                                           "lmi_range_certificate.marginal = true"),
    "extra check": (_edit_verdict(lambda d: d["checks"].append(dict(d["checks"][0], name="future_check"))),
                    "checks this verification does not define: future_check"),
    "spec edited": (_edit_verdict(lambda d: d["provenance"]["spec"]["goals"].update(peak_torque=1.0)),
                    "is not the hash of provenance.spec"),
    "version 1 verdict": (_edit_verdict(lambda d: d.update(schema="fimp.verdict/1")), "schema"),
    "missing traces": (lambda f: (f / "traces.npz").unlink(), "traces.npz: missing"),
    "corrupt traces": (_write("traces.npz", b"PK\x03\x04 not a zip"), "traces.npz: is not a readable"),
    "traces without torque": (_drop_trace("torque"), "lacks the arrays ['torque']"),
    "corrupt design.json": (_write("design.json", b"{oops"), "design.json: is not valid JSON"),
}


def test_a_goal_met_within_one_percent_of_its_limit_is_shown_marginal(run_folder, tmp_path):
    """A goal at 99.3 % of its limit passes, and the report says it passes marginally (a verdict
    the audit accepts: the value meets the spec's limit, the mark follows from the two)."""
    folder = _copy(run_folder, tmp_path / "run")
    _edit_verdict(lambda d: _set(d, "sweep_peak_torque", value=0.0745, passed=True, marginal=True, reason=""))(folder)
    html_path, pdf_path = render_report(folder)
    cell = next(c for c in _parse(html_path).cells if c["data-check"] == "sweep_peak_torque"
                and c["data-field"] == "passed")
    assert cell["text"] == "PASS (marginal)"
    assert "pass within 1% of their limit" in html_path.read_text(encoding="utf-8")
    assert "PASS (marginal)" in _pdf_text(pdf_path)


def test_marginal_follows_from_value_and_limit_for_goals_only():
    from fuzzimp.verify.verdict import is_marginal

    assert Check.decide("sweep_iae", "t", 0.0496, 0.05, "<=", marginal=True).marginal  # 0.8 % inside
    assert not Check.decide("sweep_iae", "t", 0.0490, 0.05, "<=", marginal=True).marginal  # 2 % inside
    assert not Check.decide("sweep_iae", "t", 0.0501, 0.05, "<=", marginal=True).marginal  # failed, not marginal
    assert not Check.decide("x", "t", 0.0496, 0.05, "<=").marginal  # a check that does not ask for the mark
    assert not is_marginal(True, 0.0, 0.0)  # a zero limit has no margin


@pytest.mark.parametrize("case", list(BAD_FOLDERS))
def test_bad_run_folder_raises_and_writes_nothing(case, run_folder, tmp_path):
    damage, fragment = BAD_FOLDERS[case]
    folder = _copy(run_folder, tmp_path / "run")
    (folder / REPORT_HTML).write_text("<p>stale report of an earlier verdict</p>")  # must not survive
    damage(folder)
    with pytest.raises(RunFolderError, match=re.escape(fragment)) as info:
        render_report(folder)
    assert isinstance(info.value, ValueError)
    assert not (folder / REPORT_HTML).exists() and not (folder / REPORT_PDF).exists()
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize(("edit", "fragment"), [
    (lambda f: (f / "verdict.json").write_text((f / "verdict.json").read_text().replace('"passed": false', '"passed": true')),
     "verdict.json: its contents are not the ones this run wrote"),
    (lambda f: (f / "traces.npz").unlink(), "traces.npz: listed in manifest.json but missing"),
    (lambda f: shutil.copyfile(SHIPPED_DESIGN, f / "design.json"), "design.json: not written by this run"),
    (lambda f: (f / MANIFEST).write_text("{}"), "manifest.json: unreadable or not a fimp.run/1 manifest"),
])
def test_a_folder_edited_after_its_run_is_refused(run_folder, tmp_path, edit, fragment):
    """With its manifest, a folder must hold exactly the bytes its run wrote; the report refuses
    anything else, names the file, and says how to go on. A report file is output, not evidence."""
    folder = _copy(run_folder, tmp_path / "run", manifest=True)
    (folder / REPORT_HTML).write_text("<p>an earlier report, edited</p>")  # output: never a reason to refuse
    render_report(folder)
    edit(folder)
    with pytest.raises(RunFolderError, match=re.escape(fragment)) as info:
        render_report(folder)
    assert "re-run `fimp verify" in str(info.value) and f"delete {MANIFEST}" in str(info.value)
    assert not (folder / REPORT_HTML).exists()
    with pytest.raises(RunFolderError, match=re.escape(fragment)):  # removing the stale report vouched for nothing
        render_report(folder)


@pytest.mark.slow
def test_a_folder_without_a_manifest_is_reported_as_unchecked(run_folder, tmp_path):
    folder = _copy(run_folder, tmp_path / "run")
    html_path, _ = render_report(folder)
    assert "none: this folder&#x27;s files were not checked against a record of the run" in html_path.read_text()
    manifest = read_manifest(folder)  # the report's own manifest does not vouch for what it found
    assert manifest["command"] == "report" and manifest["files"]["verdict.json"]["carried_from"].startswith("unrecorded")
    html_path, _ = render_report(folder)
    assert "were found in the folder, not written by a recorded run (unchecked)" in html_path.read_text()


def test_missing_run_folder_raises(tmp_path):
    with pytest.raises(RunFolderError, match="not a folder"):
        render_report(tmp_path / "nowhere")


def test_rendering_leaves_the_inputs_untouched(rendered):
    """The report reads the run folder's files only; they are byte-identical afterwards, and the
    manifest (the one file that changes) lists the report beside them."""
    folder = rendered[0].parent
    for name, digest in rendered[3].items():
        if name != MANIFEST:
            assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest
    manifest = read_manifest(folder)
    assert manifest["command"] == "verify + report" and manifest_problems(folder) == []
    assert set(manifest["files"]) == (set(rendered[3]) - {MANIFEST}) | {REPORT_HTML, REPORT_PDF}


def test_log_axes_label_their_ticks_in_plain_text_while_mathtext_stays_off():
    """Mathtext is off for user text; matplotlib's own log labels would then print as the literal
    ``$\\mathdefault{10^{1}}$`` (every stiffness axis of the report did). They read 10⁰, 10¹, 10²."""
    from fuzzimp.reports.mpl import plt

    fig, ax = plt.subplots()
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.plot([1.0, 100.0], [2e-4, 3e-2])
    ax.set_title("$x^{$ from a user file")  # drawn literally, not parsed
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_xticklabels() + ax.get_yticklabels() if t.get_text()]
    plt.close(fig)
    assert labels and not any("$" in t or "mathdefault" in t for t in labels), labels
    assert {"10⁰", "10¹", "10²"} <= set(labels) and "10⁻³" in labels, labels
