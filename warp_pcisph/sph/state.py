"""The per-particle state: its fields declared once, and the moves every field follows.

A :class:`State` holds one device array per :class:`Field`, each of ``capacity`` rows; the
first ``active`` rows are the particles present. The core fields (:data:`CORE_FIELDS`: x, v,
ids, ρ, p) are always there; a solver declares the fields it keeps from one step to the next
(a warm-started pressure, a stiffness) in its ``state_fields`` and the state gets them too.
Everything that moves particles between rows goes through the field list, so a new field
needs no edit anywhere else:

- :meth:`State.gather` (reordering by grid cell) and :meth:`State.compact` (dropping the
  particles a sink took) move every ``permuted`` field (the core ones in one fused pass, the
  others one launch each);
- emitters write the core fields of a new particle and :meth:`State.init_rows` sets the
  other fields to their ``initial`` value;
- checkpoints save and restore every ``checkpoint`` field (``state/<name>``).

Kernels follow :mod:`warp_pcisph.sph.launcher`'s convention (``offset``, ``chunk`` first).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

DTYPES = {"vec3": wp.vec3, "float32": wp.float32, "int32": wp.int32}
"""The element types a field may have, by name."""


@dataclass(frozen=True)
class Field:
    """One per-particle array of the state.

    Attributes:
        name: attribute name on :class:`State` (``state.<name>``) and checkpoint key (``state/<name>``).
        dtype: ``"vec3"``, ``"float32"`` or ``"int32"``.
        doc: what it holds, with its unit.
        permuted: it belongs to the particle and moves with it when rows are reordered or compacted
            (False: it is recomputed from the positions after every move, as the density is).
        checkpoint: a checkpoint saves and restores it.
        initial: the value of a new particle (emitted) and of a fresh state.
    """

    name: str
    dtype: str
    doc: str
    permuted: bool = True
    checkpoint: bool = True
    initial: float = 0.0


CORE_FIELDS = (
    Field("x", "vec3", "positions [m]"),
    Field("v", "vec3", "velocities [m/s]"),
    Field("ids", "int32", "stable particle id of each row (ids are never reused)"),
    Field("rho", "float32", "density at x [kg/m^3], valid once computed for the current positions", permuted=False),
    Field("p", "float32", "pressure of the last pressure solve [Pa]"),
)
"""The fields every state has."""


@wp.kernel
def gather_by_cell(offset: int, chunk: int, grid: wp.uint64, src: wp.array(dtype=Any),
                   # outputs
                   dst: wp.array(dtype=Any)):
    """dst[i] = src[the grid's i-th point in cell order]."""
    i = wp.tid() + offset
    dst[i] = src[wp.hash_grid_point_id(grid, i)]


@wp.kernel
def scatter_kept(offset: int, chunk: int, keep: wp.array(dtype=wp.int32), dest: wp.array(dtype=wp.int32),
                 src: wp.array(dtype=Any),
                 # outputs
                 dst: wp.array(dtype=Any)):
    """dst[dest[i]] = src[i] for each kept row (``keep[i]`` = 1; ``dest`` the exclusive prefix sum of ``keep``)."""
    i = wp.tid() + offset
    if keep[i] != 0:
        dst[dest[i]] = src[i]


@wp.kernel
def gather_core_by_cell(offset: int, chunk: int, grid: wp.uint64, x: wp.array(dtype=wp.vec3),
                        v: wp.array(dtype=wp.vec3), ids: wp.array(dtype=wp.int32), p: wp.array(dtype=wp.float32),
                        # outputs
                        x_out: wp.array(dtype=wp.vec3), v_out: wp.array(dtype=wp.vec3),
                        ids_out: wp.array(dtype=wp.int32), p_out: wp.array(dtype=wp.float32)):
    """:func:`gather_by_cell` of the four permuted core fields in one pass (the step's reorder)."""
    i = wp.tid() + offset
    src = wp.hash_grid_point_id(grid, i)
    x_out[i] = x[src]
    v_out[i] = v[src]
    ids_out[i] = ids[src]
    p_out[i] = p[src]


@wp.kernel
def scatter_core_kept(offset: int, chunk: int, keep: wp.array(dtype=wp.int32), dest: wp.array(dtype=wp.int32),
                      x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), ids: wp.array(dtype=wp.int32),
                      p: wp.array(dtype=wp.float32),
                      # outputs
                      x_out: wp.array(dtype=wp.vec3), v_out: wp.array(dtype=wp.vec3), ids_out: wp.array(dtype=wp.int32),
                      p_out: wp.array(dtype=wp.float32)):
    """:func:`scatter_kept` of the four permuted core fields in one pass."""
    i = wp.tid() + offset
    if keep[i] != 0:
        k = dest[i]
        x_out[k] = x[i]
        v_out[k] = v[i]
        ids_out[k] = ids[i]
        p_out[k] = p[i]


FUSED = ("x", "v", "ids", "p")
"""The permuted core fields, moved by one fused kernel (:func:`gather_core_by_cell`, :func:`scatter_core_kept`);
every other permuted field by the generic one."""

for _t in DTYPES.values():
    wp.overload(gather_by_cell, {"src": wp.array(dtype=_t), "dst": wp.array(dtype=_t)})
    wp.overload(scatter_kept, {"src": wp.array(dtype=_t), "dst": wp.array(dtype=_t)})


def head(a: wp.array, n: int) -> wp.array:
    """The first ``n`` rows of ``a``: ``a`` itself when that is all of it (no view is made)."""
    return a if n == a.shape[0] else a[:n]


class State:
    """Per-particle arrays that change every step, in storage order (sorted by grid cell).

    Arrays have ``capacity`` rows; the first ``active`` are the particles present (every
    per-particle launch runs over them), the rest is room for emitters. Each field of
    :attr:`fields` is an attribute: ``state.x`` [m], ``state.v`` [m/s], ``state.ids``,
    ``state.rho`` [kg/m^3], ``state.p`` [Pa], and those a solver declares.

    Args:
        arrays: name -> device array, one per field, each of ``capacity`` rows.
        fields: the :class:`Field` s, core fields first.
        active: particles present (rows 0..active-1); None: all rows.
        next_id: the id the next emitted particle gets; None: ``active``.

    Attributes:
        version: bumped whenever ``x`` changes, so derived data know when they are stale.
    """

    def __init__(self, arrays: dict[str, wp.array], fields=CORE_FIELDS, active: int | None = None,
                 next_id: int | None = None):
        self.fields: tuple[Field, ...] = tuple(fields)
        for f in self.fields:
            setattr(self, f.name, arrays[f.name])
        self.version = 0
        self.active = int(self.x.shape[0] if active is None else active)
        self.next_id = int(self.active if next_id is None else next_id)
        self._spare: dict[str, wp.array] = {}
        self._dest: wp.array | None = None

    @classmethod
    def allocate(cls, capacity: int, fields, device, x: np.ndarray, rest_density: float, active: int) -> "State":
        """A state at rest at ``x`` (its first ``active`` rows), ids 0..capacity-1, ρ = ``rest_density``, other fields
        at their ``initial``."""
        arrays = {}
        pos = np.zeros((capacity, 3), dtype=np.float32)
        pos[:active] = x
        for f in fields:
            if f.name == "x":
                arrays[f.name] = wp.array(pos, dtype=wp.vec3, device=device)
            elif f.name == "ids":
                arrays[f.name] = wp.array(np.arange(capacity, dtype=np.int32), dtype=wp.int32, device=device)
            elif f.name == "rho":
                arrays[f.name] = wp.full(capacity, rest_density, dtype=wp.float32, device=device)
            elif f.initial != 0.0:
                arrays[f.name] = wp.full(capacity, _value(f), dtype=DTYPES[f.dtype], device=device)
            else:
                arrays[f.name] = wp.zeros(capacity, dtype=DTYPES[f.dtype], device=device)
        return cls(arrays, fields, active=active, next_id=active)

    @property
    def particle_count(self) -> int:
        """Particles present (the launches' count)."""
        return self.active

    @property
    def capacity(self) -> int:
        """Rows of every array."""
        return int(self.x.shape[0])

    def array(self, name: str) -> wp.array:
        """The array of field ``name``."""
        return getattr(self, name)

    def _spare_of(self, f: Field) -> wp.array:
        a = self._spare.get(f.name)
        if a is None:
            a = self._spare[f.name] = wp.zeros_like(self.array(f.name))
        return a

    def _swap(self, f: Field) -> None:
        spare = self._spare[f.name]
        self._spare[f.name] = self.array(f.name)
        setattr(self, f.name, spare)

    def _moved(self) -> tuple[list[Field], list[Field]]:
        """(the fused core fields, the other permuted fields)."""
        by_name = {f.name: f for f in self.fields}
        return [by_name[name] for name in FUSED], [f for f in self.fields if f.permuted and f.name not in FUSED]

    def gather(self, grid: wp.HashGrid, launcher) -> None:
        """Reorder the present rows into ``grid``'s cell order (every permuted field)."""
        n = self.particle_count
        core, rest = self._moved()
        launcher.launch(gather_core_by_cell, n,
                        [grid.id] + [self.array(f.name) for f in core] + [self._spare_of(f) for f in core])
        for f in rest:
            launcher.launch(gather_by_cell, n, [wp.uint64(grid.id), self.array(f.name), self._spare_of(f)])
        for f in core + rest:
            self._swap(f)
        self.version += 1

    def compact(self, keep: wp.array, removed: int, launcher, views) -> None:
        """Drop the ``removed`` rows flagged 0 in ``keep`` and close the gaps, keeping the others' order.

        ``views(a, n)`` gives the first ``n`` rows of ``a`` (a cache of views, so no new view per step).
        """
        n = self.particle_count
        if self._dest is None:
            self._dest = wp.zeros(self.capacity, dtype=wp.int32, device=self.x.device)
        wp.utils.array_scan(views(keep, n), views(self._dest, n), inclusive=False)
        core, rest = self._moved()
        launcher.launch(scatter_core_kept, n, [keep, self._dest] + [self.array(f.name) for f in core]
                        + [self._spare_of(f) for f in core])
        for f in rest:
            launcher.launch(scatter_kept, n, [keep, self._dest, self.array(f.name), self._spare_of(f)])
        for f in core + rest:
            self._swap(f)
        self.active = n - removed
        self.version += 1

    def init_rows(self, first: int, count: int) -> None:
        """Give rows ``first .. first + count - 1`` every non-core field's ``initial`` value (new particles)."""
        core = {f.name for f in CORE_FIELDS}
        for f in self.fields:
            if f.name not in core and count > 0:
                self.array(f.name)[first : first + count].fill_(_value(f))

    def checkpoint_arrays(self) -> dict[str, wp.array]:
        """``state/<name>`` -> array for every field a checkpoint keeps."""
        return {f"state/{f.name}": self.array(f.name) for f in self.fields if f.checkpoint}


def _value(f: Field):
    if f.dtype == "vec3":
        return wp.vec3(f.initial, f.initial, f.initial)
    return int(f.initial) if f.dtype == "int32" else float(f.initial)
