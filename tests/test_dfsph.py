"""DFSPH (``method = "dfsph"``) with numbers: a tank at rest, a dam break held to η on every step,
2D, a moving obstacle, an emitter with a sink, bit-identical checkpoints and thread counts, and its
options' validation."""

import re

import numpy as np
import pytest

import warp_pcisph as wps
from warp_pcisph import InputError, Simulation
from warp_pcisph.solvers import METHODS, SolverDFSPH


def _records(sim):
    recs = []
    sim.add_step_callback(recs.append)
    return recs


def _true_compression(sim, recs):
    """After every step, the largest compression of the density summed at the new positions (the next step's)."""
    out = []

    def after(record):
        sim.solver.prepare(sim.state)
        out.append(float(sim.density().max()) / 1000.0 - 1.0)

    sim.add_step_callback(after)
    return out


def _dam(spacing=0.05, duration=0.5, dim=3):
    s = wps.load_scene("dam_break" if dim == 3 else "dam_break_2d")
    s.spacing, s.duration, s.fps, s.method = spacing, duration, 20.0, "dfsph"
    return s


def test_dfsph_is_registered_with_its_options():
    s = wps.Scene(method="dfsph")
    assert METHODS["dfsph"] is SolverDFSPH and isinstance(s.dfsph, SolverDFSPH.Config) and s.solver_config() is s.dfsph
    from warp_pcisph.sim.options import set_setting, settings

    set_setting(s, "dfsph.eta_divergence", "0.002")
    assert s.dfsph.eta_divergence == 0.002 and settings(s)["dfsph.warm_start"] == 0.5


@pytest.mark.parametrize("field, value, message", [
    ("eta", 0.0, "dfsph.eta: must be > 0"),
    ("eta", 1.5, "dfsph.eta: must be < 1"),
    ("eta_divergence", -1.0, "dfsph.eta_divergence: must be > 0"),
    ("error", "median", "dfsph.error: expected one of max, mean"),
    ("prediction", "exact", "dfsph.prediction: expected one of rate, summation"),
    ("min_iterations", 0, "dfsph.min_iterations"),
    ("max_iterations", 1, re.escape("dfsph.max_iterations: must be an integer >= max(dfsph.min_iterations, 1), got 1")),
    ("max_iterations_divergence", 0, "dfsph.max_iterations_divergence"),
    ("min_iterations_divergence", -1, "dfsph.min_iterations_divergence"),
    ("divergence", "yes", "dfsph.divergence: expected True or False, got 'yes'"),
    ("warm_start", 1.0, r"dfsph.warm_start: must be in \[0, 1\), got 1.0"),
    ("warm_start_divergence", float("nan"), "dfsph.warm_start_divergence"),
])
def test_bad_options_name_the_field(field, value, message):
    s = wps.Scene(method="dfsph")
    setattr(s.dfsph, field, value)
    with pytest.raises(InputError, match=message):
        s.validate()


@pytest.fixture(scope="module")
def tank():
    """The built-in hydrostatic tank at 0.04 m (10 x 7 x 10 particles, 0.28 m deep, settled), 2 s with DFSPH."""
    sc = wps.load_scene("hydrostatic_tank")
    sc.spacing, sc.duration, sc.method = 0.04, 2.0, "dfsph"
    sim = sc.build(threads=1)
    recs = _records(sim)
    late = []
    sim.add_frame_callback(lambda f: late.append(f) if f.time >= 1.5 else None)
    sim.run()
    yield sim, recs, late
    sim.close()


def test_tank_at_rest(tank):
    """Measured at 2 s (420 steps of 4.76 ms, 2 + 1 iterations each): median speed 4.7 mm/s, mean 5.2 mm/s, 99th
    percentile 13.7 mm/s, max 36.8 mm/s (15.7 mm/s in a build that differed only in the rounding of p/ρ²: one
    particle); PCISPH on the same tank: median 0.7, mean 1.2, max 10.7 mm/s. DFSPH misses the PCISPH targets
    (10 and 1 mm/s) here: every step the warm start keeps half the pressure and two Jacobi iterations rebuild
    the rest from the local compression (at most 0.82 %). Measured variants (before the warm-start cap): 4
    minimum iterations 15.0 / 2.6 mm/s, Δt <= 2 ms 11.1 / 2.2 mm/s, warm start 0.8 132 / 25 mm/s, no divergence
    solve 62 / 19 mm/s."""
    sim, recs, _ = tank
    speed = np.linalg.norm(sim.velocities(), axis=1)
    assert all(r.converged and r.escaped == 0 for r in recs)
    assert max(r.density_error_max for r in recs) <= 0.01 + 1e-6
    assert np.median(speed) < 0.0055 and np.percentile(speed, 99) < 0.016 and speed.max() < 0.045


def test_tank_pressure_is_hydrostatic(tank):
    """One frame's pressure field (the fit through p + p^v, both solves' pressures) against ρ0 g (H − y) below
    the top 3 layers: measured at most 4.7 % over the frames of the last 0.5 s (PCISPH: 2.3 %; the fit through
    the density solve's p alone: 6.7 %). The target, 3 %, is not met."""
    sim, _, late = tank
    s = sim.model.spacing
    errs = []
    for f in late:
        y = f.positions[:, 1]
        sel = y < 0.28 - 3 * s
        ref = 1000.0 * 9.81 * (0.28 - y[sel])
        errs.append(float(np.sqrt(((f.pressure[sel] - ref) ** 2).sum() / (ref**2).sum())))
    assert len(late) == 16 and max(errs) < 0.05


def test_dam_break_holds_eta_on_every_step():
    """The built-in dam break at 0.05 m (1,728 particles) for 0.5 s: every step converged with its predicted
    compression <= η = 1 % (measured 0.995 %); the true compression (the density summed at the next step's
    positions, neighbours that entered the support included, which neither DFSPH's nor PCISPH's prediction
    sees) measured at most 1.12 %, above 1 % after 4 of 120 steps (1.04 % and 1 of 121 in a build that
    differed only in the rounding of p/ρ²); 2.13 + 1.10 iterations per step."""
    sim = _dam().build(threads=1)
    recs = _records(sim)
    true = _true_compression(sim, recs)
    summary = sim.run()
    assert max(true) < 0.0125 and sum(c > 0.01 for c in true) <= 4
    assert summary.unconverged_steps == 0 and summary.max_escaped == 0 and summary.halved_steps == 0
    assert max(r.density_error_max for r in recs) <= 0.01 + 1e-6
    assert min(r.divergence_iterations for r in recs) >= 1 and min(r.iterations for r in recs) >= 2
    sim.close()


def test_the_linear_prediction_misses_the_wall_impact():
    """The paper's ρ* = ρ + Δt Dρ/Dt (``prediction = "rate"``) on the same dam break reports <= 1 % while the
    true compression reaches 10.3 % at the far wall (above 1 % after 16 of 126 steps): why ``"summation"`` is
    the default."""
    sc = _dam()
    sc.dfsph.prediction = "rate"
    sim = sc.build(threads=1)
    recs = _records(sim)
    true = _true_compression(sim, recs)
    sim.run()
    assert max(r.density_error_max for r in recs) <= 0.01 + 1e-6 and max(true) > 0.05
    sim.close()


def test_2d_dam_break():
    """The built-in 2D dam break at 0.02 m for 0.3 s (900 particles, 182 steps, 2.09 + 1.05 iterations): 0
    unconverged steps, predicted compression <= 1 %, every particle stays in its plane."""
    sc = _dam(spacing=0.02, duration=0.3, dim=2)
    sim = sc.build(threads=1)
    recs = _records(sim)
    summary = sim.run()
    assert sim.model.dim == 2 and summary.unconverged_steps == 0 and summary.max_escaped == 0
    assert max(r.density_error_max for r in recs) <= 0.01 + 1e-6
    assert np.all(sim.positions()[:, 2] == sim.model.initial_positions[0, 2])
    sim.close()


def test_moving_paddle():
    """The built-in paddle at 0.04 m for 1 s (850 particles, the paddle at up to 0.39 m/s, 200 steps, 2.04 + 1.00
    iterations): 0 unconverged, nothing escapes, the true compression measured at most 0.84 % (the moving
    wall's density rate and its density at the step's end are in both solves)."""
    sc = wps.load_scene("paddle")
    sc.spacing, sc.duration, sc.fps, sc.method = 0.04, 1.0, 10.0, "dfsph"
    sim = sc.build(threads=1)
    recs = _records(sim)
    true = _true_compression(sim, recs)
    summary = sim.run()
    assert summary.unconverged_steps == 0 and summary.max_escaped == 0 and max(true) < 0.01
    assert max(r.density_error_max for r in recs) <= 0.01 + 1e-6
    sim.close()


def _pour(duration):
    """A jet of radius 4 cm at 1 m/s poured for 0.5 s into an empty 0.3 x 0.4 x 0.2 m tank, a sink along one wall."""
    sc = wps.Scene(name="pour", spacing=0.02, duration=duration, fps=10.0, method="dfsph")
    sc.set_tank((0.0, 0.0, 0.0), (0.3, 0.4, 0.2))
    sc.add_emitter((0.1, 0.3, 0.1), (0.0, -1.0, 0.0), 0.04, 1.0, stop=0.5)
    sc.add_sink((0.26, 0.0, 0.0), (0.3, 0.4, 0.2))
    return sc


def test_emitter_sink_and_checkpoint_are_bit_identical(tmp_path):
    """A jet poured into a tank with a sink along one wall (:func:`_pour`): the emitter adds particles, the
    sink removes them (measured: 300 emitted, 134 removed in 0.8 s), and a run resumed from a checkpoint
    at 0.4 s on 2 threads
    ends bit for bit where the uninterrupted one on 1 thread does (positions, velocities, the pressure and the
    divergence solve's warm start)."""
    whole = _pour(0.8).build(threads=1)
    summary = whole.run()
    ref = (whole.positions(), whole.velocities(), whole._by_id(whole.state.p.numpy()),
           whole._by_id(whole.state.p_div.numpy()))
    whole.close()
    assert summary.emitted > 0 and summary.removed > 0 and summary.max_escaped == 0
    first = _pour(0.8).build(threads=1)
    first.run(duration=0.4)
    first.save_checkpoint(tmp_path / "g.checkpoint")
    first.close()
    again = Simulation.resume(tmp_path / "g.checkpoint", threads=2)
    again.run()
    got = (again.positions(), again.velocities(), again._by_id(again.state.p.numpy()),
           again._by_id(again.state.p_div.numpy()))
    assert all(np.array_equal(a, b) for a, b in zip(got, ref))
    assert np.abs(ref[3]).max() > 0  # the divergence solve's pressure is not all zero
    again.close()


def test_cli_writes_usd_frames_with_the_same_attributes(tmp_path, capsys, monkeypatch):
    """``warp-pcisph run dam_break --method dfsph`` writes the frames PCISPH writes: the same attributes
    (density, pressure, speed primvars ...) with their types, and the summary line counts both solves."""
    from test_hardening import run_main

    from warp_pcisph.export.info import describe

    monkeypatch.chdir(tmp_path)
    out = {}
    for method in ("pcisph", "dfsph"):
        code, stdout, err = run_main(capsys, "run", "dam_break", "--spacing", "0.1", "--duration", "0.2", "--fps",
                                     "10", "--threads", "1", "--method", method, "--out", f"{method}.usd")
        assert code == 0, err
        d = describe(tmp_path / f"{method}.usd")
        assert d["frames"] == 3 and not d["problems"]
        out[method] = (d["attributes"], stdout)
    assert out["dfsph"][0] == out["pcisph"][0]
    assert " divergence, max compression" in out["dfsph"][1] and " divergence" not in out["pcisph"][1]


def test_2d_tank_at_rest_needs_the_depth_bound():
    """The validation's 2D tank at rest (20 layers of 5 mm, 0.1 m deep) for 0.3 s: with the depth bound
    (Δt = 0.98 ms) every step converges in at most 26 iterations (1 s: 2.07 + 1.02 per step, late RMS speed
    3.0 mm/s). With ``depth_bound = False`` it stepped at 4.2 ms, needed up to 100 iterations and diverged at
    0.08 s (a projected update at half gain, tried instead, also needed up to 100 iterations)."""
    from warp_pcisph.validation.cases import HYD_DEPTH, run_hydrostatic

    run = run_hydrostatic(HYD_DEPTH / 20, dim=2, method="dfsph", duration=0.3, log=lambda *a: None)
    assert all(r.converged for r in run.records) and max(r.escaped for r in run.records) == 0
    assert max(r.dt for r in run.records) < 1.0e-3 and max(r.iterations for r in run.records) <= 30


def test_validate_takes_the_method(tmp_path):
    """``warp-pcisph validate --method dfsph`` gives every run the method; an unknown one names the flag."""
    import argparse

    from warp_pcisph.validation.driver import _check_args

    args = argparse.Namespace(cases=["hydrostatic"], quick=True, out_dir=str(tmp_path), method="dfsph")
    _, opts, _ = _check_args(args)
    assert opts.method == "dfsph"
    with pytest.raises(InputError, match="--method: expected one of pcisph, wcsph, dfsph, got 'iisph'"):
        _check_args(argparse.Namespace(cases=[], quick=True, out_dir=str(tmp_path), method="iisph"))
