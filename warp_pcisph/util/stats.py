"""Statistics: what one solver step did (:class:`StepStats`), the record of a step in a
run (:class:`StepRecord`, written by ``--stats``), and the totals of a run
(:class:`RunStats` accumulates them into a :class:`RunSummary`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass(frozen=True)
class StepStats:
    """What one time step did, as the solver reports it.

    Attributes:
        dt: step length [s].
        iterations: pressure iterations (PCISPH; 0 for WCSPH).
        converged: the stopping rule was met before ``max_iterations`` (always True for WCSPH).
        density_error_max: largest compression max(ρ/ρ0 - 1, 0) over fluid particles [1]
            (PCISPH: of the last predicted density; WCSPH: of the density at the step's start).
        density_error_mean: mean compression over fluid particles [1].
        max_speed: largest particle speed after the step [m/s].
        fluid_height: extent of the fluid along -gravity after the step [m].
        escaped: fluid particles outside the tank (or inside an obstacle) after the step.
        nonfinite: particles with a NaN/inf position or velocity after the step.
        halvings: times the step was halved because its pressure solve did not converge.
        removed: particles a sink removed at the end of the step.
        divergence_iterations: iterations of the divergence-free solve (DFSPH; 0 for the others).
    """

    dt: float
    iterations: int
    converged: bool
    density_error_max: float
    density_error_mean: float
    max_speed: float
    fluid_height: float
    escaped: int
    nonfinite: int
    halvings: int = 0
    removed: int = 0
    divergence_iterations: int = 0


_STEP_FIELDS = tuple(f.name for f in fields(StepStats))


@dataclass(frozen=True)
class StepRecord:
    """One step of a run: the solver's :class:`StepStats` plus where the run stands.

    The solver's fields (``dt``, ``iterations``, ``converged``, ``density_error_max``,
    ``density_error_mean``, ``max_speed``, ``fluid_height``, ``escaped``, ``nonfinite``,
    ``halvings``, ``removed``, ``divergence_iterations``) read through to :attr:`stats`, so ``record.dt`` works.

    Attributes:
        step: 1-based step number.
        t: simulated time at the end of the step [s].
        frame: index of the frame this step completed, or -1.
        wall_s: wall-clock time of the step [s].
        fluid_particles: fluid particles present after the step.
        stats: what the solver reported.
    """

    step: int
    t: float
    frame: int
    wall_s: float
    fluid_particles: int
    stats: StepStats

    def __getattr__(self, name: str):
        # only called for names that are not fields of the record itself
        if name in _STEP_FIELDS:
            return getattr(self.stats, name)
        raise AttributeError(f"{type(self).__name__!s} has no attribute {name!r}")

    def to_dict(self) -> dict:
        """One flat JSON object: the record's fields and the solver's, ``stats`` unnested."""
        d = {"step": self.step, "t": self.t, "frame": self.frame, "wall_s": self.wall_s,
             "fluid_particles": self.fluid_particles}
        d.update(asdict(self.stats))
        return d


@dataclass(frozen=True)
class RunSummary:
    """Totals of a run (or of every step so far).

    ``fluid_particles`` is the count present at the end; ``emitted`` / ``removed`` what
    emitters added and sinks removed (``fluid_particles`` - ``emitted`` + ``removed`` is
    the initial count).
    """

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
    emitted: int = 0
    removed: int = 0
    mean_divergence_iterations: float = 0.0
    """Mean iterations of the divergence-free solve per step (DFSPH; 0 for the others)."""

    def line(self) -> str:
        """The one-line summary the command line prints at the end of a run."""
        return (
            f"{self.fluid_particles} fluid + {self.boundary_particles} boundary particles, {self.steps} steps, "
            f"{self.frames} frames, t = {self.simulated_time:.4f} s, mean dt {self.mean_dt * 1e3:.3f} ms, "
            f"mean iterations {self.mean_iterations:.2f}"
            + (f" + {self.mean_divergence_iterations:.2f} divergence" if self.mean_divergence_iterations else "")
            + f", max compression {self.max_compression * 100:.3f} % "
            f"({self.unconverged_steps} unconverged, {self.halved_steps} halved steps), escaped {self.max_escaped}, "
            + (f"emitted {self.emitted}, removed {self.removed}, " if self.emitted or self.removed else "")
            + f"wall {self.wall_s:.1f} s"
        )


class RunStats:
    """Running totals over the steps of a run."""

    def __init__(self, escaped_at_start: int = 0):
        self.steps = 0
        self.sum_dt = 0.0
        self.sum_iterations = 0
        self.sum_divergence_iterations = 0
        self.sum_mean_error = 0.0
        self.max_error = 0.0
        self.max_error_converged = 0.0
        self.unconverged = 0
        self.halved = 0
        self.max_escaped = int(escaped_at_start)
        self.wall_s = 0.0
        self.removed = 0

    def add(self, s: StepStats, wall_s: float) -> None:
        """Account one step."""
        self.steps += 1
        self.sum_dt += s.dt
        self.sum_iterations += s.iterations
        self.sum_divergence_iterations += s.divergence_iterations
        self.sum_mean_error += s.density_error_mean
        self.max_error = max(self.max_error, s.density_error_max)
        if s.converged:
            self.max_error_converged = max(self.max_error_converged, s.density_error_max)
        else:
            self.unconverged += 1
        self.halved += 1 if s.halvings else 0
        self.max_escaped = max(self.max_escaped, s.escaped)
        self.wall_s += wall_s
        self.removed += s.removed

    def summary(self, *, fluid_particles: int, boundary_particles: int, frames: int, simulated_time: float,
                emitted: int = 0) -> RunSummary:
        n = max(1, self.steps)
        return RunSummary(
            fluid_particles=fluid_particles,
            boundary_particles=boundary_particles,
            steps=self.steps,
            frames=frames,
            simulated_time=simulated_time,
            mean_dt=self.sum_dt / n,
            mean_iterations=self.sum_iterations / n,
            max_compression=self.max_error,
            max_compression_converged=self.max_error_converged,
            mean_compression=self.sum_mean_error / n,
            unconverged_steps=self.unconverged,
            halved_steps=self.halved,
            max_escaped=self.max_escaped,
            wall_s=self.wall_s,
            emitted=emitted,
            removed=self.removed,
            mean_divergence_iterations=self.sum_divergence_iterations / n,
        )
