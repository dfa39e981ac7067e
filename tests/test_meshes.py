"""Triangle-mesh geometry (static meshes): reading, placing, refusing bad meshes,
boundary sampling, fills, the escape test, and runs with numbers against the box geometry."""

import struct

import numpy as np
import pytest

import warp_pcisph as wps
from warp_pcisph.boundary import escape as ME
from warp_pcisph.boundary import mesh_sampling as MB
from warp_pcisph.boundary.sampling import obstacle_layer_box, wall_layer_offset
from warp_pcisph.geometry import meshes
from warp_pcisph.geometry.shapes import box_mesh, cylinder_mesh, sphere_mesh, write_obj
from warp_pcisph.util.frame import Box


def _write_stl(path, pts, tris, binary):
    tri = pts[tris]
    if binary:
        data = b"\0" * 80 + struct.pack("<I", len(tri))
        for t in tri:
            data += struct.pack("<12fH", 0, 0, 0, *t.reshape(-1), 0)
        path.write_bytes(data)
    else:
        rows = ["solid s"] + ["facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {x} {y} {z}\n" for x, y, z in t)
                              + "endloop\nendfacet" for t in tri]
        path.write_text("\n".join(rows + ["endsolid s"]))


def _write_usd(path, pts, tris, translate):
    from pxr import Gf, Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)  # unauthored, USD means centimetres
    UsdGeom.Xform.Define(stage, "/Root").AddTranslateOp().Set(Gf.Vec3d(*translate))
    UsdGeom.Mesh.Define(stage, "/Root/Other")  # an empty mesh that the prim path skips
    m = UsdGeom.Mesh.Define(stage, "/Root/Box")
    m.CreatePointsAttr([Gf.Vec3f(*map(float, p)) for p in pts])
    m.CreateFaceVertexCountsAttr([3] * len(tris))
    m.CreateFaceVertexIndicesAttr([int(i) for i in tris.reshape(-1)])
    stage.Save()


def test_every_reader_gives_the_same_closed_box(tmp_path):
    pts, tris = box_mesh((0, 0, 0), (1, 2, 3))
    write_obj(tmp_path / "b.obj", pts, tris)
    _write_stl(tmp_path / "a.stl", pts, tris, binary=False)
    _write_stl(tmp_path / "b.stl", pts, tris, binary=True)
    _write_usd(tmp_path / "b.usda", pts, tris, (10, 0, 0))
    split = (pts[tris].reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))  # every triangle its own corners
    sources = [(pts, tris), split, tmp_path / "b.obj", str(tmp_path / "a.stl"), tmp_path / "b.stl",
               f"{tmp_path / 'b.usda'}:/Root/Box"]
    for src in sources:
        m = meshes.place("m", src, translate=(-10, 0, 0) if "usda" in str(src) else (0, 0, 0))
        assert m.closed and m.volume() == pytest.approx(6.0, rel=1e-6) and m.area() == pytest.approx(22.0), src
        np.testing.assert_allclose([m.lo, m.hi], [(0, 0, 0), (1, 2, 3)], atol=1e-6)
    # inward-facing triangles are turned outward
    assert meshes.place("m", (pts, tris[:, ::-1])).volume() == pytest.approx(6.0)


def test_placement_scales_then_rotates_then_translates():
    m = meshes.place("m", box_mesh((0, 0, 0), (1, 1, 1)), translate=(1, 0, 0), rotate_deg=(0, 90, 0), scale=2.0)
    np.testing.assert_allclose([m.lo, m.hi], [(1, 0, -2), (3, 2, 0)], atol=1e-9)
    assert m.volume() == pytest.approx(8.0)


def _open_box():
    pts, tris = box_mesh((0.1, 0.1, 0.1), (0.3, 0.3, 0.3))
    return pts, tris[1:]


def _scene(dim=3):
    s = wps.Scene(spacing=0.05, dim=dim)
    s.set_tank((0, 0, 0), (1, 1, 1))
    s.add_fluid_block((0, 0, 0), (0.5, 0.5, 0.5))
    return s


BAD = [
    (lambda s: s.add_obstacle_mesh("nope.obj"), "obstacle_meshes[0]: file 'nope.obj' does not exist"),
    (lambda s: s.add_obstacle_mesh("shape.ply"), "obstacle_meshes[0]: 'shape.ply' is not a mesh file"),
    (lambda s: s.add_obstacle_mesh((np.array([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]]), [[0, 1, 2]])),
     "obstacle_meshes[0]: vertex 1 is not finite"),
    (lambda s: s.add_obstacle_mesh(box_mesh((0, 0, 0), (1, 1, 1)), scale=0.0),
     "obstacle_meshes[0].scale: every factor must be > 0"),
    (lambda s: s.add_obstacle_mesh(box_mesh((0, 0, 0), (1, 1, 1)), scale=(1, float("inf"), 1)),
     "obstacle_meshes[0].scale[1]: must be finite"),
    (lambda s: s.add_obstacle_mesh(box_mesh((0, 0, 0), (1, 1, 1)), translate=(0, 0)),
     "obstacle_meshes[0].translate: expected 3 numbers"),
    (lambda s: s.set_container_mesh(_open_box()),
     "container_mesh: mesh 'mesh' is not closed (3 edges not shared by exactly two triangles"),
    (lambda s: s.add_fluid_mesh(_open_box()), "fluid_meshes[0]: mesh 'mesh' is not closed"),
    (lambda s: s.add_obstacle_mesh(box_mesh((0.8, 0.8, 0.8), (1.2, 0.9, 0.9))).validate(),
     "obstacle_meshes[0]: mesh 'mesh' with bounds [(0.8, 0.8, 0.8), (1.2, 0.9, 0.9)] is not inside the tank"),
    (lambda s: s.set_container_mesh(box_mesh((0, 0, 0), (1, 1, 1))).validate(),
     "container_mesh: the scene has both a tank and a container mesh"),
    (lambda s: s.add_obstacle_mesh((np.zeros((3, 3)), [[0, 1, 2]])), "obstacle_meshes[0]: the mesh has zero area"),
    (lambda s: s.add_obstacle_mesh((np.eye(3), [[0, 1, 3]])),
     "obstacle_meshes[0]: a triangle refers to vertex 3, but the mesh has 3 vertices"),
]


@pytest.mark.parametrize("call, message", BAD, ids=[m.split(":")[1][:30] for _, m in BAD])
def test_bad_mesh_names_the_field(call, message):
    with pytest.raises(wps.InputError) as err:
        call(_scene())
    assert message in str(err.value)


def test_usd_prim_path_and_2d_are_checked(tmp_path):
    pts, tris = box_mesh((0, 0, 0), (1, 1, 1))
    _write_usd(tmp_path / "b.usd", pts, tris, (0, 0, 0))
    with pytest.raises(wps.InputError, match=r"obstacle_meshes\[0\]: prim '/Root/Nope' does not exist in"):
        _scene().add_obstacle_mesh(f"{tmp_path / 'b.usd'}:/Root/Nope")
    with pytest.raises(wps.InputError, match="container_mesh: meshes are 3D only, but this scene has dim = 2"):
        wps.Scene(dim=2).set_container_mesh(box_mesh((0, 0, 0), (1, 1, 1)))
    assert meshes.place("m", tmp_path / "b.usd").closed  # no prim path: the first mesh with faces (/Root/Box)


def test_box_mesh_samples_like_the_box_walls(device):
    s = 0.05
    m = meshes.place("m", box_mesh((0, 0, 0), (1, 1, 1)))
    pts = MB.sample_mesh_layer(m, MB.wp_mesh(m, "cpu"), s, False, "cpu")
    layer = obstacle_layer_box(Box((0, 0, 0), (1, 1, 1)), s)
    area = 2 * sum(a * b for a, b in ((0, 1), (1, 2), (0, 2))
                   for a, b in [(layer.hi[a] - layer.lo[a], layer.hi[b] - layer.lo[b])])
    # measured: 3,337 samples, 1.57 per s^2 (the lattice walls: 2,168, 1.02 per s^2)
    assert abs(len(pts) / (area / s**2) - MB.SAMPLES_PER_S2) < 0.05 * MB.SAMPLES_PER_S2
    np.testing.assert_allclose([pts.min(axis=0), pts.max(axis=0)], [layer.lo, layer.hi], atol=1e-5)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + 9 * np.eye(len(pts))
    assert d.min() >= MB.CULL_RADIUS * s * (1 - 1e-5) and d.min(axis=1).max() < 1.2 * s


@pytest.mark.parametrize("drop, shift", [(0.1, 0.0), (0.2, 0.03)])
def test_mesh_container_holds_a_dropped_block(device, drop, shift):
    """A 6 cm block falling 0.1-0.2 m onto the floor of a box given as a container mesh: with
    the old sampling (dart throwing at 0.765 s) both drops leaked particles through the floor
    (0.33 s and 0.33 s, particles found 0.17-0.19 m below it); the box tank's lattice walls hold
    them with 0.8 mm penetration."""
    s = 0.01
    sc = wps.Scene(name="drop", spacing=s, duration=0.5, fps=100.0)
    sc.set_container_mesh(box_mesh((0.0, 0.0, 0.0), (0.2, 0.5, 0.2)), name="box")
    sc.add_fluid_block((0.07 + shift, drop, 0.07), (0.13 + shift, drop + 0.06, 0.13))
    sim = sc.build(device=device, threads=1)
    sim.check_results = False
    lowest = []
    sim.add_step_callback(lambda r: lowest.append((r.escaped,
                                                   float(sim.state.x.numpy()[: sim.particle_count, 1].min()))))
    sim.run()
    assert max(e for e, _ in lowest) == 0
    assert min(y for _, y in lowest) > -0.4 * s  # measured -2.0 to -2.9 mm at the worst step
@pytest.mark.parametrize("mesh", [False, True])
def test_mesh_walls_start_the_fluid_at_rest_density(device, mesh):
    """The wall offset was derived for a lattice layer; the blue-noise layer of a box container mesh
    (ψ_b evening it out) gives the first fluid layer the same density: measured 0.9983 ρ0 (box tank 0.9999)."""
    s = 0.04
    sc = wps.Scene(spacing=s)
    if mesh:
        sc.set_container_mesh(box_mesh((0, 0, 0), (0.4, 0.5, 0.4)))
    else:
        sc.set_tank((0, 0, 0), (0.4, 0.5, 0.4))
    sc.add_fluid_block((0, 0, 0), (0.4, 0.28, 0.4))
    sim = sc.build(threads=1)
    x, rho = sim.model.initial_positions, sim.density()
    inner = np.minimum.reduce([x[:, 0], 0.4 - x[:, 0], x[:, 2], 0.4 - x[:, 2]]) > 2 * s
    assert abs(rho[inner & (np.abs(x[:, 1] - 0.5 * s) < 1e-4)].mean() / 1000.0 - 1) < 0.005

def test_thin_plate_is_sampled_in_its_mid_plane(device):
    s = 0.02
    m = meshes.place("m", box_mesh((0, 0.2, 0), (0.3, 0.21, 0.3)))
    pts = MB.sample_mesh_layer(m, MB.wp_mesh(m, "cpu"), s, False, "cpu")
    np.testing.assert_allclose(pts[:, 1], 0.205, atol=1e-5)  # 0.5 cm into a 1 cm plate, not 1.2 cm
    assert wall_layer_offset(s) > 0.01


def test_fluid_mesh_fills_a_sphere(device):
    s = 0.04
    sc = wps.Scene(spacing=s)
    sc.set_tank((0, 0, 0), (1, 1, 1))
    sc.add_fluid_mesh(sphere_mesh((0.5, 0.5, 0.5), 0.3, rings=24))
    sim = sc.build(threads=1)
    x = sim.model.initial_positions
    r = np.linalg.norm(x - 0.5, axis=1)
    assert r.max() < 0.3
    # lattice points inside: the water's volume is the sphere's (measured: N s^3 / V = 0.995)
    assert abs(len(x) * s**3 / (4 / 3 * np.pi * 0.3**3) - 1) < 0.02



def test_escape_grid_blocks_agree_with_every_cell_asked(device):
    import warp as wp

    m = meshes.place("m", sphere_mesh((0, 0, 0), 0.2, rings=12))
    wm = MB.wp_mesh(m, "cpu")
    s, depth = 0.01, wall_layer_offset(0.01)
    lo, cell, dims, labels, _ = ME.label_grid(m, wm, s, depth, "cpu")
    bdims = (dims + ME.BLOCK - 1) // ME.BLOCK
    near = wp.full(int(bdims.prod()), ME.LABEL_NEAR, dtype=wp.int8)
    brute = wp.zeros(int(dims.prod()), dtype=wp.int8)
    wp.launch(ME._label_cells, dim=int(dims.prod()), inputs=[wm.id, wp.vec3(*lo), cell, wp.vec3i(*dims.tolist()),
              0.5 * np.sqrt(3) * cell + depth, near, wp.vec3i(*bdims.tolist())], outputs=[brute])
    np.testing.assert_array_equal(labels, brute.numpy())
    assert set(np.unique(labels)) == {ME.LABEL_OUTSIDE, ME.LABEL_INSIDE, ME.LABEL_NEAR}

def test_escape_test_understands_meshes(device):
    sc = wps.Scene(spacing=0.04)
    sc.set_container_mesh(cylinder_mesh((0.2, 0, 0.2), 0.2, 0.5))
    sc.add_fluid_block((0, 0, 0), (0.4, 0.2, 0.4))
    sc.add_obstacle_mesh(sphere_mesh((0.2, 0.3, 0.2), 0.08))
    sim = sc.build(threads=1)
    assert sim.solver.tally(sim.state)[2] == 0
    x = sim.state.x.numpy()
    # inside the sphere; outside the cylinder but inside its bounding box; just outside the sphere (not escaped)
    x[:3] = [(0.2, 0.3, 0.2), (0.01, 0.1, 0.01), (0.2, 0.3, 0.2 + 0.08 + 0.005)]
    sim.state.x.assign(x)
    assert sim.solver.tally(sim.state)[2] == 2


def test_usd_export_writes_the_meshes(tmp_path, device):
    from pxr import Usd, UsdGeom

    from warp_pcisph.export.usd import UsdExporter

    sc = wps.Scene(name="m", spacing=0.05)
    sc.set_container_mesh(cylinder_mesh((0.2, 0, 0.2), 0.2, 0.5, segments=32), name="glass")
    sc.add_fluid_block((0, 0, 0), (0.4, 0.2, 0.4))
    sc.add_obstacle_mesh(sphere_mesh((0.2, 0.3, 0.2), 0.08, rings=8))
    sim = sc.build(threads=1)
    with UsdExporter(tmp_path / "m.usd", sim.geometry) as ex:
        ex.write_frame(sim.frame_data())
    stage = Usd.Stage.Open(str(tmp_path / "m.usd"))
    glass = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Container"))
    ball = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Obstacles/mesh"))  # an unnamed array mesh: its label
    assert len(glass.GetPointsAttr().Get()) == 66 and len(glass.GetFaceVertexCountsAttr().Get()) == 128
    assert glass.GetPrim().GetCustomDataByKey("name") == "glass"
    assert len(ball.GetFaceVertexIndicesAttr().Get()) == 3 * len(sc.obstacle_meshes[0].triangles)
    assert not stage.GetPrimAtPath("/World/Tank/Walls").IsValid()  # the container replaces the tank walls


# -- runs with numbers -----------------------------------------------------------------------------
def _front(mesh: bool):
    sc = wps.load_scene("obstacle")
    sc.spacing, sc.duration, sc.fps = 0.05, 0.3, 10
    if mesh:
        box = sc.obstacles.pop()
        sc.add_obstacle_mesh(box_mesh(box.lo, box.hi))
    sim = sc.build(threads=1)
    recs = []
    sim.add_step_callback(recs.append)
    sim.run()
    x = sim.positions()
    return x[:, 0].max(), x.mean(axis=0), max(r.escaped for r in recs)


def test_box_as_mesh_behaves_like_the_box_obstacle(device):
    (f_box, mean_box, esc_box), (f_mesh, mean_mesh, esc_mesh) = _front(False), _front(True)
    # measured at t = 0.3 s: front 1.2957 m (box) and 1.2924 m (mesh), 0.07 spacings apart
    assert abs(f_mesh - f_box) < 0.05
    assert np.abs(mean_mesh - mean_box).max() < 0.01
    assert esc_box == esc_mesh == 0


def _at_rest(container: bool):
    """A pool at rest for 2 s at s = 0.04 m: (sim, mean speed and largest 99th percentile over the
    frames of the last 0.5 s, most escaped, hydrostatic ratio of the 3 lowest layers away from the walls)."""
    s = 0.04
    sc = wps.load_scene("hydrostatic_cylinder" if container else "hydrostatic_tank")
    sc.spacing, sc.duration, sc.fps = s, 2.0, 30
    sim = sc.build(threads=1)
    recs, late = [], []
    sim.add_step_callback(recs.append)
    sim.add_frame_callback(lambda f: late.append(f) if f.time >= 1.5 else None)
    sim.run()
    speed = np.mean([np.linalg.norm(f.velocities, axis=1).mean() for f in late])
    p99 = max(np.percentile(np.linalg.norm(f.velocities, axis=1), 99) for f in late)
    x = np.mean([f.positions for f in late], axis=0)  # PCISPH's pressure swings from step to step: average
    p = np.mean([f.pressure for f in late], axis=0)
    if container:  # the clipped lattice slumps into the gap at the curved wall: depth from the volume
        inner, depth = np.hypot(x[:, 0] - 0.2, x[:, 2] - 0.2) < 0.2 - 2 * s, len(x) * s**3 / (np.pi * 0.2**2)
    else:
        inner, depth = np.minimum.reduce([x[:, 0], 0.4 - x[:, 0], x[:, 2], 0.4 - x[:, 2]]) > 2 * s, 0.28
    ratios = []
    for lo, hi in ((0.0, s), (s, 2 * s), (2 * s, 3 * s)):
        layer = inner & (x[:, 1] >= lo) & (x[:, 1] < hi)
        ratios.append(p[layer].mean() / (1000.0 * 9.81 * (depth - x[layer, 1])).mean())
    return sim, speed, p99, max(r.escaped for r in recs), late, np.array(ratios)


@pytest.fixture(scope="module")
def at_rest_pair():
    return _at_rest(False), _at_rest(True)


@pytest.mark.slow
def test_water_at_rest_in_a_cylinder_mesh_is_as_quiet_as_the_box_tank(at_rest_pair):
    # both settled before t = 0: mean speed over the last 0.5 s 1.78 mm/s (cylinder) against 1.21 (box), a ratio
    # of 1.47; before settling 7.3 against 3.8 (1.89) and 8.3 against 3.8 before the denser mesh sampling
    (_, box_speed, *_), (_, speed, *_) = at_rest_pair
    assert speed < 2.0 * box_speed


@pytest.mark.slow
def test_water_at_rest_in_a_cylinder_mesh_stays_at_rest(at_rest_pair):
    (_, box_speed, box_p99, box_esc, _, box_ratios), (sim, speed, p99, esc, late, ratios) = at_rest_pair
    # measured (mean speed over the 16 frames of the last 0.5 s of 2 s), with the published PCISPH and boundary
    # model (Config.paper()): box tank 0.0086 m/s, cylinder 0.0103 m/s; fastest 1 %: 0.035 / 0.044 m/s
    # (sqrt(g H) = 1.4 m/s); with the default model: box 0.0038 m/s, cylinder 0.0083 m/s; with the denser mesh
    # sampling (0.6 s) cylinder 0.0073 m/s;
    # both scenes settled before t = 0 (Scene.settle): box 0.0012 / 0.0067, cylinder 0.0018 / 0.0119 m/s
    assert speed < 0.005 and box_speed < 0.005
    assert p99 < 0.03 and box_p99 < 0.03
    # at the last frame, the tank-at-rest test's bounds (tests/test_physics.py); measured mean 1.42,
    # median 1.01, 99th percentile 5.6 mm/s
    last = np.linalg.norm(sim.velocities(), axis=1)
    assert last.mean() < 0.0025 and np.median(last) < 0.0018 and np.percentile(last, 99) < 0.012
    assert esc == box_esc == 0
    x = np.concatenate([f.positions for f in late] + [sim.positions()])
    assert np.hypot(x[:, 0] - 0.2, x[:, 2] - 0.2).max() < 0.2 and x[:, 1].min() > 0.0  # nothing outside the mesh
    # p / (ρ0 g depth) of the floor layer and the two above: measured box 1.088, 1.023, 1.035;
    # cylinder 1.118, 1.011, 1.054
    assert np.abs(ratios - 1).max() < 0.15 and np.abs(ratios - box_ratios).max() < 0.08, (ratios, box_ratios)


SHEET = (np.array([[0, 0.2, 0], [0.3, 0.2, 0], [0.3, 0.2, 0.3], [0, 0.2, 0.3]]), [[0, 1, 2], [0, 2, 3]])


@pytest.mark.parametrize("plate, top", [(box_mesh((0, 0.2, 0), (0.3, 0.21, 0.3)), 0.21), (SHEET, 0.2)],
                         ids=["plate", "open_sheet"])
def test_no_particle_passes_a_thin_plate(device, plate, top):
    # a 1 cm plate (or an open sheet, sampled on itself) across the whole tank at 2 cm spacing,
    # hit by water falling 9 cm (1.3 m/s)
    sc = wps.Scene(name="plate", spacing=0.02, duration=0.6, fps=20)
    sc.set_tank((0, 0, 0), (0.3, 0.6, 0.3))
    sc.add_obstacle_mesh(plate)
    sc.add_fluid_block((0, 0.3, 0), (0.3, 0.5, 0.3))
    assert sc.obstacle_meshes[0].closed == (top > 0.2)
    sim = sc.build(threads=1)
    lowest = []
    sim.add_frame_callback(lambda f: lowest.append(f.positions[:, 1].min()))
    recs = []
    sim.add_step_callback(recs.append)
    sim.run()
    # measured: the lowest particle centre stays at 0.2188 m above the plate (top 0.21 m), 0.2098 m above the sheet
    assert min(lowest) > top and max(r.max_speed for r in recs) > 1.2
    assert max(r.escaped for r in recs) == 0


def test_a_surge_does_not_cross_a_slanted_thin_wall(device):
    # a quasi-2D dam break slams into a 1 cm wall leaning 14 degrees, from floor to ceiling, at 2 cm spacing
    sc = wps.Scene(name="wall", spacing=0.02, duration=0.8, fps=20)
    sc.set_tank((0, 0, 0), (0.6, 0.4, 0.1))
    sc.add_fluid_block((0, 0, 0), (0.2, 0.3, 0.1))
    p, t = box_mesh((0, 0, 0), (1, 1, 1))
    sc.add_obstacle_mesh((np.stack([0.3 + 0.01 * p[:, 0] + 0.1 * p[:, 1], 0.4 * p[:, 1], 0.1 * p[:, 2]], axis=1), t))
    sim = sc.build(threads=1)
    past, recs = [], []
    sim.add_step_callback(recs.append)
    sim.add_step_callback(lambda r: past.append((sim.positions()[:, 0] - (0.31 + 0.25 * sim.positions()[:, 1])).max()))
    sim.run()
    # measured: the surge hits at up to 3.4 m/s; no centre gets closer than 1.38 cm to the far face
    assert max(r.max_speed for r in recs) > 2.5
    assert max(past) < 0.0 and max(r.escaped for r in recs) == 0

# -- command line ----------------------------------------------------------------------------------
HEAD = ("from warp_pcisph import Scene\nfrom warp_pcisph.geometry.shapes import box_mesh\ndef make_scene():\n"
        "    s = Scene(spacing=0.05)\n")
BAD_SCRIPTS = [
    ("    s.set_container_mesh((box_mesh((0,0,0),(1,1,1))[0], box_mesh((0,0,0),(1,1,1))[1][2:]))\n",
     "container_mesh: mesh 'mesh' is not closed"),
    ("    s.set_tank((0,0,0),(1,1,1))\n    s.add_obstacle_mesh('no_such.obj')\n",
     "obstacle_meshes[0]: file 'no_such.obj' does not exist"),
    ("    s.set_tank((0,0,0),(1,1,1))\n    s.add_obstacle_mesh(box_mesh((0.5,0,0),(1.5,0.2,0.2)), name='beam')\n",
     "obstacle_meshes[0]: mesh 'beam' with bounds [(0.5, 0, 0), (1.5, 0.2, 0.2)] is not inside the tank"),
    ("    s.set_tank((0,0,0),(1,1,1))\n    s.add_obstacle_mesh(box_mesh((0,0,0),(1,1,1)), scale=(1,0,1))\n",
     "obstacle_meshes[0].scale: every factor must be > 0"),
]


@pytest.mark.parametrize("body, fragment", BAD_SCRIPTS, ids=["open", "missing", "outside", "scale"])
def test_bad_mesh_script_exits_2_with_one_line(tmp_path, body, fragment):
    from test_cli import _one_line_error, cli

    (tmp_path / "bad.py").write_text(HEAD + body + "    s.add_fluid_block((0,0,0),(0.3,0.3,0.3))\n    return s\n")
    proc = cli("run", str(tmp_path / "bad.py"), "--no-out", cwd=tmp_path)
    _one_line_error(proc, 2, fragment)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.py"]


def test_mesh_scene_runs_from_the_command_line(tmp_path):
    from pxr import Usd
    from test_cli import cli

    proc = cli("run", "mesh_obstacle", "--spacing", "0.08", "--duration", "0.1", "--threads", "1", "--quiet",
               "--out", "m.usd", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    stage = Usd.Stage.Open(str(tmp_path / "m.usd"))
    assert stage.GetPrimAtPath("/World/Obstacles/wedge").GetCustomDataByKey("name") == "wedge"  # the scene's name
