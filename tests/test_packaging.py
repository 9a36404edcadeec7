"""Installing fuzzimp: one import package, nothing generic at the top of site-packages, a library API.

The wheel is built from the checkout and unpacked into a folder of its own; the library and the
CLI are then imported from there, from a working directory outside the checkout.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GENERIC = ("design", "verify", "reports", "specs", "cli", "cli.py", "tests", "benchmarks")
TIMEOUT = 300


def test_pyproject_lists_every_package_of_the_tree():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    tree = {"fuzzimp"} | {"fuzzimp." + ".".join(p.parent.relative_to(ROOT).parts)
                          for top in ("design", "verify", "reports", "specs", "app") for p in (ROOT / top).rglob("__init__.py")}
    assert listed == tree


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of the checkout (setuptools writes build/ into the source tree)."""
    source, out = tmp_path_factory.mktemp("source") / "fuzzimp", tmp_path_factory.mktemp("wheel")
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", ".venv", "build", "runs", "*.egg-info",
                                                                 "__pycache__", ".pytest_cache", ".hypothesis"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(source)],
                   check=True, timeout=TIMEOUT, capture_output=True)
    return next(out.glob("fuzzimp-*.whl"))


def test_the_wheel_installs_one_import_package(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert tops == {"fuzzimp"}
    assert not any(n.split("/")[0] in GENERIC for n in names)
    assert {"fuzzimp/__init__.py", "fuzzimp/cli.py", "fuzzimp/specs/default.toml",
            "fuzzimp/specs/default.design.json"} <= set(names)
    entry = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("entry_points.txt"))).decode()
    assert "fimp = fuzzimp.cli:main" in entry


def test_the_installed_library_and_cli_work_outside_the_checkout(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, timeout=TIMEOUT, capture_output=True)
    # the console script goes to bin/; the one import package to the top level
    assert sorted(p.name for p in target.iterdir() if not p.name.endswith(".dist-info")) == ["bin", "fuzzimp"]
    env = {**os.environ, "PYTHONPATH": str(target)}
    code = ("import fuzzimp; print(fuzzimp.__file__); print(fuzzimp.load_spec(None).motor); "
            "from fuzzimp.cli import main; raise SystemExit(main(['model']))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=TIMEOUT)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith(str(target))  # the installed copy, not the checkout
    assert lines[1].startswith("Motor(inertia=0.01")
    assert '"speed_tf"' in proc.stdout


def test_cli_py_without_the_dependencies_says_which_setup_command_to_run(tmp_path):
    """``python cli.py model`` with a Python that has neither fuzzimp nor casadi installed."""
    bare = Path(sys.base_prefix) / "bin" / "python3"
    probe = subprocess.run([str(bare), "-c", "import casadi"], capture_output=True, timeout=TIMEOUT)
    if probe.returncode == 0:
        pytest.fail(f"{bare} has casadi installed; this test needs a Python without the dependencies")
    proc = subprocess.run([str(bare), str(ROOT / "cli.py"), "model"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=TIMEOUT)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "make test" in proc.stderr and "is not installed" in proc.stderr


def test_the_api_is_what_the_commands_call():
    import fuzzimp
    from fuzzimp import app
    from fuzzimp.verify.run import verify

    assert fuzzimp.signoff is app.signoff and fuzzimp.optimise is app.design and fuzzimp.identify is app.identify
    assert fuzzimp.verify.verify is verify and callable(fuzzimp.verify)
    for name in fuzzimp.__all__:
        assert getattr(fuzzimp, name) is not None, name
