"""Checkpoint and resume: a resumed run's frames are bit-identical to an uninterrupted run's."""

from __future__ import annotations

import json
import signal
import time

import numpy as np
import pytest
from test_hardening import one_line, popen, run_main

import warp_pcisph as wps
from warp_pcisph import InputError, Simulation


def _scene(method="pcisph"):
    s = wps.load_scene("dam_break")
    s.spacing, s.duration, s.fps, s.method = 0.08, 0.4, 20.0, method
    return s


def _last_frame(sim):
    frames = []
    sim.add_frame_callback(frames.append)
    return frames


@pytest.mark.parametrize("method", ["pcisph", "wcsph", "dfsph"])
def test_python_resume_is_bit_identical(tmp_path, method):
    whole = _scene(method).build(threads=1)
    whole.run()
    x, v, summary = whole.positions(), whole.velocities(), whole.summary()
    whole.close()

    first = _scene(method).build(threads=1)
    first.run(duration=0.2)
    first.save_checkpoint(tmp_path / "a.checkpoint")
    first.close()
    resumed = Simulation.resume(tmp_path / "a.checkpoint")
    frames = _last_frame(resumed)
    resumed.run()
    assert [f.index for f in frames] == [5, 6, 7, 8]  # frame 4 (0.2 s) was emitted before the checkpoint
    assert np.array_equal(frames[-1].positions, x) and np.array_equal(resumed.velocities(), v)
    s = resumed.summary()
    assert ((s.steps, s.frames, s.max_compression, s.mean_iterations)
            == (summary.steps, summary.frames, summary.max_compression, summary.mean_iterations))
    resumed.close()


def _usd_positions(path, k):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    return np.asarray(UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Fluid")).GetPositionsAttr().Get(k))


RUN = ["run", "dam_break", "--spacing", "0.1", "--fps", "10", "--threads", "1", "--quiet"]


def test_cli_resume_appends_bit_identical_frames(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run_main(capsys, *RUN, "--duration", "0.4", "--out", "a.usd", "--stats", "a.jsonl")[0] == 0
    assert run_main(capsys, *RUN, "--duration", "0.2", "--out", "b.usd", "--stats", "b.jsonl",
                    "--checkpoint-every", "2")[0] == 0
    assert (tmp_path / "b.usd.checkpoint").is_file()
    code, out, err = run_main(capsys, "run", "--resume", "b.usd.checkpoint", "--duration", "0.4", "--quiet")
    assert code == 0, err
    assert "wrote" in out and "(5 frames at 10 fps" in out
    from warp_pcisph.export.info import describe

    d = describe(tmp_path / "b.usd")
    assert d["frames"] == 5 and not d["problems"]
    assert np.array_equal(_usd_positions(tmp_path / "b.usd", 4), _usd_positions(tmp_path / "a.usd", 4))
    a = [json.loads(ln) for ln in (tmp_path / "a.jsonl").read_text().splitlines()]
    b = [json.loads(ln) for ln in (tmp_path / "b.jsonl").read_text().splitlines()]
    assert [r["t"] for r in a] == [r["t"] for r in b] and [r["dt"] for r in a] == [r["dt"] for r in b]


def test_sigterm_writes_a_checkpoint_that_resumes_bit_identically(tmp_path):
    args = ["run", "dam_break", "--spacing", "0.05", "--fps", "20", "--threads", "1", "--quiet"]
    ref = popen(*args, "--duration", "0.5", "--out", "ref.usd", cwd=tmp_path)
    p = popen(*args, "--duration", "10", "--out", "x.usd", "--checkpoint-every", "1000", cwd=tmp_path)
    frames = tmp_path / "x.usd.frames"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None and len(list(frames.glob("frame.*.usdc"))) < 2:
        time.sleep(0.02)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143, err
    assert "checkpoint" in err and "Traceback" not in err
    r = popen("run", "--resume", "x.usd.checkpoint", "--duration", "0.5", "--quiet", cwd=tmp_path)
    _, rerr = r.communicate(timeout=120)
    assert r.returncode == 0, rerr
    assert ref.wait(timeout=120) == 0
    assert np.array_equal(_usd_positions(tmp_path / "x.usd", 10), _usd_positions(tmp_path / "ref.usd", 10))


def _checkpoint(tmp_path, capsys):
    assert run_main(capsys, *RUN, "--duration", "0.2", "--out", "c.usd", "--checkpoint-every", "1")[0] == 0
    return tmp_path / "c.usd.checkpoint"


def test_bad_checkpoints_are_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ck = _checkpoint(tmp_path, capsys)
    good = ck.read_bytes()

    def refused(fragment, *extra):
        code, _, err = run_main(capsys, "run", "--resume", str(ck), "--quiet", *extra)
        assert code == 2, err
        one_line(err, fragment)

    refused("not the scene", "hydrostatic_tank")  # another scene
    refused("--spacing: cannot be combined with --resume", "--spacing", "0.05")
    ck.write_bytes(good[: len(good) // 2])  # truncated
    refused("is not a readable checkpoint")
    ck.write_bytes(b"garbage" * 100)
    refused("is not a readable checkpoint")
    with _npz(good) as z:  # another version
        data = {k: z[k] for k in z.files}
    meta = json.loads(bytes(data["meta"]).decode())
    meta["version"] = "0.0.1"
    data["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with open(ck, "wb") as f:
        np.savez(f, **data)
    refused("was written by warp-pcisph 0.0.1")
    with pytest.raises(InputError, match="0.0.1"):
        Simulation.resume(ck)
    ck.write_bytes(good)  # its output was overwritten by another run
    assert run_main(capsys, *RUN, "--duration", "0.1", "--out", "c.usd")[0] == 0
    refused("written by another run")
    code, _, err = run_main(capsys, "run", "--resume", "missing.checkpoint")
    assert code == 2 and "does not exist" in err


def _npz(data: bytes):
    import io

    return np.load(io.BytesIO(data), allow_pickle=False)


def test_checkpoint_needs_an_output(capsys):
    code, _, err = run_main(capsys, *RUN, "--no-out", "--checkpoint-every", "2")
    assert code == 2 and "--checkpoint-every" in err
    code, _, err = run_main(capsys, *RUN, "--checkpoint-every", "0")
    assert code == 2 and "--checkpoint-every: must be >= 1" in err
