"""An exclusive lock on an output file, so two runs never write the same output at once.

The lock is ``flock`` on a small file beside the output (``.NAME.lock``) that holds the
owner's pid. The kernel releases it when the owner exits, however it exits (SIGKILL
included), so a stale lock file never blocks a later run.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError, OutputError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no lock
    fcntl = None


def lock_path(path) -> Path:
    """The lock file of output ``path``."""
    p = Path(path)
    return p.with_name(f".{p.name}.lock")


class OutputLock:
    """Hold an exclusive lock on output ``path`` until :meth:`release`.

    Raises:
        InputError: another process holds it (the message names its pid and the lock file).
        OutputError: the lock file cannot be created.
    """

    def __init__(self, path, label: str = "--out"):
        self.path = lock_path(path)
        self._fd: int | None = None
        if fcntl is None:  # pragma: no cover
            return
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputError.from_os_error(self.path, exc) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                other = _read_pid(fd)
                os.close(fd)
                who = f"pid {other}" if other else "another process"
                raise InputError(f"{label}: '{Path(path)}' is being written by another run "
                                 f"({who}; lock file '{self.path}')") from None
            try:  # the file may have been unlinked by its previous owner between open and flock
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    def release(self) -> None:
        """Remove the lock file and release the lock. Idempotent."""
        if self._fd is None:
            return
        try:
            self.path.unlink()
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode().strip()
        return int(text) if text else None
    except (OSError, ValueError):
        return None
