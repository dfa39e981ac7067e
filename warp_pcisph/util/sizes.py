"""The size estimate's constants and helpers: memory per particle, the machine's available memory (no Warp)."""

from __future__ import annotations

BYTES_PER_FLUID = 1024
"""Memory per fluid particle [B]: measured 720-1,050 B (neighbour lists with 40 + 32 slots,
state and scratch arrays), rounded up."""
BYTES_PER_BOUNDARY = 128
"""Memory per boundary particle [B] (position, volume, its slot in the hash grid), rounded up."""
BASE_BYTES = 64 * 2**20
"""Hash grids (at most 128^3 cells) and fixed buffers [B]."""


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo [B], or None where it cannot be read."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def approx(n: int) -> str:
    """``n`` with 3 significant digits (a count too large for a float says so)."""
    try:
        return f"{float(n):.3g}"
    except OverflowError:
        return "more than 1e308"


def gib(n: int) -> str:
    """``n`` bytes in GiB, 3 significant digits."""
    try:
        return f"{n / 2**30:.3g} GiB"
    except OverflowError:
        return "more than 1e308 GiB"
