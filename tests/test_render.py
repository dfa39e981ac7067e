"""Pictures of a run without Blender: ``warp-pcisph preview`` ray casts the surface (or splats the particles)
into a PNG; ``run --preview``; the PNG writer. The Blender commands are in tests/test_blender.py."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pxr")

from warp_pcisph.cli import main  # noqa: E402
from warp_pcisph.export.usd import UsdExporter  # noqa: E402
from warp_pcisph.render.png import encode_png, linear_to_srgb, read_png, write_png  # noqa: E402
from warp_pcisph.render.preview import frame_camera, preview, read_frame  # noqa: E402
from warp_pcisph.surface import SurfaceReconstructor  # noqa: E402
from warp_pcisph.util.frame import Box, Frame, SceneGeometry  # noqa: E402

S = 0.02
W, H = 320, 180


def write(path, surface: bool, frames: int = 2):
    """A block of water (12 x 10 x 10 particles) in the left of a 1 x 0.6 x 0.6 m tank, moving right at 1 m/s."""
    geo = SceneGeometry("block", Box((0.0, 0.0, 0.0), (1.0, 0.6, 0.6)), (), S / 2, np.zeros((0, 3), np.float32), 20.0)
    axes = [(np.arange(k) + 0.5) * S for k in (12, 10, 10)]
    x0 = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32) + [0.05, 0.0, 0.2]
    n = len(x0)
    v = np.tile(np.array([1.0, 0.0, 0.0], np.float32), (n, 1))
    with UsdExporter(path, geo, surface=SurfaceReconstructor(S) if surface else None) as ex:
        for k in range(frames):
            ex.write_frame(Frame(k, k / 20.0, x0 + v * (k / 20.0), v, np.full(n, 1000.0, np.float32),
                                 np.zeros(n, np.float32), np.arange(n, dtype=np.int32)))
    return x0 + v * ((frames - 1) / 20.0)


def pixel_of(points, scene) -> tuple[int, int]:
    cam = frame_camera(scene.lo, scene.hi, W / H)
    col, row, _ = cam.project(np.asarray(points, np.float64).reshape(-1, 3), W, H)
    return int(round(row[0])), int(round(col[0]))


@pytest.mark.parametrize("surface", [True, False], ids=["surface", "particles"])
def test_preview_shows_water_where_the_particles_are(tmp_path, surface):
    """The last frame's picture: at the block's centre the pixel is water (blue over red: the ray-cast surface,
    or the splatted particles coloured by speed), far from it the background or a wall; the image is not blank."""
    path = tmp_path / "b.usd"
    x = write(path, surface)
    out = tmp_path / "b.png"
    scene = preview(path, out, width=W, height=H)
    img = read_png(out).astype(int)
    assert img.shape == (H, W, 3) and scene.index == 1 and len(scene.positions) == len(x)
    assert img.std() > 10  # not blank
    r, c = pixel_of(x.mean(axis=0), scene)
    block = img[r - 2:r + 3, c - 2:c + 3].reshape(-1, 3).mean(axis=0)
    assert block[2] > block[0] + 20, block  # water: blue (surface) or viridis of 1 m/s (teal-blue)
    away = pixel_of([0.9, 0.55, 0.5], scene)  # top right of the tank: no water
    assert abs(img[away][2] - block[2]) + abs(img[away][0] - block[0]) > 30, (img[away], block)
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_preview_from_the_command_line_and_after_a_run(tmp_path, capsys):
    path = tmp_path / "b.usd"
    write(path, surface=True)
    assert main(["preview", str(path), "-o", str(tmp_path / "p.png"), "--frame", "0", "--width", "64",
                 "--height", "48"]) == 0
    assert read_png(tmp_path / "p.png").shape == (48, 64, 3)
    assert "frame 0, 1200 particles, 64x48" in capsys.readouterr().out
    assert main(["preview", str(path), "-o", str(tmp_path / "p.jpg")]) == 2
    assert main(["preview", str(path), "--frame", "5"]) == 2
    err = capsys.readouterr().err
    assert "-o: " in err and "must end in .png" in err and "--frame: 5 is not a frame" in err and "(0..1)" in err
    assert not (tmp_path / "p.jpg").exists()


@pytest.mark.subprocess
def test_run_writes_a_preview_of_its_last_frame(tmp_path):
    from test_cli import cli

    proc = cli("run", "dam_break", "--spacing", "0.08", "--duration", "0.1", "--threads", "1", "--quiet",
               "--out", "d.usd", "--preview", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert f"preview: {tmp_path / 'd.png'}" in proc.stdout or "preview: d.png" in proc.stdout
    img = read_png(tmp_path / "d.png")
    assert img.shape == (540, 960, 3) and img.std() > 10
    assert read_frame(tmp_path / "d.usd").index == 3


def test_png_writer_round_trip_and_srgb(tmp_path):
    rgb = np.random.default_rng(1).integers(0, 256, (7, 5, 3), dtype=np.uint8)
    (tmp_path / "a.png").write_bytes(encode_png(rgb))
    np.testing.assert_array_equal(read_png(tmp_path / "a.png"), rgb)
    assert linear_to_srgb(np.array([0.0, 0.214, 1.0, 2.0])) == pytest.approx([0.0, 0.5, 1.0, 1.0], abs=1e-3)
    write_png(tmp_path / "b.png", np.full((2, 3, 3), 0.2158, np.float32))  # sRGB 128/255
    assert (read_png(tmp_path / "b.png") == 128).all()


def test_blender_commands_without_blender_say_what_to_install(tmp_path, monkeypatch, capsys):
    """Without bpy and without a blender executable, ``blender`` and ``render`` stop with one line (exit 2)
    naming the extra, and write nothing."""
    import importlib.util
    import shutil

    path = tmp_path / "b.usd"
    write(path, surface=False, frames=1)
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "bpy" else real(name, *a))
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert main(["blender", str(path), "-o", str(tmp_path / "s.blend")]) == 2
    assert main(["render", str(path), "-o", str(tmp_path / "v.mp4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("pip install 'warp-pcisph[blender]'" in line for line in err), err
    assert main(["render", str(path), "-o", str(tmp_path / "v.avi")]) == 2
    assert "must end in .png or .mp4" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.usd", "b.usd.frames"]
