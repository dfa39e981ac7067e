"""Pressure solvers and the registry of methods.

:data:`METHODS` maps a method name (``Scene.method``, ``--method``) to its solver class;
``Scene.validate``, :class:`~warp_pcisph.sim.simulation.Simulation` and the command line all
read it. A new solver subclasses :class:`SolverBase`, owns a ``Config`` dataclass with
``validate()`` and is added here (see ``docs/architecture.md``).
"""

from .base import Control, SolverBase
from .dfsph import SolverDFSPH
from .pcisph import SolverPCISPH
from .wcsph import SolverWCSPH

METHODS: dict[str, type[SolverBase]] = {"pcisph": SolverPCISPH, "wcsph": SolverWCSPH, "dfsph": SolverDFSPH}
"""Method name -> solver class."""

__all__ = ["METHODS", "Control", "SolverBase", "SolverDFSPH", "SolverPCISPH", "SolverWCSPH"]
