"""Surface tension: the option, the step bound, the σ → γ mapping, and what the force does to a drop."""

import math

import numpy as np
import pytest

from warp_pcisph import InputError, Scene, Simulation, load_scene
from warp_pcisph.sim.options import set_setting
from warp_pcisph.solvers.akinci_tension import cohesion_lambda, gamma_from_sigma
from warp_pcisph.solvers.surface_tension import capillary_dt
from warp_pcisph.surface.reconstructor import SurfaceReconstructor

trapezoid = getattr(np, "trapezoid", None) or np.trapz  # NumPy 1.x (the blender extra pins it) has only trapz

SIGMA = 0.0728  # water against air [N/m]


def _square(model: str, method: str = "pcisph", side: float = 0.01, s: float = 0.0005, duration: float = 0.01):
    """A 2D square of water in zero gravity, far from the walls."""
    sc = Scene(name="square", dim=2, spacing=s, duration=duration, fps=100.0, gravity=(0.0, 0.0, 0.0), method=method)
    sc.set_tank((-2 * side, -2 * side), (2 * side, 2 * side))
    sc.add_fluid_block((-side / 2, -side / 2), (side / 2, side / 2))
    sc.surface_tension.model = model
    return sc


@pytest.mark.parametrize("key, text, message", [
    ("surface_tension.model", "bogus", "surface_tension.model"),
    ("surface_tension.sigma", "0", "surface_tension.sigma"),
    ("surface_tension.sigma", "nan", "surface_tension.sigma"),
])
def test_bad_settings_name_the_field(key, text, message):
    sc = _square("none")
    with pytest.raises(InputError, match=message):
        set_setting(sc, key, text)
        sc.validate()


def test_none_builds_nothing_and_adds_no_bound(device):
    off = _square("none").build(device=device, threads=1)
    assert off.solver.tension is None and "capillary" not in off.dt_bounds()
    on = _square("akinci2013").build(device=device, threads=1)
    assert on.solver.tension is not None
    # half the capillary bound sqrt(ρ0 s³ / (2π σ)) of Brackbill et al. 1992
    assert on.dt_bounds()["capillary"] == pytest.approx(0.5 * math.sqrt(1000.0 * 0.0005**3 / (2 * math.pi * SIGMA)))
    assert capillary_dt(0.0005, 1000.0, SIGMA) == pytest.approx(5.228e-4, rel=1e-3)


def test_cohesion_mapping_is_kirkwood_buff():
    """In 3D the energy-form mapping equals Kirkwood & Buff's σ = (π/8) n0² ∫ r⁴ f(r) dr for the pair force
    f = γ m² C, here with h = 1, ρ0 = 1."""
    r = np.linspace(0.0, 1.0, 200001)
    c = np.where(r > 0.5, (1 - r) ** 3 * r**3, 2 * (1 - r) ** 3 * r**3 - 1 / 64) * 32 / math.pi
    assert cohesion_lambda(3) == pytest.approx(math.pi / 8 * trapezoid(r**4 * c, r), rel=1e-4)
    assert cohesion_lambda(2) == pytest.approx(0.003908, rel=1e-3)
    h = 0.002
    assert gamma_from_sigma(SIGMA, 1000.0, h, 3) == pytest.approx(SIGMA / (1000.0**2 * h**2 * cohesion_lambda(3)))


@pytest.mark.parametrize("method", ["pcisph", "wcsph", "dfsph"])
def test_square_corners_are_pulled_in(device, method):
    """Every method sees the force: the corners of a square drop move in (the farthest particle from 6.72 mm
    to below 97 % of where it is without surface tension), and none is thrown off."""
    out = {}
    for model in ("none", "akinci2013"):
        sim = _square(model, method, duration=0.01).build(device=device, threads=2)
        sim.run()
        x = sim.positions()
        out[model] = float(np.linalg.norm(x - x.mean(axis=0), axis=1).max())
    assert out["none"] == pytest.approx(math.hypot(0.00475, 0.00475), rel=0.03)  # WCSPH: the lattice's 0.09 %
    assert out["akinci2013"] < 0.97 * out["none"]


def test_resume_is_bit_identical_with_surface_tension(device, tmp_path):
    def scene():
        sc = _square("akinci2013", side=0.006, s=0.001, duration=0.04)
        sc.gravity = (0.0, -9.81, 0.0)  # a falling square: the tension acts while it moves
        return sc

    whole = scene().build(device=device, threads=1)
    whole.run()
    first = scene().build(device=device, threads=1)
    first.run(duration=0.02)
    first.save_checkpoint(tmp_path / "st.checkpoint")
    first.close()
    resumed = Simulation.resume(tmp_path / "st.checkpoint")
    resumed.run()
    assert np.array_equal(resumed.positions(), whole.positions())
    assert np.array_equal(resumed.velocities(), whole.velocities())


def _sphericity(x: np.ndarray, s: float) -> float:
    """ψ = π^(1/3) (6 V)^(2/3) / A of the free-surface mesh of the particles."""
    mesh = SurfaceReconstructor(spacing=s, device="cpu").reconstruct(x.astype(np.float32))
    p, f = mesh.points.astype(np.float64), mesh.face_vertex_indices
    area = 0.5 * np.linalg.norm(np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]), axis=1).sum()
    return math.pi ** (1 / 3) * (6 * mesh.volume()) ** (2 / 3) / area


def test_cube_relaxes_to_a_sphere(device):
    """A 1 cm cube of water (s = 1 mm, 1,000 particles) in zero gravity: after one capillary time
    t_c = sqrt(ρ0 L³ / σ) = 0.117 s its surface mesh has sphericity above 0.97; without surface
    tension it keeps the meshed cube's."""
    side, s = 0.01, 0.001
    psi = {}
    for model in ("none", "akinci2013"):
        sc = Scene(name="cube", spacing=s, duration=0.12, fps=25.0, gravity=(0.0, 0.0, 0.0))
        sc.set_tank((-1.5 * side,) * 3, (1.5 * side,) * 3)
        sc.add_fluid_block((-side / 2,) * 3, (side / 2,) * 3)
        sc.surface_tension.model = model
        sim = sc.build(device=device, threads=2)
        if model == "none":
            psi["start"] = _sphericity(sim.positions(), s)
        sim.run()
        psi[model] = _sphericity(sim.positions(), s)
    assert psi["start"] < 0.92 and psi["none"] == pytest.approx(psi["start"], abs=1e-3)
    assert psi["akinci2013"] > 0.97


@pytest.mark.xfail(strict=True, reason="a pair cohesion holds an internal pressure of order 10 sigma/h inside the "
                   "drop besides the Laplace pressure sigma/R (docs/theory.md, Surface tension)")
def test_laplace_pressure_of_a_drop(device):
    """A 2D drop of R = 5 mm (R/s = 10) at rest: its inside pressure within 20 % of σ/R."""
    s, radius = 0.0005, 0.005
    sc = Scene(name="drop2d", dim=2, spacing=s, duration=0.04, fps=100.0, gravity=(0.0, 0.0, 0.0))
    sc.set_tank((-4 * radius, -4 * radius), (4 * radius, 4 * radius))
    for y in np.arange(-radius, radius - 1e-9, s):  # a disc of the lattice, row by row
        half = round(math.sqrt(max(radius**2 - (y + s / 2) ** 2, 0.0)) / s) * s
        if half >= s / 2:
            sc.add_fluid_block((-half, y), (half, y + s))
    sc.surface_tension.model = "akinci2013"
    sim = sc.build(device=device, threads=2)
    sim.run()
    x = sim.positions()
    r_eq = math.sqrt(len(x) * s * s / math.pi)
    inner = np.linalg.norm(x - np.median(x, axis=0), axis=1) < 0.5 * r_eq
    p = sim.state.p.numpy()[: sim.state.particle_count]
    ids = sim.state.ids.numpy()[: sim.state.particle_count]
    p_id = np.empty_like(p)
    p_id[ids] = p
    assert float(p_id[inner].mean()) == pytest.approx(SIGMA / r_eq, rel=0.2)


def _jet(model: str) -> dict[float, tuple[float, float]]:
    """The glass scene's jet at s = 5 mm after 0.3 s: per height [m], (radius [m], falling speed [m/s]) of the
    particles within one spacing of it and 4 cm of the axis (the radius of a uniform disc, sqrt(2 <r²>))."""
    sc = load_scene("glass")
    sc.spacing, sc.duration = 0.005, 0.3
    sc.surface_tension.model = model
    sim = sc.build(threads=2)
    sim.run()
    x, v = sim.positions(), sim.velocities()
    out = {}
    for height in (0.27, 0.24, 0.19, 0.14):
        r = np.linalg.norm(x[:, [0, 2]] - 0.15, axis=1)
        near = (np.abs(x[:, 1] - height) < sc.spacing) & (r < 0.04)
        out[height] = (math.sqrt(2 * np.mean(r[near] ** 2)), -float(v[near, 1].mean()))
    return out


@pytest.mark.slow
def test_glass_jet_thins_as_continuity_says():
    """With surface tension the jet's radius follows r2 = r1 sqrt(v1 / v2) within 20 % (measured 1.5 % and 5 %);
    without it the jet keeps its radius as it speeds up (measured 25.2 mm at every height, 19-30 % too wide)."""
    jet = _jet("akinci2013")
    for upper, lower in ((0.27, 0.19), (0.24, 0.14)):
        (r1, v1), (r2, v2) = jet[upper], jet[lower]
        assert v2 > 1.15 * v1  # it falls faster
        assert r2 == pytest.approx(r1 * math.sqrt(v1 / v2), rel=0.2)
    plain = _jet("none")
    assert plain[0.14][0] > 0.98 * plain[0.27][0]
