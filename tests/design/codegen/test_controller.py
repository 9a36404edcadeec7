"""Generated C controller: compiles cleanly, replays a closed-loop run to 1e-12, is fast."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fuzzimp.design.codegen import generate_controller, initial_controller_state, specialised_controller
from fuzzimp.design.model.loop import CONTROLLER_STATE_NAMES
from fuzzimp.design.simulation.simulate import simulate
from fuzzimp.design.spec import Spec

HARNESS = Path(__file__).parent / "data" / "harness.c"
CFLAGS = ["-std=c99", "-Wall", "-pedantic", "-Werror", "-O2"]  # -Wextra flags CasADi's unused iw/w/mem
AGREEMENT = 1e-12  # relative to the command scale


def _compiler() -> str:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.fail("no C compiler (gcc) on PATH: install build-essential to test the generated controller")
    return cc


def build(spec: Spec, folder: Path) -> Path:
    gen = generate_controller(spec)
    for name, text in gen.files.items():
        (folder / name).write_text(text)
    exe = folder / "harness"
    cmd = [_compiler(), *CFLAGS, "-I", str(folder), str(HARNESS), *(str(folder / n) for n in gen.files
                                                                     if n.endswith(".c")), "-lm", "-o", str(exe)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr  # no warnings under -pedantic
    return exe


def replay(exe: Path, rows: np.ndarray, engaged: bool) -> np.ndarray:
    text = "\n".join(" ".join(float(v).hex() for v in row) for row in rows) + "\n"
    out = subprocess.run([str(exe)] + (["engaged"] if engaged else []), input=text, capture_output=True,
                         text=True, check=True).stdout
    return np.array([[float.fromhex(v) for v in line.split()] for line in out.strip().splitlines()])


def _inputs(r) -> np.ndarray:
    ref = r.reference.signals
    return np.column_stack([r.position, r.speed, r.torque, ref[0], ref[1], ref[3]])


CASES = {
    "fixed": Spec(),
    "fuzzy-continuous": dataclasses.replace(Spec(), fuzzy=dataclasses.replace(Spec().fuzzy, enabled=True)),
    "fuzzy-table-2stage": dataclasses.replace(Spec(), fuzzy=dataclasses.replace(
        Spec().fuzzy, enabled=True, controller="table", stages=2)),
    "delay-filter": dataclasses.replace(Spec(), controller=dataclasses.replace(
        Spec().controller, delay_samples=1, force_filter_cutoff=20.0)),
    "delay-lines": dataclasses.replace(Spec(), controller=dataclasses.replace(
        Spec().controller, delay_samples=3, force_delay_samples=2, force_filter_cutoff=20.0)),
    "delay-biquad": dataclasses.replace(Spec(), controller=dataclasses.replace(
        Spec().controller, delay_samples=2, force_filter_cutoff=30.0, force_filter_order=2)),
    "delay-lines-fuzzy": dataclasses.replace(Spec(), fuzzy=dataclasses.replace(Spec().fuzzy, enabled=True),
                                             controller=dataclasses.replace(Spec().controller, delay_samples=3)),
}
EXACT = {"fixed", "delay-filter", "delay-lines", "delay-biquad"}  # the replay equals the simulation bit for bit (measured)


@pytest.mark.parametrize("name", list(CASES))
def test_c_controller_replays_the_simulation(tmp_path, name):
    spec = dataclasses.replace(CASES[name], scenario=dataclasses.replace(CASES[name].scenario, duration=4.0))
    exe = build(spec, tmp_path)
    r = simulate(spec)
    out = replay(exe, _inputs(r), r.reference.start_engaged)
    scale = max(1.0, np.max(np.abs(r.command)))
    np.testing.assert_allclose(out[:, 0], r.command, rtol=0, atol=AGREEMENT * scale)
    if name in EXACT:
        assert np.array_equal(out[:, 0], r.command)
    # and the Python specialised controller gives the same states, step by step
    f = specialised_controller(spec)
    c = initial_controller_state(r.reference.start_engaged, spec)
    assert c.size == len(CONTROLLER_STATE_NAMES) + spec.controller.delay_samples - (spec.controller.delay_samples > 0) \
        + spec.controller.force_delay_samples + (spec.controller.force_filter_order == 2)
    rows = _inputs(r)
    for k in range(0, 400):
        c_next, u, _ = f(c, rows[k, :3], rows[k, 3:])
        c = np.array(c_next).ravel()
        np.testing.assert_allclose(out[k, 1:], c, rtol=1e-13, atol=1e-13)
    assert np.ptp(r.command) > 0.1  # the replay exercises a real trajectory


def test_controller_state_layout_matches_the_header(tmp_path):
    gen = generate_controller(Spec())
    header = gen.files["fimp_controller.h"]
    for k, name in enumerate(CONTROLLER_STATE_NAMES):
        assert f"c[{k}] {name}" in header
    assert f"#define FIMP_N_STATE {len(CONTROLLER_STATE_NAMES)}" in header
    lines = generate_controller(CASES["delay-lines"]).files["fimp_controller.h"]
    n = len(CONTROLLER_STATE_NAMES)
    for k, name in enumerate(("command_delay_2", "command_delay_3", "force_delay_1", "force_delay_2"), start=n):
        assert f"c[{k}] {name}" in lines
    assert f"#define FIMP_N_STATE {n + 4}" in lines
    assert "malloc" not in "".join(gen.files.values())


def test_step_latency_is_under_a_microsecond(tmp_path):
    exe = build(Spec(), tmp_path)
    ns = float(subprocess.run([str(exe), "bench", "2000000"], capture_output=True, text=True, check=True).stdout)
    assert ns < 1000.0, f"{ns:.1f} ns per step"


def test_export_cli_writes_sources_that_compile(tmp_path, capsys):
    from fuzzimp import cli

    out = tmp_path / "c"
    assert cli.main(["export", "--out", str(out), "--set", "fuzzy.enabled=true"]) == 0
    names = {p.name for p in out.iterdir()}
    assert names == {"fimp_core.c", "fimp_core.h", "fimp_controller.c", "fimp_controller.h", "manifest.json"}
    proc = subprocess.run([_compiler(), *CFLAGS, "-c", str(out / "fimp_core.c"), str(out / "fimp_controller.c")],
                          cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == ""
    assert cli.main(["export", "--out", str(tmp_path / "bad"), "--set", "pid.kp=-1"]) == 2
    assert not (tmp_path / "bad").exists()


def test_export_of_the_shipped_design_replays_its_simulation(tmp_path, capsys):
    import json

    from fuzzimp import cli
    from fuzzimp.design.optimisation.space import apply_design

    shipped = Path(__file__).resolve().parents[3] / "specs" / "default.design.json"
    record = json.loads(shipped.read_text())
    out = tmp_path / "c"
    assert cli.main(["export", "--design", str(shipped), "--out", str(out)]) == 0
    spec = apply_design(Spec(), record["parameters"])
    header = (out / "fimp_controller.h").read_text()
    assert record["design_spec_hash"] in header  # the exported controller is the designed one
    exe = tmp_path / "harness"
    cmd = [_compiler(), *CFLAGS, "-I", str(out), str(HARNESS), str(out / "fimp_core.c"),
           str(out / "fimp_controller.c"), "-lm", "-o", str(exe)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    r = simulate(dataclasses.replace(spec, scenario=dataclasses.replace(spec.scenario, duration=4.0)))
    got = replay(exe, _inputs(r), r.reference.start_engaged)
    np.testing.assert_allclose(got[:, 0], r.command, rtol=0, atol=AGREEMENT * max(1.0, np.max(np.abs(r.command))))
    # An infeasible design is refused, and nothing is written.
    record["feasible"], record["violated"] = False, ["iae"]
    bad = tmp_path / "design.infeasible.json"
    bad.write_text(json.dumps(record))
    assert cli.main(["export", "--design", str(bad), "--out", str(tmp_path / "no")]) == 2
    assert not (tmp_path / "no").exists()
    assert "infeasible" in capsys.readouterr().err


def test_inlined_min_max_keep_c99_fmin_fmax_semantics(tmp_path):
    from fuzzimp.design.codegen.controller import _MIN_MAX

    core = generate_controller(CASES["fuzzy-continuous"]).files["fimp_core.c"]
    assert "return fmin(x, y);" not in core and "return fmax(x, y);" not in core
    selects = list(_MIN_MAX.values())
    assert all(s in core for s in selects)
    program = tmp_path / "minmax.c"
    program.write_text(f"""#include <math.h>
#include <stdio.h>
static double my_min(double x, double y) {{
{selects[0]}
}}
static double my_max(double x, double y) {{
{selects[1]}
}}
int main(void) {{
    const double v[] = {{-INFINITY, -2.5, -0.0, 0.0, 1e-300, 3.0, INFINITY, NAN}};
    int bad = 0, i, j;
    for (i = 0; i < 8; ++i) for (j = 0; j < 8; ++j) {{
        double a = my_min(v[i], v[j]), b = fmin(v[i], v[j]);
        double c = my_max(v[i], v[j]), d = fmax(v[i], v[j]);
        if (!((a == b) || (a != a && b != b))) ++bad;
        if (!((c == d) || (c != c && d != d))) ++bad;
    }}
    printf("%d\\n", bad);
    return 0;
}}
""")
    exe = tmp_path / "minmax"
    subprocess.run([_compiler(), *CFLAGS, str(program), "-lm", "-o", str(exe)], check=True)
    assert subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.strip() == "0"
