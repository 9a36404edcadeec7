"""matplotlib as every figure of the toolkit uses it: no display (Agg), and text drawn literally.

Labels come from user files (membership-function names, variable names, check titles); with
mathtext on, a name such as ``$x^{$`` is parsed as TeX and fails deep inside ``savefig``.
Import ``plt`` from here, never ``matplotlib.pyplot`` directly.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
matplotlib.rcParams["text.parse_math"] = False
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plt"]
