"""fuzzimp — design, verification and sign-off of fuzzy impedance controllers for robot-arm axes.

The library behind ``fimp``: every command is a function here, doing exactly what the command
does (the CLI only parses arguments, prints and maps exit codes).

=====================================  ===========================================================
``load_spec(source, overrides)``        the embedded default, a TOML file or TOML text, with overrides
``simulate(spec)``                      one closed-loop run (:class:`TimeResponse`, whole-press tail)
``force_metrics(response)``             the goals' metrics of a run, over the whole press
``optimise(spec)``                      ``fimp design``: optimise ``[design]`` against ``[goals]``,
                                        post-checked (:class:`Design`)
``verify(spec, design=None)``           every check (:class:`VerificationRun`; ``.verdict``); the
                                        package ``fuzzimp.verify`` is itself this function
``write_verification(out, run)``        verdict.json, junit.xml, traces.npz
``render_report(out)``                  report.html and report.pdf of a run folder
``signoff(spec, out)``                  design -> verify -> report, as ``fimp signoff``
``load_signing_key``, ``check_signature``  ``--sign KEYFILE`` (``signoff(..., sign=key)``) and
                                        ``--trust KEY.pub`` (:mod:`fuzzimp.reports.signature`)
``read_fis(path)``, ``evaluate_fis``    MATLAB .fis files and ``evalfis``-compatible evaluation
``export_c(spec)``                      the controller as C99 sources (:class:`GeneratedController`)
=====================================  ===========================================================

Examples
--------
>>> import fuzzimp
>>> spec = fuzzimp.load_spec(None, overrides=["impedance.damping=0.5"])
>>> spec.impedance.damping
0.5
>>> response = fuzzimp.simulate(spec)
>>> metrics = fuzzimp.force_metrics(response)
>>> round(metrics.final_torque, 6), metrics.tail_status
(0.05015, 'exact')
>>> quick = fuzzimp.load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2"])
>>> run = fuzzimp.verify(quick)
>>> run.verdict.passed, run.verdict.check("eq22_stability_bound").passed
(False, False)

Names are imported on first use, so ``import fuzzimp`` stays cheap.
"""

from __future__ import annotations

from importlib import import_module

from fuzzimp.version import __version__

_API = {
    "load_spec": "fuzzimp.specs",
    "spec_from_toml": "fuzzimp.specs",
    "Spec": "fuzzimp.design.spec",
    "SpecError": "fuzzimp.errors",
    "FisFormatError": "fuzzimp.errors",
    "SolverFailure": "fuzzimp.errors",
    "RunFolderError": "fuzzimp.errors",
    "TimeResponse": "fuzzimp.design.simulation.simulate",
    "simulate": "fuzzimp.design.simulation.simulate",
    "simulate_batch": "fuzzimp.design.simulation.simulate",
    "ForceMetrics": "fuzzimp.design.simulation.metrics",
    "force_metrics": "fuzzimp.design.simulation.metrics",
    "Design": "fuzzimp.design.optimisation.optimise",
    "optimise": "fuzzimp.design.optimisation.optimise",
    "VerificationRun": "fuzzimp.verify.run",
    "Verdict": "fuzzimp.verify.verdict",
    "Check": "fuzzimp.verify.verdict",
    "write_verification": "fuzzimp.reports.signoff",
    "signoff": "fuzzimp.reports.signoff",
    "SignoffResult": "fuzzimp.reports.signoff",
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
}
__all__ = ["__version__", "verify", "evaluate_fis", "export_c", *_API]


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


def export_c(spec):
    """The spec's controller as C99 sources (``fimp export``): a :class:`GeneratedController`.

    Examples
    --------
    >>> import fuzzimp
    >>> generated = fuzzimp.export_c(fuzzimp.load_spec(None))
    >>> "double fimp_step(" in generated.files["fimp_controller.h"]
    True
    """
    from fuzzimp.design.codegen import generate_controller

    return generate_controller(spec)


def __getattr__(name: str):
    if name == "verify":  # the package, callable as its main function (fuzzimp.verify.verify)
        return import_module("fuzzimp.verify")
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'fuzzimp' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
