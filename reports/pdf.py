"""Lay out a report :class:`~reports.document.Document` as a PDF with fpdf2 (pure Python).

All text is real, selectable PDF text in DejaVu Sans, the TrueType font shipped inside
matplotlib (already a dependency), so Unicode symbols (ξ, √, ≥, ∞, θ) render without system
fonts. Tables use fpdf2's table layout with repeated headers; figures are the same PNGs as in
the HTML. Every page carries the verdict in its footer; sections appear in the PDF outline.
"""

from __future__ import annotations

import io
import struct
from datetime import datetime, timezone
from pathlib import Path

import matplotlib
from fpdf import FPDF, FontFace, XPos, YPos

from fuzzimp.reports.document import (
    FAIL, PASS, WARN, BulletList, Cell, Document, Equation, Figure, Paragraph, Section, Table,
)

__all__ = ["render_pdf", "FONT_DIR"]

FONT_DIR = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
_FONTS = {("sans", ""): "DejaVuSans.ttf", ("sans", "B"): "DejaVuSans-Bold.ttf",
          ("sans", "I"): "DejaVuSans-Oblique.ttf", ("mono", ""): "DejaVuSansMono.ttf"}
_COLOURS = {PASS: (30, 125, 69), FAIL: (179, 38, 30), WARN: (138, 90, 0), "": (29, 29, 31)}
_FILLS = {PASS: (230, 244, 234), FAIL: (251, 233, 231), WARN: (255, 244, 214)}
_MUTED = (95, 99, 104)
_BODY_PT, _TABLE_PT, _SMALL_PT = 9.5, 7.3, 8.0
_WIDE_TABLE_COLUMNS, _WIDE_TABLE_PT = 8, 6.6  # tables this wide get a smaller font to keep rows on one line
_LINE_MM = 4.6  # body line height at _BODY_PT


class _ReportPDF(FPDF):
    """FPDF with a footer showing the verdict and page numbers."""

    def __init__(self, footer_text: str) -> None:
        super().__init__(orientation="portrait", unit="mm", format="A4")
        self.footer_text = footer_text

    def footer(self) -> None:
        self.set_y(-11)
        self.set_font("sans", "", 7.5)
        self.set_text_color(*_MUTED)
        self.cell(0, 5, f"{self.footer_text} · page {self.page_no()}/{{nb}}", align="C")


def _png_size(png: bytes) -> tuple[int, int]:
    if png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) >= 24:
        return struct.unpack(">II", png[16:24])
    return 1, 1


def _creation_date(text: str) -> datetime | None:
    try:
        return datetime.strptime(text, "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=timezone.utc)
    except (TypeError, ValueError):
        return None


def _body(pdf: FPDF, status: str = "", size: float = _BODY_PT, style: str = "") -> None:
    pdf.set_font("sans", style, size)
    pdf.set_text_color(*_COLOURS.get(status, _COLOURS[""]))


def _ensure_space(pdf: FPDF, height: float) -> None:
    if pdf.get_y() + height > pdf.page_break_trigger:
        pdf.add_page()


def _height_hint(pdf: FPDF, block: object) -> float:
    """Rough height [mm] of a block's start, to keep a heading with what follows it."""
    if isinstance(block, Figure):
        width, height = _png_size(block.plot.png)
        return min(pdf.epw * height / width + 12, pdf.eph * 0.8)
    if isinstance(block, Section):
        return 12 + (_height_hint(pdf, block.blocks[0]) if block.blocks else 0)
    if isinstance(block, Table):
        return 8 + 4.5 * min(len(block.rows), 4)
    return 14


def _heading(pdf: FPDF, title: str, level: int, following: float) -> None:
    size = {0: 14.0, 1: 11.5}.get(level, 10.5)
    _ensure_space(pdf, 12 + following)
    pdf.ln(3 if level else 5)
    pdf.start_section(title, level=level, strict=False)
    _body(pdf, size=size, style="B")
    pdf.multi_cell(0, size * 0.5, title, align="L", new_x=XPos.LMARGIN, new_y=YPos.NEXT)
    if level == 0:
        pdf.set_draw_color(208, 212, 218)
        pdf.set_line_width(0.5)
        pdf.line(pdf.l_margin, pdf.get_y() + 0.8, pdf.w - pdf.r_margin, pdf.get_y() + 0.8)
        pdf.ln(2.5)
    pdf.ln(1)


def _paragraph(pdf: FPDF, block: Paragraph) -> None:
    _body(pdf, block.status)
    if block.status in _FILLS:
        pdf.set_fill_color(*_FILLS[block.status])
        pdf.multi_cell(0, _LINE_MM, block.text, fill=True, padding=(1.2, 2.0), align="L", new_x=XPos.LMARGIN,
                       new_y=YPos.NEXT)
    else:
        pdf.multi_cell(0, _LINE_MM, block.text, align="L", new_x=XPos.LMARGIN, new_y=YPos.NEXT)
    pdf.ln(1.5)


def _bullets(pdf: FPDF, block: BulletList) -> None:
    left = pdf.l_margin
    for lead, text in block.items:
        _ensure_space(pdf, _LINE_MM * 2)
        pdf.set_x(left + 1.5)
        _body(pdf)
        pdf.write(_LINE_MM, "• ")
        pdf.set_left_margin(left + 5)
        if lead:
            _body(pdf, style="B")
            pdf.write(_LINE_MM, f"{lead}: ")
            _body(pdf)
        pdf.write(_LINE_MM, text)
        pdf.set_left_margin(left)
        pdf.ln(_LINE_MM + 0.6)
    pdf.ln(1)


def _table(pdf: FPDF, table: Table) -> None:
    _body(pdf, size=_TABLE_PT if len(table.columns) < _WIDE_TABLE_COLUMNS else _WIDE_TABLE_PT)
    pdf.set_fill_color(255, 255, 255)  # fpdf2 tables would otherwise inherit the last fill colour
    pdf.set_draw_color(190, 195, 202)
    pdf.set_line_width(0.15)
    heading = FontFace(emphasis="BOLD", fill_color=(241, 243, 244))
    with pdf.table(col_widths=table.widths, width=pdf.epw, text_align="LEFT", line_height=3.5,
                   headings_style=heading, padding=(0.8, 1.2), repeat_headings=1, v_align="TOP") as out:
        header = out.row()
        for column in table.columns:
            header.cell(column)
        for index, row in enumerate(table.rows):
            row_status = table.row_status[index] if index < len(table.row_status) else ""
            target = out.row()
            for number, cell in enumerate(row):
                target.cell(_fitting(cell.text), style=_cell_style(cell, row_status if number == 0 else ""),
                            align="RIGHT" if _numeric(cell) else "LEFT")
    pdf.ln(2.5)


PDF_CELL_CHARS = 600  # a table row must fit on a page: longer cell text is cut (report.html keeps it whole)


def _fitting(text: str) -> str:
    if len(text) <= PDF_CELL_CHARS:
        return text
    return f"{text[:PDF_CELL_CHARS]}… [{len(text) - PDF_CELL_CHARS} more characters in report.html]"


def _numeric(cell: Cell) -> bool:
    return any(key == "json" for key, _ in cell.data)


def _cell_style(cell: Cell, row_status: str) -> FontFace | None:
    fill = _FILLS.get(row_status) if row_status == FAIL else None
    if cell.status in (PASS, FAIL):
        return FontFace(emphasis="BOLD", color=_COLOURS[cell.status], fill_color=fill)
    if cell.status == WARN:
        return FontFace(color=_COLOURS[WARN], fill_color=fill)
    return FontFace(fill_color=fill) if fill else None


def _equation(pdf: FPDF, eq: Equation) -> None:
    _ensure_space(pdf, 20)
    label_w = 34.0
    top = pdf.get_y()
    _body(pdf, size=_SMALL_PT)
    pdf.set_text_color(*_MUTED)
    pdf.set_xy(pdf.l_margin, top + (2.6 if eq.denominator else 0.0))
    pdf.cell(label_w, 5, f"eq. {eq.label}")
    _body(pdf, size=10.5)
    x = pdf.l_margin + label_w
    left = f"{eq.lhs} {eq.relation} "
    if eq.denominator:
        pdf.set_xy(x, top + 2.6)
        pdf.cell(pdf.get_string_width(left) + 0.5, 5, left)
        x += pdf.get_string_width(left) + 1.0
        width = max(pdf.get_string_width(eq.numerator), pdf.get_string_width(eq.denominator)) + 3.0
        pdf.set_xy(x, top)
        pdf.cell(width, 5, eq.numerator, align="C")
        pdf.set_line_width(0.25)
        pdf.set_draw_color(29, 29, 31)
        pdf.line(x, top + 5.4, x + width, top + 5.4)
        pdf.set_xy(x, top + 5.8)
        pdf.cell(width, 5, eq.denominator, align="C")
        pdf.set_y(top + 11.5)
    else:
        pdf.set_xy(x, top)
        pdf.cell(0, 5, left + eq.numerator)
        pdf.set_y(top + 6)
    if eq.note:
        _body(pdf, size=_SMALL_PT)
        pdf.set_text_color(*_MUTED)
        pdf.set_x(pdf.l_margin + label_w)
        pdf.multi_cell(pdf.epw - label_w, 3.8, eq.note, align="L", new_x=XPos.LMARGIN, new_y=YPos.NEXT)
    pdf.ln(2)


def _figure(pdf: FPDF, figure: Figure) -> None:
    plot = figure.plot
    width_px, height_px = _png_size(plot.png)
    width = pdf.epw
    height = width * height_px / width_px
    _ensure_space(pdf, height + 12)
    pdf.image(io.BytesIO(plot.png), x=pdf.l_margin, y=pdf.get_y(), w=width, h=height, alt_text=plot.title)
    pdf.set_y(pdf.get_y() + height + 1.5)
    _body(pdf, size=_SMALL_PT, style="B")
    pdf.set_text_color(*_MUTED)
    pdf.write(3.8, f"{plot.title}. ")
    _body(pdf, size=_SMALL_PT)
    pdf.set_text_color(*_MUTED)
    pdf.write(3.8, plot.caption)
    pdf.ln(7)


def _section(pdf: FPDF, section: Section, level: int) -> None:
    _heading(pdf, section.title, level, _height_hint(pdf, section.blocks[0]) if section.blocks else 0)
    for block in section.blocks:
        if isinstance(block, Section):
            _section(pdf, block, level + 1)
        elif isinstance(block, Paragraph):
            _paragraph(pdf, block)
        elif isinstance(block, BulletList):
            _bullets(pdf, block)
        elif isinstance(block, Table):
            _table(pdf, block)
        elif isinstance(block, Equation):
            _equation(pdf, block)
        elif isinstance(block, Figure):
            _figure(pdf, block)
        else:
            raise TypeError(f"unknown report block {type(block).__name__}")


def _banner(pdf: FPDF, document: Document) -> None:
    status = document.banner_status
    top = pdf.get_y()
    pdf.set_fill_color(*_FILLS[status])
    pdf.set_draw_color(*_COLOURS[status])
    pdf.set_line_width(0.8)
    _body(pdf, size=8.5)
    lines = [text for text in (document.verdict_detail, document.signature) if text]
    count = sum(len(pdf.multi_cell(pdf.epw - 10, 3.8, text, dry_run=True, output="LINES")) for text in lines)
    height = max(21.0, 14.5 + 3.8 * count + 2.5)
    pdf.rect(pdf.l_margin, top, pdf.epw, height, style="DF")
    pdf.set_xy(pdf.l_margin + 5, top + 2.5)
    _body(pdf, status, size=22, style="B")
    pdf.cell(pdf.epw - 10, 10, document.verdict_text, align="L", new_x=XPos.LMARGIN, new_y=YPos.NEXT)
    _body(pdf, size=8.5)
    for text in lines:
        pdf.set_x(pdf.l_margin + 5)
        pdf.multi_cell(pdf.epw - 10, 3.8, text, align="L", new_x=XPos.LMARGIN, new_y=YPos.NEXT)
    pdf.set_y(max(pdf.get_y() + 2, top + height + 3))


def render_pdf(document: Document, *, created: str = "") -> bytes:
    """The report as PDF bytes.

    Parameters
    ----------
    document : Document
        Built by :func:`reports.content.build_document`.
    created : str, optional
        ``YYYY-MM-DDTHH:MM:SSZ`` written as the PDF creation date (the verification date, so
        the same run folder gives the same PDF); default: now.

    Returns
    -------
    bytes
        A4 PDF with selectable text, an outline and the figures.
    """
    pdf = _ReportPDF(f"{document.verdict_text} · {document.title}")
    for (family, style), name in _FONTS.items():
        pdf.add_font(family, style, str(FONT_DIR / name))
    pdf.set_margins(12, 12, 12)
    pdf.set_auto_page_break(True, margin=15)
    pdf.set_title(f"{document.verdict_text}: {document.title}")
    pdf.set_author("fuzzimp")
    pdf.set_subject(document.subtitle)
    pdf.set_lang("en")
    date = _creation_date(created)
    if date is not None:
        pdf.set_creation_date(date)
    pdf.add_page()
    _body(pdf, size=15, style="B")
    pdf.multi_cell(0, 7, document.title, align="L", new_x=XPos.LMARGIN, new_y=YPos.NEXT)
    _body(pdf, size=_SMALL_PT)
    pdf.set_text_color(*_MUTED)
    pdf.multi_cell(0, 4, document.subtitle, align="L", new_x=XPos.LMARGIN, new_y=YPos.NEXT)
    pdf.ln(2)
    _banner(pdf, document)
    for section in document.sections:
        _section(pdf, section, 0)
    return bytes(pdf.output())
