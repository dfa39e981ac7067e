"""Exact kernel integrals over boxes, for the implicit boundary: the orthant tables and the wall constants.

For the cubic spline w(y) = W(|y|) of support h, the integral of any function of y over an
axis-aligned box [A, B] (coordinates relative to the fluid particle, so that the box is
``lo − x`` to ``hi − x``) is an inclusion–exclusion over the box's corners of the integral
over an orthant O(a) = {y : y_k > a_k for every axis k}::

    ∫_[A,B] f = Σ_corners c  (−1)^(number of c_k = B_k) F(c),    F(a) = ∫_O(a) f(y) dy.

F needs a table only on [−h, h]^dim: beyond h along an axis the orthant misses the support
(F = 0), below −h it holds all of it along that axis (F(a) = F(a with a_k = −h)). So one table
per integrand, independent of the geometry, gives exact integrals (up to the table's
interpolation) over boxes of any size, edges, corners and thin plates included; a rotated or
moving box is the same integral in its own frame. The tables (:func:`orthant_tables`):

- ``G`` = (F[w], ∂F[w]/∂a_1, ∂F[w]/∂a_2, ∂F[w]/∂a_3): the density integral Λ and its gradient,
  ∂/∂x of F(c − x) being −∂F/∂a;
- ``T`` = F[y_k ∇w(y)] for the gravity axis k: the first moment that the hydrostatic wall
  pressure integrates (:mod:`warp_pcisph.boundary.implicit`);
- ``V`` = F[|y| w'(|y|) / (|y|² + ε)]: the wall viscosity's integral (Morris et al. 1997 with
  the wall as the neighbour), ε = 0.01 h².

They are built once per (h, dimension, gravity axis) by reverse cumulative sums of the
integrand on a fine grid of cell-centred samples (the midpoint rule on cells of h/64 in 3D,
h/256 in 2D: errors of order 1e-4 of the integral), then kept every few nodes.

The wall constants follow from a particle of a full lattice beside a flat wall
(:func:`wall_constants`): the surface offset that gives that particle the lattice's density,
and the gains that balance uniform and hydrostatic pressure on it (Koschier & Bender 2017
calibrate nothing; these constants make the implicit wall agree with the lattice SPH sums
that the fluid side of the same particle uses).
"""

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..sph.kernels import cubic_grad_w_np, cubic_w_np

FINE = {3: 128, 2: 512}
"""Fine cells per axis over [−h, h] for the cumulative sums."""
NODES = {3: 65, 2: 129}
"""Table nodes per axis over [−h, h] (3D: a node every h/32 = s/16, 8.8 MB for the two tables; 2D: every h/64;
with h/16 in 3D the gradient's interpolation error reached 0.69 % of its largest value)."""
MOMENT_NODES = {3: 33, 2: 129}
"""Nodes per axis of the moment tables ``T`` and ``V`` (read once a step, not in the pressure iteration; 0.6 MB in
3D)."""


def _reverse_cumsum(f: np.ndarray, axes) -> np.ndarray:
    """Σ over index ≥ i along each of ``axes``, with a zero appended (the sums at the cells' lower faces)."""
    for ax in axes:
        f = np.flip(np.cumsum(np.flip(f, axis=ax), axis=ax), axis=ax)
        pad = [(0, 0)] * f.ndim
        pad[ax] = (0, 1)
        f = np.pad(f, pad)
    return f


def orthant_tables(h: float, dim: int, gravity_axis: int = 1) -> dict[str, np.ndarray]:
    """The orthant tables for support ``h`` [m] in ``dim`` dimensions (module doc), float32.

    Returns ``{"G": (n,)*dim + (4,), "T": (m,)*dim + (3,), "V": (m,)*dim}`` on the nodes
    ``linspace(−h, h, n)`` per axis (:data:`NODES`; m: :data:`MOMENT_NODES`; 2D: the z components are 0).
    ``G[..., 0]`` is dimensionless,
    ``G[..., 1:]`` [1/m], ``T`` [1] (y [m] times ∇w [1/m^(dim+1)] over m^dim), ``V`` [1/m^2]. Built once
    per dimension for a unit support and scaled: F[w](a) does not change with h at a/h, ∇ scales as 1/h,
    T not at all and V (with ε = 0.01 h²) as 1/h².
    """
    unit = _unit_tables(dim, gravity_axis)
    g = unit["G"].copy()
    g[..., 1:] /= h
    return {"G": g, "T": unit["T"], "V": (unit["V"] / (h * h)).astype(np.float32)}


@functools.cache
def _unit_tables(dim: int, gravity_axis: int) -> dict[str, np.ndarray]:
    h = 1.0
    nf, n = FINE[dim], NODES[dim]
    step = (nf // (n - 1))
    dy = 2.0 * h / nf
    centres = -h + (np.arange(nf) + 0.5) * dy
    faces = -h + np.arange(nf + 1) * dy
    grids = np.meshgrid(*([centres] * dim), indexing="ij")
    y = np.stack(grids, axis=-1)
    r = np.linalg.norm(y, axis=-1)
    w = cubic_w_np(r, h, dim)
    vol = dy**dim
    keep = (slice(None, None, step),) * dim
    g = _reverse_cumsum(w * vol, range(dim))[keep]
    # ∂F/∂a_1 = −∫ over the other axes of w(a_1, ...) at the face a_1
    yf = np.stack(np.meshgrid(faces, *([centres] * (dim - 1)), indexing="ij"), axis=-1)
    d1 = -_reverse_cumsum(cubic_w_np(np.linalg.norm(yf, axis=-1), h, dim) * dy ** (dim - 1), range(1, dim))
    d1 = d1[keep]
    grads = [d1, np.swapaxes(d1, 0, 1)] + ([np.swapaxes(d1, 0, 2)] if dim == 3 else [])  # F is symmetric in a
    gw = cubic_grad_w_np(y, h, dim)
    moment = y[..., gravity_axis:gravity_axis + 1] * gw
    keep_m = (slice(None, None, nf // (MOMENT_NODES[dim] - 1)),) * dim
    t = np.stack([_reverse_cumsum(moment[..., k] * vol, range(dim))[keep_m] for k in range(dim)], axis=-1)
    eps = 0.01 * h * h
    radial = np.einsum("...k,...k->...", y, gw)  # |y| w'(|y|) = y · ∇w
    v = _reverse_cumsum(radial / (r * r + eps) * vol, range(dim))[keep_m]
    out_g = np.zeros((n,) * dim + (4,), np.float32)
    out_g[..., 0] = g
    for k, gk in enumerate(grads):
        out_g[..., 1 + k] = gk
    out_t = np.zeros((MOMENT_NODES[dim],) * dim + (3,), np.float32)
    out_t[..., :dim] = t
    return {"G": out_g, "T": out_t, "V": v.astype(np.float32)}


def table_value(tab: np.ndarray, a: np.ndarray, h: float) -> np.ndarray:
    """Multilinear value of an orthant table (support ``h`` [m]) at corner ``a`` [m] (each component clamped to
    [−h, h]), as the Warp side reads it."""
    dim = tab.ndim - 1
    n = tab.shape[0]
    u = (np.clip(np.asarray(a, float)[:dim], -h, h) + h) / (2.0 * h) * (n - 1)
    i = np.minimum(u.astype(int), n - 2)
    f = u - i
    out = 0.0
    for corner in itertools.product((0, 1), repeat=dim):
        w = np.prod([f[k] if corner[k] else 1.0 - f[k] for k in range(dim)])
        out = out + w * tab[tuple(i[k] + corner[k] for k in range(dim))]
    return out


def half_space(d: np.ndarray, h: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(Λ, dΛ/dd) of a solid half-space at signed distance ``d`` [m] (positive outside the solid), from the
    G table of support ``h``: the orthant integral with every other axis at −h."""
    tab = orthant_tables(h, dim)["G"]
    nodes = np.linspace(-h, h, NODES[dim])
    line = tab[(slice(None),) + (0,) * (dim - 1)]
    dd = np.clip(np.asarray(d, float), -h, h)
    return np.interp(dd, nodes, line[:, 0]), np.interp(dd, nodes, line[:, 1])


def _lattice(spacing: float, h: float, dim: int) -> np.ndarray:
    r = int(math.ceil(h / spacing))
    k = np.arange(-r, r + 1) * spacing
    off = np.stack(np.meshgrid(*([k] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    return off[(np.linalg.norm(off, axis=1) < h) & (np.linalg.norm(off, axis=1) > 0)]


def _missing(spacing: float, h: float, dim: int, walls) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lattice offsets x_j − x_i of a particle s/2 from the walls normal to ``walls`` (axes; beyond each the solid)
    that lie in the solid, their m/ρ0 W and their m/ρ0 ∇_i W(x_i − x_j)."""
    off = _lattice(spacing, h, dim)
    m = off[(off[:, list(walls)] < -0.5 * spacing).any(axis=1)]
    vol = spacing**dim
    return m, cubic_w_np(np.linalg.norm(m, axis=1), h, dim) * vol, cubic_grad_w_np(-m, h, dim) * vol


@dataclass(frozen=True)
class WallConstants:
    """The implicit wall's constants (:func:`wall_constants`)."""

    offset: float
    """δ: how far the integration surface lies behind each face [m]."""
    scale: float
    """c: the wall's density is ρ0 c Λ [1]."""
    support: float
    """h_w: the support of the wall's kernel [m]."""
    gain: float
    """γ: the gain on the wall's p_i ∇Λ pressure term [1]."""
    gain_h: float
    """γ_h: the gain on its hydrostatic moment [1]."""


UNIT_CONSTANTS = {
    3: (0.0188454297313001, 1.0667696118354795, 1.7112735509872437, 1.9999999838598401, 2.4687124707497317),
    2: (0.008510851784376425, 1.0352112412452703, 1.7271901369094849, 2.0000000602622032, 2.430191285494659),
}
"""(δ/s, c, h_w/s, γ, γ_h) that :func:`fit_wall_constants` gives at h = 2 s, the project's support, stored because the
fit takes seconds (``tests/test_implicit_boundary.py`` fits them again and compares)."""


def wall_constants(spacing: float, h: float, dim: int) -> WallConstants:
    """The implicit wall's constants for particle spacing ``spacing`` [m] and support ``h`` [m]
    (:func:`fit_wall_constants`; at h = 2 s the stored :data:`UNIT_CONSTANTS`, scaled by the spacing)."""
    if abs(h / spacing - 2.0) < 1e-9:
        d, c, hw, g, gh = UNIT_CONSTANTS[dim]
        return WallConstants(d * spacing, c, hw * spacing, g, gh)
    return fit_wall_constants(spacing, h, dim)


@functools.cache
def fit_wall_constants(spacing: float, h: float, dim: int) -> WallConstants:
    """The constants of the implicit wall, from a full ``spacing`` lattice filling a box tank (particle centres s/2
    from the faces), which a run of the fluid's h = 2 s sums sees as at rest.

    The wall's share of ρ_i is ρ0 c Λ_w, Λ_w the integral over the solid of the cubic spline of support h_w, the
    solid's faces δ behind the tank's. Three lattice conditions fix (δ, c, h_w): the first layer at a face gets the
    density and the density gradient of the lattice points missing beyond the face (m/ρ0 Σ W and m/ρ0 Σ ∇W: what
    PCISPH's prediction and its linearisation see of the neighbours the wall stands for), and a particle in a corner
    the missing points' density. Then the second layer, which a lattice's h = 2 s support leaves without missing
    neighbours, gets almost none from the wall either (h_w < 1.5 s + δ), and edges start within 0.01 %. In 3D at
    h = 2 s: δ = 0.03 s, c = 1.07, h_w = 1.71 s (with the fluid's kernel, h_w = h and c = 1: δ = 0.084 s, the
    wall's gradient 0.84 of the lattice's, the second layer +0.056 %, edges −0.17 % and corners −0.41 %; a
    settled tank then moved at twice the speed and 50x more particles reached the walls' surface).

    - γ: the gain on p_i ∇Λ that balances uniform pressure on the first layer: the fluid side's
      −(2 p m / ρ0²) Σ_present ∇W equals (2 p m / ρ0²) Σ_missing ∇W (a full lattice sums to zero); with the
      gradient matched it is 2, the symmetric pressure term of the missing neighbours at p_j = p_i;
    - γ_h: the gain on the hydrostatic moment that makes the first layer on a floor feel the hydrostatic pressure
      gradient as the lattice's bulk does, p_j = p_i + ρ0 g (z_i − z_j): the missing neighbours'
      (m/ρ0) Σ (z_i − z_j) ∇W_ij against the floor's moment c ∫_solid (z_i − z) ∇W_w dz.
    """
    s = spacing
    up = dim - 1  # the floor is normal to the last lattice axis, gravity along it
    miss, w_face, g_face = _missing(s, h, dim, (up,))
    face, slope = float(w_face.sum()), float(g_face[:, up].sum())
    corner = float(_missing(s, h, dim, range(dim))[1].sum())

    unit = _unit_tables(dim, 1)["G"]

    def lam_at(pos: np.ndarray, delta: float, hw: float) -> np.ndarray:
        """(Λ, ∇Λ) inside a container whose faces (through the origin, solid beyond) are ``pos`` + δ away."""
        r = table_value(unit, -(np.asarray(pos, float) + delta) / hw, 1.0)
        return np.concatenate([[1.0 - r[0]], r[1:] / hw])

    far = np.full(dim, 10.0 * h)
    at_face = far.copy()
    at_face[up] = 0.5 * s

    def delta_for(c: float, hw: float) -> float:
        lo, hi = -0.45 * s, 0.9 * s  # Λ falls with the distance
        for _ in range(32):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if c * lam_at(at_face, mid, hw)[0] > face else (lo, mid)
        return 0.5 * (lo + hi)

    def fit(hw: float) -> tuple[float, float, float]:
        lo, hi = 0.8, 2.0  # the corner's density rises with c (δ following the face)
        for _ in range(24):
            mid = 0.5 * (lo + hi)
            d = delta_for(mid, hw)
            lo, hi = (lo, mid) if mid * lam_at(np.full(dim, 0.5 * s), d, hw)[0] > corner else (mid, hi)
        c = 0.5 * (lo + hi)
        d = delta_for(c, hw)
        return c, d, c * float(lam_at(at_face, d, hw)[1 + up]) / slope

    lo, hi = 1.2 * s, h  # the gradient ratio falls as the support grows
    for _ in range(24):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fit(mid)[2] > 1.0 else (lo, mid)
    hw = 0.5 * (lo + hi)
    c, d, _ = fit(hw)
    g_w = c * float(lam_at(at_face, d, hw)[1 + up])
    need = float((-miss[:, up] * g_face[:, up]).sum())  # m/ρ0 Σ (z_i − z_j) ∂W/∂z_i over the missing
    return WallConstants(d, c, hw, 2.0 * slope / g_w, 2.0 * need / (c * _wall_moment(0.5 * s + d, hw, dim, up)))


def _wall_moment(d: float, h: float, dim: int, axis: int) -> float:
    """∫_solid (z_i − z) ∂W/∂z_i dz for a half-space solid beyond ``d`` [m] along −``axis`` (z the last axis), by the
    T table: F[u_z ∂w/∂u_z] over u_axis < −d (z_i − z = −u_z and ∂W/∂z_i = −∂w/∂u_z: the signs cancel)."""
    tab = orthant_tables(h, dim, dim - 1)["T"]
    nodes = np.linspace(-h, h, MOMENT_NODES[dim])
    index = [0] * dim
    index[axis] = slice(None)
    line = tab[tuple(index)][:, dim - 1]
    return float(line[0] - np.interp(-d, nodes, line))
