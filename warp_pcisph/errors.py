"""Exceptions and the exit codes of the command line: the one home of both.

========  ==================================================================
code      meaning
========  ==================================================================
0         success
1         a validation metric or benchmark case failed; ``info`` found a damaged file
2         bad input: one line on stderr naming the field and value, nothing written
3         the simulation diverged, or particles left the tank (frames written so far are kept)
4         could not write an output: one line naming the path and the OS error (finished frames are kept)
130       interrupted by SIGINT (frames written so far are kept)
143       interrupted by SIGTERM (frames written so far are kept)
========  ==================================================================
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_INPUT = 2
EXIT_DIVERGED = 3
EXIT_WRITE = 4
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


class OutputError(WarpPcisphError, OSError):
    """An output could not be written (disk full, read-only folder, ...).

    The command line prints ``could not write 'PATH': OS error`` and exits with code 4.

    Attributes:
        path: the file or folder that could not be written.
        reason: the operating system's message (e.g. ``[Errno 28] No space left on device``).
    """

    exit_code = EXIT_WRITE

    def __init__(self, path, reason):
        self.path = str(path)
        self.reason = str(reason)
        Exception.__init__(self, f"could not write '{self.path}': {self.reason}")

    def __str__(self) -> str:
        return f"could not write '{self.path}': {self.reason}"

    @classmethod
    def from_os_error(cls, path, exc: BaseException) -> "OutputError":
        """From an :class:`OSError` (its errno and message) about ``path``."""
        if isinstance(exc, OutputError):
            return exc
        if isinstance(exc, OSError) and exc.strerror:
            reason = f"[Errno {exc.errno}] {exc.strerror}" if exc.errno else exc.strerror
        else:
            reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        return cls(getattr(exc, "filename", None) or path, reason)
