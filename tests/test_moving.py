"""Moving obstacles: a paddle pushes water, nothing crosses it, bad motions are refused,
USD animation is followed and written, checkpoints resume a moving scene bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_hardening import one_line, run_main

import warp_pcisph as wps
from warp_pcisph import InputError, Simulation
from warp_pcisph.geometry.motion import Oscillation, Rocking, Sweep, UsdMotion, quat_matrix, transform

V = 0.2  # paddle speed [m/s]
DEPTH, L = 0.16, 0.7  # water depth and length in front of the paddle [m]


def push_scene(motion=None, duration=0.3, spacing=0.02) -> wps.Scene:
    """A 0.1 m wide channel: water [0.1, 0.8] x [0, 0.16] behind a full-width paddle at x = 0.06-0.1 m."""
    s = wps.Scene(name="push", spacing=spacing, duration=duration, fps=20.0)
    s.set_tank((0, 0, 0), (0.8, 0.3, 0.1))
    s.add_fluid_block((0.1, 0, 0), (0.8, DEPTH, 0.1))
    s.add_obstacle_box((0.06, 0, 0), (0.1, 0.3, 0.1), motion=motion)
    return s


def run_frames(scene):
    sim = scene.build(threads=1)
    frames = []
    sim.add_frame_callback(frames.append)
    summary = sim.run()
    sim.close()
    return frames, summary


@pytest.fixture(scope="module")
def pushed():
    return run_frames(push_scene(Sweep(velocity=(V, 0.0, 0.0))))


def bore_mean_velocity(t: float) -> float:
    """Mean x-velocity [m/s] of water of depth d and length L pushed by a piston started at speed v, at time t:
    shallow-water theory, a bore running ahead at U (mass: η U = (d + η) v; momentum: U² = g (d + η)(2 d + η) / (2 d)),
    behind which the water moves at v, so the fluid's momentum is ρ d U t v per unit width: mean v U t / L
    (until the bore reaches the far wall: U t = 0.42 m < L = 0.7 m at t = 0.3 s). U = 1.408 m/s here
    (c = sqrt(g d) = 1.253 m/s; linear theory would give v c t / L, 11 % less)."""
    g, d, v = 9.81, DEPTH, V
    lo, hi = d * (1 + 1e-9), 2 * d
    for _ in range(200):  # the bore's depth d + η
        mid = 0.5 * (lo + hi)
        if (mid * v / (mid - d)) ** 2 > g * mid * (mid + d) / (2 * d):
            lo = mid
        else:
            hi = mid
    u = lo * v / (lo - d)
    return v * u * t / L


def test_a_moving_paddle_pushes_water(pushed):
    """The fluid's mean x-velocity rises as the bore theory says (:func:`bore_mean_velocity`). Measured at
    t = 0.3 s (s = 0.02 m, 8 particles in the depth, 1,400 particles): 0.1114 m/s against 0.1206 m/s
    (-7.7 %; in 2D the same channel converges: -4.0 %, +0.25 %, -1.2 % at s = 0.02, 0.01, 0.005 m,
    test_a_2d_paddle_pushes_water); a static paddle: -0.0021 m/s (the lattice settling)."""
    frames, summary = pushed
    static, _ = run_frames(push_scene(None))
    theory = bore_mean_velocity(frames[-1].time)
    moving_vx = float(frames[-1].velocities[:, 0].mean())
    static_vx = float(static[-1].velocities[:, 0].mean())
    assert abs(moving_vx / theory - 1.0) < 0.1, (moving_vx, theory)
    assert abs(static_vx) < 0.05 * moving_vx, static_vx
    rises = [float(f.velocities[:, 0].mean()) for f in frames[1:]]
    assert all(b > a for a, b in zip(rises, rises[1:])), rises  # the momentum keeps rising while the paddle pushes
    assert summary.max_compression <= 0.01 * (1 + 1e-6)  # PCISPH sees the paddle where it goes: no hidden compression


def test_no_particle_crosses_the_moving_paddle(pushed):
    """Every frame: no fluid particle behind the paddle's front face (x = 0.1 + v t); escaped stays 0.
    Measured: the closest particle centre stays 0.23-0.5 s in front of the face (its layer is 0.6 s inside)."""
    frames, summary = pushed
    assert summary.max_escaped == 0
    s = 0.02
    gaps = [float(f.positions[:, 0].min() - (0.1 + V * f.time)) for f in frames]
    assert min(gaps) > 0.0, gaps
    assert min(gaps) > 0.2 * s, gaps  # not even half a particle radius into the face


def test_escape_is_tested_where_the_obstacle_is():
    """A particle put in the moved box's core counts as escaped; one where the core was at t = 0 does not
    (box, and a rotating closed mesh queried in its body frame)."""
    s = push_scene(Sweep(velocity=(V, 0.0, 0.0)), duration=0.1)
    sim = s.build(threads=1)
    sim.run()
    assert sim.solver.tally(sim.state)[2] == 0
    x = sim.state.x.numpy()
    keep = x[0].copy()
    for point, escaped in (((0.08 + V * sim.time, 0.2, 0.05), 1), ((0.08, 0.2, 0.05), 0)):
        x[0] = point
        sim.state.x.assign(x)
        assert sim.solver.tally(sim.state)[2] == escaped, point
    x[0] = keep
    sim.close()

    from warp_pcisph.geometry.shapes import box_mesh

    m = wps.Scene(name="rot", spacing=0.04, duration=0.25, fps=4.0)
    m.set_tank((0, 0, 0), (1, 0.6, 0.6))
    m.add_fluid_block((0.7, 0, 0), (1, 0.2, 0.6))
    m.add_obstacle_mesh(box_mesh((0.2, 0.2, 0.25), (0.5, 0.3, 0.35)),
                        motion=Rocking(axis=(0, 0, 1), amplitude_deg=90.0, period=1.0))
    sim = m.build(threads=1)
    sim.run()  # t = 0.25 s: turned by 90 degrees about z through (0.35, 0.25, 0.3): it now spans x 0.3-0.4, y 0.1-0.4
    x = sim.state.x.numpy()
    r = quat_matrix(Rocking(axis=(0, 0, 1), amplitude_deg=90.0, period=1.0)(0.25)[1])
    c = np.array([0.35, 0.25, 0.3])
    tip = c + r @ (np.array([0.46, 0.25, 0.3]) - c)  # 0.04 m in from the box's +x end, in the body frame
    for point, escaped in ((tip, 1), ((0.46, 0.25, 0.3), 0)):
        x[0] = point
        sim.state.x.assign(x)
        assert sim.solver.tally(sim.state)[2] == escaped, point
    sim.close()


@pytest.mark.parametrize("motion, fragment", [
    (lambda t: ((0.0, 0.0), (0, 0, 0, 1)),
     "obstacles[0].motion(0): the translation must be 3 numbers [m], got shape (2,)"),
    (lambda t: ((0.0, 0.0, 0.0), (0, 0, 1)), "obstacles[0].motion(0): the rotation must be a quaternion of 4 numbers"),
    (lambda t: ((math.nan, 0.0, 0.0), (0, 0, 0, 1)), "obstacles[0].motion(0): the translation is not finite"),
    (lambda t: ((0.0, 0.0, 0.0), (0, 0, 0, 2)),
     "obstacles[0].motion(0): the rotation quaternion must be a unit quaternion"),
    (lambda t: ((0.0, 0.0, 0.0), (0, 0, 0, math.inf)), "obstacles[0].motion(0): the rotation quaternion is not finite"),
    (lambda t: 3.0, "obstacles[0].motion(0): expected (translation, rotation_quat), got 3.0"),
    (lambda t: 1 / 0, "obstacles[0].motion(0): raised ZeroDivisionError"),
    (lambda t: ((0.01, 0.0, 0.0), (0, 0, 0, 1)), "obstacles[0].motion(0): must be the identity"),
    ("usd", "obstacles[0].motion: expected a callable motion(t)"),
])
def test_bad_motions_are_refused_naming_the_field(motion, fragment):
    with pytest.raises(InputError) as err:
        push_scene(motion)
    assert fragment in str(err.value), str(err.value)


def test_junk_later_in_the_run_and_a_path_out_of_the_tank_are_refused_at_build():
    s = push_scene(lambda t: ((0.0, 0.0, 0.0), (0, 0, 0, 1)) if t < 0.1 else ((math.nan, 0, 0), (0, 0, 0, 1)))
    with pytest.raises(InputError, match=r"obstacles\[0\].motion\(0\.1\d*\): the translation is not finite"):
        s.build(threads=1)
    s = push_scene(Sweep(velocity=(-0.5, 0.0, 0.0)))  # 0.06 m behind it is the wall: reached at t = 0.12 s
    with pytest.raises(InputError, match=r"obstacles\[0\].motion: at t = 0.125 s the obstacle reaches \[\(-0.0025"):
        s.build(threads=1)


def test_cli_refuses_a_bad_motion_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.py").write_text(
        "from warp_pcisph import Scene\n"
        "def make_scene():\n"
        "    s = Scene(name='bad', spacing=0.05, duration=0.1)\n"
        "    s.set_tank((0, 0, 0), (1, 1, 1))\n"
        "    s.add_fluid_block((0.5, 0, 0), (1, 0.5, 1))\n"
        "    s.add_obstacle_box((0.1, 0, 0), (0.2, 0.5, 1), motion=lambda t: ((0, 0, 0), (0, 0, 0, 3)))\n"
        "    return s\n")
    code, out, err = run_main(capsys, "run", "bad.py", "--quiet")
    assert code == 2
    one_line(err, "obstacles[0].motion(0): the rotation quaternion must be a unit quaternion (x, y, z, w), got norm 3")
    assert not list(tmp_path.glob("*.usd*"))


def _animated_usd(path, tcps=24.0):
    """A 0.1 m cube moving +0.1 m along x and turning 90 degrees about z over time codes 0..24."""
    from pxr import Gf, Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(tcps)
    xf = UsdGeom.Xform.Define(stage, "/Rig")
    t = xf.AddTranslateOp()
    t.Set(Gf.Vec3d(0.3, 0.25, 0.3), 0.0)
    t.Set(Gf.Vec3d(0.4, 0.25, 0.3), 24.0)
    r = xf.AddRotateZOp()
    r.Set(0.0, 0.0)
    r.Set(90.0, 24.0)
    mesh = UsdGeom.Mesh.Define(stage, "/Rig/Cube")
    h = 0.05
    pts = [(x, y, z) for x in (-h, h) for y in (-h, h) for z in (-h, h)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    mesh.CreatePointsAttr([Gf.Vec3f(*p) for p in pts])
    mesh.CreateFaceVertexCountsAttr([4] * 6)
    mesh.CreateFaceVertexIndicesAttr([i for q in quads for i in q])
    stage.Save()
    return stage


def test_a_usd_animated_obstacle_follows_its_time_samples(tmp_path):
    """motion='usd': at t = 0.5 s (time code 12 at 24/s) the boundary particles are where USD puts the
    cube's rest samples at time code 12 (linear translate, 45 degrees about z); measured within 1e-6 m."""
    from pxr import Usd, UsdGeom

    stage = _animated_usd(tmp_path / "cube.usda")
    s = wps.Scene(name="usdmove", spacing=0.04, duration=0.5, fps=8.0)
    s.set_tank((0, 0, 0), (1, 0.6, 0.6))
    s.add_fluid_block((0.7, 0, 0), (1, 0.2, 0.6))
    s.add_obstacle_mesh(str(tmp_path / "cube.usda") + ":/Rig/Cube", motion="usd")
    motion = s.motions["obstacle_meshes[0]"]
    assert isinstance(motion, UsdMotion) and motion.times == (0.0, 1.0)
    sim = s.build(threads=1)
    rest = sim.boundary.positions[sim.boundary.moving_first:].astype(np.float64)
    sim.run()
    now = sim.boundary.x.numpy()[sim.boundary.moving_first:].astype(np.float64)
    sim.close()
    prim = UsdGeom.Xformable(stage.GetPrimAtPath("/Rig/Cube"))
    m0 = np.asarray(prim.ComputeLocalToWorldTransform(Usd.TimeCode(0)))
    m12 = np.asarray(prim.ComputeLocalToWorldTransform(Usd.TimeCode(12)))
    want = (np.c_[rest, np.ones(len(rest))] @ np.linalg.inv(m0) @ m12)[:, :3]
    assert np.abs(now - want).max() < 1e-6, np.abs(now - want).max()
    tr, q = motion(0.5)
    assert (np.allclose(tr, (0.05, 0.0, 0.0), atol=1e-12)
            and np.allclose(q, (0, 0, math.sin(math.pi / 8), math.cos(math.pi / 8)), atol=1e-12))
    with pytest.raises(InputError, match=(r"obstacle_meshes\[1\].motion: motion 'usd', "
                                          r"but prim '/Still' in .* has no animated transform")):
        from pxr import Gf

        UsdGeom.Mesh.Define(stage, "/Still").CreatePointsAttr([Gf.Vec3f(0.3, 0.3, 0.3), Gf.Vec3f(0.35, 0.3, 0.3),
                                                               Gf.Vec3f(0.3, 0.35, 0.3)])
        UsdGeom.Mesh(stage.GetPrimAtPath("/Still")).CreateFaceVertexCountsAttr([3])
        UsdGeom.Mesh(stage.GetPrimAtPath("/Still")).CreateFaceVertexIndicesAttr([0, 1, 2])
        stage.Save()
        s.add_obstacle_mesh(str(tmp_path / "cube.usda") + ":/Still", motion="usd")


def test_the_usd_output_animates_the_moving_obstacle(tmp_path):
    """xformOp:translate and :orient have one time sample per frame, c + T(k / fps) and q(k / fps); the
    points are about c, so the world corners at frame k are the box moved; ``info`` says it moves."""
    from pxr import Usd, UsdGeom

    from warp_pcisph.export.info import describe, format_description
    from warp_pcisph.export.usd import UsdExporter

    osc = Oscillation(amplitude=(0.02, 0.0, 0.0), period=0.4)
    sim = push_scene(osc, duration=0.2).build(threads=1)
    with UsdExporter(tmp_path / "m.usd", sim.geometry) as ex:
        sim.add_frame_callback(ex.write_frame)
        sim.run()
    sim.close()
    stage = Usd.Stage.Open(str(tmp_path / "m.usd"))
    prim = stage.GetPrimAtPath("/World/Obstacles/Obstacle_00")
    xf = UsdGeom.Xformable(prim)
    ops = {op.GetOpName(): op for op in xf.GetOrderedXformOps()}
    assert ops["xformOp:translate"].GetTimeSamples() == [float(k) for k in range(5)]
    pts = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(), dtype=np.float64)
    for k in range(5):
        m = np.asarray(xf.ComputeLocalToWorldTransform(Usd.TimeCode(k)))
        world = (np.c_[pts, np.ones(8)] @ m)[:, :3]
        want = transform(np.array([[a, b, c] for a in (0.06, 0.1) for b in (0, 0.3) for c in (0, 0.1)]),
                         np.array([0.08, 0.15, 0.05]), *map(np.asarray, osc(k / 20.0)))
        assert np.abs(np.sort(world, axis=0) - np.sort(want, axis=0)).max() < 1e-6
    d = describe(tmp_path / "m.usd")
    assert d["moving_prims"][0]["target"] == "obstacles[0]" and d["moving_prims"][0]["samples"] == 5
    assert ("moving       /World/Obstacles/Obstacle_00 (obstacles[0]): 5 transform samples, centre x 0.08..0.1"
            in format_description(d))


def _paddle(duration):
    s = wps.load_scene("paddle")
    s.spacing, s.duration, s.fps = 0.03, duration, 20.0
    return s


def _whole_and_resumed(make, split: float, path):
    """(positions, velocities, boundary positions) of an uninterrupted run of ``make()`` and of the
    same run checkpointed at ``split`` [s] and resumed to its end."""
    out = []
    for stop in (None, split):
        sim = make().build(threads=1)
        if stop is not None:
            sim.run(duration=stop)
            sim.save_checkpoint(path)
            sim.close()
            sim = Simulation.resume(path)
        sim.run()
        out.append((sim.positions(), sim.velocities(), sim.boundary.x.numpy()))
        sim.close()
    return out


def test_a_resumed_moving_scene_is_bit_identical(tmp_path):
    (x, v, bx), (rx, rv, rbx) = _whole_and_resumed(lambda: _paddle(0.4), 0.2, tmp_path / "p.checkpoint")
    assert np.array_equal(rx, x) and np.array_equal(rv, v)
    assert np.array_equal(rbx, bx)


def test_a_checkpoint_refuses_a_python_callable(tmp_path, capsys, monkeypatch):
    s = push_scene(lambda t: ((0.1 * t, 0.0, 0.0), (0, 0, 0, 1)), duration=0.1, spacing=0.04)
    sim = s.build(threads=1)
    with pytest.raises(InputError, match=r"obstacles\[0\].motion: a checkpoint cannot store a Python callable"):
        sim.save_checkpoint(tmp_path / "c.checkpoint")
    sim.close()
    assert not (tmp_path / "c.checkpoint").exists()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "fn.py").write_text(
        "from warp_pcisph import Scene\n"
        "def paddle(t):\n"
        "    return (0.1 * t, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)\n"
        "def make_scene():\n"
        "    s = Scene(name='fn', spacing=0.05, duration=0.1)\n"
        "    s.set_tank((0, 0, 0), (1, 1, 1))\n"
        "    s.add_fluid_block((0.5, 0, 0), (1, 0.5, 1))\n"
        "    s.add_obstacle_box((0.1, 0, 0), (0.2, 0.5, 1), motion=paddle)\n"
        "    return s\n")
    code, _, err = run_main(capsys, "run", "fn.py", "--quiet", "--checkpoint-every", "1")
    assert code == 2
    one_line(err, "obstacles[0].motion: a checkpoint cannot store a Python callable")
    assert not list(tmp_path.glob("*.usd*"))


def test_static_scenes_take_no_moving_path():
    """A scene without motions builds no MovingBoundary: its kernels get moving_first = -1 and the
    density prediction reads the same boundary array as the lists (``tools/regress_positions.py``
    compares the built-in scenes' positions bit for bit between two revisions)."""
    s = wps.load_scene("obstacle")
    s.spacing, s.duration = 0.08, 0.05
    sim = s.build(threads=1)
    assert sim.boundary.mover is None and sim.boundary.data.moving_first == -1 and not sim.boundary.moving
    assert sim.boundary.data.x_pred is sim.boundary.x
    assert sim.geometry.motions == () and len(sim.geometry.boundary_positions) == sim.boundary.count
    sim.close()


def _lid(v):
    """A 0.4 m lid sliding along x on a 0.1 m layer of water (a channel 1 x 0.2 x 0.1 m)."""
    s = wps.Scene(name="lid", spacing=0.02, duration=0.3, fps=10.0)
    s.set_tank((0, 0, 0), (1.0, 0.2, 0.1))
    s.add_fluid_block((0, 0, 0), (1.0, 0.1, 0.1))
    s.add_obstacle_box((0.1, 0.1, 0.0), (0.5, 0.14, 0.1), motion=Sweep(velocity=(v, 0.0, 0.0)))
    return s


def test_the_viscosity_sees_the_wall_velocity():
    """A lid sliding at 0.3 m/s drags the water under it (the boundary viscosity with u_ib = v_i - v_b): the
    top 0.04 m reach a mean 0.0298 m/s in 0.3 s (measured); with that term off (free slip, as static walls)
    0.0004 m/s, the same as under a lid at rest."""
    means = []
    for friction in (True, False):
        sim = _lid(0.3).build(threads=1)
        if not friction:
            sim.boundary.data.moving_first = -1  # the kernels' switch for the moving walls' viscosity
        sim.run()
        x, u = sim.positions(), sim.velocities()
        means.append(float(u[x[:, 1] > 0.06, 0].mean()))
        assert sim.summary().max_escaped == 0
        sim.close()
    assert means[0] > 0.02 and abs(means[1]) < 0.002, means


def test_rigid_volumes_do_not_change_as_bodies_move():
    """ψ_b per rigid set: the paddle's volumes are those of its own samples, which moving does not change
    (recomputed at the moved positions: equal within 2e-6 relative); the static ones those of the static set."""
    from warp_pcisph.boundary.sampling import boundary_volumes
    from warp_pcisph.geometry.motion import pose

    s = wps.load_scene("paddle")
    s.spacing = 0.04
    sim = s.build(threads=1)
    m = sim.model
    b = sim.boundary.bodies[0]
    psi = sim.boundary.psi.numpy()
    moved = transform(b.rest, b.center, *pose("p", b.motion, 0.6)).astype(np.float32)
    again = boundary_volumes(wp_array(moved), m.grid_dims, m.h, m.device, 3).numpy()
    assert np.abs(again / psi[b.first:] - 1).max() < 2e-6
    sim.close()


def wp_array(x):
    import warp as wp

    return wp.array(x, dtype=wp.vec3)


def test_a_2d_paddle_pushes_water():
    """2D: a paddle (rectangle) at 0.2 m/s in a 0.16 m deep channel (s = 0.01 m, 1,120 particles): the mean
    x-velocity at 0.3 s is the bore theory's (:func:`bore_mean_velocity`): measured +0.25 %; nothing escapes."""
    s = wps.Scene(name="push2d", dim=2, spacing=0.01, duration=0.3, fps=10.0)
    s.set_tank((0, 0), (0.8, 0.3))
    s.add_fluid_block((0.1, 0), (0.8, DEPTH))
    s.add_obstacle_box((0.06, 0), (0.1, 0.3), motion=Sweep(velocity=(V, 0.0)))
    frames, summary = run_frames(s)
    theory = bore_mean_velocity(frames[-1].time)
    assert abs(float(frames[-1].velocities[:, 0].mean()) / theory - 1.0) < 0.02
    assert summary.max_escaped == 0


def test_pcisph_predicts_the_density_with_the_boundary_where_the_step_leaves_it():
    """A paddle at 0.5 m/s: the density at every step's end (recomputed with the paddle moved) stays
    within η = 1 % (measured max 0.95 %) because the prediction takes the boundary at x_b + Δt v_b; with
    the boundary left at the step's start (the prediction's array swapped back) the water is compressed
    by up to 4.3 % while the solver reports 0.99 %."""
    worst = {}
    for aware in (True, False):
        sim = push_scene(Sweep(velocity=(0.5, 0.0, 0.0))).build(threads=1)
        if not aware:
            sim.boundary.data.x_pred = sim.boundary.x
        rho = []
        sim.add_step_callback(lambda rec: rho.append(float(sim.density().max())))
        sim.run()
        worst[aware] = max(rho) / 1000.0 - 1.0
        assert sim.summary().max_compression <= 0.01 * (1 + 1e-6)
        sim.close()
    assert worst[True] <= 0.01 and worst[False] > 0.03, worst


def _rocking_mesh(duration):
    from warp_pcisph.geometry.shapes import box_mesh

    s = wps.Scene(name="rockmesh", spacing=0.04, duration=duration, fps=20.0)
    s.set_tank((0, 0, 0), (1, 0.6, 0.4))
    s.add_fluid_block((0.4, 0, 0), (1, 0.2, 0.4))
    s.add_obstacle_mesh(box_mesh((0.1, 0.05, 0.1), (0.3, 0.35, 0.3)),
                        motion=Rocking(axis=(0, 0, 1), amplitude_deg=15.0, period=0.5))
    return s


def test_a_resumed_rotating_mesh_is_bit_identical(tmp_path):
    """A checkpoint stores a mesh obstacle (its numpy arrays) and its motion; the resumed run's positions
    and boundary equal the uninterrupted run's."""
    (x, _, bx), (rx, _, rbx) = _whole_and_resumed(lambda: _rocking_mesh(0.3), 0.15, tmp_path / "m.checkpoint")
    assert np.array_equal(rx, x) and np.array_equal(rbx, bx)


def test_usd_motion_needs_a_usd_source():
    from warp_pcisph.geometry.shapes import box_mesh

    s = wps.Scene(name="x", spacing=0.04)
    s.set_tank((0, 0, 0), (1, 1, 1))
    with pytest.raises(InputError, match=r"obstacle_meshes\[0\].motion: motion 'usd' needs a USD source"):
        s.add_obstacle_mesh(box_mesh((0.1, 0.1, 0.1), (0.3, 0.3, 0.3)), motion="usd")
    with pytest.raises(InputError, match=r"obstacle_meshes\[0\].motion: expected a callable or 'usd', got 'spin'"):
        s.add_obstacle_mesh(box_mesh((0.1, 0.1, 0.1), (0.3, 0.3, 0.3)), motion="spin")


def test_a_moving_obstacle_with_an_emitter_is_hashed_where_it_is():
    """With a changing particle count (an emitter) the neighbour search's points hold the moving body at
    rows active + b, equal to the boundary positions at the end of the run."""
    s = wps.Scene(name="emitpaddle", spacing=0.04, duration=0.3, fps=10.0)
    s.set_tank((0, 0, 0), (1.0, 0.6, 0.3))
    s.add_fluid_block((0.2, 0, 0), (1.0, 0.12, 0.3))
    s.add_obstacle_box((0.1, 0, 0), (0.18, 0.4, 0.3), motion=Sweep(velocity=(0.1, 0.0, 0.0)))
    s.add_emitter((0.7, 0.4, 0.15), (0, -1, 0), 0.08, 0.5)
    sim = s.build(threads=1)
    n0 = sim.state.particle_count
    sim.run()
    sim._refresh()
    n, first = sim.state.particle_count, sim.boundary.moving_first
    assert n > n0 and sim.summary().max_escaped == 0
    pts = sim.solver.neighbors.points.numpy()
    assert np.array_equal(pts[n + first : n + sim.boundary.count], sim.boundary.x.numpy()[first:])
    assert np.allclose(sim.boundary.x.numpy()[first:], sim.boundary.positions[first:] + (0.1 * 0.3, 0, 0), atol=1e-6)
    sim.close()


def test_settling_before_t0_holds_the_obstacle_still():
    """Scene.settle runs solver steps before the clock starts: the paddle stays at its t = 0 pose (its
    boundary particles bit for bit), and the run then moves it as without settling."""
    s = push_scene(Sweep(velocity=(V, 0.0, 0.0)), duration=0.1)
    s.settle.duration = 0.05
    sim = s.build(threads=1)
    first = sim.boundary.moving_first
    assert np.array_equal(sim.boundary.x.numpy()[first:], sim.boundary.positions[first:])
    assert sim.boundary.time == 0.0 and sim.settle_steps > 0
    sim.run()
    moved = sim.boundary.x.numpy()[first:] - sim.boundary.positions[first:]
    assert np.allclose(moved, (V * 0.1, 0.0, 0.0), atol=1e-6) and sim.summary().max_escaped == 0
    sim.close()
