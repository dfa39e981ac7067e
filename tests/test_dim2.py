"""2D mode: the kernel, lattice density and δ in 2D, a 2D tank at rest, a 2D dam break,
scene input in 2D, and 3D runs unchanged by the dimension parameter."""

import itertools
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import warp_pcisph as wps
from warp_pcisph.solvers.pcisph import pcisph_delta_dt2, prototype_neighbors
from warp_pcisph.sph.kernels import cubic_w_np, kernel_norms

ROOT = Path(__file__).resolve().parents[1]


def test_2d_kernel_integrates_to_one_over_the_plane():
    h = 0.04
    n = 4000  # midpoint rule on [-h, h]^2
    c = (np.arange(n) + 0.5) / n * 2 * h - h
    gx, gy = np.meshgrid(c, c, indexing="ij")
    w = cubic_w_np(np.hypot(gx, gy), h, 2)
    assert abs(w.sum() * (2 * h / n) ** 2 - 1.0) < 1e-4
    # the normalisation the solver kernels use is the same as the numpy twin's
    assert abs(kernel_norms(2, h)[0] / cubic_w_np(0.0, h, 2) - 1.0) < 1e-6


def test_2d_lattice_density_is_rest_density():
    s = 0.01
    d = prototype_neighbors(s, 2 * s, dim=2)
    assert len(d) == 8  # the 2D lattice neighbours with W > 0 within h = 2 s (distances s and sqrt(2) s)
    rho = 1000.0 * s**2 * (cubic_w_np(0.0, 2 * s, 2) + cubic_w_np(np.linalg.norm(d, axis=1), 2 * s, 2).sum())
    assert abs(rho / 1000.0 - 1.0) < 1e-3


def _brute_force_delta_dt2_2d(s, h, mass, rho0):
    eps = 1e-7 * h
    grads = []
    for i, j in itertools.product(range(-3, 4), repeat=2):
        if (i, j) == (0, 0):
            continue
        d = np.array([i, j], dtype=np.float64) * s
        g = np.zeros(2)
        for a in range(2):
            e = np.zeros(2)
            e[a] = eps
            g[a] = (cubic_w_np(np.linalg.norm(d + e), h, 2) - cubic_w_np(np.linalg.norm(d - e), h, 2)) / (2 * eps)
        grads.append(g)
    grads = np.array(grads)
    sg = grads.sum(axis=0)
    beta = 2.0 * mass**2 / rho0**2
    return -1.0 / (beta * (-(sg @ sg) - float((grads * grads).sum())))


def test_2d_delta_matches_brute_force():
    for s in (0.005, 0.01, 0.02):
        mass = 1000.0 * s**2
        ours = pcisph_delta_dt2(s, 2 * s, mass, 1000.0, dim=2)
        ref = _brute_force_delta_dt2_2d(s, 2 * s, mass, 1000.0)
        assert ours > 0 and abs(ours - ref) / ref < 1e-6


def test_2d_scene_input():
    sc = wps.Scene(dim=2, spacing=0.02)
    sc.set_tank((0, 0), (0.4, 0.3))
    sc.add_fluid_block((0, 0, 0), (0.2, 0.2, 0))  # 3 components with z = 0 are accepted
    sc.gravity = (0.0, -9.81)
    sc.validate()
    assert sc.tank.hi == (0.4, 0.3, 0.0) and sc.gravity == (0.0, -9.81, 0.0)
    with pytest.raises(wps.InputError, match=r"fluid_block.lo: a 2D scene lies in the z = 0 plane"):
        sc.add_fluid_block((0, 0, 0.1), (0.2, 0.2, 0))
    with pytest.raises(wps.InputError, match=r"tank.hi: expected 2 numbers"):
        sc.set_tank((0, 0), (0.4, 0.3, 0.2, 1.0))
    with pytest.raises(wps.InputError, match=r"tank.lo: expected 3 numbers"):
        wps.Scene(spacing=0.02).set_tank((0, 0), (0.4, 0.3))  # a 3D scene needs 3
    bad = wps.Scene(dim=4)
    with pytest.raises(wps.InputError, match="dim: expected 2 or 3, got 4"):
        bad.validate()


@pytest.fixture(scope="module")
def tank_2d():
    sc = wps.load_scene("hydrostatic_tank_2d")
    sc.spacing = 0.02  # 20 x 15 particles, 0.3 m deep
    sc.duration = 2.0
    sim = sc.build(threads=1)
    recs = []
    sim.add_step_callback(recs.append)
    late = []
    sim.add_frame_callback(lambda f: late.append(f) if f.time >= 1.5 else None)
    sim.run()
    return sim, recs, late


def test_2d_tank_stays_at_rest(tank_2d):
    sim, recs, late = tank_2d
    assert sim.model.dim == 2 and sim.model.mass == pytest.approx(1000.0 * 0.02**2)
    x = sim.positions()
    assert np.all(x[:, 2] == 0.0)  # nothing leaves the plane
    speed = np.linalg.norm(sim.velocities(), axis=1)
    # the same bounds as the 3D tank at rest (tests/test_physics.py). The scene settles before t = 0
    # as the 3D one does: measured mean 0.23, median 0.20, 99th percentile 0.80 mm/s at 2 s;
    # from the cubic lattice (settle.duration = 0) 5.4 / 5.2 / 15.3 mm/s
    assert speed.mean() < 0.0025
    assert np.median(speed) < 0.0018
    assert np.percentile(speed, 99) < 0.012
    assert all(r.escaped == 0 and r.converged for r in recs)
    assert max(r.density_error_max for r in recs if r.t > 1.0) <= sim.scene.pcisph.eta
    top0 = sim.model.initial_positions[:, 1].max()
    assert abs(np.percentile(x[:, 1], 99) - top0) < sim.model.spacing


def test_2d_tank_pressure_is_hydrostatic(tank_2d):
    # one frame's pressure field (the 3D tank's target, 3 %); measured 2.0-2.3 % at 0.02 m and
    # 2.08 % at the scene's 0.01 m, where the particles' own pressures scatter 5.8 %
    sim, _, late = tank_2d
    s = sim.model.spacing
    for f in late:
        x, p = f.positions, f.pressure
        sel = x[:, 1] < 0.3 - 3 * s  # below the top 3 layers
        ref = 1000.0 * 9.81 * (0.3 - x[sel, 1])
        l2 = np.sqrt(((p[sel] - ref) ** 2).sum() / (ref**2).sum())
        assert l2 < 0.03, (f.time, l2)


def test_2d_dam_break_runs_and_holds_eta():
    sc = wps.load_scene("dam_break_2d")
    sc.spacing = 0.03
    sc.duration = 0.5
    sim = sc.build(threads=2)
    recs = []
    sim.add_step_callback(recs.append)
    summary = sim.run()
    assert summary.fluid_particles == 400 and summary.unconverged_steps == 0
    assert max(r.density_error_max for r in recs) <= sc.pcisph.eta
    assert max(r.escaped for r in recs) == 0
    x = sim.positions()
    assert np.all(x[:, 2] == 0.0)
    assert x[:, 0].max() > 1.0  # the surge has run most of the tank's length in 0.5 s
    # WCSPH runs in 2D too
    sc.method, sc.duration = "wcsph", 0.1
    assert sc.build(threads=1).run().steps > 0


@pytest.mark.subprocess
def test_cli_runs_a_2d_scene_and_info_says_2d(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    def cli(*a):
        return subprocess.run([sys.executable, "-m", "warp_pcisph", *a], capture_output=True, text=True, cwd=tmp_path,
                              env=env, timeout=300)

    proc = cli("run", "dam_break_2d", "--spacing", "0.05", "--duration", "0.1", "--fps", "20", "--quiet")
    assert proc.returncode == 0, proc.stderr
    info = cli("info", "dam_break_2d.usd")
    assert info.returncode == 0 and "2D (particles in the z = 0 plane)" in info.stdout
    assert "3 frames" in info.stdout


def test_2d_particle_estimate_matches_the_built_scene():
    for name in ("dam_break_2d", "hydrostatic_tank_2d"):
        sc = wps.load_scene(name)
        sc.spacing = 0.02
        sc.validate()
        est = sc.estimate()
        sim = sc.build(threads=1)
        assert (est["fluid"], est["boundary"]) == (sim.model.fluid_count, sim.boundary.count)
        sim.close()


def test_2d_escape_into_a_static_obstacle_is_tallied():
    """A 2D obstacle's core has no z extent of its own; a particle in it still counts as escaped (it did not before)."""
    sc = wps.Scene(name="esc2d", dim=2, spacing=0.02, duration=0.1, fps=10.0)
    sc.set_tank((0, 0), (1.0, 0.5))
    sc.add_fluid_block((0, 0), (0.2, 0.2))
    sc.add_obstacle_box((0.5, 0.0), (0.7, 0.2))
    sim = sc.build(threads=1)
    assert sim.solver.tally(sim.state)[2] == 0
    x = sim.state.x.numpy()
    for point, escaped in (((0.6, 0.1, 0.0), 1), ((0.4, 0.1, 0.0), 0)):
        x[0] = point
        sim.state.x.assign(x)
        assert sim.solver.tally(sim.state)[2] == escaped, point
