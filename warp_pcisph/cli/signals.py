"""SIGINT and SIGTERM for the command line: noted at any moment, acted on at safe points.

A handler that raises at once can land inside an import (pxr swallows exceptions raised
while it post-processes its modules, so the signal was lost) or in the middle of a step
(no consistent state to checkpoint). So the handlers installed first thing in ``main``
only note the signal; :func:`check` raises :class:`Interrupted` at points where the run
can stop cleanly (after each step, after imports, before outputs are opened). Commands
without a checkpoint (validate, bench) call :func:`arm` once their imports are done: from
then on a signal raises right away.
"""

from __future__ import annotations

import signal

from ..errors import EXIT_SIGINT, EXIT_SIGTERM

_pending: list[int] = []
_armed = False
_saved: dict[int, object] = {}


class Interrupted(Exception):
    """A SIGINT or SIGTERM arrived; ``exit_code`` is 130 or 143."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.exit_code = EXIT_SIGINT if signum == signal.SIGINT else EXIT_SIGTERM


def _handler(signum, frame) -> None:
    if not _pending:
        _pending.append(signum)
    if _armed:
        raise Interrupted(_pending[0])


def install() -> None:
    """Note SIGINT and SIGTERM from now on (main thread only; elsewhere a no-op)."""
    global _armed
    _pending.clear()
    _armed = False
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            _saved[sig] = signal.signal(sig, _handler)
        except ValueError:  # not the main thread
            return


def restore() -> None:
    """Put back the handlers :func:`install` replaced."""
    global _armed
    _armed = False
    while _saved:
        sig, old = _saved.popitem()
        signal.signal(sig, old)


def check() -> None:
    """Raise :class:`Interrupted` if a signal arrived."""
    if _pending:
        raise Interrupted(_pending[0])


def arm() -> None:
    """From now on a signal raises at once (after raising for one that already arrived)."""
    global _armed
    check()
    _armed = True

