"""A pressure solver is one class and one registry entry: a test-only method registered from here gets
its scene options without a Scene field, and a per-particle field it declares follows every particle
through reordering, emitters, sinks and a checkpoint."""

import dataclasses

import numpy as np
import pytest

import warp_pcisph as wps
from warp_pcisph.solvers import METHODS, SolverPCISPH
from warp_pcisph.sph.state import Field


class SolverTagged(SolverPCISPH):
    """PCISPH with a per-particle tag the solver never touches (what a warm-started field needs)."""

    name = "tagged"
    state_fields = (Field("tag", "float32", "a label per particle (test)", initial=-1.0),)

    @dataclasses.dataclass
    class Config(SolverPCISPH.Config):
        label: float = 1.0


def _scene() -> wps.Scene:
    s = wps.Scene(name="tagged", spacing=0.04, duration=0.4, fps=10.0, method="tagged")
    s.set_tank((0.0, 0.0, 0.0), (0.8, 0.6, 0.4))
    s.add_fluid_block((0.0, 0.0, 0.0), (0.56, 0.16, 0.4))
    s.add_emitter((0.2, 0.45, 0.2), (0.0, -1.0, 0.0), 0.08, 1.0)
    s.add_sink((0.6, 0.0, 0.0), (0.8, 0.6, 0.4))
    return s


@pytest.fixture
def tagged(monkeypatch):
    monkeypatch.setitem(METHODS, "tagged", SolverTagged)


def _tag_by_id(sim) -> tuple[np.ndarray, np.ndarray]:
    n = sim.state.particle_count
    return sim.state.ids.numpy()[:n], sim.state.tag.numpy()[:n]


def test_the_method_gets_its_options_without_a_scene_field(tagged):
    s = _scene()
    assert isinstance(s.tagged, SolverTagged.Config) and s.solver_config() is s.tagged
    s.tagged.eta = 0.02
    from warp_pcisph.sim.options import set_setting, settings

    set_setting(s, "tagged.label", "2.5")
    assert s.tagged.label == 2.5 and settings(s)["tagged.eta"] == 0.02
    s.validate()


def test_a_declared_field_follows_the_particles(tagged, tmp_path):
    """The tag starts as each particle's id; after 0.4 s of reordering every step, 0.2 s of emission and
    a sink that removed particles, every initial particle still carries its own id and every emitted
    one the field's initial value; a checkpoint restores the field bit for bit."""
    sim = _scene().build(threads=2)
    n0 = sim.state.particle_count
    sim.state.tag.assign(np.where(np.arange(sim.state.capacity) < n0, sim.state.ids.numpy(), -1).astype(np.float32))
    summary = sim.run()
    ids, tag = _tag_by_id(sim)
    assert summary.emitted > 0 and summary.removed > 0 and ids.max() >= n0
    assert np.array_equal(tag[ids < n0], ids[ids < n0].astype(np.float32))
    assert (tag[ids >= n0] == -1.0).all()
    path = tmp_path / "t.checkpoint"
    sim.save_checkpoint(path)
    sim.close()
    again = wps.Simulation.resume(path, threads=1)
    ids2, tag2 = _tag_by_id(again)
    assert np.array_equal(ids2, ids) and np.array_equal(tag2, tag)
    again.close()


def test_the_methods_options_are_part_of_the_scene_fingerprint(tagged):
    """A checkpoint's scene check sees a registered method's options, whether or not they were used yet."""
    from warp_pcisph.sim.checkpoint import fingerprint

    a, b = _scene(), _scene()
    fa = fingerprint(a)
    assert fingerprint(b) == fa and b.tagged.label == 1.0 and fingerprint(b) == fa
    b.tagged.label = 2.0
    assert fingerprint(b) != fa
