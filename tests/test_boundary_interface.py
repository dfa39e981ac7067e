"""The boundary interface holds for a model without particles: a test-only model of the tank's walls
as analytic half-spaces, registered from here (one class and one registry entry, no solver edit),
holds a tank of water at rest with PCISPH and WCSPH.

The model: each wall is a solid half-space; a fluid particle at distance d from a wall gets the
density ρ0 Φ(d) of the fluid the half-space would hold within its support, Φ(d) = ∫ W over the
half-space = 2π ∫_d^h W(r) r (r − d) dr (3D), and a mirrored pressure force through ∇Φ
(−2 p_i/ρ_i² ρ0 ∇Φ, the symmetric SPH pressure term of that missing fluid at p_b = p_i).
"""

import numpy as np
import pytest
import warp as wp

import warp_pcisph as wps
from warp_pcisph import boundary as boundaries
from warp_pcisph.boundary.base import Boundary
from warp_pcisph.sph.kernels import cubic_w_np
from warp_pcisph.sph.neighbors import NeighborLists

TABLE = 257
trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy 1.x (the blender extra pins it) has only trapz


@wp.struct
class PlaneData:
    normal: wp.array(dtype=wp.vec3)  # unit normals into the fluid
    offset: wp.array(dtype=float)  # d = normal . x - offset [m]
    phi: wp.array(dtype=float)  # Φ(d) on d in [-h, h]
    dphi: wp.array(dtype=float)  # dΦ/dd [1/m]
    h: float


@wp.func
def _lookup(table: wp.array(dtype=float), d: float, h: float):
    u = (wp.clamp(d, -h, h) + h) / (2.0 * h) * float(table.shape[0] - 1)
    k = wp.min(int(u), table.shape[0] - 2)
    f = u - float(k)
    return table[k] * (1.0 - f) + table[k + 1] * f


@wp.func
def plane_density(i: int, xi: wp.vec3, rho0: float, nl: NeighborLists, bd: PlaneData):
    s = float(0.0)
    for k in range(bd.normal.shape[0]):
        s += _lookup(bd.phi, wp.dot(bd.normal[k], xi) - bd.offset[k], bd.h)
    return rho0 * s


@wp.func
def _grad(xi: wp.vec3, rho0: float, bd: PlaneData):
    g = wp.vec3(0.0, 0.0, 0.0)
    for k in range(bd.normal.shape[0]):
        n = bd.normal[k]
        g += n * (rho0 * _lookup(bd.dphi, wp.dot(n, xi) - bd.offset[k], bd.h))
    return g


@wp.func
def plane_density_gradients(i: int, xi: wp.vec3, rho0: float, nl: NeighborLists, bd: PlaneData):
    g = _grad(xi, rho0, bd)
    return g, 2.0 * g


@wp.func
def plane_pressure_accel(i: int, xi: wp.vec3, pp: float, inv_ri2: float, rho0: float, nl: NeighborLists, bd: PlaneData):
    return _grad(xi, rho0, bd) * (2.0 * pp * inv_ri2)


@wp.func
def plane_friction(i: int, xi: wp.vec3, vi: wp.vec3, nu: float, alpha_ch: float, eps: float, nl: NeighborLists,
                   bd: PlaneData):
    return wp.vec3(0.0, 0.0, 0.0)


@wp.func
def plane_density_rate(i: int, xi: wp.vec3, vi: wp.vec3, rho0: float, nl: NeighborLists, bd: PlaneData):
    return wp.dot(_grad(xi, rho0, bd), vi)


def half_space_tables(h: float, n: int = TABLE) -> tuple[np.ndarray, np.ndarray]:
    """Φ(d) and dΦ/dd on d = linspace(-h, h, n) for the 3D cubic spline (Φ(-d) = 1 - Φ(d))."""
    r = np.linspace(0.0, h, 4001)
    w = cubic_w_np(r, h)
    d = np.linspace(-h, h, n)
    phi, dphi = np.empty(n), np.empty(n)
    for k, dk in enumerate(np.abs(d)):
        m = r >= dk
        phi[k] = 2 * np.pi * trapezoid(w[m] * r[m] * (r[m] - dk), r[m])
        dphi[k] = -2 * np.pi * trapezoid(w[m] * r[m], r[m])
    phi = np.where(d < 0, 1.0 - phi, phi)
    return phi, dphi


def face_offset(spacing: float, h: float) -> float:
    """How far behind the tank's face the half-space starts [m], so that a particle of a full
    s-lattice at s/2 from the face has the density of the lattice inside: ρ0 Φ(s/2 + δ) equals the
    missing neighbours' m Σ W (found by bisection; m = ρ0 s³)."""
    r = int(np.ceil(h / spacing))
    k = np.arange(-r, r + 1) * spacing
    off = np.stack(np.meshgrid(k, k, k, indexing="ij"), axis=-1).reshape(-1, 3)
    missing = float(cubic_w_np(np.linalg.norm(off[off[:, 2] < 0], axis=1), h).sum()) * spacing**3
    phi, _ = half_space_tables(h)
    d = np.linspace(-h, h, TABLE)
    lo, hi = -0.5 * spacing, h
    for _ in range(60):  # Φ falls with the distance
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.interp(0.5 * spacing + mid, d, phi) > missing else (lo, mid)
    return 0.5 * (lo + hi)


class PlaneBoundary(Boundary):
    """The tank's six faces as analytic half-spaces (static, no samples)."""

    name = "test_planes"
    Data = PlaneData
    density = plane_density
    density_gradients = plane_density_gradients
    pressure_accel = plane_pressure_accel
    friction = plane_friction
    density_rate = plane_density_rate

    def __init__(self, model, scene):
        super().__init__(model, scene)
        delta = face_offset(model.spacing, model.h)
        lo, hi = np.asarray(model.tank.lo, float) - delta, np.asarray(model.tank.hi, float) + delta
        normals, offsets = [], []
        for axis in range(3):
            e = np.eye(3)[axis]
            normals += [e, -e]
            offsets += [lo[axis], -hi[axis]]
        phi, dphi = half_space_tables(model.h)
        dev = model.device
        self.data = PlaneData()
        self.data.normal = wp.array(np.array(normals, np.float32), dtype=wp.vec3, device=dev)
        self.data.offset = wp.array(np.array(offsets, np.float32), dtype=float, device=dev)
        self.data.phi = wp.array(phi.astype(np.float32), dtype=float, device=dev)
        self.data.dphi = wp.array(dphi.astype(np.float32), dtype=float, device=dev)
        self.data.h = model.h


def test_half_space_integral_is_one_inside_and_half_at_the_face():
    phi, dphi = half_space_tables(0.04)
    assert (phi[0] == pytest.approx(1.0, abs=1e-4) and phi[TABLE // 2] == pytest.approx(0.5, abs=1e-4)
            and phi[-1] == pytest.approx(0.0, abs=1e-6))
    # dΦ/dd integrates back to Φ
    d = np.linspace(-0.04, 0.04, TABLE)
    assert trapezoid(dphi, d) == pytest.approx(-1.0, abs=2e-3)


def _tank(method: str) -> wps.Scene:
    s = wps.Scene(name="planes", spacing=0.02, duration=0.5, fps=20.0, method=method)
    s.set_tank((0.0, 0.0, 0.0), (0.2, 0.3, 0.2))
    s.add_fluid_block((0.0, 0.0, 0.0), (0.2, 0.16, 0.2))
    s.boundary.model = "test_planes"
    return s


@pytest.mark.parametrize("method", ["pcisph", "wcsph", "dfsph"])
def test_a_registered_boundary_model_holds_a_tank(monkeypatch, method):
    """0.16 m of water in a 0.2 m box for 0.5 s with the walls as half-spaces: nothing escapes and the
    walls carry the water (its centre of mass moves less than a tenth of the spacing: measured 1.3 mm
    PCISPH, 1.1 mm WCSPH, 1.3 mm DFSPH; in free fall it would drop 1.2 m). The water is not quite at rest
    (largest speed 0.22-0.26 m/s at 0.5 s; DFSPH 0.29 m/s): the half-spaces are summed without
    inclusion-exclusion, so the tank's edges and corners start up to 5.6 % over-dense."""
    monkeypatch.setitem(boundaries.MODELS, "test_planes", PlaneBoundary)
    sim = _tank(method).build(threads=1)
    assert isinstance(sim.boundary, PlaneBoundary) and sim.boundary.count == 0
    x0 = sim.positions().mean(axis=0)
    summary = sim.run()
    assert summary.max_escaped == 0
    assert np.linalg.norm(sim.positions().mean(axis=0) - x0) < 0.1 * 0.02
    sim.close()


def test_the_solver_pushes_through_the_models_pressure_function(monkeypatch):
    """With the model's pressure acceleration zeroed (walls that only add density), PCISPH cannot hold the
    same tank: the water compresses into the floor and the solve stalls (measured: 10.1 % after 400
    iterations at step 5), so the solver's kernels call the registered function."""

    @wp.func
    def no_push(i: int, xi: wp.vec3, pp: float, inv_ri2: float, rho0: float, nl: NeighborLists, bd: PlaneData):
        return wp.vec3(0.0, 0.0, 0.0)

    class NoPush(PlaneBoundary):
        pressure_accel = no_push

    monkeypatch.setitem(boundaries.MODELS, "test_planes", NoPush)
    sim = _tank("pcisph").build(threads=1)
    with pytest.raises(wps.SimulationDiverged, match="did not converge|left the tank"):
        sim.run()
    sim.close()


def test_an_unknown_boundary_model_is_refused():
    s = _tank("pcisph")
    s.boundary.model = "nope"
    with pytest.raises(wps.InputError, match="boundary.model: expected one of particles, implicit"):
        s.validate()
