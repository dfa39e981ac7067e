"""The implicit boundary (``boundary.model = "implicit"``): exact kernel integrals over boxes instead of boundary
particles. Its integrals against brute-force quadrature, its wall constants, and runs with it: a tank at rest, a
dam break, a moving paddle, a checkpoint resumed."""

from dataclasses import astuple

import numpy as np
import pytest
import warp as wp

import warp_pcisph as wps
from warp_pcisph.boundary.implicit import ImplicitBoundary
from warp_pcisph.boundary.implicit_funcs import ImplicitData, body_lambda
from warp_pcisph.boundary.implicit_tables import UNIT_CONSTANTS, fit_wall_constants, half_space, wall_constants
from warp_pcisph.motion import Oscillation
from warp_pcisph.sph.kernels import cubic_grad_w_np, cubic_w_np

S = 0.02
H = 2 * S
DY = H / 32  # the brute force's cells; box faces lie on cell faces, so its midpoint rule has no staircase


@wp.kernel
def _evaluate(bd: ImplicitData, x: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec4)):
    i = wp.tid()
    acc = wp.vec4(0.0, 0.0, 0.0, 0.0)
    for b in range(bd.kind.shape[0]):
        xf = bd.xf1[b]
        r = body_lambda(bd, b, wp.transform_point(xf, x[i]))
        g = wp.quat_rotate_inv(wp.transform_get_rotation(xf), wp.vec3(r[1], r[2], r[3]))
        acc += wp.vec4(r[0], g[0], g[1], g[2])
    out[i] = acc


def _map(boundary: ImplicitBoundary, points: np.ndarray) -> np.ndarray:
    x = wp.array(points.astype(np.float32), dtype=wp.vec3)
    out = wp.zeros(len(points), dtype=wp.vec4)
    wp.launch(_evaluate, len(points), inputs=[boundary.data, x, out])
    return out.numpy().astype(np.float64)


def _brute(y: np.ndarray, lo, hi, container: bool, dim: int = 3) -> np.ndarray:
    """(Λ, ∇Λ) at ``y`` for the wall kernel (support h_w) by the midpoint rule on cells of h/32 around it:
    Σ f W dV and Σ f ∇_y W(y − z) dV over the cell centres z, f the exact share of each cell inside the solid
    (a box [lo, hi], or outside it for a container)."""
    k = (np.arange(-32, 32) + 0.5) * DY
    u = np.stack(np.meshgrid(*([k] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    u = u[np.linalg.norm(u, axis=1) < H]
    z = y[:dim] + u
    lo, hi = np.asarray(lo, float)[:dim], np.asarray(hi, float)[:dim]
    share = np.prod(np.clip(np.minimum(z + DY / 2, hi) - np.maximum(z - DY / 2, lo), 0.0, DY) / DY, axis=1)
    f = 1.0 - share if container else share
    w = wall_constants(S, H, dim)
    lam = (f * cubic_w_np(np.linalg.norm(u, axis=1), w.support, dim)).sum() * DY**dim
    grad = (f[:, None] * cubic_grad_w_np(-u, w.support, dim)).sum(axis=0) * DY**dim
    out = np.zeros(4)
    out[0], out[1:1 + dim] = lam, grad
    return out


def _grid_points(lo, count: int, rng, dim: int = 3) -> np.ndarray:
    """Points offset from ``lo`` by whole cells, within 1.2 h."""
    k = rng.integers(-38, 39, size=(count, 3)).astype(float)
    if dim == 2:
        k[:, 2] = 0.0
    return np.asarray(lo, float) + k * DY


def _box_sim(obstacle, dim: int = 3, motion=None, tank=((0.0, 0.0, 0.0), (0.4, 0.4, 0.4))):
    sc = wps.Scene(name="maps", spacing=S, duration=0.1, fps=10.0, dim=dim)
    lo, hi = tank
    sc.set_tank(lo[:dim], hi[:dim])
    sc.add_fluid_block(lo[:dim], (0.1, 0.1, 0.1)[:dim])
    if obstacle is not None:
        sc.add_obstacle_box(obstacle[0][:dim], obstacle[1][:dim], motion=motion)
    sc.boundary.model = "implicit"
    return sc.build(threads=1)


def _compare(boundary, points, lo, hi, container, dim=3):
    got = _map(boundary, points)
    want = np.array([_brute(p, lo, hi, container, dim) for p in points])
    gmax = np.abs(want[:, 1:]).max()
    return np.abs(got[:, 0] - want[:, 0]).max(), np.abs(got[:, 1:] - want[:, 1:]).max() / gmax, want


def test_the_wall_constants_follow_from_a_lattice_filling_a_box_tank():
    """δ, c and h_w give a full lattice's first layer at a face the density and the density gradient of its missing
    neighbours, and a particle in the tank's corner its missing density (3D: δ = 0.0188 s, c = 1.0668,
    h_w = 1.711 s; 2D: 0.0085 s, 1.0352, 1.727 s); γ = 2 follows (the missing neighbours' symmetric pressure term)
    and γ_h = 2.469 (2D 2.430)."""
    for dim, want in ((3, (0.0188, 1.0668, 1.711, 2.0, 2.469)), (2, (0.0085, 1.0352, 1.727, 2.0, 2.430))):
        w = fit_wall_constants(S, H, dim)
        got = (w.offset / S, w.scale, w.support / S, w.gain, w.gain_h)
        assert got == pytest.approx(want, abs=1e-3)
        # what runs at h = 2 s use without the fit: the fit's bisections resolve 1e-7, but the tables' float64 sums
        # round differently under NumPy 1.x and 2.x, which moves δ and c by 2e-5 relative (stored under NumPy 2)
        assert got == pytest.approx(UNIT_CONSTANTS[dim], rel=1e-4)
        stored = astuple(wall_constants(S, H, dim))
        assert stored == pytest.approx((got[0] * S, got[1], got[2] * S, got[3], got[4]), rel=1e-4)
        k = np.arange(-2, 3) * S
        lat = np.stack(np.meshgrid(*([k] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
        missing = lat[lat[:, -1] < -0.5 * S]
        dens = cubic_w_np(np.linalg.norm(missing, axis=1), H, dim).sum() * S**dim
        assert w.scale * half_space(0.5 * S + w.offset, w.support, dim)[0] == pytest.approx(dens, rel=1e-5)


@pytest.mark.parametrize("case", ["tank corner", "box edge", "thin plate", "rotated plate"])
def test_box_integrals_match_brute_force_quadrature(case):
    """Λ and ∇Λ of the tank (a container), a solid box, a plate 0.5 s thick and the same plate turned 30° about
    z by its motion, at 80 points within 1.2 h of a corner, against the midpoint rule on h/32 cells in the body frame.
    Measured: Λ within 1.5e-4 (of 1), ∇Λ within 0.05 % (box, tank) and 0.11 % (plates) of its largest value."""
    rng = np.random.default_rng(7)
    off = wall_constants(S, H, 3).offset
    if case == "tank corner":
        sim = _box_sim(None)
        lo, hi, container = np.zeros(3) - off, np.full(3, 0.4 + off), True  # the tank grown by δ
    else:
        thick = 0.01 if "plate" in case else 0.1
        box = ((0.2, 0.2, 0.2), (0.3, 0.2 + thick, 0.3))
        motion = None
        if case == "rotated plate":
            angle = np.radians(30.0)

            def motion(t):
                a = angle * min(t / 0.05, 1.0)
                return (0.0, 0.0, 0.0), (0.0, 0.0, np.sin(a / 2), np.cos(a / 2))
        sim = _box_sim(box, motion=motion)
        sim.boundary.place(0.05)
        shrink = min(off, 0.25 * thick)
        lo, hi, container = np.array(box[0]) + shrink, np.array(box[1]) - shrink, False
    y = _grid_points(lo, 80, rng)
    if case == "rotated plate":  # the points in the body frame; query them where the body put them
        b = sim.boundary.bodies[0]
        from warp_pcisph.geometry.motion import transform
        tr, q = b.motion(0.05)
        world = transform(y, b.center, np.asarray(tr, float), np.asarray(q, float))
        got = _map(sim.boundary, world)
        want = np.array([_brute(p, lo, hi, container) for p in y])
        from warp_pcisph.geometry.motion import quat_matrix
        rot = quat_matrix(np.asarray(q, float))
        want[:, 1:] = want[:, 1:] @ rot.T  # gradients turn with the body
        gmax = np.abs(want[:, 1:]).max()
        err_lam, err_grad = np.abs(got[:, 0] - want[:, 0]).max(), np.abs(got[:, 1:] - want[:, 1:]).max() / gmax
    else:
        err_lam, err_grad, want = _compare(sim.boundary, y, lo, hi, container)
    assert want[:, 0].max() > (0.1 if "plate" in case else 0.3)  # the points reach into the solid
    assert err_lam < 0.005 and err_grad < 0.005
    sim.close()


def test_box_integrals_in_2d():
    """The 2D tables: the tank's corner at 80 points, Λ and ∇Λ within 0.5 % (measured 1.8e-4 and 0.05 %)."""
    rng = np.random.default_rng(3)
    off = wall_constants(S, H, 2).offset
    sim = _box_sim(None, dim=2)
    lo = np.zeros(3) - off
    y = _grid_points(lo, 80, rng, dim=2)
    err_lam, err_grad, want = _compare(sim.boundary, y, lo, np.full(3, 0.4 + off), True, dim=2)
    assert want[:, 0].max() > 0.3 and err_lam < 0.005 and err_grad < 0.005
    sim.close()


def _tank(dim: int, model: str, duration: float = 0.5) -> wps.Scene:
    s = wps.Scene(name="tank", spacing=S, duration=duration, fps=10.0, dim=dim)
    s.set_tank((0.0, 0.0, 0.0)[:dim], (0.2, 0.3, 0.2)[:dim])
    s.add_fluid_block((0.0, 0.0, 0.0)[:dim], (0.2, 0.16, 0.2)[:dim])
    s.boundary.model = model
    return s


@pytest.mark.parametrize("dim", [3, 2])
def test_a_filled_tank_starts_at_the_bulk_density_at_its_faces(dim):
    """A tank filled with a lattice starts at the bulk's density at its faces, edges and corners within 0.05 %,
    without corner factors (the bulk is 0.99997 ρ0 in 3D and 1.00086 ρ0 in 2D, the cubic spline's lattice sums).
    Measured 3D: faces +0.007 %, the second layer +0.010 %, edges −0.020 %, corners 0.000 %."""
    sim = _tank(dim, "implicit").build(threads=1)
    sim.solver.prepare(sim.state)
    rho = sim.state.rho.numpy()[: sim.state.particle_count] / 1000.0
    x = sim.positions()
    axes = [0, 2] if dim == 3 else [0]
    away = np.ones(len(x), bool)
    for a in axes:
        away &= (x[:, a] > 0.2 * S + H) & (x[:, a] < 0.2 - H - 0.5 * S)
    bulk = away & (np.abs(x[:, 1] - 0.07) < 1e-4)
    near = np.zeros(len(x), bool)  # within h of the floor or a side wall, below the free surface's reach
    for a in [1] + axes:
        near |= x[:, a] < H
        if a != 1:
            near |= x[:, a] > 0.2 - H
    near &= x[:, 1] < 0.16 - H
    assert bulk.sum() > 0 and near.sum() > (100 if dim == 3 else 20)
    assert np.abs(rho[near] / rho[bulk].mean() - 1.0).max() < 5e-4
    sim.close()


@pytest.mark.parametrize("dim", [3, 2])
def test_a_tank_holds_its_water_without_boundary_particles(dim):
    """0.16 m of water in a 0.2 m box, 0.5 s from the lattice: no boundary particle, nothing escapes, every step
    converges within η, the walls carry the water (its centre of mass drops less than 0.15 s; in free fall it would
    drop 1.2 m) and the largest speed stays below 0.1 m/s.

    Measured: centre of mass 0.78 mm (3D) and 0.53 mm (2D), against the particle model's 0.36 and 0.20 mm; largest
    speed 0.061 and 0.069 m/s against 0.121 and 0.131 m/s."""
    sim = _tank(dim, "implicit").build(threads=1)
    assert sim.boundary.count == 0
    x0 = sim.positions().mean(axis=0)
    vmax = []
    sim.add_frame_callback(lambda f: vmax.append(float(np.linalg.norm(f.velocities, axis=1).max())))
    summary = sim.run()
    assert summary.max_escaped == 0 and summary.unconverged_steps == 0
    assert summary.max_compression_converged <= 0.01 + 1e-6
    assert np.linalg.norm(sim.positions().mean(axis=0) - x0) < 0.15 * S
    assert max(vmax) < 0.1
    sim.close()


def test_a_dam_break_with_implicit_walls_stays_in_the_tank():
    """A 2D column 0.2 m wide collapses for 0.6 s with implicit walls: nothing escapes, no particle is faster than
    8.6 m/s (the canonical dam break's bound; measured 7.1 m/s in the splash off the far wall, the particle model's
    6.1 m/s) and every centre is inside the tank. Not every step converges: 4 of 965 steps at the far wall's impact
    stall at 1.001 % against η = 1 % (the particles pressed into the bottom corner; the particle model has none),
    so the test holds the compression of every step within 1.01 η."""
    s = wps.Scene(name="dam2d", spacing=0.01, duration=0.6, fps=10.0, dim=2)
    s.set_tank((0.0, 0.0), (0.8, 0.5))
    s.add_fluid_block((0.0, 0.0), (0.2, 0.4))
    s.boundary.model = "implicit"
    sim = s.build(threads=2)
    vmax, comp = [], []
    sim.add_step_callback(lambda r: (vmax.append(r.max_speed), comp.append(r.stats.density_error_max)))
    summary = sim.run()
    assert summary.max_escaped == 0 and summary.unconverged_steps <= 0.005 * summary.steps
    assert max(comp) <= 1.01 * 0.01 and max(vmax) < 8.6
    x = sim.positions()
    assert (x[:, 0] >= 0).all() and (x[:, 0] <= 0.8).all() and (x[:, 1] >= 0).all()
    sim.close()


def test_a_moving_paddle_pushes_water_and_no_particle_enters_it():
    """The ``paddle`` scene's piston (a moving box, its map in the body frame) at 0.04 m for 0.8 s: the water moves
    away from it, nothing escapes, and no fluid centre is ever inside the paddle at a frame."""
    from warp_pcisph.sim.scripts import load_scene

    sc = load_scene("paddle")
    sc.spacing, sc.duration, sc.fps = 0.04, 0.8, 10.0
    sc.boundary.model = "implicit"
    sim = sc.build(threads=2)
    inside = []

    def check(f):
        tr, _ = sim.boundary.bodies[0].motion(f.time)
        x = f.positions - np.asarray(tr, float)
        eps = 1e-6  # a centre put back on a face lies on it, to rounding
        inside.append(int(((x[:, 0] > 0.08 + eps) & (x[:, 0] < 0.12 - eps) & (x[:, 1] < 0.4 - eps)).sum()))

    sim.add_frame_callback(check)
    summary = sim.run()
    assert summary.max_escaped == 0 and max(inside) == 0
    assert float(np.abs(sim.velocities()).max()) > 0.05  # the paddle moved water
    sim.close()


def test_moving_meshes_are_refused_with_a_clear_error():
    from warp_pcisph.sim.scripts import load_scene

    sc = load_scene("mesh_obstacle")
    sc.motions["obstacle_meshes[0]"] = Oscillation(amplitude=(0.02, 0.0, 0.0), period=1.0)
    sc.boundary.model = "implicit"
    with pytest.raises(wps.InputError, match="boundary.model: 'implicit' supports static meshes"):
        sc.build(threads=1)


def test_a_surge_runs_up_a_mesh_wedge_and_none_enters_it():
    """The ``mesh_obstacle`` scene (the dam break running up ``data/wedge.obj``) at 0.05 m for 0.8 s with the wedge's
    density map: nothing escapes, and at every frame no fluid centre is inside the wedge (its signed distance, from
    the mesh itself, is never below −1e-4 m)."""
    from warp_pcisph.boundary.mesh_sampling import signed_distances, wp_mesh
    from warp_pcisph.sim.scripts import load_scene

    sc = load_scene("mesh_obstacle")
    sc.spacing, sc.duration, sc.fps = 0.05, 0.8, 10.0
    sc.boundary.model = "implicit"
    sim = sc.build(threads=2)
    assert sim.boundary.mesh_map is not None
    wedge = wp_mesh(sim.model.obstacle_meshes[0], sim.device)
    deepest = []
    sim.add_frame_callback(
        lambda f: deepest.append(float(signed_distances(wedge, f.positions, True, sim.device).min())))
    summary = sim.run()
    assert summary.max_escaped == 0 and min(deepest) > -1e-4
    assert sim.positions()[:, 0].max() > 0.9  # the surge reached the wedge
    sim.close()


def test_water_rests_in_a_cylinder_container_mesh():
    """``hydrostatic_cylinder`` at 0.04 m (the container mesh's map, with the hydrostatic moment), settled 1 s, then
    0.5 s: nothing escapes and the median speed stays below 15 mm/s (measured 10–12 mm/s; the particle model's
    9–11 mm/s; without the moment the mesh wall's median was 39 mm/s)."""
    from warp_pcisph.sim.scripts import load_scene

    sc = load_scene("hydrostatic_cylinder")
    sc.spacing, sc.duration, sc.fps = 0.04, 0.5, 10.0
    sc.settle.duration = 1.0
    sc.boundary.model = "implicit"
    sim = sc.build(threads=2)
    med = []
    sim.add_frame_callback(lambda f: med.append(float(np.median(np.linalg.norm(f.velocities, axis=1)))))
    summary = sim.run()
    assert summary.max_escaped == 0 and max(med[1:]) < 0.015
    sim.close()


def test_a_checkpoint_resumes_bit_identically_with_implicit_walls(tmp_path):
    """A moving paddle at 0.05 m: 0.3 s straight against 0.15 s, a checkpoint, and 0.15 s more from it."""
    from warp_pcisph.sim.scripts import load_scene

    def scene(duration):
        sc = load_scene("paddle")
        sc.spacing, sc.duration, sc.fps = 0.05, duration, 20.0
        sc.boundary.model = "implicit"
        return sc

    a = scene(0.3).build(threads=1)
    a.run()
    b = scene(0.15).build(threads=1)
    b.run()
    path = tmp_path / "c.ckpt"
    b.save_checkpoint(path)
    b.close()
    c = wps.Simulation.resume(path, threads=1, duration=0.3)
    c.run()
    assert np.array_equal(a.positions(), c.positions()) and np.array_equal(a.velocities(), c.velocities())
    a.close()
    c.close()


def test_the_cli_selects_the_model(tmp_path):
    from warp_pcisph.cli import main

    out = tmp_path / "t.usd"
    rc = main(["run", "hydrostatic_tank_2d", "--boundary", "implicit", "--duration", "0.05", "--spacing", "0.02",
               "--set", "settle.duration=0", "--out", str(out), "--quiet"])
    assert rc == 0 and out.exists()


def test_an_oscillating_box_moves_its_map():
    """The map follows its body: Λ at a point the paddle's face passes through rises once the face arrives."""
    sim = _box_sim(((0.1, 0.0, 0.0), (0.14, 0.3, 0.4)),
                   motion=Oscillation(amplitude=(0.05, 0.0, 0.0), period=0.8, ramp=0.0))
    p = np.array([[0.17, 0.15, 0.2]])
    sim.boundary.place(0.0)
    before = _map(sim.boundary, p)[0, 0]
    sim.boundary.place(0.2)  # a quarter period: the box is 0.05 m further along x
    after = _map(sim.boundary, p)[0, 0]
    assert before < 0.05 and after > 0.9
    sim.close()
