"""Every shipped scene loads and steps; bad scenes are refused with the field named."""

import numpy as np
import pytest

import warp_pcisph as wps


@pytest.mark.parametrize("name", sorted(wps.builtin_scenes()))
def test_shipped_scene_loads_and_steps(device, name):
    sc = wps.load_scene(name)
    assert sc.name == name and sc.description
    side = min(sc.tank.size[:sc.dim]) if sc.tank is not None else 1.0  # the drop's box is 2 cm
    sc.spacing = min([0.05, side / 10] + [e.radius for e in sc.emitters])  # an emitter is at least one spacing wide
    sim = sc.build()
    for _ in range(3):
        rec = sim.step()
        assert rec.escaped == 0 and np.isfinite(rec.density_error_max)
    assert np.isfinite(sim.positions()).all()


def test_scene_from_path(tmp_path):
    script = tmp_path / "mine.py"
    script.write_text(
        "from warp_pcisph import Scene\n"
        "def make_scene():\n"
        "    s = Scene(spacing=0.05)\n"
        "    s.set_tank((0, 0, 0), (0.5, 0.5, 0.5))\n"
        "    s.add_fluid_block((0, 0, 0), (0.2, 0.2, 0.2))\n"
        "    return s\n"
    )
    sc = wps.load_scene(str(script))
    assert sc.name == "mine"
    sc.validate()


def _base():
    s = wps.Scene(spacing=0.05)
    s.set_tank((0, 0, 0), (1, 1, 1))
    s.add_fluid_block((0, 0, 0), (0.5, 0.5, 0.5))
    return s


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda s: setattr(s, "spacing", 0.0), "spacing: must be > 0"),
        (lambda s: setattr(s, "spacing", float("nan")), "spacing: must be finite"),
        (lambda s: setattr(s, "method", "sph"), "method: expected one of pcisph, wcsph"),
        (lambda s: s.add_fluid_block((0.8, 0.8, 0.8), (1.2, 0.9, 0.9)), "fluid_blocks[1]"),
        (lambda s: s.add_obstacle_box((0.4, 0, 0), (0.7, 0.2, 0.2)),
         "obstacles[0]: [(0.4, 0, 0), (0.7, 0.2, 0.2)] overlaps fluid_blocks[0]"),
        (lambda s: s.add_fluid_block((0.2, 0.2, 0.2), (0.7, 0.7, 0.7)), "overlaps fluid_blocks[0]"),
        (lambda s: setattr(s.pcisph, "eta", -1), "pcisph.eta: must be > 0"),
        (lambda s: setattr(s, "fps", 0), "fps: must be > 0"),
        (lambda s: setattr(s, "duration", 0.001), "duration: shorter than one frame"),
        (lambda s: s.fluid_blocks.clear(), "fluid_blocks: the scene has no fluid"),
        (lambda s: setattr(s, "tank", None), "tank: not set"),
        (lambda s: s.add_fluid_block((0.6, 0.6, 0.6), (0.62, 0.9, 0.9)), "must be at least one spacing"),
    ],
)
def test_bad_scene_names_the_field(mutate, message):
    s = _base()
    mutate(s)
    with pytest.raises(wps.InputError) as err:
        s.validate()
    assert message in str(err.value)


def test_bad_vector_is_refused():
    with pytest.raises(wps.InputError, match=r"tank.lo\[1\]: must be finite"):
        wps.Scene().set_tank((0, float("inf"), 0), (1, 1, 1))
    with pytest.raises(wps.InputError, match="fluid_block.hi: expected 3 numbers"):
        wps.Scene().add_fluid_block((0, 0, 0), (1, 1))


def test_builtin_scenes_are_found_from_a_source_checkout(monkeypatch):
    """Run from a checkout (``python -m pytest`` imports the source tree, where no ``warp_pcisph.scenes``
    package exists), the built-in scenes are the checkout's ``scenes/`` folder, every one of them."""
    import importlib.util
    from pathlib import Path

    from warp_pcisph.sim import scripts

    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    folder = scripts.builtin_dir()
    assert folder == Path(__file__).resolve().parents[1] / "scenes"
    names = set(scripts.builtin_scenes())
    assert {"dam_break", "hydrostatic_tank", "paddle", "glass"} <= names
    assert names == {p.stem for p in folder.glob("*.py") if not p.stem.startswith("_")}
