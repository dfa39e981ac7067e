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
(the integration kernel flags it; :meth:`~warp_pcisph.sph.state.State.compact` moves the
survivors together). Ids are never reused: a new particle takes the next id.

The emitters' specification, schedule and checks (host side) are in :mod:`warp_pcisph.sim.emitters`;
this module places their particles on the device.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..sph.launcher import Launcher
from ..errors import InputError
from .emitters import layer_offsets, layers_due, plane_axes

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
        frames = [plane_axes(em, dim) for em in self.emitters] or [(np.zeros(3),) * 3]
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
