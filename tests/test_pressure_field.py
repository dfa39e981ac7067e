"""The pressure field that frames carry (solvers.kernels.pressure_field): a first-order
moving-least-squares fit of the particle pressures, checked on fields with a known answer."""

import numpy as np
import pytest

import warp_pcisph as wps


def _built(scene: str, spacing: float, jitter: float):
    sc = wps.load_scene(scene)
    sc.spacing, sc.duration = spacing, 0.1
    sc.settle.duration = 0.0
    sim = sc.build(threads=1)
    st = sim.state
    n = st.particle_count
    rng = np.random.default_rng(3)
    x = st.x.numpy()
    off = rng.uniform(-jitter, jitter, (n, 3)) * spacing
    if sim.model.dim == 2:
        off[:, 2] = 0.0
    x[:n] += off
    st.x.assign(x)
    st.version += 1  # the positions changed: the lists are rebuilt
    return sim


@pytest.mark.parametrize("scene", ["hydrostatic_tank", "hydrostatic_tank_2d"])
def test_field_reproduces_a_linear_pressure_on_a_disordered_set(scene):
    # a linear field through a jittered fill, surface and walls included: a first-order fit is exact
    sim = _built(scene, 0.05 if scene == "hydrostatic_tank" else 0.02, 0.3)
    st = sim.state
    n = st.particle_count
    x = st.x.numpy()[:n].astype(np.float64)
    lin = 5000.0 + 1000.0 * x[:, 0] - 9810.0 * x[:, 1] + (300.0 * x[:, 2] if sim.model.dim == 3 else 0.0)
    p = st.p.numpy()
    p[:n] = lin
    st.p.assign(p)
    got = sim.solver.pressure_field(st).numpy()[:n]
    assert np.abs(got - lin).max() < 1e-3 * np.abs(lin).max(), np.abs(got - lin).max()
    # a Shepard average leans toward the neighbours: at the floor it reads the layers above it
    w = np.zeros(n)
    shep = np.zeros(n)
    h = sim.model.h
    for i in range(n):
        r = np.linalg.norm(x - x[i], axis=1)
        q = np.clip(r / h, 0, 1)
        wi = np.where(q <= 0.5, 6 * q**3 - 6 * q**2 + 1, 2 * (1 - q) ** 3)
        w[i] = wi.sum()
        shep[i] = (wi * lin).sum() / w[i]
    floor = x[:, 1] < x[:, 1].min() + 0.5 * sim.model.spacing
    assert np.abs(shep[floor] - lin[floor]).mean() > 50 * np.abs(got[floor] - lin[floor]).mean()


def test_field_of_a_lone_particle_is_its_own_pressure():
    # no neighbours to fit: the field falls back on the (Shepard) average, the particle's own value
    sc = wps.Scene(name="drop", spacing=0.05, duration=0.1)
    sc.set_tank((0, 0, 0), (1, 1, 1))
    sc.add_fluid_block((0.5, 0.5, 0.5), (0.55, 0.55, 0.55))
    sim = sc.build(threads=1)
    st = sim.state
    assert st.particle_count == 1
    st.p.assign(np.array([1234.0], dtype=np.float32))
    assert sim.solver.pressure_field(st).numpy()[0] == pytest.approx(1234.0)


def test_frames_carry_the_field_and_the_particle_pressures():
    sc = wps.load_scene("hydrostatic_tank")
    sc.spacing, sc.duration, sc.fps = 0.05, 0.05, 20
    sc.settle.duration = 0.0
    sim = sc.build(threads=1)
    frames = []
    sim.add_frame_callback(frames.append)
    sim.run()
    f = frames[-1]
    assert np.array_equal(f.particle_pressure, sim.pressure())
    assert f.pressure.shape == f.particle_pressure.shape and f.pressure.min() >= 0.0
    assert not np.array_equal(f.pressure, f.particle_pressure)
