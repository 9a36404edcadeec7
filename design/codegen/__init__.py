"""Code generation: the controller graph as deployable C99 (:mod:`fuzzimp.design.codegen.controller`)."""

from fuzzimp.design.codegen.controller import (
    GeneratedController,
    generate_controller,
    initial_controller_state,
    specialised_controller,
)

__all__ = ["GeneratedController", "generate_controller", "specialised_controller", "initial_controller_state"]
