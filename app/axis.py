"""The axis itself: ``fimp model``, ``simulate``, ``identify``, ``export`` and ``fis`` as library calls.

Each returns what its command prints from and, given ``out``, writes the files the command
writes (one transaction; a failure leaves the folder as it was).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fuzzimp import notices
from fuzzimp.app.inputs import PathLike, as_path, as_spec, design_input
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SpecError
from fuzzimp.notices import Progress

__all__ = ["model", "simulate", "Simulation", "identify", "Identification", "export", "fis_export", "fis_eval",
           "FisEvaluation", "fis_show", "FisView", "spec_source"]


def spec_source(spec: Spec | PathLike | None) -> str:
    """How a record names the spec a command was given: its path, the embedded default, or a Spec object."""
    from fuzzimp.specs import DEFAULT_SPEC_NAME

    if spec is None:
        return DEFAULT_SPEC_NAME
    return "a Spec object" if isinstance(spec, Spec) else os.fspath(spec)


def model(spec: Spec | PathLike | None = None) -> dict:
    """The plant's transfer functions as ``fimp model`` prints them: coefficients and signal names.

    Examples
    --------
    >>> import fuzzimp
    >>> tf = fuzzimp.model()["speed_tf"]
    >>> tf["num"], [round(c, 6) for c in tf["den"]]
    ([0.01], [0.005, 0.06, 0.1001])
    """
    from fuzzimp.design.model.plant import transfer_functions

    plant = transfer_functions(as_spec(spec))

    def coefficients(tf) -> dict[str, list[float]]:
        return {"num": [float(c) for c in tf.num[0][0]], "den": [float(c) for c in tf.den[0][0]]}

    return {
        "speed_tf": coefficients(plant.speed_tf),
        "position_tf": coefficients(plant.position_tf),
        "input": "PWM command U_c [command units]",
        "speed_output": "motor-side speed ω_n [rad/s]",
        "position_output": "output position θ [rad]",
    }


@dataclass(frozen=True, slots=True)
class Simulation:
    """One closed-loop run of the spec's scenario (:func:`simulate`): the signals and their goals' metrics."""

    spec: Spec
    response: object  # TimeResponse
    metrics: object  # ForceMetrics, over the whole press
    out: Path | None = None

    def plot(self, ax=None):
        """The torque against its target, and the position (:func:`fuzzimp.plot_response`); the Axes."""
        from fuzzimp.reports.notebook import plot_response

        return plot_response(self.response, ax=ax)

    def _repr_html_(self) -> str:
        return self.metrics._repr_html_()

    def metric_rows(self) -> list[tuple[str, float, str]]:
        """(label, value, unit) of each metric a console prints (:data:`fuzzimp.design.requirements.METRICS`)."""
        from fuzzimp.design.requirements import METRICS

        return [(m.label, float(getattr(self.metrics, m.name)), m.unit) for m in METRICS]

    def __repr__(self) -> str:
        m = self.metrics
        return (f"Simulation({self.spec.scenario.kind}, K_e = {m.env_stiffness:g} N m/rad: overshoot "
                f"{m.overshoot_pct:.4g} %, settling {m.settling_time:.4g} s, steady-state error "
                f"{m.steady_state_error:.3g} N m" + (f"; written to {self.out}" if self.out else "") + ")")


def simulate(spec: Spec | PathLike | None = None, *, out: PathLike | None = None,
             progress: Progress | None = None) -> Simulation:
    """Simulate the spec's scenario at its nominal stiffness: ``fimp simulate``.

    Given ``out``, writes timeseries.csv, metrics.json and position/speed/torque PNGs;
    ``progress`` receives the compile notes of a first run (nothing is printed). For the bare
    signals of many stiffnesses at once see :func:`fuzzimp.simulate_batch`.

    Examples
    --------
    >>> import fuzzimp
    >>> run = fuzzimp.simulate(fuzzimp.load_spec(None, ["impedance.damping=0.5"]))
    >>> round(run.metrics.final_torque, 6), run.metrics.tail_status
    (0.05015, 'exact')
    """
    from fuzzimp.design.simulation.metrics import force_metrics
    from fuzzimp.design.simulation.simulate import simulate as simulate_spec
    from fuzzimp.reports.rundir import claim_run_folder
    from fuzzimp.reports.simulation import write_simulation

    spec = as_spec(spec)
    with notices.reporting_to(progress):
        if out is None:
            response = simulate_spec(spec)
            return Simulation(spec, response, force_metrics(response))
        with claim_run_folder(out):
            response = simulate_spec(spec)
            metrics = force_metrics(response)
            write_simulation(out, spec, response, metrics)
    return Simulation(spec, response, metrics, Path(out))


@dataclass(frozen=True, slots=True)
class Identification:
    """What :func:`identify` fitted (a MotorFit or a ContactFit), from which log, and what it wrote."""

    fit: object
    log: object
    out: Path | None = None
    files: tuple[str, ...] = ()

    @property
    def model_fits(self) -> bool:
        """The model explains the log (``fimp identify`` exits 1 otherwise, reporting nothing as identified)."""
        return bool(getattr(self.fit, "model_fits", True))

    def __repr__(self) -> str:
        kind = type(self.fit).__name__
        return (f"Identification({kind} of {self.log.path}, {len(self.log.time)} rows"
                + ("" if self.model_fits else "; MODEL DOES NOT FIT") + (f"; written to {self.out}" if self.out else "")
                + ")")


def identify(log: PathLike, spec: Spec | PathLike | None = None, *, overrides: Sequence[str] = (), kind: str = "auto",
             out: PathLike | None = None, progress: Progress | None = None) -> Identification:
    """Estimate the motor from a free-space log or K_e from a contact log: ``fimp identify``.

    Parameters
    ----------
    log : path
        CSV with a header: time, command and position/speed/current (free space), or time,
        torque, position and optionally surface, speed (contact).
    spec : Spec, path or None
        The axis the log comes from (the parameters not identified, the controller); a path is
        named in identified.toml's header as the spec it started from.
    overrides : sequence of str
        ``"section.key=value"`` applied to a spec given as a path (``--set``).
    kind : "auto", "free_space" or "contact"
        ``"auto"``: contact when the log has a torque column.
    out : path, optional
        Write identify.json, identified.toml and fit.png (or contact.png).
    progress : callable, optional

    Examples
    --------
    A contact log of a 50 N m/rad surface met at θ = 4 mrad:

    >>> import tempfile, pathlib
    >>> import fuzzimp
    >>> log = pathlib.Path(tempfile.mkdtemp()) / "press.csv"
    >>> _ = log.write_text("time,torque,position\\n" + "".join(
    ...     f"{k * 1e-3},{max(0.0, 50 * (k * 1e-4 - 4e-3))},{k * 1e-4}\\n" for k in range(100)))
    >>> found = fuzzimp.identify(log)
    >>> type(found.fit).__name__, round(found.fit.stiffness, 9), found.model_fits
    ('ContactFit', 50.0, True)
    """
    from fuzzimp.design.identify import identify_contact, identify_motor, read_log
    from fuzzimp.reports.identify import write_identification
    from fuzzimp.reports.rundir import claim_run_folder, run_transaction

    as_path(log, "log", "a CSV log's path")
    if kind not in ("auto", "free_space", "free-space", "contact"):
        raise SpecError("kind", kind, "auto, free_space or contact")
    spec_given = spec
    if overrides:
        if isinstance(spec, Spec):
            raise SpecError("overrides", list(overrides), "overrides of a spec given as a path or None; "
                            "apply them to a Spec with dataclasses.replace or load_spec(path, overrides)")
        from fuzzimp.specs import load_spec

        spec = load_spec(spec, overrides)
    spec = as_spec(spec)

    def fit(data):
        say = progress or (lambda _text: None)
        say(f"{data.kind.replace('_', '-')} log, {len(data.time)} rows: fitting")
        try:
            return identify_motor(data, spec, progress) if data.kind == "free_space" else identify_contact(data, spec)
        except np.linalg.LinAlgError as exc:  # values near overflow (1e300): the regressions cannot be solved
            raise SpecError("log", os.fspath(log), "a log whose values a least-squares fit can take (measured "
                            "signals in their units, far from overflow)", f"the fit failed: {exc}") from None

    with notices.reporting_to(progress):
        if out is None:
            data = read_log(log, spec, kind=kind.replace("-", "_"))
            return Identification(fit(data), data)
        with claim_run_folder(out):  # a bad --out is refused before the log is read
            data = read_log(log, spec, kind=kind.replace("-", "_"))
            found = fit(data)
            with run_transaction(out, command="identify") as stage:
                files = write_identification(stage, found, data, spec, spec_source(spec_given))
    return Identification(found, data, Path(out), tuple(files))


def export(spec: Spec | PathLike | None = None, *, design=None, out: PathLike | None = None):
    """The controller as C99 sources: ``fimp export`` (a :class:`GeneratedController`).

    ``design``: export these parameters (a Design, a design.json record or path); only a design
    the optimiser declared feasible, and made for this spec (as the verification's
    ``design_feasible`` judges it), goes to the robot. Given ``out``, the sources are written there.

    Examples
    --------
    >>> import fuzzimp
    >>> generated = fuzzimp.export()
    >>> "double fimp_step(" in generated.files["fimp_controller.h"]
    True
    """
    from fuzzimp.design.codegen import generate_controller
    from fuzzimp.design.optimisation.space import apply_design
    from fuzzimp.reports.design_file import require_feasible_design
    from fuzzimp.reports.exports import write_controller
    from fuzzimp.reports.rundir import claim_run_folder

    spec = as_spec(spec)
    given = design_input(design, spec)
    if given.record is not None:  # only a feasible design made for this spec goes to the robot
        from fuzzimp.verify.design_record import check_design_record

        require_feasible_design(given.file or "the design given", given.record)
        spec = apply_design(spec, given.record["parameters"])
        made_for = check_design_record(spec, given.record)  # as verify judges it: this spec's design
        if not made_for.passed:
            raise SpecError("design", os.fspath(given.file) if given.file else "the design given",
                            "a design made for this spec", made_for.reason)
    if out is None:
        return generate_controller(spec)
    with claim_run_folder(out):  # a bad --out is refused before the C is generated
        generated = generate_controller(spec)
        write_controller(out, generated)
    return generated


def fis_export(spec: Spec | PathLike | None = None, out: PathLike | None = None):
    """The spec's damping FIS in physical units (``fimp fis export``); written as a .fis file to ``out``.

    Examples
    --------
    >>> import fuzzimp
    >>> fis = fuzzimp.app.fis_export(fuzzimp.load_spec(None, ["fuzzy.enabled=true"]))
    >>> [v.name for v in fis.inputs], len(fis.rules)
    (['force_error', 'change_of_error'], 49)
    """
    from fuzzimp.design.model.damping import physical_fis
    from fuzzimp.reports.exports import write_fis_file

    fis = physical_fis(as_spec(spec).fuzzy)
    if out is not None:
        write_fis_file(out, fis)
    return fis


@dataclass(frozen=True, slots=True)
class FisEvaluation:
    """:func:`fis_eval`'s rows: outputs per input row, and the inputs outside their ranges."""

    fis: object
    outputs: np.ndarray  # (n, n_outputs)
    outside: dict  # input name -> rows outside its range (evaluated as given, as evalfis)

    def __repr__(self) -> str:
        names = ", ".join(v.name for v in self.fis.outputs)
        return (f"FisEvaluation({len(self.outputs)} rows of {names} from {self.fis.name!r}"
                + (f"; outside their ranges: {self.outside}" if self.outside else "") + ")")

    def csv_lines(self) -> list[str]:
        """The result as CSV: a header of the output names, a row per input row (full precision)."""
        return [",".join(v.name for v in self.fis.outputs)] + [",".join(repr(float(v)) for v in row)
                                                                for row in self.outputs]


def fis_eval(fis: PathLike, rows: PathLike | np.ndarray, *, mode: str = "matlab", header: bool = True,
             out: PathLike | None = None) -> FisEvaluation:
    """Evaluate a .fis file on rows of inputs, as MATLAB's evalfis (``fimp fis eval``).

    ``rows``: a CSV path (its header names the inputs, any order; ``header=False``: the FIS's
    input order) or an array; ``out``: write the CSV result there.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> import fuzzimp
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "damping.fis"
    >>> _ = fuzzimp.app.fis_export(None, path)
    >>> result = fuzzimp.app.fis_eval(path, np.array([[0.0, 0.0], [1e3, 0.0]]))
    >>> result.csv_lines()[0], bool(abs(result.outputs[0, 0]) < 1e-12), result.outside  # ZO at the origin
    ('damping', True, {'force_error': 1})
    """
    from fuzzimp.design.csv_input import read_named_columns
    from fuzzimp.design.fuzzy import evaluate, read_fis

    system = read_fis(fis)
    names = [v.name for v in system.inputs]
    if isinstance(rows, (str, os.PathLike)):
        x = read_named_columns(rows, names, header=header, field="csv")
    else:
        x = np.asarray(rows, float)
        if x.ndim != 2 or x.shape[1] != len(names):
            raise SpecError("rows", f"an array of shape {x.shape}", f"rows of {len(names)} inputs ({', '.join(names)}): "
                            "shape (n, inputs)")
    outside = {v.name: int(np.sum((x[:, k] < v.range[0]) | (x[:, k] > v.range[1]))) for k, v in enumerate(system.inputs)}
    y = evaluate(system, x, mode=mode) if len(x) else np.zeros((0, len(system.outputs)))
    result = FisEvaluation(system, y, {name: n for name, n in outside.items() if n})
    if out is not None:
        from fuzzimp.reports.exports import write_text_file

        write_text_file(out, "\n".join(result.csv_lines()) + "\n")
    return result


@dataclass(frozen=True, slots=True)
class FisView:
    """:func:`fis_show`'s summary of a FIS, and the plots it wrote."""

    fis: object
    text: str
    files: tuple[str, ...] = ()

    def __repr__(self) -> str:
        return self.text


def fis_show(fis: PathLike, out: PathLike | None = None) -> FisView:
    """A .fis file's summary (``fimp fis show``); given ``out``, its membership plots there (and the
    surface of a two-input system).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import fuzzimp
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = fuzzimp.app.fis_export(None, folder / "damping.fis")
    >>> view = fuzzimp.app.fis_show(folder / "damping.fis", folder / "plots")
    >>> view.files
    ('memberships.png', 'surface.png')
    """
    from fuzzimp.design.fuzzy import read_fis
    from fuzzimp.reports.fis_plots import plot_memberships, plot_surface, summary_text
    from fuzzimp.reports.rundir import run_transaction

    system = read_fis(fis)
    files = []
    if out is not None:
        with run_transaction(out, command="fis show") as stage:
            files.append(plot_memberships(stage, system).name)
            surface = plot_surface(stage, system)
            if surface is not None:
                files.append(surface.name)
    return FisView(system, summary_text(system), tuple(files))
