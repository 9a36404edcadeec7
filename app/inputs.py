"""What the commands accept, one rule for all: a spec, a design, a path.

A spec is a :class:`~fuzzimp.design.spec.Spec`, a path of a TOML file (``str`` or
:class:`os.PathLike`) or ``None`` for the embedded default; TOML *text* is
:func:`fuzzimp.specs.spec_from_toml`'s (or ``load_spec(text=...)``). A design is a
:class:`~fuzzimp.design.optimisation.optimise.Design`, a design.json record (a ``dict``, as
:func:`fuzzimp.read_design` returns it), the path of a design.json (or of a folder holding one),
or ``None`` for the spec's own parameters. A string is always a path, never content.

Examples
--------
>>> from importlib import resources
>>> from fuzzimp.app.inputs import as_spec, design_input
>>> as_spec(None).motor.inertia
0.01
>>> given = design_input(resources.files("fuzzimp.specs") / "default.design.json")
>>> given.file.name, given.record["feasible"], given.carried()[1]
('default.design.json', True, {})
>>> design_input(3.0)
Traceback (most recent call last):
...
fuzzimp.errors.SpecError: design = 3.0 is invalid: expected a Design, a design.json record (dict), the path of a design.json or of a folder holding one, or None
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from fuzzimp.errors import SpecError

if TYPE_CHECKING:  # imported where used: a reviewer's commands (app.records) load no solver
    from fuzzimp.design.optimisation.optimise import Design
    from fuzzimp.design.spec import Spec

__all__ = ["as_spec", "design_input", "DesignInput", "PathLike", "as_path", "as_signing_key"]

PathLike = str | os.PathLike[str]
_DESIGN_ALLOWED = ("a Design, a design.json record (dict), the path of a design.json or of a folder holding one, "
                   "or None")


def as_path(value, name: str, what: str = "a folder's path"):
    """``value`` when it is a path (``str`` or :class:`os.PathLike`), else SpecError naming ``name``."""
    if isinstance(value, (str, os.PathLike)) and os.fspath(value):
        return value
    raise SpecError(name, value, f"{what} (a str or os.PathLike)")


def as_signing_key(sign):
    """A command's ``sign``: None, a :class:`~fuzzimp.reports.signature.SigningKey`, or the path of
    a private key file (read and checked now, before any work, as ``--sign KEYFILE`` is)."""
    from fuzzimp.reports.signature import SigningKey, load_signing_key

    if sign is None or isinstance(sign, SigningKey):
        return sign
    if isinstance(sign, (str, os.PathLike)):
        return load_signing_key(sign)
    raise SpecError("sign", sign, "a SigningKey (fuzzimp.load_signing_key, fuzzimp.generate_key), the path of a "
                    "private key file, or None")


def as_spec(spec: Spec | PathLike | None) -> Spec:
    """The :class:`Spec` a command was given: itself, the TOML file a path names, or the default;
    its ``compute.scheduler`` checked before any work (``local:N`` beyond this machine's cap)."""
    from fuzzimp.design.spec import Spec
    from fuzzimp.executor import check_local_workers

    if spec is None or isinstance(spec, (str, os.PathLike)):
        from fuzzimp.specs import load_spec

        spec = load_spec(spec)
    if not isinstance(spec, Spec):
        raise SpecError("spec", spec, "a Spec, the path of a TOML spec file, or None for the embedded default")
    check_local_workers(spec.compute.scheduler)
    return spec


@dataclass(frozen=True, slots=True)
class DesignInput:
    """A design as a command takes it: its design.json record, where it came from."""

    record: dict | None  # the design.json object (None: the spec's own parameters)
    file: Path | None = None  # the design.json read, carried into the run folder as it is

    @property
    def feasible(self) -> bool:
        return bool(self.record and self.record["feasible"])

    @property
    def file_name(self) -> str:
        """design.json or design.infeasible.json, as a run folder names the record."""
        from fuzzimp.reports.design_file import DESIGN_FILE, INFEASIBLE_DESIGN_FILE

        return DESIGN_FILE if self.feasible else INFEASIBLE_DESIGN_FILE

    def carried(self) -> tuple[dict[str, Path], dict[str, dict]]:
        """The design as a run folder keeps it, ``(carry, records)`` for
        :func:`~fuzzimp.reports.rundir.run_transaction`: the file copied as it is, else the record
        written (a Design or a record given in memory)."""
        if self.record is None:
            return {}, {}
        if self.file is not None:
            return {self.file_name: self.file}, {}
        return {}, {self.file_name: self.record}


def design_input(design: Design | dict | PathLike | None, problem: Spec | None = None) -> DesignInput:
    """Read or convert a command's ``design`` argument (module docstring); a path is read once,
    validated (:func:`fuzzimp.read_design`), and its file kept to be carried as it is.

    ``problem``: the spec a :class:`Design` was optimised for (its record's ``spec_hash``, as
    ``fimp design`` writes it) when the design does not carry it (``Design.problem``)."""
    from fuzzimp.design.optimisation.optimise import Design
    from fuzzimp.reports.design_file import DESIGN_FILE, design_to_dict, read_design, validate_design

    if design is None:
        return DesignInput(None)
    if isinstance(design, Design):
        # the record exactly as design.json holds it (a JSON round trip: lists, not tuples)
        record = design_to_dict(design, design.problem or problem or design.spec)
        return DesignInput(json.loads(json.dumps(record, allow_nan=False)))
    if isinstance(design, dict):
        validate_design("design (a record)", design)
        return DesignInput(design)
    if isinstance(design, (str, os.PathLike)):
        source = Path(design)
        source = source / DESIGN_FILE if source.is_dir() else source
        return DesignInput(read_design(source, require_feasible=False), file=source)
    raise SpecError("design", design, _DESIGN_ALLOWED)
