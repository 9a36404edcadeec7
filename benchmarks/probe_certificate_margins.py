"""How much room a quadratic certificate leaves on the shipped fuzzy design: the numbers behind
docs/verify.md's note on certificates over the continuous box.

For the shipped fuzzy design (specs/fuzzy.toml + specs/fuzzy.design.json, nominal plant), at
K_e = 1, 10 and 100 N m/rad:

* ``decrease``: the largest t with one P (t I <= P <= I) and A(B)ᵀ P A(B) - ρ² P + t I <= 0 at 20
  dampings spread over [B_min, B_max], ρ = 1 - STABILITY_RHO_GAP (the SDP of verify/lmi.py, the
  LMI check's balanced coordinates): how much a perturbation of A a cell-wise certificate could
  absorb;
* ``remainder``: over a damping sub-interval of 1 % and of 0.1 % of the range around its middle,
  the largest ‖A(B) - A(B_c) - A'(B_c)(B - B_c)‖_2 at 21 points (A' by central differences):
  the part of A's variation inside a cell that the cell's vertices do not carry.

Run: ``.venv/bin/python benchmarks/probe_certificate_margins.py`` ->
``benchmarks/results/certificate_margins.json`` (under a minute).
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import cvxpy as cp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.model.linear import minimal_coordinates, transition_matrices  # noqa: E402
from fuzzimp.design.optimisation.space import apply_design  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402
from fuzzimp.verify.lmi import STABILITY_RHO_GAP  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "certificate_margins.json"


def _coordinates(spec, k_e: float, dampings: np.ndarray):
    """The LMI check's coordinates at this stiffness, and a function B -> A(B) in them."""
    _, kept, scale = minimal_coordinates(transition_matrices(spec, np.full(dampings.size, k_e), dampings))

    def A(b: float) -> np.ndarray:
        full = transition_matrices(spec, [k_e], [b])[0][np.ix_(kept, kept)]
        return full * (1.0 / scale)[:, None] * scale[None, :]

    return A


def _decrease(matrices: list[np.ndarray], rho: float) -> float:
    m = matrices[0].shape[0]
    P, t = cp.Variable((m, m), symmetric=True), cp.Variable()
    rows = [P << np.eye(m), P >> t * np.eye(m)]
    for A in matrices:
        lhs = A.T @ P @ A - rho * rho * P + t * np.eye(m)
        rows.append(0.5 * (lhs + lhs.T) << 0)
    problem = cp.Problem(cp.Maximize(t), rows)
    problem.solve(solver=cp.CLARABEL)
    return float(t.value), str(problem.status)


def main() -> None:
    spec = load_spec(ROOT / "specs" / "fuzzy.toml")
    spec = apply_design(spec, json.loads((ROOT / "specs" / "fuzzy.design.json").read_text())["parameters"])
    b_lo, b_hi = spec.fuzzy.damping_min, spec.fuzzy.damping_max
    rho = 1.0 - STABILITY_RHO_GAP
    rows = []
    for k_e in (1.0, 10.0, 100.0):
        grid = np.linspace(b_lo, b_hi, 20)
        A = _coordinates(spec, k_e, grid)
        matrices = [A(b) for b in grid]
        t, status = _decrease(matrices, rho)
        row = {"env_stiffness": k_e, "decrease": t, "status": status,
               "spectral_radius": max(float(np.max(np.abs(np.linalg.eigvals(M)))) for M in matrices)}
        centre = 0.5 * (b_lo + b_hi)
        for fraction in (0.01, 0.001):
            half = 0.5 * fraction * (b_hi - b_lo)
            step = 1e-3 * half
            slope = (A(centre + step) - A(centre - step)) / (2 * step)
            base = A(centre)
            row[f"remainder_{fraction:g}"] = max(float(np.linalg.norm(A(centre + s) - base - s * slope, 2))
                                                 for s in np.linspace(-half, half, 21))
        rows.append(row)
        print(json.dumps(row))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"command": "benchmarks/probe_certificate_margins.py", "rho": rho,
                                   "date": time.strftime("%Y-%m-%d"), "machine": platform.platform(),
                                   "damping_range": [b_lo, b_hi], "rows": rows}, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
