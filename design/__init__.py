"""Models, the closed-loop graph, simulation, the fuzzy damping and code generation (pure).

The one source of truth for the control law is :func:`design.model.loop.controller_step`, wrapped
with the plant by :func:`design.model.loop.closed_loop_step`; everything else derives from it.
"""

from fuzzimp.design.codegen import GeneratedController, generate_controller
from fuzzimp.design.model.damping import fuzzy_damping_law, law_parameters_for, physical_fis
from fuzzimp.errors import FisFormatError, RunFolderError, SolverFailure, SpecError
from fuzzimp.design.model.loop import closed_loop_step, controller_step, loop_parameters, loop_structure
from fuzzimp.design.simulation.metrics import ForceMetrics, StepInfo, force_metrics, step_info
from fuzzimp.design.model.plant import PlantModel, plant_ode, state_space, transfer_functions
from fuzzimp.design.model.reference import Reference, reference
from fuzzimp.design.simulation.simulate import TimeResponse, simulate, simulate_batch
from fuzzimp.design.spec import Spec, apply_overrides, spec_from_mapping, spec_hash, spec_to_mapping, spec_to_toml

__all__ = [
    "Spec", "spec_from_mapping", "spec_to_mapping", "spec_to_toml", "spec_hash", "apply_overrides",
    "SpecError", "FisFormatError", "SolverFailure", "RunFolderError",
    "PlantModel", "transfer_functions", "state_space", "plant_ode",
    "controller_step", "closed_loop_step", "loop_parameters", "loop_structure",
    "Reference", "reference", "TimeResponse", "simulate", "simulate_batch",
    "StepInfo", "ForceMetrics", "step_info", "force_metrics",
    "fuzzy_damping_law", "law_parameters_for", "physical_fis",
    "GeneratedController", "generate_controller",
]
