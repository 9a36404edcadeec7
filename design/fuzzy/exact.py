"""Continuous ("exact") defuzzification of Mamdani aggregates over the output range.

* implication ``prod`` + aggregation ``sum``: the aggregate is ``sum_g S_g m_g(y)``, so the
  centroid is a ratio of input-independent moments (closed form with ``erf`` for
  ``gaussmf``, adaptive quadrature to 1e-13 for other shapes); the bisector of Gaussian
  terms is found by bisection on the closed-form cumulative area to machine precision;
* aggregation ``max`` with Gaussian terms (either implication): the aggregate is the upper
  envelope of clipped or scaled Gaussians; its breakpoints are computed analytically and
  every piece integrated in closed form (centroid and bisector, about 1e-14);
* everything else, and always ``mom``/``som``/``lom``: the caller samples the aggregate on
  :data:`EXACT_FALLBACK_POINTS` points with trapezoid weights.
"""

from __future__ import annotations

import math

import numpy as np

from fuzzimp.design.fuzzy.plan import OutputPlan, ratio_or_middle
from fuzzimp.design.fuzzy.system import FuzzySystem, MembershipFunction

__all__ = ["EXACT_FALLBACK_POINTS", "exact_kind", "group_moments", "gaussian_moments", "linear_exact", "envelope_exact"]

#: Grid used by ``mode="exact"`` when no closed form applies. With spacing ``h`` the
#: trapezoid integrals of a piecewise-C2 aggregate with ``|mu''| <= K2``, Lipschitz
#: constant ``L`` and ``P`` kinks err by at most ``(b - a) h^2 K2 / 12 + P L h^2 / 4``;
#: for the default system's terms (sigma = 0.1416, K2 = 1/sigma^2 = 50, L = 4.3) and
#: h = 1e-4 that is below 2e-7 of the output range; mom/som/lom err by at most ``h``.
EXACT_FALLBACK_POINTS = 20001

_SQRT_HALF_PI = math.sqrt(0.5 * math.pi)
_SQRT2 = math.sqrt(2.0)
_BISECTION_STEPS = 64  # 2^-64 of the range: below one ulp of any double in it
_NEWTON_STEPS = 3


def exact_kind(fis: FuzzySystem, out: OutputPlan) -> str:
    if fis.defuzzification not in ("centroid", "bisector") or not out.terms:
        return "grid"
    gaussian = all(t.shape == "gaussmf" for t in out.terms)
    if fis.implication == "prod" and fis.aggregation == "sum":
        return "linear" if fis.defuzzification == "centroid" or gaussian else "grid"
    if fis.aggregation == "max" and gaussian and not out.negated.any():
        return "envelope"
    return "grid"


def _breakpoints(term: MembershipFunction) -> list[float]:
    p = term.params
    return {"trimf": list(p), "trapmf": list(p), "gauss2mf": [p[1], p[3]], "smf": list(p), "zmf": list(p), "pimf": list(p)}.get(
        term.shape, [p[-1]]
    )


def gaussian_moments(sigma: float, centre: float, low: float, high: float) -> tuple[float, float]:
    """Zeroth and first moment of ``gaussmf(y, [sigma, centre])`` over [low, high].

    Parameters
    ----------
    sigma, centre, low, high : float
        Width > 0, centre and integration bounds [units of the variable].

    Returns
    -------
    (float, float)
        ``integral m dy`` and ``integral y m dy``, closed form with ``erfc``.
    """
    area = sigma * _SQRT_HALF_PI * float(_erf_diff(np.array((low - centre) / (sigma * _SQRT2)), np.array((high - centre) / (sigma * _SQRT2))))
    g_low, g_high = (math.exp(-((v - centre) ** 2) / (2.0 * sigma**2)) for v in (low, high))
    return area, centre * area + sigma**2 * (g_low - g_high)


def group_moments(out: OutputPlan) -> np.ndarray:
    """Zeroth and first moments of every group's set over the output range, (2, G)."""
    low, high = out.low, out.high
    values = np.empty((2, len(out.terms)))
    for g, (term, negated) in enumerate(zip(out.terms, out.negated)):
        if term.shape == "gaussmf":
            m0, m1 = gaussian_moments(term.params[0], term.params[1], low, high)
        else:
            from scipy import integrate  # here: scipy.integrate (with scipy.optimize) costs 0.3 s to import

            points = [v for v in _breakpoints(term) if low < v < high] or None
            m0 = integrate.quad(lambda t: float(term(t)), low, high, points=points, epsabs=0.0, epsrel=1e-13, limit=400)[0]
            m1 = integrate.quad(lambda t: t * float(term(t)), low, high, points=points, epsabs=0.0, epsrel=1e-13, limit=400)[0]
        if negated:
            m0, m1 = (high - low) - m0, 0.5 * (high**2 - low**2) - m1
        values[:, g] = m0, m1
    return values


def _erf_diff(z_low: np.ndarray, z_high: np.ndarray) -> np.ndarray:
    """erf(z_high) - erf(z_low) for z_low <= z_high, without cancellation in either tail."""
    # Work with erfc of magnitudes (each <= 1): the difference of two tails is formed
    # from two small numbers instead of two numbers near +-1.
    from scipy import special

    a = special.erfc(np.abs(z_low))
    b = special.erfc(np.abs(z_high))
    return np.where(z_low >= 0.0, a - b, np.where(z_high <= 0.0, b - a, 2.0 - a - b))


def linear_exact(group: np.ndarray, moments: np.ndarray, out: OutputPlan, method: str) -> np.ndarray:
    total = group @ moments[0]
    if method == "centroid":
        return ratio_or_middle(group @ moments[1], total, out.middle)
    # Bisector: the cumulative area sum_g S_g C_g(y) is monotone; bisect it to an ulp.
    sigma = np.array([t.params[0] for t in out.terms])
    centre = np.array([t.params[1] for t in out.terms])
    z_low = (out.low - centre) / (sigma * _SQRT2)
    half = 0.5 * total
    lo = np.full(len(group), out.low)
    hi = np.full(len(group), out.high)
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        area = sigma * _SQRT_HALF_PI * _erf_diff(np.broadcast_to(z_low, (len(mid), len(sigma))), (mid[:, None] - centre) / (sigma * _SQRT2))
        area = np.where(out.negated, (mid[:, None] - out.low) - area, area)
        below = (group * area).sum(axis=1) < half
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return np.where(total > 0.0, 0.5 * (lo + hi), out.middle)


def _envelope_breakpoints(group: np.ndarray, sigma: np.ndarray, centre: np.ndarray, implication: str) -> np.ndarray:
    """Every point where the upper envelope of the implied Gaussians can change piece."""
    n, k = group.shape
    pairs = np.array([(a, b) for a in range(k) for b in range(a + 1, k)], dtype=np.intp).reshape(-1, 2)
    ka, kb = pairs[:, 0], pairs[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        if implication == "min":
            # Gaussian k meets the plateau of l: g_k(y) = S_l, y = c_k +- s_k sqrt(-2 ln S_l).
            radius = np.sqrt(-2.0 * np.log(np.where((group > 0.0) & (group < 1.0), group, np.nan)))
            offsets = sigma[None, :, None] * radius[:, None, :]
            clip = np.concatenate([centre[None, :, None] - offsets, centre[None, :, None] + offsets], axis=2).reshape(n, -1)
            # Two unclipped Gaussians cross where (y - c_a)/s_a = +-(y - c_b)/s_b.
            sa, sb, ca_, cb = sigma[ka], sigma[kb], centre[ka], centre[kb]
            same = np.where(sa != sb, (ca_ * sb - cb * sa) / (sb - sa), np.nan)
            opposite = (ca_ * sb + cb * sa) / (sb + sa)
            crossing = np.broadcast_to(np.concatenate([same, opposite]), (n, 2 * len(pairs)))
            return np.concatenate([clip, crossing], axis=1)
        # prod: ln S_a - (y-c_a)^2/(2 s_a^2) = ln S_b - (y-c_b)^2/(2 s_b^2), a quadratic in y.
        log_s = np.log(group)
        sa, sb, ca_, cb = sigma[ka], sigma[kb], centre[ka], centre[kb]
        qa = 0.5 / sb**2 - 0.5 / sa**2
        qb = ca_ / sa**2 - cb / sb**2
        qc = 0.5 * cb**2 / sb**2 - 0.5 * ca_**2 / sa**2 + log_s[:, ka] - log_s[:, kb]
        linear = np.broadcast_to(qa == 0.0, qc.shape)
        disc = qb**2 - 4.0 * qa * qc
        root = np.sqrt(disc)
        q = -0.5 * (qb + np.copysign(root, qb))
        first = np.where(linear, -qc / qb, q / qa)
        second = np.where(linear, np.nan, qc / q)
        return np.concatenate([first, second], axis=1)


def envelope_exact(group: np.ndarray, out: OutputPlan, implication: str, method: str) -> np.ndarray:
    """Centroid/bisector of max-aggregated clipped (min) or scaled (prod) Gaussians."""
    sigma = np.array([t.params[0] for t in out.terms])
    centre = np.array([t.params[1] for t in out.terms])
    low, high = out.low, out.high
    points = _envelope_breakpoints(group, sigma, centre, implication)
    points = np.where(np.isfinite(points), np.clip(points, low, high), low)
    edges = np.sort(np.concatenate([np.full((len(group), 1), low), points, np.full((len(group), 1), high)], axis=1), axis=1)
    lo, hi = edges[:, :-1], edges[:, 1:]
    mid = 0.5 * (lo + hi)
    # The winning piece on each interval is found in the log domain: a few multiplies per
    # candidate instead of an exp, and the same ordering.
    log_grade = -((mid[:, :, None] - centre) ** 2) * (0.5 / sigma**2)
    with np.errstate(divide="ignore"):
        log_level = np.log(group)[:, None, :]
    implied = np.minimum(log_level, log_grade) if implication == "min" else log_level + log_grade
    best = np.argmax(implied, axis=2)
    s, c = sigma[best], centre[best]
    rows = np.arange(len(group))[:, None]
    strength = group[rows, best]
    plateau = (implication == "min") & (log_level[:, 0, :][rows, best] <= np.take_along_axis(log_grade, best[:, :, None], axis=2)[:, :, 0])
    scale = strength if implication == "prod" else np.ones_like(strength)
    z_lo, z_hi = (lo - c) / (s * _SQRT2), (hi - c) / (s * _SQRT2)
    with np.errstate(under="ignore"):
        g_lo, g_hi = np.exp(-(z_lo**2)), np.exp(-(z_hi**2))
    gauss_area = scale * s * _SQRT_HALF_PI * _erf_diff(z_lo, z_hi)
    area = np.where(plateau, strength * (hi - lo), gauss_area)
    moment = np.where(plateau, 0.5 * strength * (hi + lo) * (hi - lo), c * gauss_area + scale * s**2 * (g_lo - g_hi))
    total = area.sum(axis=1)
    if method == "centroid":
        return ratio_or_middle(moment.sum(axis=1), total, out.middle)
    # Bisector: locate the piece where the running area reaches half, then solve inside it.
    cumulative = np.cumsum(area, axis=1)
    half = 0.5 * total
    piece = np.argmax(cumulative >= half[:, None], axis=1)[:, None]

    def pick(a: np.ndarray) -> np.ndarray:
        return np.take_along_axis(a, piece, axis=1)[:, 0]

    remainder = np.maximum(half - (pick(cumulative) - pick(area)), 0.0)
    p_lo, p_hi, p_s, p_c, p_scale, p_strength = (pick(a) for a in (lo, hi, s, c, scale, strength))
    from scipy import special

    with np.errstate(divide="ignore", invalid="ignore"):
        flat = np.clip(p_lo + remainder / p_strength, p_lo, p_hi)
        target = special.erf((p_lo - p_c) / (p_s * _SQRT2)) + remainder / (p_scale * p_s * _SQRT_HALF_PI)
        y = np.clip(p_c + p_s * _SQRT2 * special.erfinv(np.clip(target, -1.0, 1.0)), p_lo, p_hi)
        y = np.where(np.isfinite(y), y, 0.5 * (p_lo + p_hi))
        for _ in range(_NEWTON_STEPS):
            # erfinv loses digits in the tails; Newton on the exact piece area restores them.
            area_to_y = p_scale * p_s * _SQRT_HALF_PI * _erf_diff((p_lo - p_c) / (p_s * _SQRT2), (y - p_c) / (p_s * _SQRT2))
            slope = p_scale * np.exp(-((y - p_c) ** 2) / (2.0 * p_s**2))
            step = np.where(slope > 0.0, (area_to_y - remainder) / slope, 0.0)
            y = np.clip(y - step, p_lo, p_hi)
    result = np.where(pick(plateau), flat, y)
    return np.where(total > 0.0, result, out.middle)
