"""The free surface in the USD output: one mesh per frame in the frame layers, the Points
twin, the exporter's guarantees with a surface (validation, interrupts, flat memory),
``warp-pcisph surface`` and ``warp-pcisph pack``."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom, UsdValidation  # noqa: E402

from warp_pcisph.export.cache import mesh_cache, pack
from warp_pcisph.export.info import describe, format_description
from warp_pcisph.export.schema import FLUID_PATH, FLUID_POINTS_PATH, SURFACE_PATH
from warp_pcisph.export.usd import UsdExporter
from warp_pcisph.surface import SurfaceReconstructor, boundary_edge_count, mesh_volume
from warp_pcisph.util.frame import Box, Frame, SceneGeometry

REPO = pathlib.Path(__file__).resolve().parents[1]
S = 0.02
FPS = 20.0
VEL = np.array([0.3, 0.0, -0.2], dtype=np.float32)


def geometry() -> SceneGeometry:
    return SceneGeometry("block", Box((0.0, 0.0, 0.0), (1.0, 0.6, 0.6)), (Box((0.7, 0.0, 0.2), (0.8, 0.1, 0.3)),),
                         S / 2, np.zeros((0, 3), np.float32), FPS)


def block(nx=10, ny=8, nz=9) -> np.ndarray:
    axes = [(np.arange(k) + 0.5) * S + 0.0123 for k in (nx, ny, nz)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)


def frame(k: int, x0: np.ndarray) -> Frame:
    n = len(x0)
    return Frame(k, k / FPS, x0 + VEL * np.float32(k / FPS), np.tile(VEL, (n, 1)),
                 np.full(n, 1000.0, np.float32), np.full(n, 10.0 * k, np.float32), np.arange(n, dtype=np.int32))


def write(path, frames=4, surface=True, **kw):
    x0 = block()
    rec = SurfaceReconstructor(S) if surface else None
    with UsdExporter(path, geometry(), surface=rec, **kw) as ex:
        for k in range(frames):
            ex.write_frame(frame(k, x0))
    return x0


def validate(stage_or_layer):
    registry = UsdValidation.ValidationRegistry()
    ctx = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    return [e for e in ctx.Validate(stage_or_layer) if not e.HasNoError()]


def mesh_at(stage, k):
    m = UsdGeom.Mesh(stage.GetPrimAtPath(SURFACE_PATH))
    pts = np.asarray(m.GetPointsAttr().Get(k))
    counts = np.asarray(m.GetFaceVertexCountsAttr().Get(k))
    idx = np.asarray(m.GetFaceVertexIndicesAttr().Get(k)).reshape(-1, 3)
    return m, pts, counts, idx


def test_one_surface_mesh_per_frame(tmp_path):
    path = tmp_path / "s.usd"
    x0 = write(path, frames=4)
    stage = Usd.Stage.Open(str(path))
    n = len(x0)
    for k in range(4):
        m, pts, counts, idx = mesh_at(stage, k)
        assert len(idx) > 100 and np.all(counts == 3) and len(counts) == len(idx)
        assert boundary_edge_count(idx) == 0  # closed
        assert mesh_volume(pts, idx) == pytest.approx(n * S**3, rel=0.05)
        normals = np.asarray(m.GetNormalsAttr().Get(k))
        assert normals.shape == pts.shape and m.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
        speed = np.asarray(UsdGeom.PrimvarsAPI(m).GetPrimvar("speed").Get(k))
        np.testing.assert_allclose(speed, np.linalg.norm(VEL), rtol=1e-4)
        # the mesh moves with the particles
        centre = (x0 + VEL * np.float32(k / FPS)).mean(axis=0)
        np.testing.assert_allclose(pts.mean(axis=0), centre, atol=0.25 * S)
        ext = np.asarray(m.GetExtentAttr().Get(k))
        np.testing.assert_allclose(ext, [pts.min(0), pts.max(0)], atol=1e-6)
    # the topology is animated too: every frame layer holds all of it
    layer = Sdf.Layer.FindOrOpen(str(tmp_path / "s.usd.frames" / "frame.000002.usdc"))
    for name in ("points", "faceVertexCounts", "faceVertexIndices", "normals", "primvars:speed"):
        assert layer.ListTimeSamplesForPath(Sdf.Path(f"{SURFACE_PATH}.{name}")) == [2.0], name
    assert layer.customLayerData["surfaceTriangles"] == len(mesh_at(stage, 2)[3])
    d = describe(path)
    assert d["surface"]["frames"] == 4 and d["surface"]["triangles"]["min"] > 100
    assert SURFACE_PATH not in d["static_prims"]
    assert "surface      /World/FluidSurface (Mesh), 4 frames" in format_description(d)


def test_validation_passes_with_surface_and_twin(tmp_path):
    path = tmp_path / "v.usd"
    write(path, frames=3)
    stage = Usd.Stage.Open(str(path))
    problems = validate(stage)
    assert not problems, [(e.GetName(), e.GetMessage()) for e in problems]
    for layer_path in [path, *sorted((tmp_path / "v.usd.frames").iterdir())]:
        problems = validate(Sdf.Layer.FindOrOpen(str(layer_path)))
        assert not problems, (layer_path, [(e.GetName(), e.GetMessage()) for e in problems])


def test_points_twin_carries_the_attributes_for_blender(tmp_path):
    twin_path, plain_path = tmp_path / "twin.usd", tmp_path / "plain.usd"
    write(twin_path, frames=3, surface=False)
    write(plain_path, frames=3, surface=False, points_twin=False)
    stage = Usd.Stage.Open(str(twin_path))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath(FLUID_PATH))
    twin = UsdGeom.Points(stage.GetPrimAtPath(FLUID_POINTS_PATH))
    assert twin and inst.GetPurposeAttr().Get() == UsdGeom.Tokens.proxy
    assert twin.GetPurposeAttr().Get() == UsdGeom.Tokens.render
    assert twin.GetProxyPrimRel().GetTargets() == [Sdf.Path(FLUID_PATH)]
    for k in range(3):
        np.testing.assert_array_equal(np.asarray(twin.GetPointsAttr().Get(k)),
                                      np.asarray(inst.GetPositionsAttr().Get(k)))
        for name in ("density", "pressure", "speed", "displayColor"):
            a = UsdGeom.PrimvarsAPI(twin).GetPrimvar(name)
            b = UsdGeom.PrimvarsAPI(inst).GetPrimvar(name)
            assert a.GetInterpolation() == UsdGeom.Tokens.vertex
            np.testing.assert_array_equal(np.asarray(a.Get(k)), np.asarray(b.Get(k)))
    # crate stores an array written twice once: the twin costs (almost) nothing on disk
    size = {p: sum(f.stat().st_size for f in (tmp_path / f"{p}.usd.frames").glob("frame.*")) for p in ("twin", "plain")}
    assert size["twin"] < 1.02 * size["plain"], size
    assert not Usd.Stage.Open(str(plain_path)).GetPrimAtPath(FLUID_POINTS_PATH)


WRITER = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {repo!r}); sys.path.insert(0, {tests!r})
    from test_surface_usd import block, frame, geometry, S
    from warp_pcisph.export.usd import UsdExporter
    from warp_pcisph.surface import SurfaceReconstructor
    x0 = block()
    ex = UsdExporter({path!r}, geometry(), surface=SurfaceReconstructor(S))
    for k in range(100000):
        ex.write_frame(frame(k, x0))
        print("frame", k, flush=True)
    """
)


@pytest.mark.subprocess
def test_sigkill_keeps_every_finished_frames_mesh(tmp_path):
    path = tmp_path / "kill.usd"
    code = WRITER.format(repo=str(REPO), tests=str(REPO / "tests"), path=str(path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen, deadline = 0, time.monotonic() + 120
    while seen < 4:
        line = proc.stdout.readline()
        if not line or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"writer ended early: {proc.stderr.read()}")
        seen += line.startswith("frame")
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    count = describe(path)["frames"]
    assert count >= 4
    stage = Usd.Stage.Open(str(path))
    for k in range(count):
        _, pts, _, idx = mesh_at(stage, k)
        assert len(idx) > 100 and boundary_edge_count(idx) == 0, k
    assert not [e for e in validate(stage) if e.GetType() == UsdValidation.ValidationErrorType.Error]


MEMORY = textwrap.dedent(
    """
    import dataclasses, json, resource, sys
    sys.path.insert(0, {repo!r}); sys.path.insert(0, {tests!r})
    from test_surface_usd import block, frame, geometry, S, FPS
    from warp_pcisph.export.usd import UsdExporter
    from warp_pcisph.surface import SurfaceReconstructor
    x0 = block(14, 10, 12)
    with UsdExporter({path!r}, geometry(), surface=SurfaceReconstructor(S)) as ex:
        for k in range({frames}):
            # the block drifts back and forth: every frame a new mesh of about the same size
            ex.write_frame(dataclasses.replace(frame(k % 20, x0), index=k, time=k / FPS))
            if k == 9:
                warm = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({{"warm_kib": warm, "peak_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}}))
    """
)


@pytest.mark.subprocess
def test_memory_stays_flat_with_a_surface(tmp_path):
    """10 vs 120 frames of 1,680 particles with a ~20k-triangle surface per frame (~0.9 MB of
    mesh arrays each): keeping them would cost ~100 MiB; the bound is 15 MiB of peak RSS."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", MEMORY.format(repo=str(REPO), tests=str(REPO / "tests"), frames=f,
                                                 path=str(tmp_path / f"m{f}.usd"))],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        for f in (10, 120)
    ]
    res = []
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
        res.append(json.loads(out.strip().splitlines()[-1]))
    small, large = res
    assert (large["peak_kib"] - small["peak_kib"]) / 1024 < 15, res
    assert describe(tmp_path / "m120.usd")["surface"]["frames"] == 120


def test_mesh_an_existing_cache_and_pack_it(tmp_path):
    src = tmp_path / "cache.usd"
    x0 = write(src, frames=3, surface=False)
    out = tmp_path / "meshed.usd"
    assert mesh_cache(src, out, SurfaceReconstructor(S)) == 3
    stage = Usd.Stage.Open(str(out))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath(FLUID_PATH))
    for k in range(3):
        np.testing.assert_array_equal(np.asarray(inst.GetPositionsAttr().Get(k)), frame(k, x0).positions)
        _, pts, _, idx = mesh_at(stage, k)
        assert mesh_volume(pts, idx) == pytest.approx(len(x0) * S**3, rel=0.05)
    assert stage.GetTimeCodesPerSecond() == FPS
    assert stage.GetPrimAtPath("/World/Obstacles/Obstacle_00")
    # one self-contained file: usdz (default name) and a flattened crate layer
    for target in (None, tmp_path / "flat.usdc"):
        packed = pack(out, target)
        assert packed.is_file() and packed.suffix in (".usdz", ".usdc")
        p = Usd.Stage.Open(str(packed))
        pinst = UsdGeom.PointInstancer(p.GetPrimAtPath(FLUID_PATH))
        assert pinst.GetPositionsAttr().GetTimeSamples() == [0.0, 1.0, 2.0]
        assert not Usd.ClipsAPI(pinst.GetPrim()).GetClips()  # baked: no clip files needed
        for k in range(3):
            np.testing.assert_array_equal(np.asarray(pinst.GetPositionsAttr().Get(k)), frame(k, x0).positions)
            assert len(mesh_at(p, k)[3]) == len(mesh_at(stage, k)[3])
    assert (tmp_path / "meshed.usdz").is_file()


def cli(*args, cwd=None, timeout=600):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "warp_pcisph", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=timeout)


@pytest.mark.slow
@pytest.mark.subprocess
def test_cli_run_surface_then_surface_and_pack(tmp_path):
    proc = cli("run", "dam_break", "--spacing", "0.06", "--duration", "0.1", "--fps", "20", "--threads", "1",
               "--quiet", "--surface", "--out", "db.usd", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    last = proc.stdout.strip().splitlines()[-1]
    assert "3 frames at 20 fps" in last and "Blender" in last
    assert any(ln.startswith("surface: ") for ln in proc.stdout.splitlines())
    d = describe(tmp_path / "db.usd")
    assert d["frames"] == 3 and d["surface"]["frames"] == 3
    # mesh a particle-only cache after the fact, with another cell size
    assert cli("run", "dam_break", "--spacing", "0.06", "--duration", "0.1", "--fps", "20", "--threads", "1",
               "--quiet", "--no-surface", "--out", "p.usd", cwd=tmp_path).returncode == 0
    assert describe(tmp_path / "p.usd")["surface"] is None
    proc = cli("surface", "p.usd", "--cell", "0.4", "--iso", "0.55", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Warp" not in proc.stderr
    d = describe(tmp_path / "p_surface.usd")
    assert d["frames"] == 3 and d["surface"]["frames"] == 3
    assert d["surface"]["cell_m"] == pytest.approx(0.4 * 0.06) and d["surface"]["iso"] == pytest.approx(0.55)
    proc = cli("pack", "p_surface.usd", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "p_surface.usdz").is_file()
    for args, fragment in ((["pack", "missing.usd"], "does not exist"), (["surface", "missing.usd"], "does not exist"),
                           (["pack", "p.usd", "x.txt"], "extension"), (["surface", "p.usd", "--cell", "0"], "--cell")):
        proc = cli(*args, cwd=tmp_path)
        assert proc.returncode == 2 and fragment in proc.stderr and "Traceback" not in proc.stderr, (args, proc.stderr)


def test_escaped_and_non_finite_particles_do_not_break_the_surface(tmp_path):
    x0 = block()
    rec = SurfaceReconstructor(S)
    with UsdExporter(tmp_path / "e.usd", geometry(), surface=rec) as ex:
        f = frame(0, x0)
        pos = f.positions.copy()
        pos[0] = (500.0, 500.0, 500.0)  # escaped far away: ignored by the surface, kept as a particle
        pos[1] = (np.nan, 0.0, 0.0)
        ex.write_frame(Frame(0, 0.0, pos, f.velocities, f.density, f.pressure, f.ids))
    stage = Usd.Stage.Open(str(tmp_path / "e.usd"))
    _, pts, _, idx = mesh_at(stage, 0)
    assert boundary_edge_count(idx) == 0 and pts.max() < 1.0
    assert len(UsdGeom.PointInstancer(stage.GetPrimAtPath(FLUID_PATH)).GetPositionsAttr().Get(0)) == len(x0)
    with pytest.raises(ValueError, match="blocks"):
        rec.reconstruct(np.array([[0.0, 0.0, 0.0], [500.0, 500.0, 500.0]], dtype=np.float32))


def rendered_prims(stage):
    """Prims a final-frame renderer draws: imageable, visible, purpose default or render."""
    out = []
    for prim in stage.Traverse():
        img = UsdGeom.Imageable(prim)
        if not img or prim.IsA(UsdGeom.Xform) or prim.IsA(UsdGeom.Scope):
            continue
        if img.ComputePurpose() in (UsdGeom.Tokens.default_, UsdGeom.Tokens.render) and \
                img.ComputeVisibility() != UsdGeom.Tokens.invisible:
            out.append(prim)
    return out


def test_a_renderer_draws_the_water_surface_not_beads(tmp_path):
    """With a surface, no particle prim has a purpose a renderer draws (the twin is a guide, the instancer a
    proxy; both keep their arrays), and the surface carries the water material: a smooth dielectric with the
    IOR of water; the walls are clear glass. Without a surface the twin is what renders."""
    from pxr import UsdShade

    from warp_pcisph.export.static import GLASS_IOR, WATER_IOR

    path = tmp_path / "w.usd"
    x0 = write(path, frames=2)
    stage = Usd.Stage.Open(str(path))
    drawn = rendered_prims(stage)
    assert not [p for p in drawn if p.IsA(UsdGeom.Points) or p.IsA(UsdGeom.PointInstancer)], drawn
    assert stage.GetPrimAtPath(SURFACE_PATH) in drawn
    twin = UsdGeom.Points(stage.GetPrimAtPath(FLUID_POINTS_PATH))
    assert twin.GetPurposeAttr().Get() == UsdGeom.Tokens.guide and len(twin.GetPointsAttr().Get(1)) == len(x0)
    assert UsdGeom.PrimvarsAPI(twin).GetPrimvar("density").Get(1) is not None

    def inputs(prim):
        material = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
        shader = UsdShade.Shader(material.GetPrim().GetChild("PreviewSurface"))
        return material.GetPath().name, {i.GetBaseName(): i.Get() for i in shader.GetInputs()}

    name, water = inputs(stage.GetPrimAtPath(SURFACE_PATH))
    assert name == "Water" and water["ior"] == pytest.approx(1.33) and WATER_IOR == pytest.approx(1.33)
    assert water["roughness"] <= 0.05 and 0.0 < water["opacity"] < 0.5
    name, wall = inputs(stage.GetPrimAtPath("/World/Tank/Walls"))
    assert name == "Wall" and wall["ior"] == pytest.approx(GLASS_IOR) and wall["opacity"] <= 0.1
    assert wall["roughness"] < 0.1

    plain = tmp_path / "p.usd"
    write(plain, frames=1, surface=False)
    stage = Usd.Stage.Open(str(plain))
    assert [p.GetPath() for p in rendered_prims(stage) if p.IsA(UsdGeom.Points)] == [Sdf.Path(FLUID_POINTS_PATH)]


def test_obstacle_meshes_keep_their_scene_names(tmp_path):
    """Prim names come from the scene's ``name=``: made valid identifiers and unique."""
    from warp_pcisph.export.static import mesh_prim_names
    from warp_pcisph.geometry.meshes import TriMesh

    def mesh(name):
        return TriMesh(name, np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.int32), False, "test")

    names = ["pillar", "pillar", "2 rocks", "Obstacle_00", "", "Pillar", "a-b.c"]
    assert mesh_prim_names([mesh(n) for n in names]) == ["pillar", "pillar_1", "__rocks", "Mesh_Obstacle_00",
                                                          "Mesh_04", "Pillar", "a_b_c"]
