"""Exceptions and the exit codes of the command line: the one home of both.

========  ==================================================================
code      meaning
========  ==================================================================
0         success
1         a validation metric or benchmark case failed
2         bad input: one line on stderr naming the field and value, nothing written
3         the simulation diverged (frames written so far are kept)
130       interrupted by SIGINT (frames written so far are kept)
143       interrupted by SIGTERM (frames written so far are kept)
========  ==================================================================
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_INPUT = 2
EXIT_DIVERGED = 3
EXIT_SIGINT = 130
EXIT_SIGTERM = 143


class WarpPcisphError(Exception):
    """Base class of the library's errors; ``exit_code`` is what the command line returns for it."""

    exit_code = EXIT_FAIL


class InputError(WarpPcisphError, ValueError):
    """Bad input: a scene, parameter, flag or path. The message names the field and the value.

    The command line prints it as one line on stderr and exits with code 2.
    """

    exit_code = EXIT_INPUT


class SimulationDiverged(WarpPcisphError, RuntimeError):
    """The simulation blew up (NaN/inf, runaway compression or speed).

    Attributes:
        step: number of the step that diverged (0-based count of completed steps).
        time: simulated time at the start of that step [s].
    """

    exit_code = EXIT_DIVERGED

    def __init__(self, message: str, step: int, time: float):
        super().__init__(f"simulation diverged at step {step}, t = {time:.6f} s: {message}")
        self.step = step
        self.time = time
