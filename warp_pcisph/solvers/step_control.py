"""A time step that follows the pressure solve's iteration count.

SPlisHSPlasH's "CFL - iterations" step rule (``Simulation::updateTimeStepSize``, cflMethod 2:
J. Bender, D. Koschier et al., SPlisHSPlasH, https://github.com/InteractiveComputerGraphics/SPlisHSPlasH)
scales its step by 0.9 after a pressure solve that took more than a maximum iteration count and by
1.1 after one that took fewer than a minimum, then caps it by the CFL bound. Here the controlled
quantity is a factor on PCISPH's depth-bound step (``time.pressure_factor`` × the depth bound of the
current fluid height), so that a change of the water's depth moves the step at once, and the rule
only learns how conservative the bound is. The factor is capped (the depth bound stays a ceiling)
and a step that another bound or the frame clock shortened does not grow it.
"""

import math

from ..errors import InputError
from ..util import inputs

STEP_RULES = ("iterations", "depth")

PRESSURE_LIMITED = 0.8
"""A step asked for at least this fraction of the controlled step counts as set by it (frame landing
shortens the steps of a frame to n/(n+1) of it at worst); shorter ones (CFL, viscosity) do not grow it."""


def validate(config) -> None:
    """Check the step-rule fields of a :class:`~warp_pcisph.solvers.pcisph.SolverPCISPH.Config`."""
    inputs.choice("pcisph.step_rule", config.step_rule, STEP_RULES)
    inputs.integer("pcisph.grow_below", config.grow_below, minimum=1)
    inputs.integer("pcisph.shrink_above", config.shrink_above, minimum=1)
    if config.shrink_above < config.grow_below - 1:
        raise InputError(f"pcisph.shrink_above: must be >= pcisph.grow_below - 1 ({config.grow_below - 1!r}), "
                         f"got {config.shrink_above!r}")
    inputs.positive("pcisph.step_ceiling", config.step_ceiling)


GROW = 1.1
"""Growth of the factor after a step that converged in fewer than ``grow_below`` iterations (SPlisHSPlasH's)."""
SHRINK = 0.9
"""Shrink of the factor after a step that took more than ``shrink_above`` iterations (SPlisHSPlasH's)."""


def next_factor(factor: float, asked: float, aimed: float, iterations: int, converged: bool, halvings: int,
                config, ceiling: float) -> float:
    """The factor on the depth-bound step for the next step.

    Args:
        factor: the current factor [1].
        asked: the step the solver was asked for [s] (before any halving).
        aimed: the controlled step for the step's start, ``factor`` × the depth-bound step [s]
            (``inf`` without gravity or water).
        iterations: pressure iterations of the step (all tries).
        converged: whether its last try converged.
        halvings: how often the step was halved.
        config: the PCISPH options (``grow_below``, ``shrink_above``).
        ceiling: the largest factor [1]; the smallest is 1 (the depth bound's step).

    A step not set by the controlled one (``asked`` below :data:`PRESSURE_LIMITED` × ``aimed``: the CFL
    bound, or a short step that lands on a frame) does not grow the factor; when it needed more than
    ``shrink_above`` iterations the factor is anchored at the step asked for (at most halved), as
    SPlisHSPlasH caps its step by the CFL bound, so that the factor does not run far ahead of the steps
    that converge.
    """
    if not math.isfinite(aimed) or aimed <= 0.0:
        return factor
    ratio = asked / aimed
    limited = ratio >= PRESSURE_LIMITED
    if halvings or not converged:
        new = factor * max(min(ratio, 1.0), 0.5) * SHRINK * 0.5**halvings
    elif iterations > config.shrink_above:
        new = factor * max(min(ratio, 1.0), 0.5) * SHRINK
    elif iterations < config.grow_below and limited:
        new = factor * GROW
    else:
        new = factor
    return min(max(new, 1.0), ceiling)
