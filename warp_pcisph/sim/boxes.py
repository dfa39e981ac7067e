"""Checks of the scene's boxes where they enter: a valid box, one inside another, two that overlap."""

from __future__ import annotations

from ..errors import InputError
from ..util import inputs
from ..util.frame import Box


def check_box(name: str, b: Box, dim: int = 3) -> None:
    """Raise :class:`InputError` naming ``name`` unless ``b`` is a :class:`Box` with finite corners and hi > lo."""
    if not isinstance(b, Box):
        raise InputError(f"{name}: expected a Box (use the scene's set_/add_ methods), got {b!r}")
    inputs.point(f"{name}.lo", b.lo, dim)
    inputs.point(f"{name}.hi", b.hi, dim)
    if len(b.lo) != 3 or len(b.hi) != 3:
        raise InputError(f"{name}: expected a Box of 3-component corners (use the scene's set_/add_ methods), "
                         f"got {box_text(b)}")
    for d in range(dim):
        if not b.hi[d] > b.lo[d]:
            raise InputError(f"{name}: hi must exceed lo on every axis, got {box_text(b)}")


def box_inside(inner: Box, outer: Box, eps: float, dim: int = 3) -> bool:
    """Whether ``inner`` lies inside ``outer`` within ``eps`` [m] on the first ``dim`` axes."""
    return all(inner.lo[d] >= outer.lo[d] - eps and inner.hi[d] <= outer.hi[d] + eps for d in range(dim))


def boxes_overlap(a: Box, b: Box, eps: float, dim: int = 3) -> bool:
    """Whether ``a`` and ``b`` overlap by more than ``eps`` [m] on each of the first ``dim`` axes."""
    return all(min(a.hi[d], b.hi[d]) - max(a.lo[d], b.lo[d]) > eps for d in range(dim))


def box_text(b: Box) -> str:
    """``[(lo), (hi)]`` for messages."""
    def f(v):
        return "(" + ", ".join(f"{x:g}" for x in v) + ")"

    return f"[{f(b.lo)}, {f(b.hi)}]"
