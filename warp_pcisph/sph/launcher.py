"""Chunked kernel launches that use every CPU core.

Warp runs a CPU kernel launch on one OS thread but releases the GIL while it runs
(docs/performance.md, "Warp on the CPU": two threads on half the range each ran
1.87x faster on 2 cores). :class:`Launcher` splits a per-particle launch into one
contiguous chunk per worker, launches the chunks from a small thread pool and joins
them before returning, so kernels run in the same order as a serial program.

The calling thread only waits: packing a launch's arguments holds the GIL, so the chunks
are handed to ``threads`` workers and start as soon as each is packed. Measured on the
canonical dam break (27k particles): 1.5x over one thread on 2 cores; a chunk that runs
in 2.6 ms alone takes 3.6 ms while the other chunk runs, so the kernels share a resource
(memory bandwidth or the cores of the virtual machine). Splitting into 4 chunks per
thread was slower (60 vs 54 ms per step).

Kernel convention: every chunked kernel takes ``offset: int`` as its first argument
and ``chunk: int`` as its second, and processes particle ``wp.tid() + offset``.
``chunk`` indexes per-chunk reduction slots (``partial[chunk, ...]``), so no two
chunks ever write the same memory and results are bit-identical for any thread count.
On a CUDA device the launcher makes one plain launch (offset 0, chunk 0).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import warp as wp

REDUCTION_ROW = 32
"""float32 slots per chunk row of a reduction array (128 bytes, two cache lines)."""


def default_thread_count() -> int:
    """Cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


class Launcher:
    """Launches per-particle kernels over ``threads`` contiguous chunks.

    Args:
        device: Warp device.
        threads: worker threads on a CPU device (>= 1); ignored on CUDA.
    """

    def __init__(self, device: wp.context.Device, threads: int = 1):
        if threads < 1:
            raise ValueError(f"threads: must be >= 1, got {threads!r}")
        self.device = device
        self.threads = 1 if device.is_cuda else int(threads)
        self._chunks = self.threads
        self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="warp-pcisph") if self.threads > 1 else None

    @property
    def chunks(self) -> int:
        """Number of reduction slots a chunked kernel needs."""
        return self._chunks

    def reduction_array(self, columns: int) -> wp.array:
        """A zeroed float32 array of one row per chunk for ``columns`` per-chunk reductions.

        Rows are padded to 128 bytes: two chunks updating adjacent slots on every particle
        would otherwise share a cache line and bounce it between the cores.
        """
        if columns > REDUCTION_ROW:
            raise ValueError(f"columns: at most {REDUCTION_ROW}, got {columns!r}")
        return wp.zeros((self.chunks, REDUCTION_ROW), dtype=wp.float32, device=self.device)

    def ranges(self, n: int) -> list[tuple[int, int]]:
        """(offset, count) of each chunk for ``n`` items; empty chunks are kept (count 0)."""
        t = self._chunks
        bounds = [n * c // t for c in range(t + 1)]
        return [(bounds[c], bounds[c + 1] - bounds[c]) for c in range(t)]

    def launch(self, kernel, n: int, inputs: list) -> None:
        """Launch ``kernel(offset, chunk, *inputs)`` over ``n`` items and wait for all chunks."""
        if n <= 0:
            return
        if self._pool is None or n < 2 * self._chunks:
            wp.launch(kernel, dim=n, inputs=[0, 0, *inputs], device=self.device)
            return
        futures = [
            self._pool.submit(wp.launch, kernel, dim=count, inputs=[off, c, *inputs], device=self.device)
            for c, (off, count) in enumerate(self.ranges(n))
            if count > 0
        ]
        for f in futures:
            f.result()

    def launch_ranges(self, kernel, ranges, inputs: list) -> None:
        """Launch ``kernel(offset, *inputs)`` once per ``(offset, count)`` range, concurrently, and wait.

        For kernels whose work is split by the caller (e.g. groups of slabs that never write
        the same memory); ranges of count 0 are skipped.
        """
        ranges = [(o, c) for o, c in ranges if c > 0]
        if self._pool is None or len(ranges) < 2:
            for o, c in ranges:
                wp.launch(kernel, dim=c, inputs=[o, *inputs], device=self.device)
            return
        futures = [self._pool.submit(wp.launch, kernel, dim=c, inputs=[o, *inputs], device=self.device)
                   for o, c in ranges]
        for f in futures:
            f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self):  # pragma: no cover - interpreter shutdown order
        try:
            self.close()
        except Exception:
            pass
