"""Lay out a report :class:`~reports.document.Document` as one self-contained HTML file.

Plots are embedded as base64 PNG, the CSS is inline, there are no scripts, and a
Content-Security-Policy forbids every network fetch, so the file opens identically offline,
in a mail attachment or from an archive. Every text from the run folder goes through
:func:`html.escape`. A print stylesheet gives A4 pages without the navigation.
"""

from __future__ import annotations

import base64
import html
import re
import struct
from collections.abc import Iterable

from fuzzimp.reports.document import (
    BulletList, Cell, Document, Equation, Figure, Paragraph, Section, Table,
)

__all__ = ["render_html", "CONTENT_SECURITY_POLICY"]

CONTENT_SECURITY_POLICY = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"

_CSS = """
:root { --pass: #1e7d45; --pass-bg: #e6f4ea; --fail: #b3261e; --fail-bg: #fbe9e7; --warn: #8a5a00;
        --warn-bg: #fff4d6; --ink: #1d1d1f; --muted: #5f6368; --rule: #d0d4da; }
* { box-sizing: border-box; }
html { font-size: 15px; }
body { margin: 0; color: var(--ink); background: #fff; line-height: 1.45;
       font-family: system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", "Liberation Sans", sans-serif; }
main, header.top, nav { max-width: 1120px; margin: 0 auto; padding: 0 24px; }
header.top h1 { font-size: 1.6rem; margin: 22px 0 2px; }
header.top .subtitle { color: var(--muted); font-size: .9rem; margin: 0 0 14px; }
.banner { border-radius: 8px; padding: 16px 22px; margin: 0 0 14px; border: 2px solid; }
.banner.pass { background: var(--pass-bg); border-color: var(--pass); color: var(--pass); }
.banner.fail { background: var(--fail-bg); border-color: var(--fail); color: var(--fail); }
.banner.warn { background: var(--warn-bg); border-color: var(--warn); color: var(--warn); }
.banner .verdict { font-size: 2.1rem; font-weight: 800; letter-spacing: .04em; }
.banner .detail { color: var(--ink); margin-top: 2px; }
.banner .signature { color: var(--ink); margin-top: 4px; font-size: .9rem; overflow-wrap: anywhere; }
nav ol { columns: 2; margin: 6px 0 4px; padding-left: 22px; font-size: .92rem; }
nav a { color: #174ea6; text-decoration: none; }
h2 { font-size: 1.3rem; border-bottom: 2px solid var(--rule); padding-bottom: 4px; margin: 34px 0 10px; }
h3 { font-size: 1.08rem; margin: 24px 0 8px; }
p.note { padding: 8px 12px; border-radius: 6px; border-left: 4px solid; }
p.note.pass { background: var(--pass-bg); border-color: var(--pass); }
p.note.fail { background: var(--fail-bg); border-color: var(--fail); }
p.note.warn { background: var(--warn-bg); border-color: var(--warn); }
ul { margin: 6px 0 12px; padding-left: 22px; }
li { margin: 2px 0; }
.table-wrap { overflow-x: auto; margin: 8px 0 14px; }
table { border-collapse: collapse; font-size: .86rem; min-width: 60%; }
th, td { border: 1px solid var(--rule); padding: 4px 8px; text-align: left; vertical-align: top; }
th { background: #f1f3f4; font-weight: 600; }
td.n { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.pass { color: var(--pass); font-weight: 600; }
td.fail { color: var(--fail); font-weight: 600; }
td.warn { color: var(--warn); }
tr.fail td:first-child { box-shadow: inset 4px 0 0 var(--fail); }
tr.pass td:first-child { box-shadow: inset 4px 0 0 var(--pass); }
table#checks td:nth-child(2), table#traceability td:nth-child(2) { font-family: ui-monospace, "DejaVu Sans Mono",
    monospace; font-size: .82rem; }
figure { margin: 12px 0 20px; }
figure img { display: block; max-width: 100%; height: auto; border: 1px solid #eceff1; }
figcaption { color: var(--muted); font-size: .88rem; margin-top: 4px; }
.equation { display: flex; align-items: center; gap: 18px; margin: 12px 0 2px; }
.equation .label { color: var(--muted); min-width: 150px; font-size: .9rem; }
.equation .math { font-family: "Cambria Math", "STIX Two Math", "DejaVu Serif", Georgia, serif; font-size: 1.1rem; }
.frac { display: inline-flex; flex-direction: column; vertical-align: middle; text-align: center; margin: 0 4px; }
.frac > span { padding: 0 4px; }
.math sub { font-size: .72em; }
.frac > span:first-child { border-bottom: 1px solid var(--ink); }
p.eqnote { color: var(--muted); font-size: .88rem; margin: 2px 0 8px 168px; }
@media (max-width: 720px) { nav ol { columns: 1; } .equation { flex-direction: column; align-items: flex-start; }
  p.eqnote { margin-left: 0; } }
@page { size: A4; margin: 14mm 12mm; }
@media print {
  html { font-size: 10.5pt; }
  nav { display: none; }
  main, header.top { max-width: none; padding: 0; }
  * { -webkit-print-color-adjust: exact; print-color-adjust: exact; }
  h2, h3 { break-after: avoid; }
  figure, tr, .equation, .banner { break-inside: avoid; }
  .table-wrap { overflow: visible; }
  a { color: inherit; }
}
"""


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _png_size(png: bytes) -> tuple[int, int]:
    # PNG header: 8-byte signature, IHDR length and type, then big-endian width and height.
    if png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) >= 24:
        return struct.unpack(">II", png[16:24])
    return 0, 0


def _cell(cell: Cell, tag: str = "td") -> str:
    classes = [cell.status] if cell.status else []
    if any(k == "json" for k, _ in cell.data):
        classes.append("n")
    attrs = "".join(f' data-{_e(k)}="{_e(v)}"' for k, v in cell.data)
    cls = f' class="{" ".join(classes)}"' if classes else ""
    return f"<{tag}{cls}{attrs}>{_e(cell.text)}</{tag}>"


def _table(table: Table) -> str:
    head = "".join(f"<th>{_e(c)}</th>" for c in table.columns)
    body = []
    for index, row in enumerate(table.rows):
        status = table.row_status[index] if index < len(table.row_status) else ""
        cls = f' class="{status}"' if status else ""
        body.append(f"<tr{cls}>" + "".join(_cell(c) for c in row) + "</tr>")
    return (f'<div class="table-wrap"><table id="{_e(table.key)}"><thead><tr>{head}</tr></thead>'
            f'<tbody>{"".join(body)}</tbody></table></div>')


# In equations, "K_T", "σ_min", "U_c(s)" are subscripts: a symbol letter, "_", then letters/digits.
_SUBSCRIPT = re.compile(r"(?<=[A-Za-zθξρσ])_([A-Za-z0-9]+)")


def _math(text: str) -> str:
    return _SUBSCRIPT.sub(r"<sub>\1</sub>", _e(text))  # applied after escaping: no markup can slip in


def _equation(eq: Equation) -> str:
    if eq.denominator:
        rhs = f'<span class="frac"><span>{_math(eq.numerator)}</span><span>{_math(eq.denominator)}</span></span>'
    else:
        rhs = _math(eq.numerator)
    out = (f'<div class="equation" data-linear="{_e(eq.linear)}"><span class="label">eq. {_e(eq.label)}</span>'
           f'<span class="math">{_math(eq.lhs)} {_e(eq.relation)} {rhs}</span></div>')
    if eq.note:
        out += f'<p class="eqnote">{_e(eq.note)}</p>'
    return out


def _figure(figure: Figure) -> str:
    plot = figure.plot
    width, height = _png_size(plot.png)
    size = f' width="{width}" height="{height}"' if width and height else ""
    data = base64.b64encode(plot.png).decode("ascii")
    return (f'<figure id="fig-{_e(plot.key)}"><img alt="{_e(plot.title)}"{size} src="data:image/png;base64,{data}">'
            f"<figcaption><b>{_e(plot.title)}.</b> {_e(plot.caption)}</figcaption></figure>")


def _block(block: object, level: int) -> str:
    if isinstance(block, Section):
        return _section(block, level + 1)
    if isinstance(block, Paragraph):
        cls = f' class="note {block.status}"' if block.status else ""
        return f"<p{cls}>{_e(block.text)}</p>"
    if isinstance(block, BulletList):
        items = "".join(f"<li><b>{_e(lead)}</b>: {_e(text)}</li>" if lead else f"<li>{_e(text)}</li>"
                        for lead, text in block.items)
        return f"<ul>{items}</ul>"
    if isinstance(block, Table):
        return _table(block)
    if isinstance(block, Equation):
        return _equation(block)
    if isinstance(block, Figure):
        return _figure(block)
    raise TypeError(f"unknown report block {type(block).__name__}")


def _section(section: Section, level: int = 2) -> str:
    tag = f"h{min(level, 4)}"
    inner = "\n".join(_block(b, level) for b in section.blocks)
    return f'<section id="{_e(section.key)}"><{tag}>{_e(section.title)}</{tag}>\n{inner}</section>'


def _nav(sections: Iterable[Section]) -> str:
    items = "".join(f'<li><a href="#{_e(s.key)}">{_e(s.title)}</a></li>' for s in sections)
    return f'<nav aria-label="contents"><ol>{items}</ol></nav>'


def render_html(document: Document) -> str:
    """The report as one self-contained HTML page.

    Parameters
    ----------
    document : Document
        Built by :func:`reports.content.build_document`.

    Returns
    -------
    str
        UTF-8 HTML text (no scripts, no external resources).
    """
    status, verdict_id = document.banner_status, document.banner_id
    signature = f'<div class="signature" id="signature">{_e(document.signature)}</div>' if document.signature else ""
    body = "\n".join(_section(s) for s in document.sections)
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{CONTENT_SECURITY_POLICY}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{_e(document.verdict_text)} · {_e(document.title)}</title>
<style>{_CSS}</style>
</head>
<body>
<header class="top">
<h1>{_e(document.title)}</h1>
<p class="subtitle">{_e(document.subtitle)}</p>
<div class="banner {status}" id="banner" data-verdict="{verdict_id}">
<div class="verdict">{_e(document.verdict_text)}</div>
<div class="detail">{_e(document.verdict_detail)}</div>
{signature}
</div>
</header>
{_nav(document.sections)}
<main>
{body}
</main>
</body>
</html>
"""
