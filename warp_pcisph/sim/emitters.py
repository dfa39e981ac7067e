"""Emitters on the host: the specification (:class:`Emitter`), its checks, the layer lattice and the time
schedule that fixes how many particles a run can hold (:func:`emitted_total`).

The schedule and what a layer holds are described in :mod:`warp_pcisph.sim.sources`, which places the
layers on the device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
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
    _, u, w = plane_axes(em, dim)
    if dim == 2:
        return a[:, None] * u[None, :]
    ga, gb = (g.ravel() for g in np.meshgrid(a, a, indexing="ij"))
    if em.shape == "circle":
        inside = ga * ga + gb * gb <= (em.radius * (1.0 + 1e-9)) ** 2
        ga, gb = ga[inside], gb[inside]
    return ga[:, None] * u[None, :] + gb[:, None] * w[None, :]


def plane_axes(em: Emitter, dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
