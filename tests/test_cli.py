"""The command line: exit codes, one-line errors, stats file, summary, scenes listing."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def cli(*args, cwd=None, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "warp_pcisph", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=timeout)


def _one_line_error(proc, code, fragment):
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and not ln.startswith(("Warp ", "   "))]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert fragment in lines[0], lines[0]


@pytest.mark.subprocess
def test_scenes_lists_every_builtin():
    proc = cli("scenes")
    assert proc.returncode == 0
    names = [ln.split()[0] for ln in proc.stdout.splitlines()]
    assert names == ["dam_break", "dam_break_2d", "drop", "glass", "hydrostatic_cylinder", "hydrostatic_tank",
                     "hydrostatic_tank_2d", "mesh_obstacle", "obstacle", "paddle", "spheric2"]
    assert all(len(ln.split(None, 1)) == 2 for ln in proc.stdout.splitlines())


BAD_INPUTS = [
    (["run", "no_such_scene"], "scene: unknown scene 'no_such_scene'"),
    (["run", "--spacing", "0"], "--spacing: must be a finite number > 0, got '0'"),
    (["run", "--spacing", "nan"], "--spacing: must be a finite number > 0, got 'nan'"),
    (["run", "--fps", "abc"], "--fps: expected a number, got 'abc'"),
    (["run", "--method", "sph"], "--method: invalid choice: 'sph'"),
    (["run", "--eta", "2"], "pcisph.eta: must be < 1"),
    (["run", "--threads", "0"], "--threads: must be >= 1"),
    (["run", "--bogus"], "unrecognized arguments: --bogus"),
    (["run", "missing_dir/scene.py"], "scene: file 'missing_dir/scene.py' does not exist"),
    (["run", "--stats", "/no/such/dir/s.jsonl", "--no-out"], "--stats: folder '/no/such/dir' does not exist"),
    (["run", "--out", "/no/such/dir/x.usd"], "--out"),
    (["run", "--out", "x.txt"], "--out"),
    (["run", "--device", "tpu:7", "--no-out"], "device: 'tpu:7'"),
    (["info", "/no/such/file.usd"], "file: '/no/such/file.usd' does not exist"),
]


@pytest.mark.subprocess
@pytest.mark.parametrize("args, fragment", BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_bad_input_exits_2_with_one_line(tmp_path, args, fragment):
    proc = cli(*args, cwd=tmp_path)
    _one_line_error(proc, 2, fragment)
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def _scene_file(tmp_path, body):
    path = tmp_path / "bad.py"
    path.write_text("from warp_pcisph import Scene\n" + body)
    return path


@pytest.mark.subprocess
@pytest.mark.parametrize(
    "body, fragment",
    [
        ("def make_scene():\n    raise RuntimeError('boom')\n", "make_scene() failed: RuntimeError: boom"),
        ("import nonexistent_module_xyz\n", "failed to load: ModuleNotFoundError"),
        ("x = 1\n", "defines neither make_scene() nor scene"),
        ("def make_scene():\n    s = Scene(spacing=0.05)\n    s.set_tank((0,0,0),(1,1,1))\n"
         "    s.add_fluid_block((0.5,0,0),(1.5,0.5,0.5))\n    return s\n",
         "fluid_blocks[0]: [(0.5, 0, 0), (1.5, 0.5, 0.5)] is not inside the tank"),
        ("def make_scene():\n    s = Scene(spacing=0.05)\n    s.set_tank((0,0,0),(1,1,1))\n"
         "    s.add_fluid_block((0,0,0),(0.5,0.5,0.5))\n    s.add_obstacle_box((0.2,0,0),(0.3,0.3,0.3))\n"
         "    return s\n",
         "obstacles[0]"),
    ],
)
def test_bad_scene_script_exits_2(tmp_path, body, fragment):
    path = _scene_file(tmp_path, body)
    proc = cli("run", str(path), "--no-out", cwd=tmp_path)
    _one_line_error(proc, 2, fragment)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.py"]


@pytest.mark.subprocess
def test_run_writes_stats_and_summary(tmp_path):
    stats = tmp_path / "s.jsonl"
    proc = cli("run", "dam_break", "--spacing", "0.06", "--duration", "0.1", "--fps", "20", "--stats", str(stats),
               "--no-out", "--quiet", "--threads", "1", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = proc.stdout.strip().splitlines()[-1]
    assert ("fluid" in summary and "steps" in summary and "mean iterations" in summary and "escaped 0" in summary
            and "wall" in summary)
    recs = [json.loads(ln) for ln in stats.read_text().splitlines()]
    assert len(recs) >= 2
    for key in ("t", "dt", "iterations", "density_error_max", "density_error_mean", "fluid_particles", "escaped",
                "wall_s"):
        assert key in recs[0]
    assert recs[-1]["t"] == pytest.approx(0.1, abs=1e-12)
    assert abs(sum(r["dt"] for r in recs) - 0.1) < 1e-9
    assert all(r["fluid_particles"] == 1000 for r in recs)  # 10^3 particles at 0.06 m
    assert all(r["iterations"] >= 3 for r in recs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.jsonl"]  # --no-out wrote no USD


@pytest.mark.subprocess
def test_run_default_writes_usd_named_after_the_scene(tmp_path):
    proc = cli("run", "hydrostatic_tank", "--spacing", "0.1", "--duration", "0.1", "--fps", "20", "--quiet",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "hydrostatic_tank.usd").is_file()
    info = cli("info", "hydrostatic_tank.usd", cwd=tmp_path)
    assert info.returncode == 0, info.stderr
    assert "3" in info.stdout  # 3 frames: 0, 1, 2


@pytest.mark.subprocess
def test_divergence_exits_3_and_keeps_frames(tmp_path):
    script = tmp_path / "blowup.py"
    script.write_text(
        "from warp_pcisph import Scene\n"
        "def make_scene():\n"
        "    s = Scene(spacing=0.05, method='wcsph', duration=1.0, fps=50)\n"
        "    s.wcsph.stiffness = 10.0\n"  # far too soft: the column collapses into itself
        "    s.time.dt = 0.02\n"
        "    s.set_tank((0, 0, 0), (1, 1, 1))\n"
        "    s.add_fluid_block((0, 0, 0), (0.5, 0.8, 0.5))\n"
        "    return s\n"
    )
    proc = cli("run", str(script), "--out", "b.usd", "--quiet", cwd=tmp_path)
    assert proc.returncode == 3, (proc.returncode, proc.stderr)
    assert "simulation diverged at step" in proc.stderr and "t = " in proc.stderr
    assert "Traceback" not in proc.stderr
    from pxr import Usd

    stage = Usd.Stage.Open(str(tmp_path / "b.usd"))
    assert stage is not None and stage.GetEndTimeCode() >= 0


@pytest.mark.subprocess
@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_interrupted_run_keeps_finished_frames(tmp_path, sig, code):
    import signal
    import time

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "warp_pcisph", "run", "dam_break", "--spacing", "0.05", "--duration", "20", "--fps",
         "60", "--out", "x.usd", "--quiet"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    frames_dir = tmp_path / "x.usd.frames"
    deadline = time.time() + 240
    while time.time() < deadline:
        if frames_dir.is_dir() and len(list(frames_dir.glob("frame.*.usdc"))) >= 5:
            break
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(getattr(signal, sig))
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "interrupted at t = " in err and "Traceback" not in err
    kept = int(err.split("; ")[-1].split(" frames kept")[0])
    assert kept >= 4  # 5 frame files were seen; the newest may not be referenced by the root yet
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(tmp_path / "x.usd"))
    assert stage.GetEndTimeCode() == kept - 1
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Fluid"))
    for k in range(kept):
        assert len(inst.GetPositionsAttr().Get(k)) == 1728  # 12^3 particles at 0.05 m
