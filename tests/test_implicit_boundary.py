"""The implicit boundary (``boundary.model = "implicit"``): exact kernel integrals over boxes instead of boundary
particles. Its integrals against brute-force quadrature, its wall constants, and runs with it: a tank at rest, a
dam break, a moving paddle, a checkpoint resumed."""

import numpy as np
import pytest
import warp as wp

import warp_pcisph as wps
from warp_pcisph.boundary.implicit import ImplicitBoundary
from warp_pcisph.boundary.implicit_funcs import ImplicitData, body_lambda
from warp_pcisph.boundary.implicit_tables import half_space, wall_constants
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
    """(Λ, ∇Λ) at ``y`` by the midpoint rule on cells of h/32 around it: Σ f W dV and Σ f ∇_y W(y − z) dV over the
    cell centres z, f the exact share of each cell inside the solid (a box [lo, hi], or outside it for a container)."""
    k = (np.arange(-32, 32) + 0.5) * DY
    u = np.stack(np.meshgrid(*([k] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    u = u[np.linalg.norm(u, axis=1) < H]
    z = y[:dim] + u
    lo, hi = np.asarray(lo, float)[:dim], np.asarray(hi, float)[:dim]
    share = np.prod(np.clip(np.minimum(z + DY / 2, hi) - np.maximum(z - DY / 2, lo), 0.0, DY) / DY, axis=1)
    f = 1.0 - share if container else share
    lam = (f * cubic_w_np(np.linalg.norm(u, axis=1), H, dim)).sum() * DY**dim
    grad = (f[:, None] * cubic_grad_w_np(-u, H, dim)).sum(axis=0) * DY**dim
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


def test_the_integration_surface_and_gains_follow_from_a_lattice_beside_a_flat_wall():
    """δ gives the first layer of a full lattice its density: ρ0 Λ(s/2 + δ) = m Σ W over the missing neighbours
    (3D: δ = 0.0840 s, γ = 2.396, γ_h = 2.565; 2D: 0.0762 s, 2.348, 2.484)."""
    for dim, (d_s, gamma, gamma_h) in ((3, (0.0840, 2.396, 2.565)), (2, (0.0762, 2.348, 2.484))):
        off, g, gh = wall_constants(S, H, dim)
        assert (off / S, g, gh) == pytest.approx((d_s, gamma, gamma_h), abs=2e-3)
        k = np.arange(-2, 3) * S
        lat = np.stack(np.meshgrid(*([k] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
        missing = lat[lat[:, -1] < -0.5 * S]
        want = cubic_w_np(np.linalg.norm(missing, axis=1), H, dim).sum() * S**dim
        assert half_space(0.5 * S + off, H, dim)[0] == pytest.approx(want, rel=1e-6)


@pytest.mark.parametrize("case", ["tank corner", "box edge", "thin plate", "rotated plate"])
def test_box_integrals_match_brute_force_quadrature(case):
    """Λ and ∇Λ of the tank (a container), a solid box, a plate 0.5 s thick and the same plate turned 30° about
    z by its motion, at 80 points within 1.2 h of a corner, against the midpoint rule on h/32 cells in the body frame.
    Measured: Λ within 1.5e-4 (of 1), ∇Λ within 0.05 % (box, tank) and 0.11 % (plates) of its largest value."""
    rng = np.random.default_rng(7)
    off = wall_constants(S, H, 3)[0]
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
    off = wall_constants(S, H, 2)[0]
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
    """First-layer particles at one face (s/2 from it, more than h from every other face) start at the density of the
    lattice's bulk within 0.005 % (measured 0.000 %; the bulk itself is 0.99997 ρ0 in 3D and 1.00086 ρ0 in 2D, the
    cubic spline's lattice sums). The continuum wall's tail reaches the second layer, which the lattice's h = 2 s
    support does not: 3D +0.053 % there, edges −0.18 %, corners −0.42 % (no corner factors; docs/theory.md)."""
    sim = _tank(dim, "implicit").build(threads=1)
    sim.solver.prepare(sim.state)
    rho = sim.state.rho.numpy()[: sim.state.particle_count] / 1000.0
    x = sim.positions()
    axes = [0, 2] if dim == 3 else [0]
    away = np.ones(len(x), bool)
    for a in axes:
        away &= (x[:, a] > 0.2 * S + H) & (x[:, a] < 0.2 - H - 0.5 * S)
    face = away & (np.abs(x[:, 1] - 0.5 * S) < 1e-4)
    bulk = away & (np.abs(x[:, 1] - 0.07) < 1e-4)
    assert face.sum() > 0 and bulk.sum() > 0
    assert np.abs(rho[face] - rho[bulk].mean()).max() < 5e-5
    sim.close()


@pytest.mark.parametrize("dim", [3, 2])
def test_a_tank_holds_its_water_without_boundary_particles(dim):
    """0.16 m of water in a 0.2 m box, 0.5 s from the lattice: no boundary particle, nothing escapes, every step
    converges within η, the walls carry the water (its centre of mass drops less than 0.15 s; in free fall it would
    drop 1.2 m) and the largest speed stays below 0.2 m/s (measured 3D 0.15 m/s at 0.1 s).

    Not at rest as the particle model is: the centre of mass drops 2.3 mm (particle model 0.36 mm) because the first
    layers creep toward the walls (floor 0.7 mm, sides 1.5 mm): the continuum wall pushes the second layer, which a
    lattice's h = 2 s support leaves without wall neighbours (docs/theory.md, "Implicit boundary")."""
    sim = _tank(dim, "implicit").build(threads=1)
    assert sim.boundary.count == 0
    x0 = sim.positions().mean(axis=0)
    vmax = []
    sim.add_frame_callback(lambda f: vmax.append(float(np.linalg.norm(f.velocities, axis=1).max())))
    summary = sim.run()
    assert summary.max_escaped == 0 and summary.unconverged_steps == 0
    assert summary.max_compression_converged <= 0.01 + 1e-6
    assert np.linalg.norm(sim.positions().mean(axis=0) - x0) < 0.15 * S
    assert max(vmax) < 0.2
    sim.close()


def test_a_dam_break_with_implicit_walls_stays_in_the_tank():
    """A 2D column 0.2 m wide collapses for 0.6 s with implicit walls: nothing escapes, every step converges within
    η, no particle is faster than 8.6 m/s (the canonical dam break's bound; measured 5.7 m/s in the splash off the
    far wall, the particle model's 6.1 m/s) and every centre is inside the tank."""
    s = wps.Scene(name="dam2d", spacing=0.01, duration=0.6, fps=10.0, dim=2)
    s.set_tank((0.0, 0.0), (0.8, 0.5))
    s.add_fluid_block((0.0, 0.0), (0.2, 0.4))
    s.boundary.model = "implicit"
    sim = s.build(threads=2)
    vmax = []
    sim.add_step_callback(lambda r: vmax.append(r.max_speed))
    summary = sim.run()
    assert summary.max_escaped == 0 and summary.unconverged_steps == 0
    assert max(vmax) < 8.6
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


def test_meshes_are_refused_with_a_clear_error():
    from warp_pcisph.sim.scripts import load_scene

    sc = load_scene("mesh_obstacle")
    sc.boundary.model = "implicit"
    with pytest.raises(wps.InputError, match="boundary.model: 'implicit' supports box tanks and box obstacles"):
        sc.build(threads=1)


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
