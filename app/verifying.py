"""``fimp verify`` and ``fimp verify --reproduce`` as library calls: each does what its command
does and returns what the command prints from."""

from __future__ import annotations


from fuzzimp import notices
from fuzzimp.app.inputs import PathLike, as_signing_key, as_spec, design_input
from fuzzimp.design.optimisation.optimise import Design
from fuzzimp.design.spec import Spec
from fuzzimp.notices import Progress
from fuzzimp.reports.rundir import claim_run_folder
from fuzzimp.reports.signature import SigningKey
from fuzzimp.reports.verdict_files import write_verification
from fuzzimp.verify.run import VerificationRun
from fuzzimp.verify.run import verify as verify_spec

__all__ = ["verify", "reproduce"]


def verify(spec: Spec | PathLike | None = None, design: Design | dict | PathLike | None = None, *,
           out: PathLike | None = None, sign: SigningKey | None = None,
           progress: Progress | None = None) -> VerificationRun:
    """Every check of the verification: ``fimp verify``.

    Parameters
    ----------
    spec : Spec, path or None
        The controller, plant, goals and the ranges to verify over (``None``: the embedded default).
    design : Design, design.json record, path or None
        Verify these parameters (applied to ``spec``) instead of the spec's own: what
        :func:`fuzzimp.optimise` returned, a record as :func:`fuzzimp.read_design` reads it,
        or the path of a design.json (or of a folder holding one).
    out : path, optional
        Write the run folder as one step: verdict.json, junit.xml, traces.npz (fuzzy.json for a
        fuzzy law), the design verified, manifest.json; claimed before any work.
    sign : SigningKey or path, optional
        Sign the folder (``signature.json``): a key (:func:`fuzzimp.load_signing_key`) or its
        file's path, read before any work.
    progress : callable, optional
        One line of text per stage; nothing is printed.

    Returns
    -------
    VerificationRun
        ``.verdict`` (``passed``, ``checks``) and the traces behind the sweep checks.

    Examples
    --------
    >>> import fuzzimp
    >>> quick = fuzzimp.load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2"])
    >>> run = fuzzimp.verify(quick)  # the seed's own parameters: eq. 22 does not hold
    >>> run.verdict.passed, run.verdict.check("eq22_stability_bound").passed
    (False, False)
    """
    key = as_signing_key(sign)  # a bad key is refused before any work
    spec = as_spec(spec)
    given = design_input(design, spec)
    with notices.reporting_to(progress):
        if out is None:
            return verify_spec(spec, progress=progress, design=given.record)
        carry, records = given.carried()
        with claim_run_folder(out):
            run = verify_spec(spec, progress=progress, design=given.record)
            write_verification(out, run, carry=carry, records=records, sign=key)
    return run


def reproduce(run_dir: PathLike, *, scheduler: str = "", progress: Progress | None = None):
    """Recompute a run folder's verification from its own spec and design and compare:
    ``fimp verify --reproduce`` (:func:`fuzzimp.reports.reproduce.reproduce`). Writes nothing.

    Returns
    -------
    Reproduction
        ``reproduced`` and each difference named (timings and dates aside).

    Examples
    --------
    >>> import tempfile
    >>> import fuzzimp
    >>> spec = fuzzimp.load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5",
    ...                                    "verify.search_starts=0"])
    >>> folder = tempfile.mkdtemp()
    >>> _ = fuzzimp.verify(spec, out=folder)
    >>> again = fuzzimp.reproduce(folder)
    >>> again.reproduced, again.differences
    (True, ())
    """
    from fuzzimp.app.records import require_run_folder
    from fuzzimp.executor import check_local_workers
    from fuzzimp.reports.reproduce import reproduce as recompute

    require_run_folder(run_dir, "run_dir")  # a folder, not a link to one, nothing inside it a link
    if scheduler:
        check_local_workers(scheduler)
    with notices.reporting_to(progress):
        return recompute(run_dir, progress=progress, scheduler=scheduler)
