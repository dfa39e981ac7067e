"""The boundary interface: what a pressure solver asks of walls and obstacles.

A boundary model is a subclass of :class:`Boundary`. The solver never looks inside it: its
kernels take the model's data as one Warp struct (:attr:`Boundary.Data`) and call the
model's Warp functions for each fluid particle ``i`` at position ``xi``:

- ``density``: the boundary's part of ρ_i [kg/m^3], with the boundary at the step's end (the
  density prediction sees it where the step leaves it);
- ``density_gradients``: (∇_i ρ_b, the gradient the boundary's pressure term acts through)
  [kg/m^4]; PCISPH's per-particle diagonal uses both;
- ``pressure_accel``: the boundary's pressure acceleration [m/s^2], subtracted from the fluid's
  (given p_i [Pa] and 1/ρ_i² [m^6/kg^2]);
- ``friction``: the boundary's viscous acceleration [m/s^2], added to the fluid's;
- ``density_rate``: the boundary's part of Dρ_i/Dt [kg/m^3/s] for a fluid velocity ``vi`` [m/s]
  (Akinci: ρ0 Σ_b ψ_b (v_i − v_b)·∇W_ib, v_b = 0 for a static sample); DFSPH's divergence and
  density predictions (Bender & Koschier 2017, eq. 9) add it to the fluid's m Σ_j (v_i − v_j)·∇W_ij.

Their signatures (``nl`` is the step's :class:`~warp_pcisph.sph.neighbors.NeighborLists`,
``bd`` the model's struct)::

    density(i: int, xi: vec3, rho0: float, nl: NeighborLists, bd: Data) -> float
    density_gradients(i: int, xi: vec3, rho0: float, nl: NeighborLists, bd: Data) -> (vec3, vec3)
    pressure_accel(i: int, xi: vec3, p_i: float, inv_rho_i2: float, rho0: float, nl: NeighborLists, bd: Data) -> vec3
    friction(i: int, xi: vec3, vi: vec3, nu: float, alpha_ch: float, eps: float, nl: NeighborLists, bd: Data) -> vec3
    density_rate(i: int, xi: vec3, vi: vec3, rho0: float, nl: NeighborLists, bd: Data) -> float

The solvers build their kernels for a model class once (:func:`warp_pcisph.solvers.kernels.boundary_kernels`),
so a new model needs no edit of a solver kernel: it is one module with a subclass and one entry
in :data:`warp_pcisph.boundary.MODELS` (docs/architecture.md).

A model made of sampled particles (Akinci et al. 2012) hands its samples to the neighbour
search (:attr:`Boundary.sample_x`, :attr:`Boundary.sample_psi`): one hash-grid query per fluid
particle then finds fluid and boundary neighbours alike, and the list build adds
ρ0 Σ_b ψ_b W_ib to the density. A model without samples leaves them empty and adds its density
in :meth:`Boundary.add_density` after each build.

Besides the forces, a boundary owns the step tally's geometry (:attr:`Boundary.tally`) and the
moving bodies: :meth:`Boundary.predict` places them at the step's end before the pressure solve,
:meth:`Boundary.commit` moves them there after the integration, :meth:`Boundary.place` puts them
where they are at a given time (a start, a resume).
"""


import functools
from typing import ClassVar

import numpy as np
import warp as wp

from ..sph.neighbors import NeighborLists
from .moving import MovingTally, moving_tally
from .tally import StepTally, step_tally


class Boundary:
    """Base class of the boundary models (see the module doc for the Warp functions a model provides).

    Args:
        model: the built :class:`~warp_pcisph.sim.model.Model` (geometry, spacing, device).
        scene: the validated scene (its ``boundary`` config and motions).
        moving: the escape test of the model's moving bodies (:class:`~warp_pcisph.boundary.moving.MovingTally`);
            ``None``: none move.

    Attributes:
        data: the model's :attr:`Data` struct, passed to every solver kernel.
        tally: the step tally's escape and sink geometry (:class:`~warp_pcisph.boundary.tally.StepTally`).
        sample_x: sample positions hashed with the fluid [m] (empty without samples).
        sample_psi: each sample's volume ψ_b [m^dim] (empty without samples).
        sample_slots: initial boundary neighbour slots per fluid particle.
        moving_samples: ``(first, count)`` of the samples that move (copied into the search's points
            at every update), or ``None``.
        count: boundary particles (the run summary's count; 0 for a model without samples).
    """

    name: ClassVar[str] = ""
    """The registry key (``Scene.boundary.model``)."""
    Data: ClassVar[type]
    density: ClassVar[wp.Function]
    density_gradients: ClassVar[wp.Function]
    pressure_accel: ClassVar[wp.Function]
    friction: ClassVar[wp.Function]
    density_rate: ClassVar[wp.Function]
    supports_moving: ClassVar[bool] = False
    """Whether the model can move obstacles (a scene with motions is refused otherwise)."""
    has_samples: ClassVar[bool] = False
    """Whether the model hands samples to the neighbour search, whose list build then adds their density
    (False: :meth:`add_density` adds the model's ``density`` after each build)."""

    def __init__(self, model, scene, moving: "MovingTally | None" = None):
        self.model = model
        self.device = model.device
        self.sample_x = wp.zeros(0, dtype=wp.vec3, device=self.device)
        self.sample_psi = wp.zeros(0, dtype=wp.float32, device=self.device)
        self.sample_slots = 1
        self.moving_samples: tuple[int, int] | None = None
        self.count = 0
        self.time = 0.0
        self.tally: StepTally = step_tally(model, moving if moving is not None else moving_tally([], [], self.device),
                                           model.up)

    # -- geometry for exporters -----------------------------------------------------------
    def export_points(self) -> np.ndarray:
        """Static boundary particle centres for exporters [m], shape (m, 3) (none by default)."""
        return np.zeros((0, 3), dtype=np.float32)

    # -- per step ---------------------------------------------------------------------------
    def add_density(self, state, lists: NeighborLists, launcher) -> None:
        """Add the boundary's density to ``state.rho`` after a list build (models without samples)."""
        if not self.has_samples:
            launcher.launch(add_boundary_density(type(self)), state.particle_count,
                            [state.x, lists, self.model.rest_density, self.data, state.rho])

    @property
    def moving(self) -> bool:
        """Whether any obstacle moves."""
        return False

    def place(self, t: float) -> None:
        """Put the moving bodies where they are at time ``t`` [s], at rest (nothing by default)."""
        self.time = float(t)

    def predict(self, t_end: float, dt: float) -> None:
        """Place the moving bodies at the step's end ``t_end`` [s] for a step of ``dt`` [s] (nothing by default)."""

    def commit(self) -> None:
        """After the integration: the moving bodies move to where :meth:`predict` put them (nothing by default)."""

    def after_integrate(self, state, launcher, dt: float) -> None:
        """Right after the solver's integration of a step of ``dt`` [s], before its tally is read: a model's
        position correction (nothing by default; the implicit model puts centres found beyond a surface back on it)."""

    def projections(self) -> int:
        """How many particle centres :meth:`after_integrate` put back on a surface since the start (0 by default)."""
        return 0


@functools.cache
def add_boundary_density(cls: type[Boundary]) -> wp.Kernel:
    """The kernel ρ_i += ``cls.density`` at x_i, for a model without samples in the neighbour search."""
    density = cls.density

    @wp.kernel(module="unique")
    def add_density(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), nl: NeighborLists, rho0: float, bd: cls.Data,
                    # outputs
                    rho: wp.array(dtype=wp.float32)):
        i = wp.tid() + offset
        rho[i] = rho[i] + density(i, x[i], rho0, nl, bd)

    return add_density
