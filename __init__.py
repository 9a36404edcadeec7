"""fuzzimp — design, verification and sign-off of fuzzy impedance controllers for robot-arm axes.

The library behind ``fimp``: every command is a function here, the very function the command
calls (:mod:`fuzzimp.app`; the CLI only parses arguments, prints and maps exit codes). Specs are
a :class:`Spec`, a TOML path or ``None`` (the embedded default); designs a :class:`Design`, a
design.json record or path; a string is always a path. Nothing prints: pass ``progress=print``
(or any callable taking one line) to follow a long command. Results are short in ``repr``, have
an HTML summary in a notebook, and ``.plot()`` where there is something to draw.

=========================================  ===========================================================
``load_spec(path, overrides)``              the embedded default or a TOML file, with overrides
                                            (TOML text: ``load_spec(text=...)``)
``simulate(spec, out=None)``                ``fimp simulate``: one run and its metrics (:class:`Simulation`)
``simulate_batch(spec, stiffnesses)``       the bare signals of many runs (:class:`TimeResponse`)
``optimise(spec, out=None)``                ``fimp design``: optimised and post-checked (:class:`Design`)
``pareto(spec, "iae,max_overshoot_pct")``   ``fimp design --pareto``: the trade-off fronts
``verify(spec, design=None, out=None)``     ``fimp verify``: every check (:class:`VerificationRun`;
                                            ``.verdict``); ``fuzzimp.verify`` is also the package
``signoff(spec, out, design="optimise")``   ``fimp signoff``: design -> verify -> report
``report(run_dir)``, ``reproduce(run_dir)``  ``fimp report``, ``fimp verify --reproduce``
``check_certificate(run_dir)``              ``fimp certificate check``: numpy re-checks every claim
``identify(log, spec)``                     ``fimp identify``: motor or K_e from a log
``commission(free, contact, spec, out=)``   ``fimp commission``: two logs -> a signed-off controller in C
``export(spec, design=None, out=None)``     ``fimp export``: the controller as C99 sources
``generate_key``, ``load_signing_key``,     ``fimp keygen``, ``--sign KEYFILE``, ``--trust KEY.pub``
``load_trusted_keys``, ``check_signature``
``read_fis(path)``, ``evaluate_fis``        MATLAB .fis files and ``evalfis``-compatible evaluation
``plot_response``, ``plot_sweep``,          a response, a verification's sweep, each goal's worst case
``plot_worst_cases``                        against its limit (matplotlib Axes; ``ax=`` to draw on yours)
=========================================  ===========================================================

Examples
--------
>>> import fuzzimp
>>> spec = fuzzimp.load_spec(None, overrides=["impedance.damping=0.5"])
>>> spec.impedance.damping
0.5
>>> run = fuzzimp.simulate(spec)
>>> round(run.metrics.final_torque, 6), run.metrics.tail_status
(0.05015, 'exact')
>>> quick = fuzzimp.load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2"])
>>> verification = fuzzimp.verify(quick)
>>> verification.verdict.passed, verification.verdict.check("eq22_stability_bound").passed
(False, False)

Names are imported on first use, so ``import fuzzimp`` stays cheap.
"""

from __future__ import annotations

import sys
import types
from importlib import import_module

from fuzzimp.version import __version__


def _verify_command():
    """fimp verify's function (imported on first use: ``import fuzzimp`` stays cheap)."""
    from fuzzimp.app import verify

    return verify


class _CommandPackage(types.ModuleType):
    # The fuzzimp.verify package, callable as fimp verify's function (fuzzimp.app.verify):
    # fuzzimp.verify(spec, design) reads as the command a notebook user expects; its signature
    # (a notebook's completion) and its documentation (help(), inspect.getdoc) are the command's,
    # the package's own following. Only the package root knows this: the verify layer does not
    # import the app.

    @property
    def __doc__(self) -> str:  # a data descriptor: it wins over the module's own __doc__
        import inspect

        package = inspect.cleandoc(self.__dict__.get("__doc__") or "")
        command = inspect.cleandoc(_verify_command().__doc__)
        return f"{command}\n\nThe package fuzzimp.verify\n--------------------------\n{package}"

    @property
    def __signature__(self):
        import inspect

        return inspect.signature(_verify_command())

    def __call__(self, *args, **kwargs):
        return _verify_command()(*args, **kwargs)

    def __reduce__(self):  # pickled by name (a process pool's task): unpickled as the package again
        return import_module, (self.__name__,)


class _Package(types.ModuleType):
    """The package root: as the import system binds the ``verify`` subpackage to it, that module
    becomes a :class:`_CommandPackage` (module ``__class__`` assignment)."""

    def __setattr__(self, name: str, value) -> None:
        if name == "verify" and type(value) is types.ModuleType:
            value.__class__ = _CommandPackage
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

_API = {
    "load_spec": "fuzzimp.specs",
    "spec_from_toml": "fuzzimp.specs",
    "Spec": "fuzzimp.design.spec",
    "SpecError": "fuzzimp.errors",
    "FisFormatError": "fuzzimp.errors",
    "SolverFailure": "fuzzimp.errors",
    "RunFolderError": "fuzzimp.errors",
    "TimeResponse": "fuzzimp.design.simulation.simulate",
    "simulate": "fuzzimp.app",
    "Simulation": "fuzzimp.app",
    "simulate_batch": "fuzzimp.design.simulation.simulate",
    "ForceMetrics": "fuzzimp.design.simulation.metrics",
    "force_metrics": "fuzzimp.design.simulation.metrics",
    "Design": "fuzzimp.design.optimisation.optimise",
    "optimise": "fuzzimp.app",  # fimp design (fuzzimp.app.design; fuzzimp.design is the package)
    "pareto": "fuzzimp.app",
    "ParetoStudy": "fuzzimp.app",
    "VerificationRun": "fuzzimp.verify.run",
    "Verdict": "fuzzimp.verify.verdict",
    "Check": "fuzzimp.verify.verdict",
    "write_verification": "fuzzimp.reports.verdict_files",
    "signoff": "fuzzimp.app",
    "SignoffResult": "fuzzimp.app",
    "report": "fuzzimp.app",
    "reproduce": "fuzzimp.app",
    "check_certificate": "fuzzimp.app",
    "identify": "fuzzimp.app",
    "Identification": "fuzzimp.app",
    "commission": "fuzzimp.app",
    "CommissionResult": "fuzzimp.app",
    "export": "fuzzimp.app",
    "model": "fuzzimp.app",
    "fis_export": "fuzzimp.app",
    "fis_eval": "fuzzimp.app",
    "fis_show": "fuzzimp.app",
    "render_report": "fuzzimp.reports.report",
    "generate_key": "fuzzimp.reports.signature",
    "load_signing_key": "fuzzimp.reports.signature",
    "load_trusted_keys": "fuzzimp.reports.signature",
    "check_signature": "fuzzimp.reports.signature",
    "read_design": "fuzzimp.reports.design_file",
    "write_design": "fuzzimp.reports.design_file",
    "FuzzySystem": "fuzzimp.design.fuzzy",
    "read_fis": "fuzzimp.design.fuzzy",
    "write_fis": "fuzzimp.design.fuzzy",
    "GeneratedController": "fuzzimp.design.codegen",
    "plot_response": "fuzzimp.reports.notebook",
    "plot_sweep": "fuzzimp.reports.notebook",
    "plot_worst_cases": "fuzzimp.reports.notebook",
}
_PACKAGES = ("app", "verify")  # subpackages a user reaches as fuzzimp.<name> (fuzzimp.verify is also callable)
__all__ = ["__version__", *_PACKAGES, "evaluate_fis", *_API]


def evaluate_fis(fis, inputs, mode: str = "matlab"):
    """Evaluate a FIS on rows of inputs, ``(n, n_inputs) -> (n, n_outputs)`` (MATLAB ``evalfis``).

    Examples
    --------
    >>> import fuzzimp
    >>> from fuzzimp.design.fuzzy import default_fis
    >>> round(float(fuzzimp.evaluate_fis(default_fis(), [[0.0, 0.0]])[0, 0]), 12)  # ZO at the origin
    0.0
    """
    from fuzzimp.design.fuzzy import evaluate

    return evaluate(fis, inputs, mode=mode)


def __getattr__(name: str):
    if name in _PACKAGES:  # fuzzimp.verify: the package, callable as fimp verify's function
        return import_module(f"fuzzimp.{name}")
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'fuzzimp' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API) | set(_PACKAGES))
