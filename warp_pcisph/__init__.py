"""warp-pcisph: Predictive-Corrective Incompressible SPH in NVIDIA Warp, exported to USD.

Quick use::

    import warp_pcisph as wps

    scene = wps.load_scene("dam_break")   # or build a wps.Scene yourself
    scene.spacing = 0.04
    sim = scene.build(device="cpu")
    sim.add_frame_callback(lambda f: print(f.index, f.positions[:, 0].max()))
    print(sim.run(duration=0.5).line())
"""

from .errors import InputError, OutputError, SimulationDiverged, WarpPcisphError
from .version import __version__

# Everything else is imported on first use (PEP 562), so that ``warp_pcisph.cli`` can install
# its signal handlers before Warp and its native libraries load.
_LAZY = {
    "Box": "util.frame", "Frame": "util.frame", "SceneGeometry": "util.frame",
    "Scene": "sim.scene", "builtin_scenes": "sim.scripts", "load_scene": "sim.scripts",
    "Simulation": "sim.simulation",
    "METHODS": "solvers", "SolverDFSPH": "solvers", "SolverPCISPH": "solvers", "SolverWCSPH": "solvers",
    "RunSummary": "util.stats", "StepRecord": "util.stats", "StepStats": "util.stats",
    "TimeStepConfig": "sim.timestep",
    "SettleConfig": "sim.settle",
    "SurfaceTensionConfig": "solvers.surface_tension",
    "TriMesh": "geometry.meshes",
}


def __getattr__(name: str):
    import importlib

    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "Box",
    "Frame",
    "InputError",
    "OutputError",
    "METHODS",
    "RunSummary",
    "Scene",
    "SceneGeometry",
    "SettleConfig",
    "Simulation",
    "SimulationDiverged",
    "SolverDFSPH",
    "SolverPCISPH",
    "SolverWCSPH",
    "StepRecord",
    "StepStats",
    "SurfaceTensionConfig",
    "TimeStepConfig",
    "TriMesh",
    "WarpPcisphError",
    "builtin_scenes",
    "load_scene",
    "__version__",
]
