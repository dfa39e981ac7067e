"""The step tally: what every step counts per particle (speed, height, escape, non-finite values, sinks).

One :class:`StepTally` struct holds everything the test needs: the box through the tank's
boundary layer, the cores of the static obstacle boxes, the closed meshes
(:class:`~warp_pcisph.boundary.escape.MeshTally`), the moving bodies in their own frame
(:class:`~warp_pcisph.boundary.moving.MovingTally`) and the sink boxes. The integration kernel
calls :func:`tally_particle` for each particle it moves; reductions go to the columns below,
one row per chunk (:mod:`warp_pcisph.sph.launcher`).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .escape import MeshTally, mesh_escaped
from .moving import MovingTally, moving_escaped

# columns of the step tally
TALLY_VMAX = 0  # largest speed after integration [m/s]
TALLY_ESCAPED = 1  # particles outside the tank's boundary layer or inside an obstacle core (boxes and meshes)
TALLY_NONFINITE = 2  # particles with a NaN/inf position or velocity
TALLY_TOP = 3  # largest height x . up of a fluid particle [m]
TALLY_NEG_BOTTOM = 4  # minus the smallest height [m]
TALLY_REMOVED = 5  # particles whose centre is inside a sink (removed after the step)
TALLY_COLUMNS = 6


@wp.struct
class StepTally:
    """The escape test and the sinks.

    ``lo``/``hi``: the box through the tank's boundary layer [m]; ``up``: the unit vector
    against gravity (heights are x · up); ``obst_lo``/``obst_hi``: per static obstacle box, the
    box through its layer [m]; ``meshes``: the closed static meshes; ``moving``: the moving
    bodies; ``sink_lo``/``sink_hi``: per sink, its box [m].
    """

    lo: wp.vec3
    hi: wp.vec3
    up: wp.vec3
    obst_lo: wp.array(dtype=wp.vec3)
    obst_hi: wp.array(dtype=wp.vec3)
    meshes: MeshTally
    moving: MovingTally
    sink_lo: wp.array(dtype=wp.vec3)
    sink_hi: wp.array(dtype=wp.vec3)


def step_tally(model, moving: MovingTally, up) -> StepTally:
    """The :class:`StepTally` of a built model, with the moving bodies' tally ``moving`` and the unit vector ``up``."""
    t = StepTally()
    t.lo = wp.vec3(*model.escape_lo)
    t.hi = wp.vec3(*model.escape_hi)
    t.up = wp.vec3(*np.asarray(up, dtype=np.float64))
    t.obst_lo, t.obst_hi = model.obstacle_core_lo, model.obstacle_core_hi
    t.meshes = model.mesh_tally
    t.moving = moving
    t.sink_lo, t.sink_hi = model.sink_lo, model.sink_hi
    return t


@wp.func
def in_sink(xi: wp.vec3, sink_lo: wp.array(dtype=wp.vec3), sink_hi: wp.array(dtype=wp.vec3)):
    """Whether ``xi`` is strictly inside one of the sink boxes."""
    inside = int(0)
    for k in range(sink_lo.shape[0]):
        a = sink_lo[k]
        b = sink_hi[k]
        if xi[0] > a[0] and xi[1] > a[1] and xi[2] > a[2] and xi[0] < b[0] and xi[1] < b[1] and xi[2] < b[2]:
            inside = 1
    return inside != 0


@wp.func
def escaped(xi: wp.vec3, t: StepTally):
    """Whether ``xi`` has left the water's side of the walls.

    Outside ``[lo, hi]`` (the box through the tank's boundary layer), inside the core of a
    static obstacle box, deeper than the layer inside an obstacle mesh or outside the container
    mesh (:func:`~warp_pcisph.boundary.escape.mesh_escaped`), or inside a moving obstacle where it
    is at the tallied time (:func:`~warp_pcisph.boundary.moving.moving_escaped`).
    """
    lo = t.lo
    hi = t.hi
    out = xi[0] < lo[0] or xi[1] < lo[1] or xi[2] < lo[2] or xi[0] > hi[0] or xi[1] > hi[1] or xi[2] > hi[2]
    for k in range(t.obst_lo.shape[0]):
        a = t.obst_lo[k]
        b = t.obst_hi[k]
        if xi[0] > a[0] and xi[1] > a[1] and xi[2] > a[2] and xi[0] < b[0] and xi[1] < b[1] and xi[2] < b[2]:
            out = True
    if not out and t.meshes.ids.shape[0] > 0:
        out = mesh_escaped(xi, t.meshes)
    if not out and (t.moving.box_lo.shape[0] > 0 or t.moving.mesh_xf.shape[0] > 0):
        out = moving_escaped(xi, t.moving)
    return out


@wp.func
def tally_particle(i: int, chunk: int, xi: wp.vec3, vi: wp.vec3, t: StepTally, keep: wp.array(dtype=wp.int32),
                   partial: wp.array2d(dtype=wp.float32)):
    """Adds one particle to the step tally: speed, height along ``up``, escape (:func:`escaped`), non-finite values.

    With sinks, ``keep[i]`` is set to 0 for a particle inside one (it is counted as removed
    and nothing else) and to 1 otherwise.
    """
    if t.sink_lo.shape[0] > 0:
        if in_sink(xi, t.sink_lo, t.sink_hi):
            keep[i] = 0
            wp.atomic_add(partial, chunk, TALLY_REMOVED, 1.0)
            return
        keep[i] = 1
    s = wp.length(vi)
    if wp.isfinite(s) and wp.isfinite(xi[0]) and wp.isfinite(xi[1]) and wp.isfinite(xi[2]):
        wp.atomic_max(partial, chunk, TALLY_VMAX, s)
        height = wp.dot(xi, t.up)
        wp.atomic_max(partial, chunk, TALLY_TOP, height)
        wp.atomic_max(partial, chunk, TALLY_NEG_BOTTOM, -height)
        if escaped(xi, t):
            wp.atomic_add(partial, chunk, TALLY_ESCAPED, 1.0)
    else:
        wp.atomic_add(partial, chunk, TALLY_NONFINITE, 1.0)


@wp.kernel
def tally_state(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), t: StepTally,
                # outputs
                keep: wp.array(dtype=wp.int32), partial: wp.array2d(dtype=wp.float32)):
    """The step tally of positions ``x`` and velocities ``v`` without moving anything (the initial state)."""
    i = wp.tid() + offset
    tally_particle(i, chunk, x[i], v[i], t, keep, partial)


def tally_init(partial: wp.array) -> wp.array:
    """The start values of the reduction array ``partial`` (one row per chunk): zeros, and -inf-like for the two height
    columns."""
    init = np.zeros(partial.shape, dtype=np.float32)
    init[:, TALLY_TOP] = init[:, TALLY_NEG_BOTTOM] = -np.finfo(np.float32).max
    return wp.array(init, dtype=wp.float32, device=partial.device)


def read_tally(partial: wp.array) -> tuple[float, float, int, int, int]:
    """(max speed [m/s], fluid height [m], escaped, non-finite, in a sink) of a finished tally: one host read."""
    t = partial.numpy()
    height = max(0.0, float(t[:, TALLY_TOP].max()) + float(t[:, TALLY_NEG_BOTTOM].max()))
    return (float(t[:, TALLY_VMAX].max()), height, int(round(t[:, TALLY_ESCAPED].sum())),
            int(round(t[:, TALLY_NONFINITE].sum())), int(round(t[:, TALLY_REMOVED].sum())))
