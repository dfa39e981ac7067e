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
boundary around the nozzle. A layer's point that would land closer than
:data:`OVERLAP` s to water already there (an emitter submerged in a pool, or a glass full
up to its nozzle) is not emitted: the water ahead has not moved away, and placing it
anyway compressed the water by tens of per cent in one step (a nozzle under 0.1 m of water
at 0.5 m/s: 95 unconverged steps and spray at 3.6 m/s over 1 s, measured). So an emitter
adds speed x area / s^3 particles per second into free space, and fewer where the water
in front of it is slower.

A sink removes every fluid particle whose centre is inside its box at the end of a step
(the integration kernel flags it; :meth:`~warp_pcisph.sph.neighbors.NeighborSearch.compact`
moves the survivors together). Ids are never reused: a new particle takes the next id.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..errors import InputError
from ..sph.launcher import Launcher
from ..util import inputs
from ..util.frame import Box, Vec3

SHAPES = ("circle", "square")


@dataclass(frozen=True)
class Emitter:
    """An inflow (see :meth:`Scene.add_emitter <warp_pcisph.sim.scene.Scene.add_emitter>`).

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
    m = int(math.floor(em.radius / s + 1e-6))
    a = (np.arange(-m, m) + 0.5) * s
    _, u, w = _plane(em, dim)
    if dim == 2:
        return a[:, None] * u[None, :]
    ga, gb = (g.ravel() for g in np.meshgrid(a, a, indexing="ij"))
    if em.shape == "circle":
        inside = ga * ga + gb * gb <= (em.radius * (1.0 + 1e-9)) ** 2
        ga, gb = ga[inside], gb[inside]
    return ga[:, None] * u[None, :] + gb[:, None] * w[None, :]


def _plane(em: Emitter, dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(direction, u, w): the emitter's direction and the two axes of its plane that :func:`layer_offsets` uses (2D:
    w = 0)."""
    d = np.asarray(em.direction, dtype=np.float64)
    if dim == 2:
        return d, np.array([-d[1], d[0], 0.0]), np.zeros(3)
    u = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return d, u, np.cross(d, u)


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
    """Particles the scene's emitters add over its duration (an upper bound: the run's last step may start before a last
    layer is due)."""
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
            raise InputError(f"{name}.center: the emitter at {em.center} (radius {em.radius:g} m) is not inside the "
                             f"tank {tank.lo}..{tank.hi} (its particles must be at least s/2 from the walls)")
    for k, b in enumerate(scene.sinks):
        name = f"sinks[{k}]"
        if not isinstance(b, Box):
            raise InputError(f"{name}: expected a Box (use scene.add_sink), got {b!r}")
        if any(not b.hi[a] - b.lo[a] >= s * (1 - 1e-6) for a in range(d)):
            raise InputError(f"{name}: every side must be at least one spacing ({s} m) so no particle steps over it, "
                             f"got size {b.size[:d]}")
        if any(b.lo[a] < tank.lo[a] - 1e-9 or b.hi[a] > tank.hi[a] + 1e-9 for a in range(d)):
            raise InputError(f"{name}: {b.lo}..{b.hi} is not inside the tank {tank.lo}..{tank.hi}")
        for m, f in enumerate(scene.fluid_blocks):
            if all(min(b.hi[a], f.hi[a]) - max(b.lo[a], f.lo[a]) > 1e-9 for a in range(d)):
                raise InputError(f"{name}: {b.lo}..{b.hi} overlaps fluid_blocks[{m}] "
                                 f"(a sink removes what enters it; start the water outside)")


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


OVERLAP = 0.5
"""A new particle closer than this many spacings to an existing one is not emitted (the
layer ahead of it, moving at the emitter's speed, is one spacing away)."""


@wp.kernel
def layer_free(
    offset: int,
    chunk: int,
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    points: wp.array(dtype=wp.vec3),
    shift: wp.vec3,
    radius: float,
    # outputs
    keep: wp.array(dtype=wp.int32),
):
    """keep[i] = 1 when no particle of ``x`` (hashed in ``grid``) is within ``radius`` of points_i + shift."""
    i = wp.tid() + offset
    q = points[i] + shift
    free = int(1)
    query = wp.hash_grid_query(grid, q, radius)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        if wp.length_sq(x[j] - q) < radius * radius:
            free = 0
    keep[i] = free


BUFFER = 2.0
"""Length of an emitter's inflow zone along its direction, in spacings: its newest layers move at
the emitter's velocity while they are in it and the emitter runs."""
HELD_LAYERS = 2
"""How many of an emitter's newest layers the inflow zone holds (by id)."""


@wp.kernel
def hold_inflow(
    offset: int,
    chunk: int,
    t: float,
    x: wp.array(dtype=wp.vec3),
    ids: wp.array(dtype=wp.int32),
    held: wp.array3d(dtype=wp.int32),
    centers: wp.array(dtype=wp.vec3),
    dirs: wp.array(dtype=wp.vec3),
    us: wp.array(dtype=wp.vec3),
    ws: wp.array(dtype=wp.vec3),
    params: wp.array2d(dtype=wp.float32),
    # outputs
    v: wp.array(dtype=wp.vec3),
):
    """v = speed · direction for a particle of one of emitter k's newest layers (ids in
    ``held[k, l, 0] <= id < held[k, l, 1]``) while it is in the running emitter's inflow zone: from
    half a spacing behind its plane to ``params[k, 5]`` ahead, over its disc (square: its square;
    2D: its segment). ``params[k]`` = (radius, speed, start, stop, square, length, half spacing).
    """
    i = wp.tid() + offset
    xi = x[i]
    pid = ids[i]
    for k in range(centers.shape[0]):
        mine = int(0)
        for layer in range(held.shape[1]):
            if pid >= held[k, layer, 0] and pid < held[k, layer, 1]:
                mine = 1
        if mine != 0 and t >= params[k, 2] and t < params[k, 3]:
            d = xi - centers[k]
            along = wp.dot(d, dirs[k])
            if along >= -params[k, 6] and along < params[k, 5]:
                a = wp.dot(d, us[k])
                b = wp.dot(d, ws[k])
                r = params[k, 0]
                inside = a * a + b * b <= r * r
                if params[k, 4] > 0.5:
                    inside = wp.abs(a) <= r and wp.abs(b) <= r
                if inside:
                    v[i] = dirs[k] * params[k, 1]


@wp.kernel
def place_layer(
    offset: int,
    chunk: int,
    base: int,
    first_id: int,
    points: wp.array(dtype=wp.vec3),
    keep: wp.array(dtype=wp.int32),
    dest: wp.array(dtype=wp.int32),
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
    """Appends the kept points of one layer (``dest``: the exclusive prefix sum of ``keep``) at slots
    base + dest_i: x = points_i + shift, v = vel, id = first_id + dest_i, p = 0."""
    i = wp.tid() + offset
    if keep[i] != 0:
        k = base + dest[i]
        x[k] = points[i] + shift
        v[k] = vel
        ids[k] = first_id + dest[i]
        rho[k] = rho0
        p[k] = 0.0


class Sources:
    """The emitters of a built model at run time: their layer templates on the device and how many layers each has
    emitted.

    Args:
        emitters: the scene's :class:`Emitter` s.
        spacing: s [m]; dim: 2 or 3; rest_density: ρ0 [kg/m^3] (the new particles' density until the next neighbour
            pass).
    """

    def __init__(self, emitters, spacing: float, dim: int, rest_density: float, device, grid_dims=(1, 1, 1)):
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
        largest = max((t.shape[0] for t in self._templates), default=0)
        self._keep = wp.zeros(max(largest, 1), dtype=wp.int32, device=device)
        self._dest = wp.zeros(max(largest, 1), dtype=wp.int32, device=device)
        self._grid = wp.HashGrid(*grid_dims, device=device) if self.emitters else None
        """The present water's positions, hashed before a layer is placed (the overlap test)."""
        frames = [_plane(em, dim) for em in self.emitters] or [(np.zeros(3),) * 3]
        def vec(rows):
            return wp.array(np.asarray(rows, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)
        self._centers = vec([em.center for em in self.emitters] or [(0.0, 0.0, 0.0)])
        self._dirs, self._us, self._ws = (vec([f[c] for f in frames]) for c in range(3))
        params = np.array([[em.radius, em.speed, em.start, np.inf if em.stop is None else em.stop,
                            float(em.shape == "square"), BUFFER * spacing, 0.5 * spacing] for em in self.emitters]
                          or [[0.0] * 7], dtype=np.float32)
        self._windows = params[: len(self.emitters), 2:4].copy()
        """Per emitter, [start, stop) in float32, as the inflow kernel compares them."""
        self._params = wp.array(params, dtype=wp.float32, device=device)
        self._held_host = np.zeros((max(len(self.emitters), 1), HELD_LAYERS, 2), dtype=np.int32)
        self._held = wp.array(self._held_host, dtype=wp.int32, device=device)
        """Per emitter, the id ranges [lo, hi) of its newest HELD_LAYERS layers (written when a layer is placed)."""
        self.max_speed = max((e.speed for e in self.emitters), default=0.0)
        """The largest emitter speed [m/s] (the adaptive step's CFL rule takes it into account)."""

    def due(self, t: float) -> int:
        """Particles that emitting every layer due by ``t`` [s] adds."""
        return sum((layers_due(e, self.spacing, t) - k) * tpl.shape[0]
                   for e, k, tpl in zip(self.emitters, self.layers, self._templates))

    def emit(self, state, t: float, launcher: Launcher) -> int:
        """Append every layer due by ``t`` [s] to ``state`` (its ``active`` count and ``next_id`` grow); returns the
        particles added."""
        added = 0
        for k, (em, tpl) in enumerate(zip(self.emitters, self._templates)):
            due = layers_due(em, self.spacing, t)
            while self.layers[k] < due:
                t_k = em.start + self.layers[k] * self.spacing / em.speed
                n = tpl.shape[0]
                if state.active + n > state.x.shape[0]:
                    raise RuntimeError(f"emitters: capacity {state.x.shape[0]} exceeded "
                                       f"(a bug: the capacity is the schedule's upper bound)")
                shift = wp.vec3(*(np.asarray(em.direction) * em.speed * max(t - t_k, 0.0)))
                vel = wp.vec3(*(np.asarray(em.direction) * em.speed))
                kept = self._free_points(state, tpl, shift, launcher)
                if kept:
                    launcher.launch(place_layer, n, [state.active, state.next_id, tpl, self._keep, self._dest, shift,
                                                     vel, self.rest_density, state.x, state.v, state.ids, state.rho,
                                                     state.p])
                    state.init_rows(state.active, kept)  # the fields a solver adds
                self._held_host[k, 1:] = self._held_host[k, :-1]
                self._held_host[k, 0] = (state.next_id, state.next_id + kept)
                state.active += kept
                state.next_id += kept
                self.layers[k] += 1
                added += kept
        if added:
            state.version += 1
            self.emitted += added
            self._held.assign(self._held_host)
        return added

    def hold(self, state, t: float, launcher: Launcher) -> None:
        """Give each running emitter's newest :data:`HELD_LAYERS` layers the emitter's velocity at time
        ``t`` [s] while they are in its inflow zone (:data:`BUFFER` s long), before the step: a
        prescribed-velocity inflow region, as inflow buffers in SPH (Federico et al., Eur. J. Mech.
        B 34, 2012). Without it the pressure at a jet's free rear pushed its newest layer back toward
        the nozzle (0.54 s within one layer period in a 2D jet), so the next layer overlapped it."""
        t32 = np.float32(t)
        # no launch once every emitter has stopped
        if state.active and bool(((self._windows[:, 0] <= t32) & (t32 < self._windows[:, 1])).any()):
            launcher.launch(hold_inflow, state.active, [float(t), state.x, state.ids, self._held, self._centers,
                                                        self._dirs, self._us, self._ws, self._params, state.v])

    def held_ranges(self) -> list:
        """The id ranges the inflow zones hold (a checkpoint saves them), as nested lists."""
        return self._held_host.tolist()

    def set_held_ranges(self, ranges) -> None:
        """Restore :meth:`held_ranges` (``None``: a checkpoint from before they existed: none held)."""
        if ranges is not None:
            arr = np.asarray(ranges, dtype=np.int32)
            if arr.shape != self._held_host.shape:
                raise InputError(f"checkpoint: its emitters' held layers have shape {arr.shape}, "
                                 f"the scene needs {self._held_host.shape}")
            self._held_host[:] = arr
            self._held.assign(self._held_host)

    def _free_points(self, state, tpl, shift, launcher: Launcher) -> int:
        """Flag the template's points (moved by ``shift``) that have no particle within OVERLAP s; returns how many."""
        n = tpl.shape[0]
        keep, dest = (self._keep[:n] if n < self._keep.shape[0] else self._keep,
                      self._dest[:n] if n < self._dest.shape[0] else self._dest)
        if state.active == 0:
            keep.fill_(1)
        else:
            x = state.x[: state.active] if state.active < state.x.shape[0] else state.x
            self._grid.build(x, OVERLAP * self.spacing)
            launcher.launch(layer_free, n, [self._grid.id, state.x, tpl, shift, OVERLAP * self.spacing, keep])
        wp.utils.array_scan(keep, dest, inclusive=False)
        last = np.concatenate([keep[n - 1:].numpy(), dest[n - 1:].numpy()])  # one small read per layer placed
        return int(last[0] + last[1])
