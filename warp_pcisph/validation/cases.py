"""Validation scenes and the runs that record what the metrics read.

Constants set the scenes explicitly (gravity, density, viscosity, η), so that a change of
a library default shows up in the validation instead of being absorbed by it.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

G = 9.81
"""Gravity used by every validation scene and its reference solutions [m/s^2]."""
RHO0 = 1000.0
VISCOSITY = 1e-6
"""Kinematic viscosity of the validation scenes [m^2/s]: water's, the library default
(``Scene.viscosity``; tests/test_validation.py checks that they agree). The validation runs
the library's own model, not a viscosity calibrated to the surge front (0.01 m^2/s)."""
ETA = 0.01
"""PCISPH compression bound of the validation runs [1]."""
# -- surge front set-up --------------------------------------------------------------------
DAM_A = 0.1
"""Column width a [m]; the column is a wide and 2a high."""
DAM_TANK_LENGTH = 8.0
"""Tank length in units of a; reference points are used while Z/a <= DAM_Z_LIMIT."""
DAM_Z_LIMIT = 6.5
DAM_T_END = 5.5
"""Simulated time in units of sqrt(a / 2g)."""
DAM_DEPTH_LAYERS = 4
"""Tank depth (z) in spacings: a quasi-2D slab between free-slip walls."""
FRONT_BAND = 3.0
"""The front is sought among particles within this many spacings of the floor."""
FRONT_RADIUS = 2.0
FRONT_MIN_NEIGHBORS = 4
"""A front particle needs this many other particles within FRONT_RADIUS spacings (a droplet does not count)."""
REFERENCE_SERIES = "a=1.125in"
"""The Martin & Moyce series the pass/fail uses (the other is reported too)."""

# -- hydrostatic set-up ----------------------------------------------------------------------
HYD_DEPTH = 0.1
HYD_WIDTH = 0.1
HYD_DURATION = 1.0
HYD_AVERAGE_FROM = 0.75
"""Pressure and speeds are averaged over t >= HYD_AVERAGE_FROM * duration."""
HYD_SKIP_SURFACE_LAYERS = 2
"""Layers under the free surface left out of the pressure and density errors (their kernel support is cut by the
surface)."""

QUICK_SPACING = 0.01
"""--quick: the tank at 0.01 m, the dam break at a/s = 5, 10 and 20."""
FULL_SPACING = DAM_A / 15
"""The tank at a/15, the dam break at a/s = 7.5, 15 and 30 (a/s = 40 gives the same front
to 0.003 in Z/a at 2.5x the cost; docs/validation.md)."""
DAM_LEVELS = (("coarse", 2.0), ("medium", 1.0), ("fine", 0.5))
"""The dam-break resolutions: label and spacing in units of M (``--spacing``)."""
DAM2D_AOS = {"full": (25.0, 50.0, 100.0), "quick": (10.0, 20.0, 40.0)}
"""a/s of the coarse, medium and fine 2D dam breaks (a true 2D run costs a fraction of the slab)."""
HYD2D_LAYERS = {"full": 40, "quick": 20}
"""Particle layers across the depth of the 2D tank at rest."""

def surge_front(positions: np.ndarray, spacing: float, floor: float = 0.0) -> float:
    """Surge front position [m]: the leading edge of the fluid on the floor.

    The largest x among particles within FRONT_BAND spacings of the floor that have at
    least FRONT_MIN_NEIGHBORS other particles within FRONT_RADIUS spacings (isolated
    droplets do not count), plus half a spacing (a particle stands for a cube of side s,
    so the initial column's front is at x = a exactly).
    """
    x = np.asarray(positions, dtype=np.float64)
    band = np.where(x[:, 1] < floor + FRONT_BAND * spacing)[0]
    if band.size == 0:
        return float("nan")
    order = band[np.argsort(-x[band, 0])]
    r2 = (FRONT_RADIUS * spacing) ** 2
    for i in order:
        d2 = ((x - x[i]) ** 2).sum(axis=1)
        if int((d2 < r2).sum()) - 1 >= FRONT_MIN_NEIGHBORS:
            return float(x[i, 0] + 0.5 * spacing)
    return float("nan")



@dataclass
class RunData:
    """What the cases read from one simulation run."""

    name: str
    spacing: float
    fluid_count: int
    mass: float
    records: list = field(default_factory=list)  # StepRecord
    frame_t: list = field(default_factory=list)
    frame_counts: list = field(default_factory=list)
    frame_ke: list = field(default_factory=list)
    frame_nonfinite: list = field(default_factory=list)
    front: list = field(default_factory=list)  # surge front [m] per frame (dam break)
    extra: dict = field(default_factory=dict)
    wall_s: float = 0.0
    eta: float = ETA
    max_iterations: int = 100


def _frame_recorder(run: RunData, spacing: float, front: bool):
    def cb(f):
        v = f.velocities.astype(np.float64)
        run.frame_t.append(float(f.time))
        run.frame_counts.append(int(f.positions.shape[0]))
        run.frame_ke.append(0.5 * run.mass * float((v * v).sum()))
        run.frame_nonfinite.append(int((~np.isfinite(f.positions)).any(axis=1).sum()))
        if front:
            run.front.append(surge_front(f.positions, spacing))

    return cb


def use_method(sc, method: str):
    """Select the pressure solver ``method`` on ``sc`` with the validation's η (for a method that has one)."""
    sc.method = method
    cfg = sc.solver_config()
    if hasattr(cfg, "eta"):
        cfg.eta = ETA
    return sc


def dam_break_scene(spacing: float, a: float = DAM_A, gravity_scale: float = 1.0, dim: int = 3, method: str = "pcisph"):
    """Martin & Moyce's column (a wide, 2a high) in a tank 8a long: a quasi-2D slab
    ``DAM_DEPTH_LAYERS`` spacings deep between free-slip walls, or (``dim=2``) a true 2D run."""
    from ..sim.scene import Scene

    t_end = DAM_T_END * math.sqrt(a / (2 * G))
    depth = DAM_DEPTH_LAYERS * spacing if dim == 3 else 0.0
    sc = Scene(name="validation_dam_break" + ("_2d" if dim == 2 else ""), dim=dim, spacing=spacing,
               viscosity=VISCOSITY, rest_density=RHO0, gravity=(0.0, -G * gravity_scale, 0.0), duration=t_end,
               fps=20.0 / math.sqrt(a / (2 * G)))
    sc.set_tank((0.0, 0.0, 0.0), (DAM_TANK_LENGTH * a, 2.5 * a, depth))
    sc.add_fluid_block((0.0, 0.0, 0.0), (a, 2 * a, depth))
    return use_method(sc, method)


def hydrostatic_scene(spacing: float, gravity_scale: float = 1.0, duration: float = HYD_DURATION, dim: int = 3,
                      method: str = "pcisph"):
    """A pool HYD_DEPTH deep at rest in a tank HYD_WIDTH wide (3D: square; 2D: a rectangle)."""
    from ..sim.scene import Scene

    sc = Scene(name="validation_hydrostatic" + ("_2d" if dim == 2 else ""), dim=dim, spacing=spacing,
               viscosity=VISCOSITY, rest_density=RHO0, gravity=(0.0, -G * gravity_scale, 0.0), duration=duration,
               fps=30.0)
    width = HYD_WIDTH if dim == 3 else 0.0
    sc.set_tank((0.0, 0.0, 0.0), (HYD_WIDTH, 1.5 * HYD_DEPTH, width))
    sc.add_fluid_block((0.0, 0.0, 0.0), (HYD_WIDTH, HYD_DEPTH, width))
    return use_method(sc, method)


Configure = Callable[[object], None]


def timed_run(sim, run: RunData):
    """``sim.run()`` to the scene's end, its wall time into ``run.wall_s``, the simulation closed after; returns the
    summary."""
    t0 = time.perf_counter()
    try:
        return sim.run()
    finally:
        run.wall_s = time.perf_counter() - t0
        sim.close()


def run_dam_break(spacing: float, device: str = "cpu", threads: int | None = None,
                  configure: Configure | None = None, gravity_scale: float = 1.0, log=print, dim: int = 3,
                  method: str = "pcisph") -> RunData:
    """The surge-front dam break at ``spacing``; ``configure(sim)`` may modify the built simulation (tests)."""
    sc = dam_break_scene(spacing, gravity_scale=gravity_scale, dim=dim, method=method)
    sim = sc.build(device=device, threads=threads)
    sim.check_results = False  # escapes and unconverged steps are metrics here, not a reason to stop
    if configure is not None:
        configure(sim)
    run = RunData("dam_break" + ("_2d" if dim == 2 else ""), spacing, sim.model.fluid_count, sim.model.mass,
                  eta=sc.solver_config().eta, max_iterations=sc.solver_config().max_iterations)
    sim.add_step_callback(run.records.append)
    sim.add_frame_callback(_frame_recorder(run, spacing, front=True))
    summary = timed_run(sim, run)
    run.extra["summary"] = asdict(summary)
    log(f"  dam break{' 2D' if dim == 2 else ''} s = {spacing:g} m: {summary.line()}")
    return run


def run_hydrostatic(spacing: float, device: str = "cpu", threads: int | None = None,
                    configure: Configure | None = None, gravity_scale: float = 1.0,
                    duration: float = HYD_DURATION, log=print, dim: int = 3, method: str = "pcisph") -> RunData:
    """The tank at rest; pressure and speeds are averaged per particle over the last quarter."""
    sc = hydrostatic_scene(spacing, gravity_scale=gravity_scale, duration=duration, dim=dim, method=method)
    sim = sc.build(device=device, threads=threads)
    sim.check_results = False  # escapes and unconverged steps are metrics here, not a reason to stop
    if configure is not None:
        configure(sim)
    n = sim.model.fluid_count
    run = RunData("hydrostatic" + ("_2d" if dim == 2 else ""), spacing, n, sim.model.mass, eta=sc.solver_config().eta,
                  max_iterations=sc.solver_config().max_iterations)
    sim.add_frame_callback(_frame_recorder(run, spacing, front=False))
    sim.add_frame_callback(lambda f: run.extra.update(last_frame=(f.positions.astype(np.float64),
                                                                  f.pressure.astype(np.float64))))
    p_sum = np.zeros(n)
    v2_sum = 0.0
    count = 0
    t_avg = HYD_AVERAGE_FROM * duration
    end = sc.frame_count - 1
    t0 = time.perf_counter()
    try:
        sim.run(duration=0.0)  # emit frame 0
        while sim.frame < end:
            rec = sim.step()
            run.records.append(rec)
            if sim.time >= t_avg - 1e-9:
                ids = sim.state.ids.numpy()
                p = np.empty(n)
                acting = getattr(sim.solver, "acting_pressure", None)  # DFSPH: both solves' pressures
                p[ids] = (acting(sim.state) if acting else sim.state.p).numpy()  # the pressure that acted in this step
                p_sum += p
                v = sim.state.v.numpy().astype(np.float64)
                v2_sum += float((v * v).sum(axis=1).mean())
                count += 1
        summary = sim.summary()
        run.extra["positions"] = sim.positions().astype(np.float64)
        run.extra["density"] = sim.density().astype(np.float64)
    finally:
        run.wall_s = time.perf_counter() - t0
        sim.close()
    run.extra["pressure_avg"] = p_sum / max(count, 1)
    run.extra["rms_speed_late"] = math.sqrt(v2_sum / max(count, 1))
    run.extra["summary"] = asdict(summary)
    log(f"  hydrostatic{' 2D' if dim == 2 else ''} s = {spacing:g} m: {summary.line()}")
    return run



