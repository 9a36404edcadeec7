"""``fimp commission`` as a library call: two logs of the machine -> a signed-off controller in C.

One transaction, one folder (docs/identify.md, "Commissioning"):

1. **identify the motor** from the free-space log (:func:`~fuzzimp.design.identify.identify_motor`):
   its estimates, Coulomb friction tested on a joint, and the ``[uncertainty]`` box the fit
   supports (:mod:`fuzzimp.design.identify.box`);
2. **identify the surface** from the contact log (:func:`~fuzzimp.design.identify.identify_contact`)
   on the identified motor: ``environment.stiffness`` and ``stiffness_range``;
3. **design** on that spec, with as many worst-case rounds as it needs within ``rounds``;
4. **verify** with the box certificate on, and write the sign-off report with an identification
   section;
5. **export** the C controller, only when signed off.

Each stage's result is a file of the folder (``commission.json`` lists them). A stage that
fails stops the run: the folder then holds what was done and ``commission.json`` says where and
why it stopped (no verdict, no report, no C), and :attr:`CommissionResult.passed` is False.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from fuzzimp import notices
from fuzzimp.app.inputs import PathLike, as_path, as_signing_key, as_spec
from fuzzimp.design.spec import Spec, spec_hash, spec_to_toml
from fuzzimp.errors import SpecError
from fuzzimp.notices import Progress
from fuzzimp.reports.identify import START_SPEC, commissioned_spec
from fuzzimp.reports.signature import SigningKey

__all__ = ["COMMISSION_FILE", "COMMISSION_SCHEMA", "DEFAULT_ROUNDS", "CommissionResult", "commission"]

COMMISSION_FILE, COMMISSION_SCHEMA = "commission.json", "fuzzimp.commission/1"
DEFAULT_ROUNDS = 8  # the design stage's budget of worst-case rounds (it stops as soon as nothing is violated)
CONTROLLER_FOLDER = "controller"  # the C sources, beside the report
LOGS_FOLDER = "logs"  # the two logs as given (their SHA-256 in identify.json): the folder re-derives itself
STAGES = ("identify motor", "identify surface", "design", "verify", "export")


@dataclass(frozen=True)
class CommissionResult:
    """What :func:`commission` wrote and decided."""

    out: Path
    stages: tuple[dict, ...]  # per stage run: name, status ("done" / "stopped"), files, reason
    spec: Spec | None  # the identified spec (None when the motor's identification stopped)
    signoff: object | None = None  # the verification run, when the run got that far

    @property
    def passed(self) -> bool:
        """Signed off, and the controller exported."""
        return bool(self.stages) and all(s["status"] == "done" for s in self.stages) and len(self.stages) == len(STAGES)

    @property
    def stopped(self) -> dict | None:
        return next((s for s in self.stages if s["status"] != "done"), None)

    def _repr_html_(self) -> str:
        from fuzzimp.design.display import status_html, table_html

        rows = [(s["name"], status_html(s["status"] == "done", "" if s["status"] == "done" else "stopped"),
                 ", ".join(s["files"]), s["reason"]) for s in self.stages]
        decision = "SIGNED OFF, controller exported" if self.passed else "NOT SIGNED OFF"
        head = table_html(rows, header=("stage", "result", "files", "why it stopped"),
                          caption=f"fimp commission: {decision} ({self.out})")
        return head + (self.signoff.verdict._repr_html_() if self.signoff is not None else "")

    def __repr__(self) -> str:
        stop = self.stopped
        return (f"CommissionResult({'SIGNED OFF, controller exported' if self.passed else 'NOT SIGNED OFF'}: {self.out}"
                + (f"; stopped at {stop['name']}: {stop['reason']}" if stop else "") + ")")


class _Stop(Exception):
    """A stage failed: the run stops there (its reason is the message)."""


def commission(free_space: PathLike, contact: PathLike, spec: Spec | PathLike | None = None, *, out: PathLike,
               overrides: Sequence[str] = (), rounds: int = DEFAULT_ROUNDS, sign: SigningKey | None = None,
               progress: Progress | None = None) -> CommissionResult:
    """Identify, design, verify, sign off and export from two logs: ``fimp commission``.

    Parameters
    ----------
    free_space, contact : path
        The free-space and contact CSV logs (docs/identify.md, "The log").
    spec : Spec, path or None
        The axis as known before (transmission, loads, controller structure, goals; its motor
        values are the fit's starts and the datasheet the damping is judged against).
    out : path
        The run folder, written as one transaction.
    overrides : sequence of str
        ``"section.key=value"`` applied to a spec given as a path.
    rounds : int
        The design stage's budget of worst-case rounds (``design.max_rounds`` of the run).
    sign : SigningKey or path, optional
        Sign the folder's manifest.

    Returns
    -------
    CommissionResult
        ``passed``: signed off and exported; otherwise ``stopped`` names the stage and why.

    Examples
    --------
    The seed's motor logged by its position alone: two combinations of its parameters reach no
    signal, so no tolerance box can be built from the log, and the run stops at its first stage,
    naming the signal that would resolve them.

    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from scipy.linalg import expm
    >>> import fuzzimp
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> A = np.array([[0, 1, 0, 0], [0, -10, 1, 0], [0, -0.02, -2, 2], [0, 0, 0, 0.0]])  # θ, ω, i, u
    >>> M, x, rows = expm(A * 1e-3), np.zeros(3), ["time,command,position"]
    >>> for k in range(600):
    ...     u = 5.0 if (k // 50) % 2 else -5.0
    ...     rows.append(f"{k * 1e-3},{u},{x[0]}")
    ...     x = M[:3, :3] @ x + M[:3, 3] * u
    >>> _ = (folder / "free.csv").write_text("\\n".join(rows) + "\\n")
    >>> _ = (folder / "press.csv").write_text("time,torque,position\\n" + "".join(
    ...     f"{k * 1e-3},{max(0.0, 50 * (k * 1e-4 - 4e-3))},{k * 1e-4}\\n" for k in range(100)))
    >>> result = fuzzimp.commission(folder / "free.csv", folder / "press.csv", out=folder / "run")
    >>> result.passed, result.stopped["name"], "log the motor current too" in result.stopped["reason"]
    (False, 'identify motor', True)
    >>> "FAIL (stopped)" in result._repr_html_()  # a notebook shows the stages as a table
    True
    >>> sorted(p.name for p in (folder / "run").iterdir())
    ['commission.json', 'fit.png', 'identify.json', 'logs', 'manifest.json', 'start.toml']
    """
    from fuzzimp.app.axis import spec_source
    from fuzzimp.reports.rundir import claim_run_folder, run_transaction
    from fuzzimp.reports.verdict_files import signer

    for name, path in (("free_space", free_space), ("contact", contact)):
        as_path(path, name, "a CSV log's path")
        if not Path(path).is_file() or not os.access(path, os.R_OK):
            raise SpecError(name, os.fspath(path), "a readable CSV log file",
                            "no such file" if not Path(path).exists() else "not a readable file")
    as_path(out, "out")
    if isinstance(rounds, bool) or not isinstance(rounds, int) or not 1 <= rounds <= 50:
        raise SpecError("rounds", rounds, "a whole number of design rounds in [1, 50]")
    key = as_signing_key(sign)
    source = spec_source(spec)
    if overrides:
        if isinstance(spec, Spec):
            raise SpecError("overrides", list(overrides), "overrides of a spec given as a path or None")
        from fuzzimp.specs import load_spec

        spec = load_spec(spec, overrides)
    start = as_spec(spec)
    say = progress or (lambda _text: None)
    with notices.reporting_to(progress), claim_run_folder(out):
        with run_transaction(out, command="commission", sign=signer(key)) as stage:
            run = _Run(stage, start, source, rounds, key, say, progress)
            try:  # (the stages write commission.json themselves where they end normally: before the report)
                run.all(Path(free_space), Path(contact))
            except _Stop as stop:
                run.stages[-1].update(status="stopped", reason=str(stop))
                say(f"stopped at {run.stages[-1]['name']}: {stop}")
                run.record()
    return CommissionResult(Path(out), tuple(run.stages), run.state.get("spec"), run.state.get("run"))


@dataclass
class _Run:
    """One commissioning run's stages, writing into the transaction's staging folder."""

    stage: Path
    start: Spec
    source: str
    rounds: int
    key: SigningKey | None
    say: Progress
    progress: Progress | None
    stages: list = dataclasses.field(default_factory=list)
    state: dict = dataclasses.field(default_factory=dict)

    def begin(self, name: str) -> dict:
        entry = {"name": name, "status": "running", "files": [], "reason": ""}
        self.stages.append(entry)
        self.say(f"stage {len(self.stages)}/{len(STAGES)}: {name}")
        return entry

    def record(self) -> None:
        """commission.json: the stages, their files and where the run stopped (identify.json too
        when the run stopped before the surface stage wrote it)."""
        if "motor" in self.state and not (self.stage / "identify.json").exists():
            self.write_identification()
        spec = self.state.get("spec")
        stopped = next((s for s in self.stages if s["status"] != "done"), None)
        data = {"schema": COMMISSION_SCHEMA, "start_spec": self.source,
                "identified_spec": None if spec is None else {"file": "identified.toml", "hash": spec_hash(spec)},
                "design_rounds_budget": self.rounds, "stages": self.stages,
                "signed_off": stopped is None and len(self.stages) == len(STAGES),
                "stopped": None if stopped is None else {"stage": stopped["name"], "reason": stopped["reason"]}}
        _write_json(self.stage / COMMISSION_FILE, data)

    def write_identification(self) -> list[str]:
        """identify.json from what has been identified so far; returns identified.toml's header lines."""
        from fuzzimp.reports.identify import commission_identification

        motor, free_log = self.state["motor"]
        surface, contact_log = self.state.get("contact", (None, None))
        data, header = commission_identification(motor, free_log, surface, contact_log, self.start, self.source,
                                                 self.rounds, spec=self.state.get("spec"))
        _write_json(self.stage / "identify.json", data)
        return header

    def all(self, free_space: Path, contact: Path) -> None:
        """Every stage in turn (commission.json and the report written where it ends normally)."""
        (self.stage / LOGS_FOLDER).mkdir()  # the folder holds what it was made from: it re-derives itself
        for name, path in (("free_space.csv", free_space), ("contact.csv", contact)):
            shutil.copyfile(path, self.stage / LOGS_FOLDER / name)
        (self.stage / START_SPEC).write_text(f"# the spec fimp commission started from ({self.source})\n"
                                             + spec_to_toml(self.start), encoding="utf-8")
        self.identify_motor(free_space)
        spec = self.identify_surface(contact)
        record = self.design(spec)
        if self.verify(spec, record):
            self.export(spec, record)

    def identify_motor(self, free_space: Path) -> None:
        from fuzzimp.design.identify import identify_motor, read_log
        from fuzzimp.reports.identify import write_identify_figures

        entry = self.begin("identify motor")
        free_log = read_log(free_space, self.start, kind="free_space")
        motor = identify_motor(free_log, self.start, self.progress)
        self.state["motor"] = (motor, free_log)
        entry["files"] = write_identify_figures(self.stage, motor) + ["identify.json"]
        if not motor.model_fits:
            raise _Stop("the model does not fit the free-space log: " + ", ".join(
                f"{s}'s residual carries the command ({r:.3g} standard deviations)" for s, r in motor.misfits.items())
                + " (identify.json fit_quality; docs/identify.md, 'Does the model fit?')")
        if motor.flags:
            raise _Stop("; ".join(motor.flags))
        if not motor.box.built:
            raise _Stop(f"no [uncertainty] box from the fit: {motor.box.refused}")
        entry["status"] = "done"

    def identify_surface(self, contact: Path) -> Spec:
        from fuzzimp.design.identify import identify_contact, read_log
        from fuzzimp.reports.identify import write_identify_figures

        entry = self.begin("identify surface")
        motor = self.state["motor"][0]
        contact_log = read_log(contact, motor.spec, kind="contact")
        surface = identify_contact(contact_log, motor.spec)
        self.state["contact"] = (surface, contact_log)
        entry["files"] = write_identify_figures(self.stage, surface)
        if not any(p.usable for p in surface.presses):
            raise _Stop("no press of the contact log bounds K_e away from 0 (identify.json presses)")
        spec = commissioned_spec(surface.spec, self.rounds)
        self.state["spec"] = spec
        header = self.write_identification()
        (self.stage / "identified.toml").write_text("\n".join(header) + spec_to_toml(spec), encoding="utf-8")
        entry["files"] += ["identified.toml"]
        entry["status"] = "done"
        return spec

    def design(self, spec: Spec) -> dict:
        from fuzzimp.design.optimisation.optimise import optimise
        from fuzzimp.reports.design_file import read_design, write_design
        from fuzzimp.verify.run import certify_design

        entry = self.begin("design")
        found = certify_design(optimise(spec, progress=self.progress))
        record = read_design(write_design(self.stage, found, spec), require_feasible=False)
        entry["files"] = sorted(p.name for p in self.stage.glob("design*.json"))
        if not found.feasible:
            raise _Stop(f"the design is infeasible within {self.rounds} round{'s' * (self.rounds != 1)} on the "
                        "identified box: "
                        f"{', '.join(found.violated) or 'its checks'} not met (design.infeasible.json)")
        entry["status"] = "done"
        return record

    def verify(self, spec: Spec, record: dict) -> bool:
        """Verified and reported; False (the stage stopped, the report saying why) when not signed off."""
        from fuzzimp.reports.report import write_report
        from fuzzimp.reports.verdict_files import write_run_files
        from fuzzimp.verify.run import verify as verify_spec

        entry = self.begin("verify")
        run = verify_spec(spec, progress=self.progress, design=record)
        self.state["run"] = run
        write_run_files(self.stage, run)
        entry["files"] = ["verdict.json", "junit.xml", "traces.npz", "report.html", "report.pdf"]
        if (self.stage / "fuzzy.json").exists():
            entry["files"].insert(3, "fuzzy.json")
        if run.verdict.passed:
            entry["status"] = "done"
            return True
        failed = [c.name for c in run.verdict.checks if not c.passed]  # no C goes to the robot
        entry.update(status="stopped", reason=f"not signed off: {', '.join(failed)} failed (report.html says why)")
        self.say(f"stopped at verify: {entry['reason']}")
        self.record()
        write_report(self.stage, "commission", self.key)
        return False

    def export(self, spec: Spec, record: dict) -> None:
        from fuzzimp.design.codegen import generate_controller
        from fuzzimp.design.optimisation.space import apply_design
        from fuzzimp.reports.report import write_report

        entry = self.begin("export")
        generated = generate_controller(apply_design(spec, record["parameters"]))
        (self.stage / CONTROLLER_FOLDER).mkdir()
        for name, text in generated.files.items():
            (self.stage / CONTROLLER_FOLDER / name).write_text(text, encoding="utf-8")
        entry["files"] = [f"{CONTROLLER_FOLDER}/{name}" for name in sorted(generated.files)]
        entry["status"] = "done"
        self.record()
        write_report(self.stage, "commission", self.key)  # last: it shows the manifest of every file above


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
