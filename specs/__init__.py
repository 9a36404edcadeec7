"""Specs: the embedded default (``default.toml``), the shipped designs, and the spec loader.

:func:`load_spec` is how both the CLI (``--spec``, ``--set``) and library users get a
:class:`~fuzzimp.design.spec.Spec`: from the embedded default, a TOML file, or TOML text
(``text=``), with ``section.key=value`` overrides in TOML syntax.

Examples
--------
>>> from fuzzimp.specs import load_spec
>>> load_spec(None, overrides=["impedance.damping=0.5"]).impedance.damping
0.5
>>> load_spec(text="[motor]\\ninertia = 0.02\\n").motor.inertia
0.02
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

__all__ = ["load_spec", "spec_from_toml", "default_spec_text", "DEFAULT_SPEC_NAME"]

DEFAULT_SPEC_NAME = "specs/default.toml (embedded)"


def default_spec_text() -> str:
    """The embedded default spec, as TOML text.

    Examples
    --------
    >>> default_spec_text().splitlines()[0].startswith("# Embedded default spec")
    True
    """
    return resources.files(__name__).joinpath("default.toml").read_text(encoding="utf-8")


def spec_from_toml(text: str, overrides: Sequence[str] = (), *, name: str = "<spec text>"):
    """A validated spec from TOML text, with ``section.key=value`` overrides applied.

    Raises
    ------
    SpecError
        Invalid TOML (naming ``name``; also numbers of more digits than Python converts and
        nesting deeper than it recurses), an unknown section or key, a wrong type or an
        out-of-range value (naming the field, the value and what is allowed).

    Examples
    --------
    >>> spec_from_toml("[pid]\\nkp = 200.0\\n", ["pid.kd=50"]).pid.kp, spec_from_toml("").pid.kd
    (200.0, 80.0)
    >>> spec_from_toml("[pid]\\nkp = -1.0\\n")
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: pid.kp = -1.0 is invalid: expected a finite number >= 0
    """
    from fuzzimp.errors import SpecError
    from fuzzimp.design.spec import apply_overrides, spec_from_mapping

    if not isinstance(text, str):
        raise SpecError("spec", name, "TOML text (a str)", f"got {type(text).__name__}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError("spec", name, "valid TOML", str(exc)) from None
    except ValueError as exc:  # tomllib lets Python's int() limit through: an integer of > 4300 digits
        raise SpecError("spec", name, "valid TOML with numbers of at most 4300 digits", str(exc)) from None
    except RecursionError:
        raise SpecError("spec", name, "valid TOML", "arrays or tables nested too deeply to read") from None
    return spec_from_mapping(apply_overrides(data, overrides))


def load_spec(source: str | os.PathLike[str] | None = None, overrides: Sequence[str] = (), *,
              text: str | None = None):
    """Load a spec: the embedded default (``None``), a TOML file, or TOML text given as ``text=``.

    Parameters
    ----------
    source : None, str or path
        ``None`` for ``specs/default.toml``; otherwise the path of a TOML file (a string is
        always a path, never TOML: the rule by type, as :func:`fuzzimp.read_fis`'s). Sections
        and keys not given take the default spec's values.
    overrides : sequence of str
        ``"section.key=value"`` in TOML syntax, applied in order (as ``--set``).
    text : str, optional
        TOML text instead of a file (:func:`spec_from_toml`); not with ``source``.

    Returns
    -------
    Spec

    Raises
    ------
    SpecError
        The file cannot be read or is not UTF-8 text, the TOML is invalid, or a value is not
        allowed; the message names the file or field, the value and what is allowed.

    Examples
    --------
    >>> spec = load_spec(None, ["environment.stiffness_range=[2.0, 50.0]"])
    >>> spec.environment.stiffness_range, spec.motor.inertia
    ((2.0, 50.0), 0.01)
    >>> load_spec(text="[motor]\\ninertia = 0.02\\n").motor.inertia
    0.02
    >>> load_spec("no/such/axis.toml")
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: spec = 'no/such/axis.toml' is invalid: expected a readable UTF-8 TOML file (no such file)
    """
    from fuzzimp.errors import SpecError

    if text is not None:
        if source is not None:
            raise SpecError("text", "(given with a source)", "either a spec file (source) or TOML text (text=), not both")
        return spec_from_toml(text, overrides)
    if source is None:
        return spec_from_toml(default_spec_text(), overrides, name=DEFAULT_SPEC_NAME)
    if not isinstance(source, (str, os.PathLike)):
        raise SpecError("spec", source, "the path of a TOML file (str or os.PathLike), or None for the default; "
                        "TOML text goes in text=")
    if isinstance(source, str) and "\n" in source:  # never guessed: said
        raise SpecError("spec", source, "the path of a TOML file", "this str has line breaks, as TOML text does: "
                        "pass it as load_spec(text=...)")
    from fuzzimp.textfile import UnreadableFile, read_text

    path = Path(source)
    try:
        text = read_text(path)
    except UnreadableFile as exc:
        raise SpecError("spec", str(path), "a readable UTF-8 TOML file", exc.reason) from None
    return spec_from_toml(text, overrides, name=str(path))
