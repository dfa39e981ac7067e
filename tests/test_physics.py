"""Physical behaviour with numbers: a tank at rest stays at rest; dam breaks stay bounded.

"Paper" numbers come from the same scenes with the published models (:func:`_paper_model`:
``SolverPCISPH.Config.paper()``, the prototype δ, no stiffness cap, ρ_i² in the pressure force;
``BoundaryConfig.paper()``, the mirrored boundary pressure and Akinci's volumes at the tank's edges;
ν = 0.01 and no artificial viscosity).
"""

import dataclasses

import numpy as np
import pytest

import warp_pcisph as wps
from warp_pcisph.boundary.sampling import BoundaryConfig, _plane, _wall_offset_unit, wall_pressure_gain
from warp_pcisph.sph.kernels import cubic_grad_w_np


def _paper_model(sc):
    """The published PCISPH and boundary particles, with the viscosity that calibrated the surge front."""
    sc.boundary = BoundaryConfig.paper()
    sc.pcisph = wps.SolverPCISPH.Config.paper(eta=sc.pcisph.eta, error=sc.pcisph.error)
    sc.viscosity = 0.01
    sc.artificial_viscosity = 0.0
    return sc


def _single_frame_pressure_l2(frame, depth, spacing):
    """Relative L2 error of one frame's pressure against rho0 g (H - y), particles below the top 3 layers."""
    y = frame.positions[:, 1]
    sel = y < depth - 3 * spacing
    ref = 1000.0 * 9.81 * (depth - y[sel])
    return float(np.sqrt(((frame.pressure[sel] - ref) ** 2).sum() / (ref**2).sum()))


@pytest.fixture(scope="module")
def hydrostatic():
    sc = wps.load_scene("hydrostatic_tank")
    sc.spacing = 0.04  # 10 x 7 x 10 particles, 0.28 m deep
    sc.duration = 2.0
    sim = sc.build(threads=1)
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
    # sqrt(g H) = 1.7 m/s is the speed scale of the pool. The scene settles the fluid before t = 0
    # (jittered lattice relaxed for 6 s, tools/tank_study.py): measured mean 1.16, median 0.72, 99th
    # percentile 5.98, max 10.7 mm/s. Started on the cubic lattice (settle.duration = 0) the lattice
    # creeps: mean 3.9-5.3, median 2.6-3.5, 99th percentile 17-19.5, max 21-22 mm/s in two builds that
    # differ only in rounding; with the paper's model 7.1-9.8 / 6.6-7.7 / 20-32 / 24-35 mm/s, its wall
    # layer sinking. A solver without working walls or pressure reaches metres per second here.
    assert speed.mean() < 0.0025
    assert np.median(speed) < 0.0018
    assert np.percentile(speed, 99) < 0.012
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


def test_hydrostatic_single_frame_pressure(hydrostatic):
    """One frame's pressure field (the primvar: Frame.pressure) against rho0 g (H - y): measured at
    most 2.29 % over the frames of the last 0.5 s (the target: 3 %). The particles' own
    pressures scatter 7.4 % (13.1-13.5 % with the paper's model): their layer means are within
    1.5 %, and what is left follows each particle's compression in the settled arrangement, a
    static pattern that the fit through each neighbourhood removes and a time average does not."""
    sim, _ = hydrostatic
    s = sim.model.spacing
    field = [_single_frame_pressure_l2(f, 0.28, s) for f in sim.late_frames]
    particle = [_single_frame_pressure_l2(dataclasses.replace(f, pressure=f.particle_pressure), 0.28, s)
                for f in sim.late_frames]
    assert max(field) < 0.03, field
    assert max(particle) < 0.09, particle
    assert min(particle) > 2 * max(field)  # the field is not the particle values


def test_hydrostatic_pressure_supports_the_water(hydrostatic):
    sim, _ = hydrostatic
    # PCISPH re-solves p from 0 each step; average the frames of the last 0.5 s for the layer means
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
        # measured 0.985, 0.991, 0.994 (the paper's model, mirrored wall pressure: 1.086, 1.02,
        # 1.034: its floor layer must make up for the support the wall's flat pressure lacks);
        # with Akinci's boundary term unscaled (κ = 1) the floor layer carries 1.75x the
        # hydrostatic pressure, and a wrong δ or gravity shifts them all
        assert abs(ratio - 1.0) < 0.03, (lo, ratio)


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


def _wall_layer_support(pressure: str, wall: str) -> float:
    """Vertical pressure acceleration, in units of g, on the fluid layer next to a flat wall of the
    lattice at rest under the hydrostatic pressure (s = 1, h = 2, rho0 = g = 1, depth 20 s):
    1 means the wall holds that layer up exactly. Fluid on the lattice on one side of the wall,
    boundary layer at the distance the code puts it, Akinci volumes, κ = wall_pressure_gain()."""
    h, depth = 2.0, 20.0
    k = np.arange(-4.0, 5.0)
    d0 = _wall_offset_unit() + 0.5
    if wall == "floor":
        xi = np.array([0.0, 0.5, 0.0])
        gx, gy, gz = np.meshgrid(k, np.arange(0.5, depth, 1.0), k, indexing="ij")
        bx, bz = np.meshgrid(k, k, indexing="ij")
        xb = np.stack([bx.ravel(), np.full(bx.size, 0.5 - d0), bz.ravel()], axis=1)
    else:  # a vertical wall at x < 0, the particle 10 layers below the surface
        xi = np.array([0.0, depth - 10.5, 0.0])
        gx, gy, gz = np.meshgrid(np.arange(0.0, 5.0), xi[1] + k, k, indexing="ij")
        by, bz = np.meshgrid(k, k, indexing="ij")
        xb = np.stack([np.full(by.size, -d0), xi[1] + by.ravel(), bz.ravel()], axis=1)
    xf = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    xf = xf[np.linalg.norm(xf - xi, axis=1) > 1e-9]
    p = lambda y: np.maximum(depth - y, 0.0)  # noqa: E731
    pi = p(xi[1])
    a = -((pi + p(xf[:, 1]))[:, None] * cubic_grad_w_np(xi - xf, h)).sum(axis=0)
    pb = np.maximum(pi - (xb[:, 1] - xi[1]), 0.0) if pressure == "hydrostatic" else np.full(len(xb), pi)
    psi = 1.0 / _plane(0.0)
    a -= wall_pressure_gain() * (psi * 0.5 * (pi + pb)[:, None] * cubic_grad_w_np(xi - xb, h)).sum(axis=0)
    return float(a[1])


def test_hydrostatic_wall_pressure_holds_the_wall_layer_up():
    """The lattice sums behind ``boundary.pressure``: a mirrored wall pressure (p_b = p_i) carries no
    gradient, so the layer along a vertical wall gets 86.5 % of the support it needs and the floor
    layer 51 % (the solver then raises their pressure, and the tank turns over); the hydrostatic
    extrapolation p_b = p_i + rho0 g.(x_b - x_i) gives 100.1 % and 107 %."""
    assert _wall_layer_support("mirror", "side") == pytest.approx(0.865, abs=0.005)
    assert _wall_layer_support("mirror", "floor") == pytest.approx(0.51, abs=0.01)
    assert _wall_layer_support("hydrostatic", "side") == pytest.approx(1.0, abs=0.005)
    assert _wall_layer_support("hydrostatic", "floor") == pytest.approx(1.07, abs=0.01)


def test_tank_edges_and_corners_start_at_rest(device):
    """Corner volumes: the fluid in the tank's corners started 0.82 % over-dense (edges 0.26 %);
    with the solved edge and corner factors no particle starts above rho0 by more than 0.01 %."""
    sc = wps.load_scene("hydrostatic_tank")
    sc.spacing = 0.05
    sc.settle.duration = 0.0  # the lattice as sampled (the scene settles it by default)
    assert sc.build(threads=1).density().max() <= 1000.0 * (1 + 1e-4)
    sc.boundary.corner_volumes = False
    assert sc.build(threads=1).density().max() == pytest.approx(1008.3, abs=0.2)


def test_particle_delta_keeps_the_prototype_ratio(device):
    """delta = "particle": δ_i / δ = min(1, 1 / (2 δ A_ii)), 1 inside the fluid (where the prototype
    holds) and below 1 where walls or missing neighbours make A_ii larger."""
    sc = wps.load_scene("hydrostatic_tank")
    sc.spacing = 0.05
    sc.settle.duration = 0.0  # on the lattice, where the prototype holds inside
    sim = sc.build(threads=1)
    sim.step()  # the non-pressure pass of a step computes the scale for the step's start positions
    scale = sim._by_id(sim.solver.delta_scale.numpy())
    x = sim.model.initial_positions
    s = sim.model.spacing
    side = np.minimum.reduce([x[:, 0], 0.4 - x[:, 0], x[:, 2], 0.4 - x[:, 2], x[:, 1], 0.3 - x[:, 1]])
    assert (scale <= 1.0).all()
    assert np.allclose(scale[side > 2 * s], 1.0, atol=2e-3)
    assert scale.min() < 0.8  # measured 0.708 at the tank's edges
    sc.pcisph.delta = "prototype"
    sim = sc.build(threads=1)
    sim.step()
    assert (sim.solver.delta_scale.numpy() == 1.0).all()


def start_speed(sc, dt) -> float:
    """Largest speed [m/s] over the first 0.02 s of tank scene ``sc`` at s = 0.05 m with the fixed step ``dt``
    (None: adaptive)."""
    sc.spacing, sc.duration, sc.fps = 0.05, 0.02, 100.0
    sc.time.dt = dt
    sim = sc.build(threads=1)
    recs = []
    sim.add_step_callback(recs.append)
    sim.run()
    return max(r.max_speed for r in recs)


@pytest.fixture(scope="module")
def start_speeds():
    """Largest speed [m/s] over the first 0.02 s of the built-in tank at s = 0.05 m, per fixed step."""
    out = {}
    for label, model in (("now", lambda sc: sc), ("paper", _paper_model)):
        for dt in (1e-5, 1e-4, 1e-3, None):
            if label == "paper" and dt not in (1e-5, None):
                continue
            sc = model(wps.load_scene("hydrostatic_tank"))
            sc.settle.duration = 0.0  # the cold start (settled: tests/test_settle.py)
            out[label, dt] = start_speed(sc, dt)
    return out


def test_tank_start_does_not_depend_on_the_step(start_speeds):
    """Measured max speeds, dt = 1e-5 / 1e-4 / 1e-3 s / adaptive: 0.149 / 0.148 / 0.135 / 0.108 m/s
    (the paper's model: 103 m/s at 1e-5, 0.18 m/s adaptive: every sub-η density error was projected
    away within one step, a kick growing as 1/Δt). What is left at every step is the start-up sag of
    a solver that restarts from p = 0: the column compresses until its pressure holds it."""
    now = [start_speeds["now", dt] for dt in (1e-5, 1e-4, 1e-3, None)]
    assert max(now) < 0.2, now
    assert max(now) / min(now) < 1.6, now
    assert start_speeds["paper", 1e-5] > 50.0
    assert start_speeds["paper", 1e-5] / start_speeds["paper", None] > 100.0
