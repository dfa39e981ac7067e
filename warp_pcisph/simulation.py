"""Simulation: drives time steps and frames, collects statistics, calls callbacks."""

from __future__ import annotations

import math
import time as _time
import warnings
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np
import warp as wp

from .errors import InputError, SimulationDiverged
from .frame import Frame, SceneGeometry
from .model import Model
from .parallel import Launcher, default_thread_count
from .solvers import SolverPCISPH, SolverWCSPH, StepStats


@dataclass
class StepRecord:
    """Statistics of one step, as written to ``--stats`` (one JSON object per step).

    Attributes:
        step: 1-based step number.
        t: simulated time at the end of the step [s].
        dt: step length [s].
        iterations: pressure iterations (0 for WCSPH).
        converged: the PCISPH stopping rule was met within ``max_iterations``.
        density_error_max / density_error_mean: compression max(ρ/ρ0 - 1, 0), largest and mean [1].
        max_speed: [m/s].
        fluid_particles: fluid particle count.
        escaped: particles outside the tank or inside an obstacle after the step.
        frame: index of the frame this step completed, or -1.
        wall_s: wall-clock time of the step [s].
        halvings: times the step was halved because its pressure solve did not converge.
    """

    step: int
    t: float
    dt: float
    iterations: int
    converged: bool
    density_error_max: float
    density_error_mean: float
    max_speed: float
    fluid_particles: int
    escaped: int
    frame: int
    wall_s: float
    halvings: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class RunSummary:
    """Totals of a run (or of every step so far)."""

    fluid_particles: int
    boundary_particles: int
    steps: int
    frames: int
    simulated_time: float
    mean_dt: float
    mean_iterations: float
    max_compression: float
    max_compression_converged: float
    mean_compression: float
    unconverged_steps: int
    halved_steps: int
    max_escaped: int
    wall_s: float

    def line(self) -> str:
        return (
            f"{self.fluid_particles} fluid + {self.boundary_particles} boundary particles, {self.steps} steps, "
            f"{self.frames} frames, t = {self.simulated_time:.4f} s, mean dt {self.mean_dt * 1e3:.3f} ms, "
            f"mean iterations {self.mean_iterations:.2f}, max compression {self.max_compression * 100:.3f} % "
            f"({self.unconverged_steps} unconverged, {self.halved_steps} halved steps), escaped {self.max_escaped}, "
            f"wall {self.wall_s:.1f} s"
        )


FrameCallback = Callable[[Frame], None]
StepCallback = Callable[[StepRecord], None]


class Simulation:
    """A built scene with its state, solver and clock.

    Time advances in steps that land exactly on the frame times k / fps; a frame's time is
    kept as the integer k plus the time since that frame, so it never drifts.

    Args:
        scene: a validated :class:`~warp_pcisph.scene.Scene`.
        device: Warp device (``"cpu"``, ``"cuda:0"``, or ``None`` for Warp's default).
        threads: CPU worker threads (default every core; ignored on CUDA).
    """

    divergence_compression = 0.5
    """A step whose compression exceeds this (50 %) stops the run as diverged [1]."""

    def __init__(self, scene, device: str | None = "cpu", threads: int | None = None):
        wp.init()
        try:
            self.device = wp.get_device(device)
        except (RuntimeError, ValueError, KeyError) as exc:
            raise InputError(f"device: {device!r} is not available ({exc})") from None
        if threads is not None and (not isinstance(threads, int) or threads < 1):
            raise InputError(f"threads: must be an integer >= 1, got {threads!r}")
        self.scene = scene
        self.fps = float(scene.fps)
        self.launcher = Launcher(self.device, threads or default_thread_count())
        with wp.ScopedDevice(self.device):
            self.model = Model(scene, self.device)
            self.state = self.model.state()
            if scene.method == "pcisph":
                self.solver = SolverPCISPH(self.model, self.launcher, scene.pcisph)
            else:
                self.solver = SolverWCSPH(self.model, self.launcher, scene.wcsph)
            self.solver.prepare(self.state)
            self._max_speed, self._fluid_height, escaped, _ = self.solver.tally(self.state)
        t = scene.time
        if t.dt is not None and t.dt > self.viscous_dt():
            warnings.warn(f"time.dt = {t.dt:g} s is above the explicit-viscosity bound {t.viscous_factor:g} s^2/nu = "
                          f"{self.viscous_dt():.3g} s; particles may oscillate and be kicked out of the flow", RuntimeWarning, stacklevel=2)
        self.frame = 0
        self._since_frame = 0.0
        self.step_count = 0
        self.frame_callbacks: list[FrameCallback] = []
        self.step_callbacks: list[StepCallback] = []
        self._emitted = -1
        self._sum_dt = 0.0
        self._sum_iter = 0
        self._sum_mean_err = 0.0
        self._max_err = 0.0
        self._max_err_conv = 0.0
        self._unconverged = 0
        self._halved = 0
        self._max_escaped = escaped
        self._wall = 0.0

    # -- callbacks -------------------------------------------------------------------------
    def add_frame_callback(self, fn: FrameCallback) -> None:
        """Call ``fn(frame)`` at every frame time (frame 0 = the initial state)."""
        self.frame_callbacks.append(fn)

    def add_step_callback(self, fn: StepCallback) -> None:
        """Call ``fn(record)`` after every step."""
        self.step_callbacks.append(fn)

    # -- clock -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.frame / self.fps + self._since_frame

    @property
    def end_frame(self) -> int:
        """Index of the last frame of the scene's duration."""
        return self.scene.frame_count - 1

    @property
    def geometry(self) -> SceneGeometry:
        return self.model.geometry(self.fps)

    def viscous_dt(self) -> float:
        """Stability bound of the explicit viscosity, ``time.viscous_factor`` s² / ν [s] (inf for ν = 0).

        Beyond about 0.35 s²/ν a particle's viscous acceleration flips sign every step and
        grows (Morris et al. 1997 give 0.125 h²/ν for their kernel).
        """
        nu = self.model.viscosity
        return self.scene.time.viscous_factor * self.model.spacing ** 2 / nu if nu > 0 else math.inf

    def _target_dt(self) -> float:
        cfg = self.scene.time
        if cfg.dt is not None:
            return float(cfg.dt)
        speed = self.solver.signal_speed(self._max_speed)
        dt = min(cfg.dt_max, cfg.pressure_factor * self.solver.max_dt(self._fluid_height))
        dt = min(dt, self.viscous_dt())
        if speed > 0:
            dt = min(dt, cfg.cfl * self.model.spacing / speed)
        if dt < cfg.dt_min:
            raise SimulationDiverged(f"CFL step {dt:.3g} s is below time.dt_min {cfg.dt_min:g} s (speed {self._max_speed:.3g} m/s)", self.step_count, self.time)
        return dt

    # -- stepping --------------------------------------------------------------------------
    def step(self) -> StepRecord:
        """One time step; lands exactly on the next frame time when it is within reach."""
        if self._emitted < self.frame:
            self._emit_frame()
        t0 = _time.perf_counter()
        remaining = 1.0 / self.fps - self._since_frame
        n = max(1, math.ceil(remaining / self._target_dt() - 1e-6))
        dt = remaining / n
        reorder = self.scene.reorder_interval > 0 and self.step_count % self.scene.reorder_interval == 0
        t_start = self.time
        retries = self.scene.time.retries if self.scene.time.dt is None else 0
        with wp.ScopedDevice(self.device):
            stats: StepStats = self.solver.step(self.state, dt, reorder=reorder, retries=retries)
        self.step_count += 1
        if stats.nonfinite:
            raise SimulationDiverged(f"{stats.nonfinite} particles have NaN/inf positions or velocities", self.step_count, t_start)
        if stats.density_error_max > self.divergence_compression:
            raise SimulationDiverged(f"compression {stats.density_error_max * 100:.1f} % exceeds {self.divergence_compression * 100:.0f} %", self.step_count, t_start)
        self._max_speed = stats.max_speed
        self._fluid_height = stats.fluid_height
        landed = n == 1 and stats.halvings == 0
        if landed:
            self.frame += 1
            self._since_frame = 0.0
        else:
            self._since_frame += stats.dt
        wall = _time.perf_counter() - t0
        self._account(stats, wall)
        rec = StepRecord(self.step_count, self.time, stats.dt, stats.iterations, stats.converged, stats.density_error_max,
                         stats.density_error_mean, stats.max_speed, self.model.fluid_count, stats.escaped,
                         self.frame if landed else -1, wall, stats.halvings)
        for fn in self.step_callbacks:
            fn(rec)
        if landed:
            self._emit_frame()
        return rec

    def _account(self, s: StepStats, wall: float) -> None:
        self._sum_dt += s.dt
        self._sum_iter += s.iterations
        self._sum_mean_err += s.density_error_mean
        self._max_err = max(self._max_err, s.density_error_max)
        if s.converged:
            self._max_err_conv = max(self._max_err_conv, s.density_error_max)
        else:
            self._unconverged += 1
        self._halved += 1 if s.halvings else 0
        self._max_escaped = max(self._max_escaped, s.escaped)
        self._wall += wall

    def run(self, duration: float | None = None) -> RunSummary:
        """Advance to ``duration`` [s] (default the scene's), emitting every frame on the way.

        ``duration`` is rounded down to a whole number of frames.
        """
        if duration is None:
            last = self.end_frame
        else:
            if not (duration >= 0 and math.isfinite(duration)):
                raise InputError(f"duration: must be >= 0 and finite, got {duration!r}")
            last = int(math.floor(duration * self.fps + 1e-9))
        if self._emitted < self.frame:
            self._emit_frame()
        while self.frame < last:
            self.step()
        return self.summary()

    def summary(self) -> RunSummary:
        n = max(1, self.step_count)
        return RunSummary(
            fluid_particles=self.model.fluid_count,
            boundary_particles=self.model.boundary_count,
            steps=self.step_count,
            frames=self._emitted + 1,
            simulated_time=self.time,
            mean_dt=self._sum_dt / n,
            mean_iterations=self._sum_iter / n,
            max_compression=self._max_err,
            max_compression_converged=self._max_err_conv,
            mean_compression=self._sum_mean_err / n,
            unconverged_steps=self._unconverged,
            halved_steps=self._halved,
            max_escaped=self._max_escaped,
            wall_s=self._wall,
        )

    # -- reading the state -------------------------------------------------------------------
    def _refresh(self) -> None:
        with wp.ScopedDevice(self.device):
            self.solver.prepare(self.state)

    def _by_id(self, a: np.ndarray) -> np.ndarray:
        """A host copy of a storage-order array, re-ordered so that row i is particle id i."""
        out = np.empty_like(a)
        out[self.state.ids.numpy()] = a
        return out

    def positions(self) -> np.ndarray:
        """Particle positions [m], shape (n, 3), row i = particle id i."""
        return self._by_id(self.state.x.numpy())

    def velocities(self) -> np.ndarray:
        """Particle velocities [m/s], shape (n, 3), row i = particle id i."""
        return self._by_id(self.state.v.numpy())

    def density(self) -> np.ndarray:
        """SPH density at the current positions [kg/m^3], shape (n,), row i = particle id i."""
        self._refresh()
        return self._by_id(self.state.rho.numpy())

    def pressure(self) -> np.ndarray:
        """Pressure of the last pressure solve [Pa], shape (n,), row i = particle id i.

        PCISPH: the pressure that acted during the last step (0 before the first step).
        WCSPH: the Tait pressure of the current density.
        """
        self._refresh()
        return self._by_id(self.state.p.numpy())

    def storage_ids(self) -> np.ndarray:
        """Stable id of each storage slot (the solver's cell-sorted order), shape (n,)."""
        return self.state.ids.numpy().copy()

    def frame_data(self) -> Frame:
        """A :class:`Frame` of the current state (arrays in id order)."""
        self._refresh()
        s = self.state
        return Frame(
            index=self.frame,
            time=self.frame / self.fps,
            positions=self._by_id(s.x.numpy()),
            velocities=self._by_id(s.v.numpy()),
            density=self._by_id(s.rho.numpy()),
            pressure=self._by_id(s.p.numpy()),
            ids=np.arange(s.particle_count, dtype=np.int32),
        )

    def _emit_frame(self) -> None:
        self._emitted = self.frame
        if not self.frame_callbacks:
            return
        frame = self.frame_data()
        for fn in self.frame_callbacks:
            fn(frame)

    def close(self) -> None:
        self.launcher.close()
