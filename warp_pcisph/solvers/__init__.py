"""Pressure solvers: :class:`SolverPCISPH` and the :class:`SolverWCSPH` baseline."""

from .base import SolverBase, StepStats
from .pcisph import SolverPCISPH
from .wcsph import SolverWCSPH

__all__ = ["SolverBase", "SolverPCISPH", "SolverWCSPH", "StepStats"]
