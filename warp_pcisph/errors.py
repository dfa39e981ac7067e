"""Exceptions with the exit codes the command line maps them to."""

from __future__ import annotations


class WarpPcisphError(Exception):
    """Base class of the library's errors."""

    exit_code = 1


class InputError(WarpPcisphError, ValueError):
    """Bad input: a scene, parameter, flag or path. The message names the field and the value.

    The command line prints it as one line on stderr and exits with code 2.
    """

    exit_code = 2


class SimulationDiverged(WarpPcisphError, RuntimeError):
    """The simulation blew up (NaN/inf, runaway compression or speed).

    Attributes:
        step: number of the step that diverged (0-based count of completed steps).
        time: simulated time at the start of that step [s].
    """

    exit_code = 3

    def __init__(self, message: str, step: int, time: float):
        super().__init__(f"simulation diverged at step {step}, t = {time:.6f} s: {message}")
        self.step = step
        self.time = time
