"""Silence what native libraries (Warp's) print straight to file descriptor 2."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile


@contextlib.contextmanager
def captured_fd2(replay_on_error: bool = True):
    """Redirect file descriptor 2 into a buffer for the block; yields a list that receives the text.

    With ``replay_on_error`` the captured text is written back to stderr if the block raises
    something other than a :class:`~warp_pcisph.errors.WarpPcisphError` (whose one-line message
    already says what went wrong). ``WARP_PCISPH_VERBOSE=1`` disables the capture.
    """
    out: list[str] = []
    if os.environ.get("WARP_PCISPH_VERBOSE", "") not in ("", "0"):
        yield out
        return
    from ..errors import WarpPcisphError

    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as buf:
        os.dup2(buf.fileno(), 2)
        failed = None
        try:
            yield out
        except BaseException as exc:
            failed = exc
            raise
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            buf.seek(0)
            out.append(buf.read().decode(errors="replace"))
            if failed is not None and replay_on_error and not isinstance(failed, WarpPcisphError):
                sys.stderr.write(out[-1])
