"""Every fault gets a clear answer, and no run reports success on wrong results.

Most cases call the command line in this process (``cli.main``), which is fast; the ones
about signals, native output or resource limits run it in a subprocess.
"""

from __future__ import annotations

import os
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from warp_pcisph import InputError, Scene, SimulationDiverged
from warp_pcisph.cli import main
from warp_pcisph.util.stats import StepStats

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--spacing", "0.1", "--duration", "0.2", "--fps", "10", "--threads", "1", "--quiet"]


def run_main(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str, fragment: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and fragment in lines[0], lines[0]
    return lines[0]


def popen(*args, cwd, **kw):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "warp_pcisph", *args], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _small_scene(**kw) -> Scene:
    s = Scene(**{"name": "small", "spacing": 0.1, "duration": 0.1, "fps": 10, **kw})
    s.set_tank((0, 0, 0), (1, 1, 1))
    s.add_fluid_block((0, 0, 0), (0.5, 0.5, 0.5))
    return s


# -- 1. wrong results are not a success ------------------------------------------------------
def test_escaped_fluid_ends_the_run_as_diverged(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["run", "--spacing", "0.1", "--duration", "1", "--fps", "10", "--dt", "0.1", "--threads", "1", "--quiet",
            "--out", "e.usd"]
    code, _, err = run_main(capsys, *args)
    assert code == 3
    # a 0.1 s step is above the viscous bound too: that warning may come first, on its own line
    err = "\n".join(ln for ln in err.splitlines() if not ln.startswith("warp-pcisph: warning: time.dt"))
    line = one_line(err, "fluid particles left the tank")
    assert "frames kept in" in line and "--allow-escape" in line
    code, out, _ = run_main(capsys, *args[:-2], "--no-out", "--allow-escape")  # asked for: it runs on
    escaped = re.search(r"escaped (\d+)", out)
    assert code == 0 and escaped and int(escaped.group(1)) > 100  # most of the 216 particles fell out
    # the Python API raises the same
    sc = _small_scene(duration=1.0)
    sc.tank = None
    sc.set_tank((0, 0, 0), (1.6, 0.67, 0.6))
    sc.time.dt = 0.1
    sim = sc.build(threads=1)
    with pytest.raises(SimulationDiverged, match="left the tank"):
        sim.run()
    sim.close()


def test_pcisph_step_problems():
    sim = _small_scene().build(threads=1)
    solver, eta = sim.solver, sim.scene.pcisph.eta

    def stats(converged, err):
        return StepStats(1e-3, 5, converged, err, err / 4, 0.0, 0.5, 0, 0)

    assert solver.step_problem(stats(True, eta)) is None
    assert "converged step" in solver.step_problem(stats(True, 2 * eta))
    assert solver.step_problem(stats(False, 0.04)) is None  # unconverged, but within max(10 eta, 5 %)
    assert "did not converge" in solver.step_problem(stats(False, 0.4))  # the 40 % of the report
    sim.close()


# -- 2. signals -------------------------------------------------------------------------------
SIGNAL_AT_IMPORT = """
import os, runpy, signal, sys
target, sig = sys.argv[1], getattr(signal, sys.argv[2])

class SignalOnImport:  # sends the signal to this process exactly when `target` is being imported
    def find_spec(self, name, path=None, target_=None):
        if name == target:
            sys.meta_path.remove(self)
            os.kill(os.getpid(), sig)
        return None

sys.meta_path.insert(0, SignalOnImport())
sys.argv = ["warp_pcisph"] + sys.argv[3:]
runpy.run_module("warp_pcisph", run_name="__main__", alter_sys=True)
"""


def _check_interrupted(proc, code, usd, what):
    try:
        _, err = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail(f"the signal {what} was ignored")
    assert proc.returncode == code, (what, proc.returncode, err)
    assert "Traceback" not in err and len([ln for ln in err.splitlines() if ln.strip()]) == 1, (what, err)
    if usd.exists():  # a valid file with every finished frame, or nothing
        from warp_pcisph.export.info import describe

        assert not describe(usd)["problems"], what


@pytest.mark.subprocess
def test_signal_during_imports_is_never_lost(tmp_path):
    """The report's cases, made deterministic: the signal lands while warp or pxr's Vt module is
    imported (pxr swallowed the exception a raising handler threw there, and the run exited 0)."""
    cases = [("warp", "SIGINT", 130), ("warp", "SIGTERM", 143), ("pxr.Vt._vt", "SIGTERM", 143),
             ("pxr.Vt._vt", "SIGINT", 130)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = []
    for k, (target, sig, code) in enumerate(cases):
        cmd = [sys.executable, "-c", SIGNAL_AT_IMPORT, target, sig, "run", "dam_break", *SMALL, "--duration", "30",
               "--out", f"i{k}.usd"]
        procs.append(subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True))
    for k, ((target, sig, code), p) in enumerate(zip(cases, procs)):
        _check_interrupted(p, code, tmp_path / f"i{k}.usd", f"{sig} while importing {target}")


@pytest.mark.subprocess
def test_signal_at_any_moment_of_the_start_is_never_lost(tmp_path):
    delays = [0.3, 0.7, 1.2]
    procs = []
    for k, d in enumerate(delays):
        p = popen("run", "dam_break", *SMALL, "--duration", "30", "--out", f"s{k}.usd", cwd=tmp_path)
        procs.append((p, time.monotonic() + d))
    for p, at in procs:
        time.sleep(max(0.0, at - time.monotonic()))
        p.send_signal(signal.SIGTERM)
    for k, (p, _) in enumerate(procs):
        _check_interrupted_or_default(p, tmp_path / f"s{k}.usd", delays[k])


def _check_interrupted_or_default(p, usd, delay):
    try:
        _, err = p.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail(f"the signal at {delay} s was ignored")
    # -SIGTERM: it came before the interpreter ran any of our code (Python's default action)
    assert p.returncode in (143, -signal.SIGTERM), (delay, p.returncode, err)
    assert "Traceback" not in err and len([ln for ln in err.splitlines() if ln.strip()]) <= 1, err
    if usd.exists():
        from warp_pcisph.export.info import describe

        assert not describe(usd)["problems"]


# -- 3. collisions ---------------------------------------------------------------------------
def test_roots_with_one_stem_keep_their_own_frames(tmp_path):
    from test_usd import Synthetic, write

    write(tmp_path / "x.usd", range(3), Synthetic(seed=1))
    write(tmp_path / "x.usdc", range(2), Synthetic(seed=2))
    from warp_pcisph.export.info import describe

    a, b = describe(tmp_path / "x.usd"), describe(tmp_path / "x.usdc")
    assert (a["frames"], b["frames"]) == (3, 2) and not a["problems"] and not b["problems"]
    assert (tmp_path / "x.usd.frames").is_dir() and (tmp_path / "x.usdc.frames").is_dir()


def test_a_second_writer_of_the_same_output_is_refused(tmp_path, capsys, monkeypatch):
    from test_usd import make_geometry

    from warp_pcisph.export.usd import UsdExporter

    monkeypatch.chdir(tmp_path)
    with UsdExporter(tmp_path / "same.usd", make_geometry()):
        code, _, err = run_main(capsys, "run", "hydrostatic_tank", *SMALL, "--out", "same.usd")
        assert code == 2
        one_line(err, f"is being written by another run (pid {os.getpid()}")
        with pytest.raises(InputError, match="another run"):
            UsdExporter(tmp_path / "same.usd", make_geometry())
    assert not (tmp_path / ".same.usd.lock").exists()  # released on close
    assert run_main(capsys, "run", "hydrostatic_tank", *SMALL, "--out", "same.usd")[0] == 0


# -- 4. write failures ------------------------------------------------------------------------
def test_stats_on_a_full_disk_exits_4_and_keeps_the_frames(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_main(capsys, "run", "hydrostatic_tank", *SMALL, "--out", "f.usd", "--stats", "/dev/full")
    assert code == 4
    line = one_line(err, "could not write '/dev/full': [Errno 28] No space left on device")
    from warp_pcisph.export.info import describe

    d = describe(tmp_path / "f.usd")
    assert "frames kept" in line and d["frames"] >= 1 and not d["problems"]


def _limit_file_size(nbytes):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))

    return limit


@pytest.mark.subprocess
@pytest.mark.parametrize("limit, frames_dir_left", [(200, False), (5000, True)])
def test_usd_write_failure_is_one_line_and_leaves_nothing_half_made(tmp_path, limit, frames_dir_left):
    """RLIMIT_FSIZE makes every write past ``limit`` bytes fail with EFBIG, as a full disk would:
    at 200 B the first layer fails (before start); at 5000 B the frame layers do (mid-run)."""
    p = popen("run", "dam_break", *SMALL, "--out", "y.usd", cwd=tmp_path, preexec_fn=_limit_file_size(limit))
    _, err = p.communicate(timeout=120)
    assert p.returncode == 4, err
    one_line(err, "could not write '")
    names = sorted(f.name for f in tmp_path.iterdir())
    assert not [n for n in names if n.startswith(".")], names  # no temp files, no lock
    if frames_dir_left:  # a valid root with the frames finished so far (none here)
        from warp_pcisph.export.info import describe

        assert describe(tmp_path / "y.usd")["frames"] == 0
        assert not [f for f in (tmp_path / "y.usd.frames").iterdir() if f.name.startswith(".")]
    else:
        assert names == [], names


def test_bench_and_validate_refuse_an_unwritable_place_before_running(tmp_path, capsys):
    """/proc cannot hold a file, not even for root: refused at once (2 or, as root, 4), not after the runs."""
    t0 = time.perf_counter()
    code, _, err = run_main(capsys, "bench", "--quick", "--json", "/proc/bench.json")
    assert code in (2, 4) and "'/proc" in one_line(err, "/proc")
    code, _, err = run_main(capsys, "validate", "--quick", "--out-dir", "/proc/vout")
    assert code in (2, 4) and "/proc" in one_line(err, "/proc")
    assert time.perf_counter() - t0 < 20


# -- 5. size ----------------------------------------------------------------------------------
def test_particle_count_is_estimated_and_refused_before_allocating(capsys):
    t0 = time.perf_counter()
    code, _, err = run_main(capsys, "run", "dam_break", "--spacing", "0.0005", "--no-out")
    assert code == 2
    line = one_line(err, "above max_particles = 10000000")
    assert "fluid" in line and "GiB" in line
    sc = _small_scene()
    sc.tank = None
    sc.set_tank((0, 0, 0), (1e6, 1e6, 1e6))
    with pytest.raises(InputError, match="max_particles"):
        sc.validate()
    sc = _small_scene()
    sc.spacing = 1e-300
    with pytest.raises(InputError, match="max_particles"):
        sc.validate()
    assert time.perf_counter() - t0 < 5.0
    sc = _small_scene()
    est = sc.estimate()
    sim = sc.build(threads=1)
    assert (est["fluid"], est["boundary"]) == (sim.model.fluid_count, sim.boundary.count)
    sim.close()
    sc.max_particles = 100
    with pytest.raises(InputError, match="max_particles = 100"):
        sc.validate()


def test_memory_above_what_is_available_is_refused(monkeypatch):
    import warp_pcisph.sim.scene as scene_mod

    monkeypatch.setattr(scene_mod, "available_memory", lambda: 10 * 2**20)
    with pytest.raises(InputError, match="GiB is available"):
        _small_scene().build(threads=1)


def test_boundary_sampling_uses_surface_memory_only():
    """Same points, same order as the former whole-volume grid, without allocating the volume."""
    import tracemalloc

    from warp_pcisph.boundary.sampling import _axis_samples, sample_box_surface, surface_sample_count
    from warp_pcisph.util.frame import Box

    def volume_version(lo, hi, s):
        axes = [_axis_samples(float(lo[d]), float(hi[d]), s) for d in range(3)]
        g = np.meshgrid(*axes, indexing="ij")
        on = np.zeros(g[0].shape, dtype=bool)
        for d in range(3):
            on |= True if len(axes[d]) <= 2 else (g[d] == axes[d][0]) | (g[d] == axes[d][-1])
        return np.stack([g[0][on], g[1][on], g[2][on]], axis=1).astype(np.float32)

    rng = np.random.default_rng(3)
    for _ in range(50):
        lo = rng.uniform(-1, 1, 3)
        hi = lo + rng.uniform(0.001, 1, 3)
        s = rng.uniform(0.03, 0.5)
        pts = sample_box_surface(lo, hi, s)
        np.testing.assert_array_equal(pts, volume_version(lo, hi, s))
        assert surface_sample_count(Box(tuple(lo), tuple(hi)), s) == len(pts)
    tracemalloc.start()
    pts = sample_box_surface((0, 0, 0), (6, 6, 6), 0.02)  # the report's 710 MiB case
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20 * pts.nbytes, (peak, pts.nbytes)


# -- 6. types ---------------------------------------------------------------------------------
BAD_FIELDS = [
    ("s.spacing = '0.05'", "spacing: expected a number, got '0.05'"),
    ("s.fps = '30'", "fps: expected a number"),
    ("s.duration = '1'", "duration: expected a number"),
    ("s.viscosity = '0.01'", "viscosity: expected a number"),
    ("s.gravity = '0,-9.8,0'", "gravity"),
    ("s.pcisph.eta = '0.01'", "pcisph.eta: expected a number"),
    ("s.time.dt = '0.001'", "time.dt: expected a number"),
    ("s.wcsph.stiffness = '1000'", "wcsph.stiffness: expected a number"),
    ("s.tank = ((0, 0, 0), (1, 1, 1))", "tank: expected a Box"),
    ("s.fluid_blocks = [((0, 0, 0), (0.5, 0.5, 0.5))]", "fluid_blocks[0]: expected a Box"),
    ("s.pcisph = None", "pcisph: expected a SolverPCISPH.Config, got None"),
    ("s.time = None", "time: expected a TimeStepConfig"),
    ("s.settle = None", "settle: expected a SettleConfig"),
    ("s.settle.duration = '0.3'", "settle.duration: expected a number"),
    ("s.reorder_interval = True", "reorder_interval: must be an integer"),
    ("s.max_particles = 1e9", "max_particles: must be an integer"),
    ("s.allow_escape = 'yes'", "allow_escape: expected True or False"),
]


@pytest.mark.parametrize("line, fragment", BAD_FIELDS, ids=[b[0] for b in BAD_FIELDS])
def test_wrong_field_types_are_one_line(tmp_path, capsys, line, fragment):
    script = tmp_path / "typed.py"
    script.write_text("from warp_pcisph import Scene\ndef make_scene():\n    s = Scene(spacing=0.1)\n"
                      "    s.set_tank((0, 0, 0), (1, 1, 1))\n    s.add_fluid_block((0, 0, 0), (0.5, 0.5, 0.5))\n"
                      f"    {line}\n    return s\n")
    # the flags write into the scene's configs (and replace a bad value of their own field)
    for extra in ([], ["--eta", "0.02", "--dt", "0.01"]) if "None" in line else ([],):
        code, _, err = run_main(capsys, "run", str(script), "--no-out", *extra)
        assert code == 2, err
        one_line(err, fragment)


# -- 7. threads -------------------------------------------------------------------------------
@pytest.mark.parametrize("n", ["1000000000", "99999999999999999999", str(4 * (os.cpu_count() or 1) + 1)])
def test_thread_count_is_bounded(capsys, n):
    code, _, err = run_main(capsys, "run", "--threads", n, "--no-out")
    assert code == 2
    one_line(err, f"--threads: at most {4 * (os.cpu_count() or 1)}")
    code, _, err = run_main(capsys, "bench", "--quick", "--threads", n)
    assert code == 2 and "--threads: at most" in err


def test_thread_count_is_bounded_in_python():
    with pytest.raises(InputError, match="threads: at most"):
        _small_scene().build(threads=10**9)


# -- 8. info on broken outputs ----------------------------------------------------------------
def _damage(frames_dir: Path, how: str) -> None:
    layer = frames_dir / "frame.000003.usdc"
    if how == "deleted frame":
        layer.unlink()
    elif how == "no manifest":
        (frames_dir / "manifest.usda").unlink()
    elif how == "no frames folder":
        import shutil

        shutil.rmtree(frames_dir)
    elif how == "zero-length":
        layer.write_bytes(b"")
    elif how == "truncated":
        layer.write_bytes(layer.read_bytes()[:300])
    elif how == "garbage":
        layer.write_bytes(np.random.default_rng(0).bytes(4000))


@pytest.mark.parametrize("how, fragment", [
    ("deleted frame", "frame layer 'frame.000003.usdc' is missing"),
    ("no manifest", "manifest"),
    ("no frames folder", "the root says 6 frames were written, 0 are readable"),
    ("zero-length", "frame layer 'frame.000003.usdc' is unreadable"),
    ("truncated", "frame layer 'frame.000003.usdc' is unreadable"),
    ("garbage", "frame layer 'frame.000003.usdc' is unreadable"),
])
def test_info_reports_a_damaged_output_and_exits_1(tmp_path, capsys, how, fragment):
    from test_usd import write

    from warp_pcisph.export.info import describe

    path = tmp_path / "d.usd"
    write(path, range(6))
    assert not describe(path)["problems"] and run_main(capsys, "info", str(path))[0] == 0
    _damage(tmp_path / "d.usd.frames", how)
    d = describe(path)
    assert any(fragment in p for p in d["problems"]), d["problems"]
    if how not in ("no manifest",):
        assert d["frames"] < 6
    code, out, err = run_main(capsys, "info", str(path))
    assert code == 1 and "Traceback" not in err
    assert "NOT WHOLE" in out and fragment in out


# -- 9, 10. output names ----------------------------------------------------------------------
@pytest.mark.parametrize("args, fragment", [
    (["--stats", "x.usd", "--out", "x.usd"], "--stats: "),
    (["--stats", "", "--no-out"], "--stats: '' is not a file path"),
    (["--out", ""], "--out: '' is not a file path"),
    (["--out", "a\nb.usd"], "control character"),
    (["--out", "n" * 245 + ".usd"], "--out: file name is 249 bytes long"),
    (["--out", "n" * 249 + ".usd"], "--out: file name is 253 bytes long"),
    (["--stats", "s\n.jsonl", "--no-out"], "control character"),
], ids=["stats-is-out", "empty-stats", "empty-out", "newline", "249", "253", "stats-newline"])
def test_bad_output_names_are_refused_before_writing(tmp_path, capsys, monkeypatch, args, fragment):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_main(capsys, "run", "hydrostatic_tank", *SMALL, *args)
    assert code == 2
    one_line(err, fragment)
    assert list(tmp_path.iterdir()) == []


# -- 11. sys.exit in a scene script -----------------------------------------------------------
@pytest.mark.parametrize("body", ["import sys\nsys.exit(0)\n", "import sys\ndef make_scene():\n    sys.exit(7)\n"])
def test_sys_exit_in_a_scene_is_a_scene_that_failed(tmp_path, capsys, body):
    script = tmp_path / "quits.py"
    script.write_text(body)
    code, _, err = run_main(capsys, "run", str(script), "--no-out")
    assert code == 2
    one_line(err, "called sys.exit(")


# -- 12. minor --------------------------------------------------------------------------------
def test_venv_is_ignored():
    assert ".venv/" in (ROOT / ".gitignore").read_text().split()


@pytest.mark.subprocess
def test_missing_cuda_is_one_line(tmp_path):
    import warp as wp

    if wp.is_cuda_available():
        pytest.skip("a CUDA device is present")
    p = popen("run", "hydrostatic_tank", *SMALL, "--no-out", "--device", "cuda", cwd=tmp_path)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2
    one_line(err, "device: 'cuda' is not available")


def test_scene_name_is_a_plain_file_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    script = tmp_path / "evil.py"
    script.write_text("from warp_pcisph import Scene\ndef make_scene():\n"
                      "    s = Scene(name='../../evil', spacing=0.1)\n"
                      "    s.set_tank((0, 0, 0), (1, 1, 1))\n    s.add_fluid_block((0, 0, 0), (0.5, 0.5, 0.5))\n"
                      "    return s\n")
    code, _, err = run_main(capsys, "run", str(script))
    assert code == 2
    one_line(err, "name: must be a plain file name")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evil.py"]


def test_pcisph_options_are_validated():
    """The solver's options are checked where they enter, naming the field."""
    for field, bad in (("warm_start", 1.0), ("warm_start", -0.1), ("warm_start", "0.5"), ("warm_start", float("nan")),
                       ("delta", "diagonal"), ("force_density", 1000.0)):
        sc = _small_scene()
        setattr(sc.pcisph, field, bad)
        with pytest.raises(InputError, match=f"pcisph.{field}"):
            sc.validate()


def test_edits_after_build_do_not_reach_the_simulation():
    sc = _small_scene(duration=0.2)
    sc.fps = 10
    sim = sc.build(threads=1)
    sc.fps, sc.duration, sc.spacing = 250.0, 5.0, 0.01
    sc.pcisph.eta = 0.5
    frames = []
    sim.add_frame_callback(lambda f: frames.append(f.index))
    sim.run()
    assert frames == [0, 1, 2] and sim.scene.pcisph.eta == 0.01
    sim.close()


@pytest.mark.parametrize("setup, fragment", [
    ("sc.pcisph.eta = 1e-12; sc.time.dt_max = 1.0; sc.time.dt_min = 1e-3", "pcisph.eta: the first time step would be"),
    ("sc.viscosity = 1e6", "viscosity: the first time step would be"),
])
def test_bad_input_found_at_the_first_step_is_bad_input(setup, fragment):
    sc = _small_scene()
    exec(setup, {"sc": sc})
    with pytest.raises(InputError, match=fragment) as err:
        sc.build(threads=1)
    assert "CFL" not in str(err.value)
