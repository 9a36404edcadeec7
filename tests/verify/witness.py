"""What the range certificate's tests judge a certificate with, beside the checker itself.

A witness cannot prove anything, but it can contradict a proof: at random (K_e, B, plant) points
of the certified box, the loop's own transition matrix (the simulation graph's Jacobian at that
plant, CasADi's numbers) must make the recorded P of the cell holding the point fall at the
recorded rate. And ``fimp certificate check`` must run with the toolkit's solvers unimportable.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np

from fuzzimp.design.model.linear import LINEAR_STATES, spectral_radii, transition_matrices
from fuzzimp.design.model.loop import FIXED_DAMPING, loop_structure
from fuzzimp.design.requirements import PlantCase


def cell_of(cells, k, scale):
    return next(c for c in cells if c["stiffness"][0] <= k <= c["stiffness"][1] and all(
        c["plant_box"][name][0] <= f <= c["plant_box"][name][1] for name, f in scale.items()))


def lyapunov_witness(spec, cells, n, seed):
    """The largest max eig(AᵀPA - ρ²P) of the recorded P of the cell holding each of ``n`` random
    (K_e, B, plant) points, A the loop's own matrix there, and the largest spectral radius."""
    lo, hi = spec.environment.stiffness_range
    rng = np.random.default_rng(seed)
    k_points = np.exp(rng.uniform(math.log(lo), math.log(hi), n))
    ends = sorted({spec.fuzzy.damping_min, spec.fuzzy.damping_max}) if spec.fuzzy.enabled else [spec.impedance.damping]
    b_points = rng.uniform(ends[0], ends[-1], n)
    u = spec.uncertainty
    fields = [f for f in ("inertia", "damping", "torque_constant", "resistance", "inductance") if getattr(u, f) > 0]
    scales = [{f: 1.0 + getattr(u, f) * rng.uniform(-1.0, 1.0) for f in fields} for _ in range(n)]
    columns = np.array([PlantCase(k, tuple(sc.items())).parameter_column(spec) for k, sc in zip(k_points, scales)]).T
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    own = transition_matrices(spec, k_points, b_points, structure=structure, parameters=columns)
    worst = -math.inf
    for k, sc, A in zip(k_points, scales, own):
        cell = cell_of(cells, k, sc)
        kept = [LINEAR_STATES.index(name) for name in cell["states"]]
        scale = np.array(cell["state_scaling"])
        Ar = A[np.ix_(kept, kept)] / scale[:, None] * scale[None, :]
        P, rho = np.array(cell["P"]), cell["decay_rate"]
        worst = max(worst, float(np.max(np.linalg.eigvalsh(Ar.T @ P @ Ar - rho * rho * P))))
    return worst, float(np.max(spectral_radii(own)))


def check_without_the_toolkit(verdict: dict, folder) -> subprocess.CompletedProcess:
    """``fimp certificate check`` of ``verdict`` (written to ``folder``/verdict.json) in a fresh
    Python with casadi, cvxpy and scipy unimportable; its stdout ends with ``CODE <exit code>``."""
    folder.mkdir()
    (folder / "verdict.json").write_text(json.dumps(verdict))
    code = ("import sys; sys.modules['casadi'] = None; sys.modules['cvxpy'] = None; sys.modules['scipy'] = None\n"
            "from fuzzimp.cli import main\n"
            "print('CODE', main(['certificate', 'check', sys.argv[1]]))")
    return subprocess.run([sys.executable, "-c", code, str(folder)], capture_output=True, text=True, timeout=120)
