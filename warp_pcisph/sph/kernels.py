"""Cubic spline smoothing kernel (Monaghan 1992) in 3D and 2D.

Convention: ``h`` is the **support radius** (W = 0 for r >= h), as in SPlisHSPlasH;
with particle spacing s the project uses h = 2 s (= 4 particle radii).
With q = r / h::

    W(q) = k (6 q^3 - 6 q^2 + 1)      0   <= q <= 1/2
    W(q) = k  2 (1 - q)^3             1/2 <  q <= 1
    k    = 8 / (pi h^3)   (3D)        k = 40 / (7 pi h^2)   (2D)

References: J. J. Monaghan, "Smoothed particle hydrodynamics", Annu. Rev. Astron.
Astrophys. 30 (1992); the h = support-radius normalisation follows D. Koschier et al.,
"Smoothed Particle Hydrodynamics Techniques for the Physics Based Simulation of Fluids
and Solids", Eurographics tutorial (2019).

One code path for 2D and 3D: the solver kernels call the Warp functions :func:`cubic_w_n` and
:func:`cubic_grad_factor_n` with the normalisation constants of the run's dimension
(:func:`kernel_norms`, computed once on the host in float32 exactly as :func:`cubic_w` computes
the 3D one, so 3D results are bit-identical to it; the surface reconstruction uses
:func:`cubic_w`). A 2D run keeps its particles in the z = 0 plane of the same ``wp.vec3`` arrays.
The numpy twins (``cubic_w_np``, ``cubic_grad_w_np``) serve host-side set-up (the PCISPH scaling
factor, boundary volumes) and tests.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

PI = math.pi


@wp.func
def cubic_shape(q: float) -> float:
    """The unnormalised spline: 6 q^3 - 6 q^2 + 1 (q <= 1/2), 2 (1 - q)^3 (q <= 1), else 0."""
    w = float(0.0)
    if q <= 0.5:
        q2 = q * q
        w = 6.0 * q2 * q - 6.0 * q2 + 1.0
    elif q <= 1.0:
        a = 1.0 - q
        w = 2.0 * a * a * a
    return w


@wp.func
def cubic_w_n(r: float, h: float, norm: float) -> float:
    """Cubic spline W(r) with the normalisation ``norm`` (:func:`kernel_norms`) [1/m^dim]."""
    return norm * cubic_shape(r / h)


@wp.func
def cubic_grad_factor_n(r: float, h: float, gnorm: float) -> float:
    """The scalar g with grad W = (x_i - x_j) g, for the gradient normalisation ``gnorm`` [1/m^(dim+2)]."""
    q = r / h
    g = float(0.0)
    if r > 1.0e-9 * h and q <= 1.0:
        if q <= 0.5:
            g = gnorm * q * (3.0 * q - 2.0) / (r * h)
        else:
            a = 1.0 - q
            g = -gnorm * a * a / (r * h)
    return g


def kernel_norms(dim: int, h: float) -> tuple[float, float]:
    """(W normalisation, gradient normalisation) of the cubic spline for support radius ``h`` [m].

    3D: 8/(π h³) and 48/(π h³); 2D: 40/(7π h²) and 240/(7π h²). Evaluated in float32 in the
    order the Warp functions evaluate them.
    """
    f = np.float32
    h32 = f(h)
    pi = f(3.14159265358979)
    if dim == 3:
        cube = pi * h32 * h32 * h32
        return float(f(8.0) / cube), float(f(48.0) / cube)
    if dim == 2:
        sq = f(7.0) * pi * h32 * h32
        return float(f(40.0) / sq), float(f(240.0) / sq)
    raise ValueError(f"dim: expected 2 or 3, got {dim!r}")


@wp.func
def cubic_w(r: float, h: float) -> float:
    """3D cubic spline W(r) [1/m^3] for distance r [m] and support radius h [m]."""
    return 8.0 / (3.14159265358979 * h * h * h) * cubic_shape(r / h)


def _norm(dim: int, h: float) -> tuple[float, float]:
    if dim == 3:
        return 8.0 / (PI * h**3), 48.0 / (PI * h**3)
    if dim == 2:
        return 40.0 / (7.0 * PI * h**2), 240.0 / (7.0 * PI * h**2)
    raise ValueError(f"dim: expected 2 or 3, got {dim!r}")


def cubic_w_np(r: np.ndarray, h: float, dim: int = 3) -> np.ndarray:
    """numpy twin of :func:`cubic_w` / :func:`cubic_w_2d` (float64)."""
    k, _ = _norm(dim, h)
    q = np.asarray(r, dtype=np.float64) / h
    inner = k * (6.0 * q**3 - 6.0 * q**2 + 1.0)
    outer = k * 2.0 * np.clip(1.0 - q, 0.0, None) ** 3
    return np.where(q <= 0.5, inner, outer)


def cubic_grad_w_np(d: np.ndarray, h: float, dim: int | None = None) -> np.ndarray:
    """numpy twin of :func:`cubic_grad_w`: gradients for offsets ``d`` of shape (..., dim)."""
    d = np.asarray(d, dtype=np.float64)
    dim = d.shape[-1] if dim is None else dim
    _, gnorm = _norm(dim, h)
    r = np.linalg.norm(d, axis=-1)
    q = r / h
    gq = np.where(q <= 0.5, gnorm * q * (3.0 * q - 2.0), -gnorm * np.clip(1.0 - q, 0.0, None) ** 2)
    gq = np.where((r > 1e-9 * h) & (q <= 1.0), gq, 0.0)
    scale = np.divide(gq, r * h, out=np.zeros_like(r), where=r > 0)
    return d * scale[..., None]
