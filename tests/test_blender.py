"""Blender reads the default output whole: the particle attributes, every frame, the surface
mesh, materials; and a packed file the same. Needs ``bpy`` (``pip install '.[blender]'``,
tested with bpy 5.0.1); skipped without it. bpy runs in a subprocess (tests/blender_import.py)
because it bundles its own OpenUSD and must not share a process with usd-core."""

from __future__ import annotations

import importlib.util
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

if importlib.util.find_spec("bpy") is None:
    pytest.skip("bpy (Blender as a Python module) is not installed", allow_module_level=True)
pytest.importorskip("pxr")
from pxr import Usd  # noqa: E402

from warp_pcisph.export.schema import FLUID_POINTS_PATH, SURFACE_PATH

REPO = pathlib.Path(__file__).resolve().parents[1]


def blender_import(path, frames, guides: bool = True) -> dict:
    """What Blender imports; ``guides`` ticks the importer's *Guide* option (the Points twin of a run with a
    surface is a guide)."""
    flags = ["--guides"] if guides else []
    proc = subprocess.run([sys.executable, str(REPO / "tests" / "blender_import.py"), str(path), *flags,
                           *map(str, frames)],
                          capture_output=True, text=True, timeout=600)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("JSON ")]
    assert proc.returncode == 0 and lines, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads(lines[-1][5:])


@pytest.fixture(scope="module")
def run_usd(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("blender")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-m", "warp_pcisph", "run", "dam_break", "--spacing", "0.06", "--duration",
                           "0.15", "--fps", "20", "--threads", "1", "--quiet", "--surface", "--out", "db.usd"],
                          cwd=tmp, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return tmp / "db.usd"


def expected(path, k):
    stage = Usd.Stage.Open(str(path))
    pts = stage.GetPrimAtPath(FLUID_POINTS_PATH)
    x = np.asarray(pts.GetAttribute("points").Get(k), dtype=np.float64)
    faces = len(stage.GetPrimAtPath(SURFACE_PATH).GetAttribute("faceVertexCounts").Get(k))
    dens = float(np.asarray(pts.GetAttribute("primvars:density").Get(k), dtype=np.float64).sum())
    return x, faces, dens


def check(got, path, frames):
    assert got["frame_start"] == 0 and got["frame_end"] == frames[-1]
    points = got["objects"]["FluidPoints"]
    assert points["type"] == "POINTCLOUD"
    assert {"density", "pressure", "speed", "velocity", "displayColor"} <= set(points["attributes"])
    assert "Fluid" not in got["objects"]  # the instancer is the proxy: Blender imports the render twin only
    assert got["objects"]["FluidSurface"]["type"] == "MESH" and "speed" in got["objects"]["FluidSurface"]["attributes"]
    assert got["objects"]["FluidSurface"]["materials"] == ["Water"]
    assert got["objects"]["Walls"]["materials"] == ["Wall"]
    for k in frames:
        x, faces, dens = expected(path, k)
        row = got["frames"][str(k)]
        assert row["FluidPoints"]["count"] == len(x)
        np.testing.assert_allclose(row["FluidPoints"]["position_sum"], x.sum(axis=0), rtol=1e-5)
        assert row["FluidPoints"]["density_sum"] == pytest.approx(dens, rel=1e-5)
        assert row["FluidSurface"]["faces"] == faces  # the mesh of that frame, topology included


@pytest.mark.subprocess
def test_blender_imports_the_default_output(run_usd):
    frames = [0, 1, 2, 3]
    check(blender_import(run_usd, frames), run_usd, frames)


@pytest.mark.subprocess
def test_a_default_import_renders_water_not_beads(run_usd):
    """Blender's default import (no option changed) of a run with a surface: no point cloud at all (the twin
    is a guide, the instancer a proxy), the surface with the Water material, whose Principled BSDF gets the
    USD's IOR 1.33 and opacity as Alpha (Blender's importer maps no transmission)."""
    got = blender_import(run_usd, [0, 2], guides=False)
    assert not [n for n, o in got["objects"].items() if o["type"] == "POINTCLOUD"], got["objects"]
    assert got["objects"]["FluidSurface"]["materials"] == ["Water"]
    assert not got["objects"]["FluidSurface"]["hide_render"]
    assert got["water"]["IOR"] == pytest.approx(1.33, abs=1e-6) and got["water"]["Alpha"] == pytest.approx(0.35)
    assert got["water"]["Roughness"] == pytest.approx(0.02) and got["water"]["Transmission Weight"] == 0.0
    assert got["frames"]["2"]["FluidSurface"]["faces"] == expected(run_usd, 2)[1]


@pytest.mark.subprocess
def test_blender_imports_a_packed_file_with_every_frame(run_usd):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-m", "warp_pcisph", "pack", str(run_usd)], env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    packed = run_usd.with_suffix(".usdz")
    frames = [0, 1, 2, 3]
    check(blender_import(packed, frames), run_usd, frames)


@pytest.mark.subprocess
def test_blender_imports_a_2d_run(tmp_path):
    """A 2D run opens in Blender with its particles in the z = 0 plane and every frame."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-m", "warp_pcisph", "run", "dam_break_2d", "--spacing", "0.03",
                           "--duration", "0.15", "--fps", "20", "--threads", "1", "--quiet", "--out", "d2.usd"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    path = tmp_path / "d2.usd"
    frames = [0, 1, 2, 3]
    check(blender_import(path, frames), path, frames)
    for k in frames:
        x, _, _ = expected(path, k)
        assert len(x) == 400 and np.all(x[:, 2] == 0.0)


JET = """
from warp_pcisph import Scene

def make_scene():
    sc = Scene(name="jet", spacing=0.05, duration=0.15, fps=20.0)
    sc.set_tank((0, 0, 0), (1.0, 0.6, 0.6))
    sc.add_fluid_block((0, 0, 0), (1.0, 0.1, 0.6))
    sc.add_emitter((0.2, 0.4, 0.3), (1, 0, 0), 0.1, 1.0)
    return sc
"""


@pytest.mark.subprocess
def test_blender_imports_a_run_whose_particle_count_grows(tmp_path):
    """With an emitter every frame has its own count (480, 492, 504, 516); Blender shows each frame's points."""
    (tmp_path / "jet.py").write_text(JET)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-m", "warp_pcisph", "run", "jet.py", "--threads", "1", "--quiet",
                           "--surface", "--out", "jet.usd"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    path = tmp_path / "jet.usd"
    frames = [0, 1, 2, 3]
    check(blender_import(path, frames), path, frames)
    assert [len(expected(path, k)[0]) for k in frames] == [480, 492, 504, 516]


@pytest.mark.subprocess
def test_blender_shows_the_moving_paddle_moving(tmp_path):
    """The paddle scene's obstacle imports as a mesh whose world transform follows the USD time samples:
    its world origin (the paddle's centre c + T) at frames 0, 3, 6 matches USD's within 1e-5 m (Blender
    turns Y-up into Z-up: USD (x, y, z) is Blender (x, -z, y))."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-m", "warp_pcisph", "run", "paddle", "--spacing", "0.05", "--duration",
                           "0.2", "--threads", "1", "--quiet", "--no-surface", "--out", "p.usd"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    from pxr import UsdGeom

    stage = Usd.Stage.Open(str(tmp_path / "p.usd"))
    xf = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Obstacles/Obstacle_00"))
    got = blender_import(tmp_path / "p.usd", [0, 3, 6])
    name = next(n for n in got["objects"] if n.startswith("Obstacle_00"))
    moved = []
    for k in (0, 3, 6):
        usd = np.asarray(xf.ComputeLocalToWorldTransform(Usd.TimeCode(k)))[3, :3]
        world = np.asarray(got["frames"][str(k)][name]["world"])
        blender = world[:3, 3]
        assert np.abs(blender - np.array([usd[0], -usd[2], usd[1]])).max() < 1e-5, (k, blender, usd)
        moved.append(usd[0])
    assert abs(moved[2] - moved[0] - 0.025) < 1e-6, moved  # 0.05 m x (0.2 s / 0.4 s ramp) x sin(π/2) by frame 6 (0.2 s)


BLEND_INFO = """
import json, sys
import bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
sc = bpy.context.scene
water = bpy.data.materials["Water"]
bsdf = next(n for n in water.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
print("JSON " + json.dumps({
    "fps": sc.render.fps / sc.render.fps_base, "frame_start": sc.frame_start, "frame_end": sc.frame_end,
    "camera": sc.camera.name if sc.camera else None, "lights": [o.name for o in sc.objects if o.type == "LIGHT"],
    "hidden": sorted(o.name for o in sc.objects if o.hide_render),
    "points": {o.name: sorted(a.name for a in o.data.attributes) for o in sc.objects if o.type == "POINTCLOUD"},
    "transmission": bsdf.inputs["Transmission Weight"].default_value, "ior": bsdf.inputs["IOR"].default_value}))
"""


def mp4_video(path) -> tuple[float, int]:
    """(frames per second, frame count) of an MP4's video track, read from its boxes (mdhd, stts)."""
    data = pathlib.Path(path).read_bytes()

    def boxes(start, end):
        while start + 8 <= end:
            size, kind = int.from_bytes(data[start:start + 4], "big"), data[start + 4:start + 8].decode("latin-1")
            yield kind, start + 8, start + size
            start += size

    def find(start, end, path_):
        for kind, a, b in boxes(start, end):
            if kind == path_[0]:
                return (a, b) if len(path_) == 1 else find(a, b, path_[1:])
        return None

    moov = find(0, len(data), ["moov"])
    for kind, a, b in boxes(*moov):
        if kind != "trak":
            continue
        hdlr = find(a, b, ["mdia", "hdlr"])
        if data[hdlr[0] + 8:hdlr[0] + 12] != b"vide":
            continue
        mdhd = find(a, b, ["mdia", "mdhd"])[0]
        timescale = int.from_bytes(data[mdhd + 12:mdhd + 16] if data[mdhd] == 0 else data[mdhd + 20:mdhd + 24], "big")
        stts = find(a, b, ["mdia", "minf", "stbl", "stts"])[0]
        n = int.from_bytes(data[stts + 4:stts + 8], "big")
        entries = [(int.from_bytes(data[stts + 8 + 8 * i:stts + 12 + 8 * i], "big"),
                    int.from_bytes(data[stts + 12 + 8 * i:stts + 16 + 8 * i], "big")) for i in range(n)]
        return timescale / entries[0][1], sum(c for c, _ in entries)
    raise AssertionError("no video track")


def cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "warp_pcisph", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.subprocess
def test_blender_command_makes_a_ready_blend(run_usd, tmp_path):
    """The .blend: the file's 20 fps and frames 0..3, a camera and a sun, the points' attributes there but the
    guides hidden from the render, the water made refracting (transmission 1, IOR 1.33)."""
    proc = cli("blender", run_usd, "-o", tmp_path / "s.blend")
    assert proc.returncode == 0, proc.stderr
    assert "20 fps, frames 0..3; points hidden: FluidPoints, Outline" in proc.stdout
    info = subprocess.run([sys.executable, "-c", BLEND_INFO, str(tmp_path / "s.blend")], capture_output=True,
                          text=True, timeout=600)
    got = json.loads(next(ln for ln in info.stdout.splitlines() if ln.startswith("JSON "))[5:])
    assert got["fps"] == 20 and (got["frame_start"], got["frame_end"]) == (0, 3)
    assert got["camera"] == "Camera" and got["lights"] == ["Sun"]
    assert got["hidden"] == ["FluidPoints", "Outline"]
    assert {"density", "pressure", "speed", "velocity"} <= set(got["points"]["FluidPoints"])
    assert got["transmission"] == 1.0 and got["ior"] == pytest.approx(1.33)


@pytest.mark.subprocess
def test_render_command_writes_a_video_at_the_files_fps(run_usd, tmp_path):
    """An MP4 of frames 0..3 at the file's 20 fps: 4 frames in its video track; and one frame as a PNG."""
    proc = cli("render", run_usd, "-o", tmp_path / "v.mp4", "--width", "96", "--height", "54", "--samples", "2")
    assert proc.returncode == 0, proc.stderr
    assert mp4_video(tmp_path / "v.mp4") == (20.0, 4)
    proc = cli("render", run_usd, "-o", tmp_path / "f.png", "--frames", "2", "--width", "96", "--height", "54",
               "--samples", "2")
    assert proc.returncode == 0, proc.stderr
    png = (tmp_path / "f.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and (int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")) \
        == (96, 54)
    bad = cli("render", run_usd, "-o", tmp_path / "x.png", "--frames", "2:9")
    assert bad.returncode == 2 and "--frames: '2:9' must be A:B or A with 0 <= A <= B <= 3" in bad.stderr


@pytest.mark.subprocess
def test_blender_keeps_the_scene_names(tmp_path):
    """An obstacle mesh added with name="pillar" (and a second one named the same) arrives in Blender as the
    objects "pillar" and "pillar_1"."""
    from warp_pcisph import Scene
    from warp_pcisph.export.usd import UsdExporter
    from warp_pcisph.geometry.shapes import box_mesh

    sc = Scene(name="names", spacing=0.05, duration=0.05, fps=20.0)
    sc.set_tank((0, 0, 0), (1.0, 0.6, 0.6))
    sc.add_fluid_block((0, 0, 0), (0.3, 0.3, 0.6))
    sc.add_obstacle_mesh(box_mesh((0.6, 0.0, 0.2), (0.7, 0.3, 0.3)), name="pillar")
    sc.add_obstacle_mesh(box_mesh((0.8, 0.0, 0.2), (0.9, 0.3, 0.3)), name="pillar")
    sim = sc.build(threads=1)
    with UsdExporter(tmp_path / "n.usd", sim.geometry) as ex:
        ex.write_frame(sim.frame_data())
    sim.close()
    got = blender_import(tmp_path / "n.usd", [0])
    assert {"pillar", "pillar_1"} <= set(got["objects"]), sorted(got["objects"])
