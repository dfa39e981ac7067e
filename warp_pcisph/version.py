"""The library version (and the checkpoint format it writes): one place, importable without Warp."""

__version__ = "0.1.0"
