"""Boundary models: how walls and obstacles act on the fluid, behind one interface.

:data:`MODELS` maps a model name (``Scene.boundary.model``) to its class; :func:`build` makes the
scene's. A model subclasses :class:`~warp_pcisph.boundary.base.Boundary` (its data struct and
Warp functions for density, pressure and friction) in a module of its own and adds one entry
here; the solvers' kernels are made for it without an edit (docs/architecture.md).
"""

from ..errors import InputError
from .akinci import AkinciBoundary
from .base import Boundary
from .implicit import ImplicitBoundary

MODELS: dict[str, type[Boundary]] = {"particles": AkinciBoundary, "implicit": ImplicitBoundary}
"""Model name -> boundary class."""


def build(model, scene) -> Boundary:
    """The boundary of a built :class:`~warp_pcisph.sim.model.Model` for its validated ``scene``
    (``scene.boundary.model``).

    Raises :class:`~warp_pcisph.errors.InputError` for a scene with moving obstacles and a model that cannot move them.
    """
    cls = MODELS[scene.boundary.model]
    if getattr(scene, "motions", {}) and not cls.supports_moving:
        raise InputError(f"boundary.model: {scene.boundary.model!r} cannot move obstacles, "
                         f"and the scene moves {sorted(scene.motions)}")
    return cls(model, scene)


__all__ = ["MODELS", "AkinciBoundary", "Boundary", "ImplicitBoundary", "build"]
