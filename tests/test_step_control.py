"""PCISPH's step rule that follows the iteration count (``pcisph.step_rule = "iterations"``)."""

import math

import numpy as np

import pytest

import warp_pcisph as wps
from warp_pcisph import InputError
from warp_pcisph.solvers.step_control import GROW, SHRINK, next_factor

CFG = wps.SolverPCISPH.Config(shrink_above=5)  # grows below 4 iterations, holds at 4-5, shrinks above 5


def test_the_factor_grows_holds_and_shrinks_with_the_iterations():
    assert next_factor(1.5, 1.0, 1.0, 3, True, 0, CFG, 10.0) == pytest.approx(1.5 * GROW)
    assert next_factor(1.5, 1.0, 1.0, 4, True, 0, CFG, 10.0) == 1.5
    assert next_factor(1.5, 1.0, 1.0, 5, True, 0, CFG, 10.0) == 1.5
    assert next_factor(1.5, 1.0, 1.0, 6, True, 0, CFG, 10.0) == pytest.approx(1.5 * SHRINK)
    # a halved step: at least the halving, never below the depth bound's step, never above the ceiling
    assert next_factor(3.0, 1.0, 1.0, 40, True, 1, CFG, 10.0) == pytest.approx(3.0 * SHRINK * 0.5)
    assert next_factor(1.05, 1.0, 1.0, 9, True, 0, CFG, 10.0) == 1.0
    assert next_factor(2.0, 1.0, 1.0, 3, True, 0, CFG, 2.1) == 2.1


def test_a_step_another_bound_set_does_not_grow_the_factor():
    # asked for half the controlled step (CFL): no growth; many iterations anchor it at what was asked
    assert next_factor(2.0, 0.5, 1.0, 3, True, 0, CFG, 10.0) == 2.0
    assert next_factor(4.0, 0.5, 1.0, 8, True, 0, CFG, 10.0) == pytest.approx(4.0 * 0.5 * SHRINK)
    assert next_factor(4.0, 0.01, 1.0, 8, True, 0, CFG, 10.0) == pytest.approx(4.0 * 0.5 * SHRINK)  # at most halved
    # frame landing shortens a frame's steps to n/(n+1) of the controlled one: they still count
    assert next_factor(2.0, 0.9, 1.0, 3, True, 0, CFG, 10.0) == pytest.approx(2.0 * GROW)
    assert next_factor(2.0, 1.0, math.inf, 3, True, 0, CFG, 10.0) == 2.0  # no gravity or no water: no bound


@pytest.mark.parametrize("field, value", [("step_rule", "cfl"), ("grow_below", 0), ("shrink_above", 2),
                                          ("step_ceiling", 0.0), ("step_ceiling", math.nan)])
def test_bad_step_rule_options_are_refused(field, value):
    with pytest.raises(InputError, match=f"pcisph.{field}"):
        wps.SolverPCISPH.Config(**{field: value}).validate()


def _dam(rule):
    sc = wps.load_scene("dam_break")
    sc.spacing, sc.duration, sc.fps = 0.05, 0.5, 20.0
    sc.pcisph.step_rule = rule
    sim = sc.build(threads=1)
    recs = []
    sim.add_step_callback(recs.append)
    sim.run()
    bound = [sim.solver.depth_dt(r.fluid_height) for r in recs]
    sim.close()
    return recs, bound


def test_the_iteration_rule_takes_fewer_steps_at_the_same_compression():
    """Measured (0.05 m dam break, 0.5 s): the depth rule 173 steps at 3.44 iterations, the iteration rule
    148 steps at 3.45 iterations, up to 0.850 x the depth bound; both hold every step at or below η = 1 %."""
    depth, _ = _dam("depth")
    follow, bound = _dam("iterations")
    assert len(follow) < 0.9 * len(depth)
    for recs in (depth, follow):
        assert all(r.converged and r.halvings == 0 for r in recs)
        assert max(r.density_error_max for r in recs) <= 0.01 * (1 + 1e-6)
    # the ceiling: never more than step_ceiling (0.85) x the depth bound of the height the step started from
    start = [bound[0]] + bound[:-1]
    assert all(r.dt <= 0.85 * b * (1 + 1e-9) for r, b in zip(follow[1:], start[1:]))


def test_the_factor_survives_a_checkpoint(tmp_path):
    def scene():
        sc = wps.load_scene("dam_break")
        sc.spacing, sc.duration, sc.fps = 0.05, 0.3, 20.0
        return sc

    whole = scene().build(threads=1)
    whole.run()
    x, factor = whole.positions(), whole.solver.step_factor
    whole.close()
    first = scene().build(threads=1)
    first.run(duration=0.15)
    saved = first.solver.step_factor
    first.save_checkpoint(tmp_path / "a.checkpoint")
    first.close()
    assert saved > 1.0  # the rule has moved the step by then, so the resume needs the factor
    resumed = wps.Simulation.resume(tmp_path / "a.checkpoint")
    assert resumed.solver.step_factor == saved
    resumed.run()
    assert np.array_equal(resumed.positions(), x) and resumed.solver.step_factor == factor
    resumed.close()
