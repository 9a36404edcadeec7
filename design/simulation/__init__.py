"""Simulation: the closed-loop graph rolled over time, each run's whole-press future in closed
form, and the metrics the goals are judged on.

Pipeline position: spec -> model -> **simulation** -> optimisation -> code generation.
"""

from fuzzimp.design.simulation.metrics import ForceMetrics, StepInfo, force_metrics, step_info
from fuzzimp.design.simulation.simulate import TimeResponse, simulate, simulate_batch
from fuzzimp.design.simulation.tail import Tail, TailAnalysis, whole_press_tail

__all__ = ["TimeResponse", "simulate", "simulate_batch", "Tail", "TailAnalysis", "whole_press_tail",
           "StepInfo", "ForceMetrics", "step_info", "force_metrics"]
