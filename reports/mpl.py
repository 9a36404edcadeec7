"""matplotlib as every figure of the toolkit uses it: no display (Agg) unless the program chose
one, and text drawn literally.

A backend the program already chose is kept: ``MPLBACKEND`` (which Jupyter's kernel sets to its
inline backend, so a notebook's plots show), or pyplot imported before the toolkit. Otherwise
the toolkit draws to files only (Agg): no GUI toolkit is loaded by a report or a CLI run.

Labels come from user files (membership-function names, variable names, check titles); with
mathtext on, a name such as ``$x^{$`` is parsed as TeX and fails deep inside ``savefig``.
Import ``plt`` from here, never ``matplotlib.pyplot`` directly.

With mathtext off, matplotlib's own log-axis tick labels (``$\\mathdefault{10^{1}}$``) would be
drawn as that literal string: log axes here label their ticks in plain text instead (10¹, 2×10⁻³).
"""

from __future__ import annotations

import os
import re
import sys

import matplotlib
import matplotlib.scale
import matplotlib.ticker

if "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
    matplotlib.use("Agg")
matplotlib.rcParams["text.parse_math"] = False
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plt", "PlainLogFormatter", "plain_power"]

_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
_MATHTEXT = re.compile(r"^\$\\mathdefault\{(.*)\}\$$")


def plain_power(label: str) -> str:
    """A log formatter's mathtext label as plain text; anything else unchanged.

    Examples
    --------
    >>> plain_power(r"$\\mathdefault{10^{-3}}$"), plain_power(r"$\\mathdefault{2\\times10^{4}}$"), plain_power("")
    ('10⁻³', '2×10⁴', '')
    """
    match = _MATHTEXT.match(label)
    if match is None:
        return label
    body = match.group(1).replace(r"\times", "×")
    return re.sub(r"\^\{(-?\d+)\}", lambda m: m.group(1).translate(_SUPERSCRIPT), body)


class PlainLogFormatter(matplotlib.ticker.LogFormatterSciNotation):
    """matplotlib's log-axis labels, in plain text (:func:`plain_power`)."""

    def __call__(self, x, pos=None):
        return plain_power(super().__call__(x, pos))


_LOG_DEFAULTS = matplotlib.scale.LogScale.set_default_locators_and_formatters


def _plain_log_defaults(self, axis) -> None:
    _LOG_DEFAULTS(self, axis)
    axis.set_major_formatter(PlainLogFormatter(self.base))
    axis.set_minor_formatter(PlainLogFormatter(self.base, labelOnlyBase=(self.subs is not None)))


matplotlib.scale.LogScale.set_default_locators_and_formatters = _plain_log_defaults
