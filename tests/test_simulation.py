"""Stepping: frame times, ids across reordering, threads give identical bits."""

import numpy as np
import pytest

import warp_pcisph as wps


def _small_dam(spacing=0.05, method="pcisph"):
    sc = wps.load_scene("dam_break")
    sc.spacing = spacing
    sc.method = method
    sc.duration = 0.2
    sc.fps = 20
    return sc


def test_frames_land_exactly_on_frame_times(device):
    sim = _small_dam().build(threads=1)
    frames = []
    sim.add_frame_callback(lambda f: frames.append((f.index, f.time)))
    recs = []
    sim.add_step_callback(recs.append)
    sim.run()
    assert [k for k, _ in frames] == list(range(5))
    assert all(t == k / 20 for k, t in frames)
    landed = [r for r in recs if r.frame >= 0]
    assert [r.frame for r in landed] == [1, 2, 3, 4]
    assert all(abs(r.t - r.frame / 20) < 1e-12 for r in landed)
    assert abs(sum(r.dt for r in recs) - 0.2) < 1e-9
    # the CFL rule was respected on every step
    for prev, r in zip(recs, recs[1:]):
        assert r.dt <= max(sim.scene.time.dt_max, 0) + 1e-12
        if prev.max_speed > 0:
            assert r.dt <= sim.scene.time.cfl * sim.model.spacing / prev.max_speed * (1 + 1e-9)


def test_fixed_dt_is_shortened_to_land_on_frames(device):
    sc = _small_dam()
    sc.time.dt = 0.0021  # does not divide 1/20 s
    sim = sc.build(threads=1)
    recs = []
    sim.add_step_callback(recs.append)
    sim.run(duration=0.05)
    assert len(recs) == 24  # ceil(0.05 / 0.0021)
    assert all(r.dt <= 0.0021 for r in recs)
    assert recs[-1].frame == 1 and abs(recs[-1].t - 0.05) < 1e-12


def test_stable_ids_follow_particles_through_reordering(device):
    sc = _small_dam()
    sc.time.dt = 0.004  # large steps, so that particles change cells within a few steps
    sim = sc.build(threads=1)
    assert sim.scene.reorder_interval == 1
    prev_x = sim.positions()
    orders = set()
    for _ in range(25):
        rec = sim.step()
        x = sim.positions()
        v = sim.velocities()
        # each particle moved by exactly dt * its new velocity (symplectic Euler), whatever its slot
        np.testing.assert_allclose(x, prev_x + rec.dt * v, atol=2e-6)
        prev_x = x
        orders.add(sim.storage_ids().tobytes())
    assert len(orders) > 1  # the storage order did change
    assert np.array_equal(np.sort(sim.storage_ids()), np.arange(sim.model.fluid_count))


@pytest.mark.parametrize("method", ["pcisph", "wcsph"])
def test_results_identical_for_any_thread_count(device, method):
    runs = []
    for threads in (1, 2, 3):
        sim = _small_dam(method=method).build(threads=threads)
        for _ in range(12):
            sim.step()
        runs.append((sim.positions(), sim.velocities(), sim.step_count, sim.time))
    for other in runs[1:]:
        assert np.array_equal(runs[0][0], other[0])
        assert np.array_equal(runs[0][1], other[1])
        assert runs[0][2:] == other[2:]


def test_read_back_arrays(device):
    sim = _small_dam().build(threads=1)
    n = sim.model.fluid_count
    assert sim.positions().shape == (n, 3) and sim.velocities().shape == (n, 3)
    rho = sim.density()
    assert rho.shape == (n,)
    # the initial lattice is at rest density inside (free surface particles are lighter)
    assert abs(np.median(rho) - 1000.0) < 1.0
    assert rho.max() < 1000.0 * 1.01
    assert np.all(sim.pressure() == 0.0)
    sim.step()
    assert sim.pressure().max() > 0.0
    assert sim.model.mass == pytest.approx(1000.0 * 0.05**3)


def test_unconverged_adaptive_steps_are_halved_and_still_land_on_frames(device):
    sc = _small_dam()
    sc.pcisph.eta = 1e-7  # unreachable: every step fails to converge
    sc.pcisph.max_iterations = 3
    sc.time.retries = 2
    sc.time.dt_max = 0.004
    sc.time.pressure_factor = 1e6  # the depth bound scales with sqrt(eta): keep it out of the way
    sim = sc.build(threads=1)
    recs = []
    sim.add_step_callback(recs.append)
    summary = sim.run(duration=0.05)
    unconverged = [r for r in recs if not r.converged]
    assert len(unconverged) >= len(recs) - 1  # the last, short step that lands on the frame may converge
    assert all(r.halvings == 2 and r.iterations == 9 for r in unconverged)
    assert all(r.halvings == 0 for r in recs if r.converged)
    assert summary.halved_steps == summary.unconverged_steps == len(unconverged)
    assert abs(sum(r.dt for r in recs) - 0.05) < 1e-12  # the halved steps still add up to the frame
    assert recs[-1].frame == 1 and recs[-1].t == pytest.approx(0.05, abs=1e-12)
    # a fixed step is never halved
    sc.time.dt = 0.005
    sim = sc.build(threads=1)
    rec = sim.step()
    assert rec.halvings == 0 and rec.dt == 0.005


def test_fixed_step_above_the_viscous_bound_warns(device):
    """A fixed time.dt above viscous_factor s^2/nu (where explicit viscosity goes unstable) warns once, naming both."""
    import warnings

    sc = _small_dam()  # s = 0.05 m
    sc.viscosity = 1.0  # bound 0.25 * 0.05^2 / 1 = 0.625 ms
    sc.artificial_viscosity = 0.0  # the bound also counts its equivalent α c h / 10 (0.034 m^2/s here)
    sc.time.dt = 0.001
    with pytest.warns(RuntimeWarning,
                      match=r"time.dt = 0.001 s is above the explicit-viscosity bound 0.25 s\^2/nu = 0.000625 s"):
        sc.build(threads=1)
    sc.time.dt = 0.0005
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sc.build(threads=1)
    # adaptive steps obey the bound instead
    sc.time.dt = None
    rec = sc.build(threads=1).step()
    assert rec.dt <= 0.25 * 0.05**2 / 1.0 * (1 + 1e-9)
