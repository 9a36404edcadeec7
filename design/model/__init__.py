"""The model: the axis (plant), the closed loop as one CasADi graph, the damping law, the
references of a scenario, and the loop's linearisation taken from that graph.

Pipeline position: spec -> **model** -> simulation -> optimisation -> code generation.
"""

from fuzzimp.design.model.damping import fuzzy_damping_law, law_parameters_for, physical_fis
from fuzzimp.design.model.linear import spectral_radii, stiffness_margin, transition_matrices
from fuzzimp.design.model.loop import closed_loop_step, controller_step, loop_parameters, loop_structure
from fuzzimp.design.model.plant import PlantModel, plant_ode, state_space, transfer_functions
from fuzzimp.design.model.reference import Reference, reference

__all__ = [
    "PlantModel", "transfer_functions", "state_space", "plant_ode",
    "controller_step", "closed_loop_step", "loop_parameters", "loop_structure",
    "fuzzy_damping_law", "law_parameters_for", "physical_fis",
    "Reference", "reference",
    "transition_matrices", "spectral_radii", "stiffness_margin",
]
