"""Physical behaviour with numbers: a tank at rest stays at rest; dam breaks stay bounded."""

import numpy as np
import pytest

import warp_pcisph as wps


@pytest.fixture(scope="module")
def hydrostatic():
    sc = wps.load_scene("hydrostatic_tank")
    sc.spacing = 0.04  # 10 x 7 x 10 particles, 0.28 m deep
    sc.duration = 2.0
    sim = sc.build()
    recs = []
    sim.add_step_callback(recs.append)
    late_frames = []
    sim.add_frame_callback(lambda f: late_frames.append(f) if f.time >= 1.5 else None)
    sim.run()
    sim.late_frames = late_frames
    return sim, recs


def test_hydrostatic_tank_stays_at_rest(hydrostatic):
    sim, recs = hydrostatic
    speed = np.linalg.norm(sim.velocities(), axis=1)
    # sqrt(g H) = 1.7 m/s is the speed scale of the pool. What is left after 2 s is a slow
    # stir along the floor's edges and corners (measured: mean 0.8-1.2 cm/s, the fastest
    # particle up to 14 cm/s, all at the bottom corners); a solver without working walls
    # or pressure reaches metres per second here within a fraction of a second.
    assert speed.mean() < 0.02
    assert np.percentile(speed, 99) < 0.06
    assert all(r.escaped == 0 for r in recs)
    late = [r for r in recs if r.t > 1.0]
    assert all(r.converged for r in late)
    assert max(r.density_error_max for r in late) <= sim.scene.pcisph.eta
    assert min(r.iterations for r in recs) >= sim.scene.pcisph.min_iterations
    # the real density at the end, recomputed at the particles' positions, obeys η too
    assert sim.density().max() <= 1000.0 * (1 + sim.scene.pcisph.eta)
    # the surface has not moved: the top layer is where the lattice put it, within a spacing
    x = sim.positions()
    top0 = sim.model.initial_positions[:, 1].max()
    assert abs(np.percentile(x[:, 1], 99) - top0) < sim.model.spacing


def test_hydrostatic_pressure_supports_the_water(hydrostatic):
    sim, _ = hydrostatic
    # PCISPH re-solves p from 0 each step, so one step's pressure swings with its iteration
    # count (3 or 4 iterations: about 0.95 or 1.25 of ρ0 g h); average the frames of the last 0.5 s
    frames = sim.late_frames
    assert len(frames) == 16
    x = np.mean([f.positions for f in frames], axis=0)
    p = np.mean([f.pressure for f in frames], axis=0)
    depth = 0.28  # 7 layers of 0.04 m
    s = sim.model.spacing
    side = np.minimum.reduce([x[:, 0], 0.4 - x[:, 0], x[:, 2], 0.4 - x[:, 2]])
    inner = side > 2 * s  # away from the side walls, whose corners carry their own error
    for lo, hi in ((0.0, s), (s, 2 * s), (2 * s, 3 * s)):  # the floor layer and the two above it
        layer = inner & (x[:, 1] >= lo) & (x[:, 1] < hi)
        ratio = p[layer].mean() / (1000.0 * 9.81 * (depth - x[layer, 1])).mean()
        # measured 1.06, 0.98, 1.00; with Akinci's boundary term unscaled (κ = 1) the floor layer
        # carries 1.75x the hydrostatic pressure, and a wrong δ or gravity shifts them all
        assert abs(ratio - 1.0) < 0.12, (lo, ratio)


@pytest.mark.parametrize("method", ["pcisph", "wcsph"])
def test_dam_break_smoke(device, method):
    sc = wps.load_scene("dam_break")
    sc.spacing = 0.05
    sc.duration = 0.3
    sc.fps = 10
    sc.method = method
    sim = sc.build()
    recs = []
    fronts = []
    sim.add_step_callback(recs.append)
    sim.add_frame_callback(lambda f: fronts.append(f.positions[:, 0].max()))
    summary = sim.run()
    x, v = sim.positions(), sim.velocities()
    assert np.isfinite(x).all() and np.isfinite(v).all()
    assert summary.max_escaped == 0 and all(r.escaped == 0 for r in recs)
    # the water did break: the front moved from 0.575 m to about 1.3 m in 0.3 s
    # (SPlisHSPlasH's PCISPH front is 1.309 m at t = 0.3 s at spacing 0.02)
    assert fronts[0] == pytest.approx(0.575, abs=1e-6)
    assert 1.15 < fronts[-1] < 1.45
    # nothing is inside the walls
    lo, hi = np.array(sim.model.escape_lo), np.array(sim.model.escape_hi)
    assert (x >= lo).all() and (x <= hi).all()
    if method == "pcisph":
        converged = [r for r in recs if r.converged]
        assert len(converged) == len(recs)
        assert max(r.density_error_max for r in converged) <= sc.pcisph.eta
        assert min(r.iterations for r in recs) >= sc.pcisph.min_iterations
    else:
        assert all(r.iterations == 0 for r in recs)
        assert max(r.density_error_max for r in recs) < 0.05  # c0 = sqrt(1000) m/s holds a few %
        assert summary.mean_dt < 1e-3  # the speed of sound sets the step


def test_mean_error_rule_stops_earlier(device):
    runs = {}
    for rule in ("max", "mean"):
        sc = wps.load_scene("dam_break")
        sc.spacing = 0.05
        sc.pcisph.error = rule
        sc.time.dt = 0.008  # a fixed step twice the pressure bound, so that the max rule needs more than 3 iterations
        sim = sc.build()
        recs = []
        sim.add_step_callback(recs.append)
        sim.run(duration=0.1)
        runs[rule] = recs
    assert all(r.density_error_mean <= 0.01 for r in runs["mean"])
    assert np.mean([r.iterations for r in runs["mean"]]) < np.mean([r.iterations for r in runs["max"]])


def test_max_iterations_is_counted_not_silent(device):
    sc = wps.load_scene("dam_break")
    sc.spacing = 0.05
    sc.pcisph.eta = 1e-6  # unreachable
    sc.pcisph.max_iterations = 4
    sc.time.dt = 0.004
    sim = sc.build()
    recs = []
    sim.add_step_callback(recs.append)
    summary = sim.run(duration=0.05)
    assert all(r.iterations == 4 and not r.converged for r in recs)
    assert summary.unconverged_steps == len(recs) > 0
    assert "unconverged" in summary.line()


def _viscous_tank(viscous_factor: float):
    """A 0.1 m pool at s = 0.02 m with a honey-like ν = 0.2 m²/s, where the viscous bound sets Δt."""
    from warp_pcisph import validation as V

    sc = V.hydrostatic_scene(0.02, duration=0.3)
    sc.viscosity = 0.2
    sc.time.viscous_factor = viscous_factor
    sim = sc.build(threads=1)
    recs = []
    sim.add_step_callback(recs.append)
    sim.run()
    return recs


def test_viscous_time_step_bound_keeps_a_viscous_tank_at_rest(device):
    """Explicit viscosity is unstable above Δt ≈ 0.35–0.4 s²/ν: one particle's viscous
    acceleration flips sign every step and grows. At the default bound (0.25 s²/ν) the
    tank comes to rest; at 0.5 s²/ν particles are kicked to metres per second."""
    recs = _viscous_tank(wps.TimeStepConfig().viscous_factor)
    bound = wps.TimeStepConfig().viscous_factor * 0.02**2 / 0.2
    assert all(r.dt <= bound * (1 + 1e-9) for r in recs)
    assert max(r.dt for r in recs) > 0.9 * bound  # the bound is what sets the step here
    late = max(r.max_speed for r in recs if r.t >= 0.1)
    assert late < 0.02, late  # measured 0.005 m/s
    unstable = _viscous_tank(0.5)
    assert max(r.max_speed for r in unstable if r.t >= 0.1) > 1.0  # measured 8 m/s
