"""Emitters (water entering through a disc or square) and sinks (boxes that remove water).

An emitter injects layers of particles on the lattice of the spacing s: the layer's points
are the cell centres (i + 1/2) s, (j + 1/2) s of the disc's (square's) plane that lie in the
disc, so a layer holds about area / s^2 particles (a disc of radius 5 s: 80 vs 78.5). Layer
k is due at t_k = start + k s / speed (while t_k < stop): then the layer before it, moving
at ``speed``, has advanced one spacing, so the new one does not overlap it. A layer is
placed at the start of the first step at or after t_k, advanced by speed (t - t_k) along
``direction``, so the layers stay one spacing apart whatever the steps are. The schedule
depends on time alone: how many particles exist is known on the host at every step and
the capacity (every array's length) is reserved up front from it (:func:`emitted_total`).
This is the "inflow" of an SPH emitter as in SPlisHSPlasH's ``Emitter`` (J. Bender et al.,
SPlisHSPlasH, https://github.com/InteractiveComputerGraphics/SPlisHSPlasH), without its
boundary around the nozzle. The spacing of the layers assumes the water ahead of the
emitter moves away at least at ``speed`` (a jet into free space, or falling): an emitter
submerged in slower water places its layers closer than s to what is there.

A sink removes every fluid particle whose centre is inside its box at the end of a step
(the integration kernel flags it; :meth:`~warp_pcisph.neighbors.NeighborSearch.compact`
moves the survivors together). Ids are never reused: a new particle takes the next id.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from . import inputs
from .errors import InputError
from .frame import Box, Vec3
from .parallel import Launcher

SHAPES = ("circle", "square")


@dataclass(frozen=True)
class Emitter:
    """An inflow (see :meth:`Scene.add_emitter <warp_pcisph.scene.Scene.add_emitter>`).

    Attributes:
        center: centre of the disc (square) [m].
        direction: unit vector the water leaves along [1].
        radius: disc radius, or half the side of the square [m] (2D: half the segment's length).
        speed: speed of the emitted water [m/s].
        start / stop: emission runs for start <= t < stop [s] (stop None: to the end of the run).
        shape: ``"circle"`` or ``"square"``.
    """

    center: Vec3
    direction: Vec3
    radius: float
    speed: float
    start: float = 0.0
    stop: float | None = None
    shape: str = "circle"


def make_emitter(name: str, dim: int, center, direction, radius, speed, start, stop, shape) -> Emitter:
    """An :class:`Emitter` from user arguments; :class:`InputError` naming ``name.field`` for bad ones."""
    c = inputs.point(f"{name}.center", center, dim)
    d = np.asarray(inputs.point(f"{name}.direction", direction, dim), dtype=np.float64)
    norm = float(np.linalg.norm(d))
    if not norm > 0.0:
        raise InputError(f"{name}.direction: must be a non-zero vector, got {direction!r}")
    r = inputs.positive(f"{name}.radius", radius)
    v = inputs.positive(f"{name}.speed", speed)
    t0 = inputs.finite(f"{name}.start", start)
    if t0 < 0:
        raise InputError(f"{name}.start: must be >= 0, got {start!r}")
    t1 = None
    if stop is not None:
        t1 = inputs.finite(f"{name}.stop", stop)
        if not t1 > t0:
            raise InputError(f"{name}.stop: must be > start ({t0!r}), got {stop!r}")
    inputs.choice(f"{name}.shape", shape, SHAPES)
    return Emitter(c, tuple(float(x) for x in d / norm), r, v, t0, t1, shape)  # type: ignore[arg-type]


def layer_offsets(em: Emitter, spacing: float, dim: int) -> np.ndarray:
    """The points of one layer relative to the centre [m], shape (k, 3), float64: the cell centres
    (i + 1/2) s of the emitter's plane (2D: line) inside the disc, square or segment."""
    s = spacing
    d = np.asarray(em.direction, dtype=np.float64)
    m = int(math.floor(em.radius / s + 1e-6))
    a = (np.arange(-m, m) + 0.5) * s
    if dim == 2:
        u = np.array([-d[1], d[0], 0.0])
        return a[:, None] * u[None, :]
    u = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(d, u)
    ga, gb = (g.ravel() for g in np.meshgrid(a, a, indexing="ij"))
    if em.shape == "circle":
        inside = ga * ga + gb * gb <= (em.radius * (1.0 + 1e-9)) ** 2
        ga, gb = ga[inside], gb[inside]
    return ga[:, None] * u[None, :] + gb[:, None] * w[None, :]


def layers_due(em: Emitter, spacing: float, t: float) -> int:
    """How many layers are due by time ``t`` [s]: the k >= 0 with t_k = start + k s / speed <= t and t_k < stop."""
    period = spacing / em.speed
    if t < em.start - 1e-9 * period:
        return 0
    k = int(math.floor((t - em.start) / period + 1e-6)) + 1
    if em.stop is not None:
        k = min(k, int(math.ceil((em.stop - em.start) / period - 1e-6)))
    return max(k, 0)


def emitted_total(scene) -> int:
    """Particles the scene's emitters add over its duration (an upper bound: the run's last step may start before a last layer is due)."""
    s = float(scene.spacing)
    return sum(layers_due(e, s, float(scene.duration)) * len(layer_offsets(e, s, scene.dim)) for e in scene.emitters)


def check_sources(scene, tank: Box) -> None:
    """The scene's emitters and sinks fit the spacing and the tank; :class:`InputError` naming the field."""
    s, d = float(scene.spacing), scene.dim
    for k, em in enumerate(scene.emitters):
        name = f"emitters[{k}]"
        if not isinstance(em, Emitter):
            raise InputError(f"{name}: expected an Emitter (use scene.add_emitter), got {em!r}")
        if em.radius < s * (1 - 1e-6):
            raise InputError(f"{name}.radius: must be at least one spacing ({s} m), got {em.radius!r}")
        pts = np.asarray(em.center) + layer_offsets(em, s, d)
        lo, hi = np.asarray(tank.lo) + 0.5 * s, np.asarray(tank.hi) - 0.5 * s
        if len(pts) == 0 or (pts[:, :d] < lo[:d] - 1e-9).any() or (pts[:, :d] > hi[:d] + 1e-9).any():
            raise InputError(f"{name}.center: the emitter at {em.center} (radius {em.radius:g} m) is not inside the tank "
                             f"{tank.lo}..{tank.hi} (its particles must be at least s/2 from the walls)")
    for k, b in enumerate(scene.sinks):
        name = f"sinks[{k}]"
        if not isinstance(b, Box):
            raise InputError(f"{name}: expected a Box (use scene.add_sink), got {b!r}")
        if any(not b.hi[a] - b.lo[a] >= s * (1 - 1e-6) for a in range(d)):
            raise InputError(f"{name}: every side must be at least one spacing ({s} m) so no particle steps over it, got size {b.size[:d]}")
        if any(b.lo[a] < tank.lo[a] - 1e-9 or b.hi[a] > tank.hi[a] + 1e-9 for a in range(d)):
            raise InputError(f"{name}: {b.lo}..{b.hi} is not inside the tank {tank.lo}..{tank.hi}")
        for m, f in enumerate(scene.fluid_blocks):
            if all(min(b.hi[a], f.hi[a]) - max(b.lo[a], f.lo[a]) > 1e-9 for a in range(d)):
                raise InputError(f"{name}: {b.lo}..{b.hi} overlaps fluid_blocks[{m}] (a sink removes what enters it; start the water outside)")


def emitter_height(scene, up: np.ndarray) -> float:
    """The largest fall of emitted water [m]: an emitter's height above the tank's lowest corner along ``up``,
    plus speed^2 / (2 |g|), so that sqrt(2 |g| H) bounds the speed it reaches (0 without emitters)."""
    if not scene.emitters:
        return 0.0
    t = scene.tank if scene.container_mesh is None else Box(scene.container_mesh.lo, scene.container_mesh.hi)
    corners = np.array([[(t.lo, t.hi)[(c >> a) & 1][a] for a in range(3)] for c in range(8)], dtype=np.float64)
    bottom = float((corners @ up).min())
    g = max(float(np.linalg.norm(scene.gravity)), 1e-9)
    return max(float(np.dot(e.center, up)) - bottom + e.speed**2 / (2 * g) for e in scene.emitters)


@wp.kernel
def place_layer(
    offset: int,
    chunk: int,
    base: int,
    first_id: int,
    points: wp.array(dtype=wp.vec3),
    shift: wp.vec3,
    vel: wp.vec3,
    rho0: float,
    # outputs
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    ids: wp.array(dtype=wp.int32),
    rho: wp.array(dtype=wp.float32),
    p: wp.array(dtype=wp.float32),
):
    """Appends one layer at slots base + i: x = points_i + shift, v = vel, id = first_id + i, p = 0."""
    i = wp.tid() + offset
    k = base + i
    x[k] = points[i] + shift
    v[k] = vel
    ids[k] = first_id + i
    rho[k] = rho0
    p[k] = 0.0


class Sources:
    """The emitters of a built model at run time: their layer templates on the device and how many layers each has emitted.

    Args:
        emitters: the scene's :class:`Emitter` s.
        spacing: s [m]; dim: 2 or 3; rest_density: ρ0 [kg/m^3] (the new particles' density until the next neighbour pass).
    """

    def __init__(self, emitters, spacing: float, dim: int, rest_density: float, device):
        self.emitters = tuple(emitters)
        self.spacing = float(spacing)
        self.rest_density = float(rest_density)
        self.layers = [0] * len(self.emitters)
        """Layers emitted so far, per emitter (a checkpoint saves it)."""
        self.emitted = 0
        """Particles emitted so far."""
        self._templates = []
        for em in self.emitters:
            pts = (np.asarray(em.center) + layer_offsets(em, spacing, dim)).astype(np.float32)
            self._templates.append(wp.array(pts, dtype=wp.vec3, device=device))
        self.max_speed = max((e.speed for e in self.emitters), default=0.0)
        """The largest emitter speed [m/s] (the adaptive step's CFL rule takes it into account)."""

    def due(self, t: float) -> int:
        """Particles that emitting every layer due by ``t`` [s] adds."""
        return sum((layers_due(e, self.spacing, t) - k) * tpl.shape[0] for e, k, tpl in zip(self.emitters, self.layers, self._templates))

    def emit(self, state, t: float, launcher: Launcher) -> int:
        """Append every layer due by ``t`` [s] to ``state`` (its ``active`` count and ``next_id`` grow); returns the particles added."""
        added = 0
        for k, (em, tpl) in enumerate(zip(self.emitters, self._templates)):
            due = layers_due(em, self.spacing, t)
            while self.layers[k] < due:
                t_k = em.start + self.layers[k] * self.spacing / em.speed
                n = tpl.shape[0]
                if state.active + n > state.x.shape[0]:
                    raise RuntimeError(f"emitters: capacity {state.x.shape[0]} exceeded (a bug: the capacity is the schedule's upper bound)")
                shift = wp.vec3(*(np.asarray(em.direction) * em.speed * max(t - t_k, 0.0)))
                vel = wp.vec3(*(np.asarray(em.direction) * em.speed))
                launcher.launch(place_layer, n, [state.active, state.next_id, tpl, shift, vel, self.rest_density, state.x, state.v, state.ids, state.rho, state.p])
                state.active += n
                state.next_id += n
                self.layers[k] += 1
                added += n
        if added:
            state.version += 1
            self.emitted += added
        return added
