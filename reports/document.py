"""Format-neutral model of the sign-off report.

:mod:`reports.content` builds one :class:`Document` from a run folder; :mod:`reports.html` and
:mod:`reports.pdf` only lay it out. Every string, number and figure therefore appears
identically in both files, and a number's text is produced once, by
:mod:`reports.formatting`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Union

from fuzzimp.reports.plots import Plot

__all__ = ["Cell", "Table", "Paragraph", "BulletList", "Equation", "Figure", "Section", "Document", "Block",
           "PASS", "FAIL", "WARN"]

PASS, FAIL, WARN = "pass", "fail", "warn"


@dataclass(frozen=True, slots=True)
class Cell:
    """One table cell.

    Attributes
    ----------
    text : str
        What is shown (plain text; escaped by the HTML writer).
    status : str
        ``"pass"``, ``"fail"``, ``"warn"`` or ``""``: colours the cell.
    data : tuple of (str, str)
        Machine-readable attributes for the HTML (``data-<key>="<value>"``), e.g. the exact
        JSON value behind a formatted number, so tests can tie the text to ``verdict.json``.
    """

    text: str
    status: str = ""
    data: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True, slots=True)
class Table:
    """A table with a header row.

    Attributes
    ----------
    key : str
        Identifier (HTML ``id`` and test handle).
    columns : tuple of str
        Header texts.
    rows : tuple of tuple of Cell
        Body rows, each as long as ``columns``.
    widths : tuple of float
        Relative column widths (used by the PDF; the browser sizes HTML columns itself).
    row_status : tuple of str
        Per-row status (``"pass"``/``"fail"``/``""``) for row highlighting.
    """

    key: str
    columns: tuple[str, ...]
    rows: tuple[tuple[Cell, ...], ...]
    widths: tuple[float, ...]
    row_status: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Paragraph:
    """Running text; ``status`` marks a notice (``"warn"``, ``"fail"``, ``"pass"``)."""

    text: str
    status: str = ""


@dataclass(frozen=True, slots=True)
class BulletList:
    """Bulleted items, each ``(lead, text)``: ``lead`` is shown bold (may be empty)."""

    items: tuple[tuple[str, str], ...]


@dataclass(frozen=True, slots=True)
class Equation:
    """A displayed equation ``lhs relation numerator / denominator`` (or ``lhs relation rhs``).

    Attributes
    ----------
    label : str
        Equation number as in the seed, e.g. ``"(14, 16) corrected"``.
    lhs, relation : str
        Left-hand side and relation sign.
    numerator : str
        Right-hand side, or the numerator when ``denominator`` is set.
    denominator : str
        Empty for a one-line equation.
    note : str
        One sentence under the equation.
    """

    label: str
    lhs: str
    relation: str
    numerator: str
    denominator: str = ""
    note: str = ""

    @property
    def linear(self) -> str:
        """The equation on one line (plain text)."""
        if self.denominator:
            return f"{self.lhs} {self.relation} [{self.numerator}] / ({self.denominator})"
        return f"{self.lhs} {self.relation} {self.numerator}"


@dataclass(frozen=True, slots=True)
class Figure:
    """A plot placed in the document."""

    plot: Plot


Block = Union[Paragraph, BulletList, Table, Equation, Figure, "Section"]


@dataclass(frozen=True, slots=True)
class Section:
    """A titled section; ``blocks`` may hold sub-sections."""

    key: str
    title: str
    blocks: tuple[Block, ...] = field(default_factory=tuple)


@dataclass(frozen=True, slots=True)
class Document:
    """The whole report.

    Attributes
    ----------
    title, subtitle : str
        Heading lines.
    signed_off : bool
        True iff every check in ``verdict.json`` passed.
    verdict_text : str
        ``"SIGNED OFF"`` or ``"NOT SIGNED OFF"``.
    verdict_detail : str
        One line under the banner (counts, spec hash).
    sections : tuple of Section
        In reading order.
    study : bool
        A document that decides nothing (a trade-off study): its banner is a notice, neither a
        pass nor a fail, and ``signed_off`` is False.
    signature : str
        The folder's signature, one line under the banner (:mod:`reports.signature`); empty for
        a document of no folder.
    trusted : bool
        False when the record cannot be trusted (a signature that does not hold, or trust asked
        and not met): the banner is then a failure whatever the checks say.
    """

    title: str
    subtitle: str
    signed_off: bool
    verdict_text: str
    verdict_detail: str
    sections: tuple[Section, ...]
    study: bool = False
    signature: str = ""
    trusted: bool = True

    @property
    def banner_status(self) -> str:
        """The banner's colour: ``"warn"`` for a study, else ``"pass"`` or ``"fail"``."""
        if not self.trusted:
            return FAIL
        return WARN if self.study else PASS if self.signed_off else FAIL

    @property
    def banner_id(self) -> str:
        """``data-verdict`` of the HTML banner: ``study``, ``signed-off``, ``not-signed-off`` or
        ``not-trusted``."""
        if not self.trusted:
            return "not-trusted"
        return "study" if self.study else "signed-off" if self.signed_off else "not-signed-off"
