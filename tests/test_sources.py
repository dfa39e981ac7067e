"""Emitters and sinks: particle counts that change, ids that are never reused, mass accounted for."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_hardening import one_line, run_main

import warp_pcisph as wps
from warp_pcisph import InputError, Scene, Simulation
from warp_pcisph.sim.emitters import layer_offsets

S = 0.05


def jet_scene(dim=3, *, radius=5 * S, speed=1.0, duration=0.5, sink=False, block=False, **kw) -> Scene:
    """A jet along +x in zero gravity (it keeps its speed, so its layers stay one spacing apart)."""
    sc = Scene(name="jet", dim=dim, spacing=S, duration=duration, fps=20.0, gravity=(0.0, 0.0, 0.0))
    z = (0.6,) if dim == 3 else ()
    sc.set_tank((0, 0, *(0,) * (dim == 3)), (1.0, 0.6, *z))
    sc.add_emitter((0.1, 0.3, *(0.3,) * (dim == 3)), (1.0, 0.0, *(0.0,) * (dim == 3)), radius, speed, **kw)
    if block:
        sc.add_fluid_block((0.8, 0.0, *(0.0,) * (dim == 3)), (1.0, 0.1, *z))
    if sink:
        sc.add_sink((0.5, 0.0, *(0.0,) * (dim == 3)), (0.7, 0.6, *z))
    return sc


def test_disc_emitter_adds_speed_area_time_over_s3_particles():
    """A disc of radius 5 s at 1 m/s for 0.5 s: speed x pi r^2 x T / s^3 = 785.4 particles; 10 layers of 80 = 800
    (+1.9 %)."""
    sim = jet_scene().build(threads=1)
    sim.run()
    expected = 1.0 * math.pi * (5 * S) ** 2 * 0.5 / S**3
    assert sim.particle_count == sim.sources.emitted == 800
    assert abs(sim.particle_count / expected - 1.0) < 0.05
    x = sim.positions()
    # the layers never overlap: a lattice of the spacing moving at the jet's speed
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1) + np.eye(len(x))
    assert d.min() > 0.999 * S
    layers = np.unique(np.round(x[:, 0], 4))
    np.testing.assert_allclose(np.diff(layers), S, rtol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(sim.velocities() - [1.0, 0.0, 0.0], axis=1), 0.0, atol=1e-4)
    sim.close()


def test_square_and_2d_emitters_and_the_schedule():
    sq = jet_scene(shape="square", start=0.1, stop=0.3)
    assert len(layer_offsets(sq.emitters[0], S, 3)) == 100  # (2 r / s)^2
    sim = sq.build(threads=1)
    sim.run()
    assert sim.particle_count == 4 * 100  # t_k = 0.1, 0.15, 0.2, 0.25 (< stop)
    sim.close()
    two = jet_scene(dim=2)  # a segment of half-length 5 s: speed x length x T / s^2 = 100
    sim = two.build(threads=1)
    sim.run()
    expected = 1.0 * (2 * 5 * S) * 0.5 / S**2
    assert abs(sim.particle_count / expected - 1.0) < 0.05 and sim.particle_count == 100
    assert np.all(sim.positions()[:, 2] == 0.0)
    sim.close()


def test_sink_removes_everything_that_enters_and_ids_are_never_reused():
    sim = jet_scene(sink=True, block=True, duration=0.8).build(threads=1)
    initial = sim.particle_count
    seen: set[int] = set()
    gone: set[int] = set()
    in_sink_after_step = []
    prev = set(sim.ids().tolist())

    def check(rec):
        nonlocal prev
        ids = sim.ids()
        now = set(ids.tolist())
        assert len(now) == len(ids)  # unique
        new = now - prev
        assert not (new & gone) and (not new or min(new) > max(seen | prev))  # new ids are fresh ones
        gone.update(prev - now)
        seen.update(prev)
        prev = now
        x = sim.positions()
        in_sink_after_step.append(int(((x[:, 0] > 0.5) & (x[:, 0] < 0.7)).sum()))
        assert rec.fluid_particles == len(ids)

    sim.add_step_callback(check)
    s = sim.run()
    assert max(in_sink_after_step) == 0  # every particle whose centre entered the sink was removed that step
    assert s.removed == len(gone) > 0 and s.emitted == sim.sources.emitted
    assert s.emitted - s.removed == sim.particle_count - initial  # mass accounted for exactly
    assert s.fluid_particles == sim.particle_count and s.max_escaped == 0
    assert np.all(sim.ids()[sim.ids() < initial] == np.arange(initial))  # the block is untouched
    sim.close()


def test_emitter_and_sink_resume_bit_identically(tmp_path):
    def scene():
        sc = Scene(name="pour", spacing=S, duration=0.5, fps=20.0)
        sc.set_tank((0, 0, 0), (1.0, 0.6, 0.6))
        sc.add_fluid_block((0, 0, 0), (1.0, 0.1, 0.6))
        sc.add_emitter((0.15, 0.45, 0.3), (1.0, 0.0, 0.0), 0.1, 2.5)
        sc.add_sink((0.7, 0.15, 0.0), (1.0, 0.6, 0.6))
        return sc

    whole = scene().build(threads=1)
    whole.run()
    ref = whole.summary()
    x, ids = whole.positions(), whole.ids()
    whole.close()
    assert ref.emitted > 0 and ref.removed > 0
    first = scene().build(threads=1)
    first.run(duration=0.3)
    first.save_checkpoint(tmp_path / "p.checkpoint")
    first.close()
    resumed = Simulation.resume(tmp_path / "p.checkpoint")
    resumed.run()
    s = resumed.summary()
    assert np.array_equal(resumed.ids(), ids) and np.array_equal(resumed.positions(), x)
    assert ((s.steps, s.emitted, s.removed, s.fluid_particles)
            == (ref.steps, ref.emitted, ref.removed, ref.fluid_particles))
    resumed.close()


SCRIPT = """
from warp_pcisph import Scene

def make_scene():
    sc = Scene(name="jet", spacing=0.05, duration=0.3, fps=20.0)
    sc.set_tank((0, 0, 0), (1.0, 0.6, 0.6))
    sc.add_fluid_block((0, 0, 0), (1.0, 0.1, 0.6))
    sc.add_emitter({args})
    {extra}
    return sc
"""


def _script(tmp_path, args="(0.2, 0.4, 0.3), (1, 0, 0), 0.1, 1.0", extra=""):
    p = tmp_path / "jet.py"
    p.write_text(SCRIPT.format(args=args, extra=extra))
    return str(p)


def test_max_particles_refuses_what_the_emitters_would_add(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    script = _script(tmp_path)
    sc = wps.load_scene(script)
    sc.validate()
    est = sc.estimate()
    assert est["emitted"] == 7 * 12  # 6 layers by t = 0.25 s + the one due at 0.3 s (an upper bound), 12 per layer
    limit = est["fluid"] - est["emitted"] + est["boundary"] + est["emitted"] // 2
    code, out, err = run_main(capsys, "run", script, "--max-particles", str(limit), "--quiet", "--out", "j.usd")
    assert code == 2
    one_line(err, "max_particles: the emitters add 84 particles")
    assert not (tmp_path / "j.usd").exists()


@pytest.mark.parametrize("args,extra,field", [
    ("(0.2, 0.4, 0.3), (1, 0, 0), -0.1, 1.0", "", "emitters[0].radius: must be > 0"),
    ("(0.2, 0.4, 0.3), (1, 0, 0), 0.02, 1.0", "", "emitters[0].radius: must be at least one spacing"),
    ("(0.2, 0.4, 0.3), (1, 0, 0), 0.1, 0.0", "", "emitters[0].speed: must be > 0"),
    ("(0.2, 0.4, 0.3), (0, 0, 0), 0.1, 1.0", "", "emitters[0].direction: must be a non-zero vector"),
    ("(0.2, float('nan'), 0.3), (1, 0, 0), 0.1, 1.0", "", "emitters[0].center[1]: must be finite"),
    ("(0.2, 0.55, 0.3), (1, 0, 0), 0.1, 1.0", "", "emitters[0].center: the emitter at"),
    ("(0.2, 0.4, 0.3), (1, 0, 0), 0.1, 1.0, start=0.2, stop=0.1", "", "emitters[0].stop: must be > start"),
    ("(0.2, 0.4, 0.3), (1, 0, 0), 0.1, 1.0, shape='hex'", "", "emitters[0].shape"),
    ("(0.2, 0.4, 0.3), (1, 0, 0), 0.1, 1.0", "sc.add_sink((0.5, 0.2, 0), (0.52, 0.6, 0.6))",
     "sinks[0]: every side must be at least one spacing"),
    ("(0.2, 0.4, 0.3), (1, 0, 0), 0.1, 1.0", "sc.add_sink((0.5, 0.0, 0), (0.7, 0.6, 0.6))",
     "sinks[0]: (0.5, 0.0, 0.0)..(0.7, 0.6, 0.6) overlaps fluid_blocks[0]"),
])
def test_bad_emitter_and_sink_parameters_exit_2_naming_the_field(tmp_path, capsys, monkeypatch, args, extra, field):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_main(capsys, "run", _script(tmp_path, args, extra), "--quiet", "--out", "j.usd")
    assert code == 2, err
    one_line(err, field)
    assert not (tmp_path / "j.usd").exists()


def test_emitter_inside_the_container_mesh():
    from warp_pcisph.mesh_shapes import cylinder_mesh

    sc = wps.Scene(name="cup", spacing=0.01, duration=1.0)
    sc.set_container_mesh(cylinder_mesh((0.1, 0.0, 0.1), 0.1, 0.3, segments=48), name="glass")
    # inside the cylinder's bounding box, not the cylinder
    sc.add_emitter((0.04, 0.12, 0.04), (0.0, -1.0, 0.0), 0.03, 0.5)
    with pytest.raises(InputError, match=r"emitters\[0\].center: .* is not inside the container mesh"):
        sc.build(threads=1)


def test_run_with_an_emitter_exports_growing_frames_and_info_reports_the_range(tmp_path, capsys, monkeypatch):
    from pxr import Usd, UsdGeom

    from warp_pcisph.export.info import describe, format_description

    monkeypatch.chdir(tmp_path)
    code, out, err = run_main(capsys, "run", _script(tmp_path), "--threads", "1", "--quiet", "--out", "j.usd")
    assert code == 0, err
    stage = Usd.Stage.Open(str(tmp_path / "j.usd"))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Fluid"))
    counts, ids_all = [], []
    for k in range(7):
        pos, ids = inst.GetPositionsAttr().Get(k), np.asarray(inst.GetIdsAttr().Get(k))
        assert len(pos) == len(ids) == len(inst.GetProtoIndicesAttr().Get(k)) == len(inst.GetVelocitiesAttr().Get(k))
        assert len(np.unique(ids)) == len(ids)
        counts.append(len(pos))
        ids_all.append(ids)
    # 480 initial particles, then 12 per layer every 0.05 s (the frame interval): one layer per frame
    assert counts == [480 + 12 * k for k in range(7)]
    assert all(np.array_equal(a, b[: len(a)]) for a, b in zip(ids_all, ids_all[1:]))
    surf = stage.GetPrimAtPath("/World/FluidSurface")
    assert all(len(surf.GetAttribute("faceVertexCounts").Get(k)) > 0 for k in range(7))
    d = describe(tmp_path / "j.usd")
    assert d["particles"] == {"min": 480, "max": 552} and not d["problems"]
    assert "480..552 particles per frame" in format_description(d)


def test_emission_and_removal_are_bit_identical_for_any_thread_count():
    runs = []
    for threads in (1, 2):
        sim = jet_scene(sink=True, block=True, duration=0.6).build(threads=threads)
        s = sim.run()
        runs.append((sim.ids(), sim.positions(), s.emitted, s.removed))
        sim.close()
    (ids1, x1, e1, r1), (ids2, x2, e2, r2) = runs
    assert r1 > 0 and (e1, r1) == (e2, r2)
    assert np.array_equal(ids1, ids2) and np.array_equal(x1, x2)


def test_2d_sink():
    sim = jet_scene(dim=2, sink=True, block=True, duration=0.8).build(threads=1)
    initial = sim.particle_count
    s = sim.run()
    x = sim.positions()
    assert s.removed > 0 and s.emitted - s.removed == sim.particle_count - initial
    assert not ((x[:, 0] > 0.5) & (x[:, 0] < 0.7)).any() and s.max_escaped == 0
    sim.close()


def test_an_emitter_under_water_does_not_overlap_the_pool():
    """A nozzle 0.1 m under a pool's surface: points of a layer closer than OVERLAP s to the water
    there are not emitted. Placed anyway (before), the overlaps compressed the pool by tens of per
    cent: 97 of 610 steps unconverged and a particle at 118 m/s within 0.5 s (measured)."""
    from warp_pcisph.sim.emitters import layer_offsets, layers_due
    from warp_pcisph.sim.sources import OVERLAP

    s = 0.03
    sc = Scene(name="submerged", spacing=s, duration=0.5, fps=10.0)
    sc.set_tank((0, 0, 0), (0.9, 0.5, 0.3))
    sc.add_fluid_block((0, 0, 0), (0.9, 0.21, 0.3))
    sc.add_emitter((0.1, 0.1, 0.15), (1, 0, 0), 0.06, 0.5)
    sim = sc.build(threads=1)
    recs = []
    sim.add_step_callback(recs.append)
    sim.run()
    schedule = layers_due(sc.emitters[0], s, 0.5) * len(layer_offsets(sc.emitters[0], s, 3))
    assert sim.sources.emitted <= schedule  # measured: 0 of 108 (the still pool covers every point of the nozzle)
    assert all(r.converged for r in recs) and max(r.max_speed for r in recs) < 1.0  # measured 0.18 m/s
    x = sim.positions()
    d = np.linalg.norm(x[:, None] - x[None], axis=-1) + 9 * np.eye(len(x))
    assert d.min() > OVERLAP * s
