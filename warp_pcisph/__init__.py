"""warp-pcisph: Predictive-Corrective Incompressible SPH in NVIDIA Warp, exported to USD.

Quick use::

    import warp_pcisph as wps

    scene = wps.load_scene("dam_break")   # or build a wps.Scene yourself
    scene.spacing = 0.04
    sim = scene.build(device="cpu")
    sim.add_frame_callback(lambda f: print(f.index, f.positions[:, 0].max()))
    print(sim.run(duration=0.5).line())
"""

from .errors import InputError, SimulationDiverged, WarpPcisphError
from .frame import Box, Frame, SceneGeometry
from .meshes import TriMesh
from .scene import Scene, builtin_scenes, load_scene
from .simulation import Simulation
from .solvers import METHODS, SolverPCISPH, SolverWCSPH
from .stats import RunSummary, StepRecord, StepStats
from .timestep import TimeStepConfig

PCISPHConfig = SolverPCISPH.Config
"""Alias of :class:`SolverPCISPH.Config` (``Scene.pcisph``)."""
WCSPHConfig = SolverWCSPH.Config
"""Alias of :class:`SolverWCSPH.Config` (``Scene.wcsph``)."""

__version__ = "0.1.0"

__all__ = [
    "Box",
    "Frame",
    "InputError",
    "METHODS",
    "PCISPHConfig",
    "RunSummary",
    "Scene",
    "SceneGeometry",
    "Simulation",
    "SimulationDiverged",
    "SolverPCISPH",
    "SolverWCSPH",
    "StepRecord",
    "StepStats",
    "TimeStepConfig",
    "TriMesh",
    "WCSPHConfig",
    "WarpPcisphError",
    "builtin_scenes",
    "load_scene",
    "__version__",
]
