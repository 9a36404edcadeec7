"""Optimisation: the design space, the goals judged by simulation, the NLP and its derivatives,
start points, and the robust worst-case loop around IPOPT.

Pipeline position: spec -> model -> simulation -> **optimisation** -> code generation.
"""

from fuzzimp.design.optimisation.optimise import Design, SolverStats, WarmStart, optimise
from fuzzimp.design.optimisation.space import DesignSpace, apply_design, design_space, design_values

__all__ = ["Design", "SolverStats", "WarmStart", "optimise", "DesignSpace", "design_space", "design_values",
           "apply_design"]
