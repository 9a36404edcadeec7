"""The closed loop linearised once: the Jacobians of the simulation's own step and the states they keep.

In contact, below saturation and with the latch closed, one sample of
:func:`design.model.loop.closed_loop_step` is affine in its state, so its Jacobian is the exact
one-sample transition matrix of the loop the simulator rolls (RK4 substeps of the plant, PID,
admittance, ZOH, optional delay and force filter), over one ``structure.sample_time``: nothing is
re-derived, rescaled or discretised again. :func:`loop_linearisation` builds it once per loop
structure; its users take the outputs and the states they need:

* :mod:`design.model.linear` (transition matrices of the stability checks and the stiffness
  margin, the design NLP's exact-stability rows, the range certificate's polynomial cells) needs
  ``A`` alone, at an operating point of its own, the damping frozen through the parameter column:
  :func:`linearisation_view` with output ``A``. A function of ``A`` alone, because the polynomial
  evaluation of a cell walks every instruction of the function it is given, and because the maps
  over thousands of stiffnesses need not compute the step itself;
* :func:`design.simulation.tail.whole_press_tail` needs everything: the step (the Newton residual
  of the equilibrium), its outputs, ``A`` and ``C``, at a run's state with the run's damping law
  and its parameters ``q``;
* :func:`design.simulation.tail.equilibrium_torque_function` needs the step, ``A`` and the
  outputs, on the fixed-damping graph (the damping does not move the equilibrium), inside the
  design NLP's graph where ``p`` is an expression: :func:`linearisation_view` with inputs
  ``(x, r, p)``.

All three keep the same states, :data:`LINEAR_STATES` (every state but the contact latch, which
is constant once closed). A view is CasADi's ``Function.slice`` of the one function: the same
instructions restricted to what the chosen outputs need, so it computes the same numbers, and
derivatives, as the function would.

The inner position loop (:func:`design.model.linear.inner_loop`) and the range certificate's two
stages of a sample (:func:`design.model.linear.lifted_cell`) linearise other maps: the plant step
and the controller step apart (the loop opened at the command), and the sample split where the
command is held.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from fuzzimp.design.model.loop import (
    OUTPUTS,
    PARAMETER_NAMES,
    REFERENCE_NAMES,
    STATES,
    STATE_NAMES,
    LoopStructure,
    closed_loop_step,
)

__all__ = [
    "LINEAR_STATES",
    "LINEAR_INDICES",
    "LINEAR_OUTPUTS",
    "latch_free",
    "linear_indices",
    "linear_states",
    "loop_linearisation",
    "linearisation_view",
]

LINEAR_STATES = tuple(n for n in STATE_NAMES if n != "engaged")  # the latch is constant once closed
LINEAR_INDICES = np.array(STATES.indices(LINEAR_STATES))  # where LINEAR_STATES are in the loop's state


def linear_states(structure: LoopStructure) -> tuple[str, ...]:
    """:data:`LINEAR_STATES` of a loop with its delay lines: every state of the structure but the latch.

    Examples
    --------
    >>> from fuzzimp.design.model.loop import loop_structure
    >>> from fuzzimp.specs import load_spec
    >>> linear_states(loop_structure(load_spec(None, ["controller.delay_samples=2"])))[-2:]
    ('previous_damping', 'command_delay_2')
    """
    return tuple(n for n in structure.state_names if n != "engaged")


def latch_free(state_size: int) -> np.ndarray:
    """The indices of every entry but the latch in a loop state of ``state_size`` entries (the latch
    keeps its index whatever a structure appends)."""
    return np.flatnonzero(np.arange(state_size) != STATES["engaged"])


def linear_indices(structure: LoopStructure) -> np.ndarray:
    """Where :func:`linear_states` are in the structure's state (:data:`LINEAR_INDICES`, then the
    delay lines' entries, which follow the loop's own states)."""
    return latch_free(len(structure.state_names))
# the outputs whose Jacobian C is taken: the contact torque, and the position and command whose
# bounds (theta > theta_e, |u| < limit) delimit the region where the step is affine
LINEAR_OUTPUTS = ("torque", "position", "command")
_INPUTS = ("x", "r", "p", "q")
_OUTPUTS = ("x_next", "y", "A", "C")


@functools.lru_cache(maxsize=32)
def loop_linearisation(structure: LoopStructure) -> ca.Function:
    """``(x, r, p, q) -> (x_next, y, A, C)``: one sample of the loop, its outputs and their Jacobians.

    ``x_next, y`` are :func:`~fuzzimp.design.model.loop.closed_loop_step`'s; ``A = ∂x_next/∂x``
    (n_x, n_x) and ``C = ∂y[LINEAR_OUTPUTS]/∂x`` (3, n_x) are taken over the whole state, the
    latch included; a user keeps :data:`LINEAR_INDICES` of them.

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> from fuzzimp.design.model.loop import loop_structure
    >>> f = loop_linearisation(loop_structure(Spec()))
    >>> f.size_out("A"), f.size_out("C"), LINEAR_INDICES.size  # the latch's row and column are kept out later
    ((13, 13), (3, 13), 12)
    """
    step = closed_loop_step(structure)
    x = ca.SX.sym("x", len(structure.state_names))
    r = ca.SX.sym("r", len(REFERENCE_NAMES))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    q = ca.SX.sym("q", step.size1_in(3))
    x_next, y = step(x, r, p, q)
    rows = y[OUTPUTS.indices(LINEAR_OUTPUTS)]
    return ca.Function("loop_linearisation", [x, r, p, q], [x_next, y, ca.jacobian(x_next, x), ca.jacobian(rows, x)],
                       list(_INPUTS), list(_OUTPUTS))


@functools.lru_cache(maxsize=64)
def linearisation_view(structure: LoopStructure, outputs: tuple[str, ...], inputs: tuple[str, ...] = _INPUTS,
                       name: str = "linearisation_view") -> ca.Function:
    """:func:`loop_linearisation` restricted to ``outputs`` (in that order) and ``inputs``.

    An input may be left out only if no chosen output depends on it (``q`` of a fixed-damping
    graph, which is empty).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> from fuzzimp.design.model.loop import loop_parameters, loop_structure
    >>> s = loop_structure(Spec())
    >>> x, r, p = np.zeros(13), np.zeros(4), loop_parameters(Spec())
    >>> view = linearisation_view(s, ("A",), ("x", "r", "p"))
    >>> bool(np.array_equal(view(x, r, p), loop_linearisation(s)(x, r, p, np.zeros(0))[2]))
    True
    """
    full = loop_linearisation(structure)
    chosen = [_INPUTS.index(k) for k in inputs]
    dropped = [k for k in range(len(_INPUTS)) if k not in chosen and full.numel_in(k) > 0]
    if dropped:
        raise ValueError(f"inputs {inputs} leave out {[_INPUTS[k] for k in dropped]}, which the loop reads; "
                         f"keep every non-empty input of {_INPUTS}")
    return full.slice(name, chosen, [_OUTPUTS.index(k) for k in outputs])
