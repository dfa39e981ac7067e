"""SPHERIC Test 2 (warp_pcisph.validation.spheric2): the data, the scene, the probes, the metrics,
and the --quick case (0.05 m, 0.6 s, about 10 s on 2 cores).

The probes are checked against states whose readings are known (a flat layer has height H,
a pool at rest presses rho0 g (H - y) on a wall), and the metrics against fabricated runs:
the measurement itself passes, a P1 that jumps from frame to frame or arrives late fails.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

import warp_pcisph as wps
from warp_pcisph import validation as V
from warp_pcisph.validation import spheric2 as S
from warp_pcisph.validation import spheric2_metrics as SM

RHO0, G = 1000.0, 9.81


def _lattice(lo, hi, s):
    axes = [np.arange(lo[d], hi[d] - 1e-9, s) + s / 2 for d in range(3)]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1)


def _by_name(metrics, prefix):
    found = [m for m in metrics if m.name.startswith(prefix)]
    assert found, f"no metric named {prefix!r} in {[m.name for m in metrics]}"
    return found[0]


# -- data and scene ----------------------------------------------------------------------------------
def test_measurements_are_packaged_with_their_citation():
    text = V.kleefsman_path().read_text()
    assert "Kleefsman" in text and "J. Comput. Phys. 206:363-393" in text
    ref = V.load_kleefsman()
    assert set(ref) == {"t", *S.HEIGHT_PROBES, *S.PRESSURE_SENSORS}
    assert np.allclose(np.diff(ref["t"]), 1e-3, atol=2e-5)  # one sample per millisecond
    assert ref["H4"][0] == pytest.approx(0.547, abs=0.002)  # H4 stands in the column
    peak, t_peak = SM.impact_peak(ref["t"], ref["P1"])
    assert peak == pytest.approx(11.2e3, rel=0.01) and t_peak == pytest.approx(0.415, abs=1e-3)
    # H1 (x = 1.456) is nearest the column and wet first, H3 (behind the box) last
    first_wet = {k: ref["t"][np.argmax(ref[k] > 0.02)] for k in ("H1", "H2", "H3")}
    assert first_wet["H1"] < first_wet["H2"] < first_wet["H3"]


def test_builtin_scene_is_the_validated_geometry_at_library_defaults():
    sc = wps.load_scene("spheric2")
    assert (sc.tank.lo, sc.tank.hi) == S.TANK
    assert [(b.lo, b.hi) for b in sc.fluid_blocks] == [S.WATER]
    assert [(b.lo, b.hi) for b in sc.obstacles] == [S.BOX]
    default = wps.Scene()
    for name in ("viscosity", "rest_density", "gravity", "method", "pcisph", "wcsph", "time"):
        assert getattr(sc, name) == getattr(default, name), name  # the validation calibrates nothing
    v = S.spheric2_scene(0.05, 0.6)
    assert (v.spacing, v.duration, v.fps) == (0.05, 0.6, pytest.approx(200.0))
    for name, (point, normal) in S.PRESSURE_SENSORS.items():  # every sensor lies on the box's surface
        axis = int(np.argmax(np.abs(normal)))
        assert point[axis] == pytest.approx(S.BOX[1][axis]), name
        assert all(S.BOX[0][d] < point[d] < S.BOX[1][d] for d in range(3) if d != axis), name


# -- probes ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("depth", [0.02, 0.1, 0.3])
def test_height_probe_reads_a_flat_layer(depth):
    s = 0.02
    x = _lattice((0, 0, 0), (0.4, depth, 0.4), s)
    for px, pz in ((0.2, 0.2), (0.21, 0.2), (0.213, 0.207)):  # on, between and off lattice columns
        assert S.water_height(x, px, pz, s) == pytest.approx(depth, abs=1e-4)


def test_height_probe_ignores_spray_and_reads_zero_when_dry():
    s = 0.02
    x = _lattice((0, 0, 0), (0.4, 0.1, 0.4), s)
    spray = np.array([[0.2, 0.3, 0.2], [0.21, 0.32, 0.2]])
    assert S.water_height(np.concatenate([x, spray]), 0.2, 0.2, s) == pytest.approx(0.1, abs=1e-3)
    assert S.water_height(x, 0.8, 0.2, s) == 0.0  # beyond the pool
    assert S.water_height(spray, 0.2, 0.2, s) == 0.0  # only spray above a dry floor


def test_pressure_sensor_reads_hydrostatic_pressure_on_a_wall():
    s, depth = 0.02, 0.3
    x = _lattice((0, 0, 0), (0.4, depth, 0.4), s)  # water in x > 0 against a wall at x = 0
    p = RHO0 * G * (depth - x[:, 1])
    for y in (0.061, 0.101, 0.141):
        got = S.sensor_pressure(x, p, (0.0, y, 0.2), (1, 0, 0), s, RHO0, (0, -G, 0))
        assert got == pytest.approx(RHO0 * G * (depth - y), rel=0.01)
    floor = S.sensor_pressure(x, p, (0.2, 0.0, 0.2), (0, 1, 0), s, RHO0, (0, -G, 0))
    assert floor == pytest.approx(RHO0 * G * depth, rel=0.01)  # carried down the hydrostatic gradient
    assert S.sensor_pressure(x, p, (0.0, 0.5, 0.2), (1, 0, 0), s, RHO0, (0, -G, 0)) == 0.0  # dry
    # near the floor the support is cut twice: normalised by the corner's wet fraction, not by 1/2
    pool = ((0, 0, 0), (0.4, 1.0, 0.4))
    for s_ in (0.02, 0.05):
        xl = _lattice((0, 0, 0), (0.4, depth, 0.4), s_)
        pl = RHO0 * G * (depth - xl[:, 1])
        wet = S.wet_fraction((0.0, 0.021, 0.2), (1, 0, 0), s_, tank=pool, solids=())
        assert wet < 0.5
        got = S.sensor_pressure(xl, pl, (0.0, 0.021, 0.2), (1, 0, 0), s_, RHO0, (0, -G, 0), wet)
        assert got == pytest.approx(RHO0 * G * (depth - 0.021), rel=0.02), s_
    # fluid behind the face does not count
    behind = S.sensor_pressure(x, p, (0.3, 0.1, 0.2), (-1, 0, 0), s, RHO0, (0, -G, 0))
    assert behind == pytest.approx(RHO0 * G * (depth - 0.1), rel=0.01)


def test_pressure_sensor_in_2d_reads_hydrostatic_pressure():
    # the same sensor on a 2D lattice (z = 0, V_j = s^2, the 2D kernel), as tools/spheric2_front2d.py reads P1
    s, depth = 0.01, 0.3
    g = np.arange(s / 2, 0.4, s)
    gx, gy = np.meshgrid(g, np.arange(s / 2, depth, s), indexing="ij")
    x = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
    p = RHO0 * G * (depth - x[:, 1])
    pool = ((0, 0, -1), (0.4, 1.0, 1))
    for y in (0.011, 0.061, 0.141):
        wet = S.wet_fraction((0.0, y, 0.0), (1, 0, 0), s, tank=pool, solids=(), dim=2)
        assert wet == pytest.approx(0.5, abs=1e-3) if y >= 2 * s else wet < 0.5
        got = S.sensor_pressure(x, p, (0.0, y, 0.0), (1, 0, 0), s, RHO0, (0, -G, 0), wet, dim=2)
        assert got == pytest.approx(RHO0 * G * (depth - y), rel=0.02), y


# -- metrics -----------------------------------------------------------------------------------------
def _fake_run(probes_of_t, duration=1.5, spacing=0.02):
    t = np.arange(0.0, duration + 1e-9, S.FRAME_DT)
    probes = {"t": t.tolist(), **{k: list(v) for k, v in probes_of_t(t).items()}}
    return V.RunData("spheric2", spacing, 1, 1.0, extra={"probes": probes, "viscosity": 1e-6})


def _measured(shift=0.0):
    ref = V.load_kleefsman()

    def probes(t):
        return {k: np.nan_to_num(SM.frame_average(ref["t"], ref[k], t - shift))
                for k in (*S.HEIGHT_PROBES, *S.PRESSURE_SENSORS)}

    return probes


def test_measured_curves_pass_and_noisy_or_late_pressure_fails():
    ref = V.load_kleefsman()
    ok, data = SM.spheric2_metrics(_fake_run(_measured()), ref)
    assert all(m.passed for m in ok), [m for m in ok if not m.passed]
    assert _by_name(ok, "P1 total variation").value == pytest.approx(1.0)

    def jumpy(t):
        d = _measured()(t)
        d["P1"] = d["P1"] * np.where(np.arange(len(t)) % 2, 0.05, 1.9)  # 20 -> 0.5 -> 19 kPa ...
        return d

    bad, _ = SM.spheric2_metrics(_fake_run(jumpy), ref)
    assert not _by_name(bad, "P1 total variation").passed
    assert _by_name(bad, "P1 total variation").value > 10
    late, _ = SM.spheric2_metrics(_fake_run(_measured(shift=0.06)), ref)  # the surge 60 ms late
    assert not _by_name(late, "|P1 peak time").passed
    assert _by_name(late, "P1 arrival").value == pytest.approx(0.06, abs=0.003)

    def high(t):
        d = _measured()(t)
        d["H2"] = d["H2"] * 1.5
        return d

    assert not _by_name(SM.spheric2_metrics(_fake_run(high), ref)[0], "H2 ").passed


def test_spheric2_spacing_argument_is_checked(tmp_path):
    p = argparse.ArgumentParser()
    V.add_arguments(p)
    a = p.parse_args(["spheric2", "--spheric2-spacing", "0.04", "--threads", "1"])
    assert a.cases == ["spheric2"] and a.spheric2_spacing == 0.04 and a.threads == 1
    for bad in (0.0, -0.02, float("nan"), float("inf"), 0.1):
        ns = argparse.Namespace(cases=["spheric2"], spacing=None, spheric2_spacing=bad, out_dir=str(tmp_path / "o"),
                                quick=True)
        with pytest.raises(wps.InputError, match="spheric2-spacing"):
            V.run_validation(ns)
    assert not (tmp_path / "o").exists()


# -- the quick case ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def quick(tmp_path_factory, device):
    out = tmp_path_factory.mktemp("spheric2") / "out"
    args = argparse.Namespace(cases=["spheric2"], spacing=None, out_dir=str(out), quick=True)
    rc = V.run_validation(args)
    return rc, json.loads((out / "report.json").read_text()), out


@pytest.mark.slow
def test_quick_spheric2_runs_and_reads_every_probe(quick):
    _, report, out = quick
    d = report["cases"]["spheric2"]
    assert d["spacing"] == S.QUICK_SPACING and d["quick"] and d["tolerances"] == SM.TOL_QUICK
    t = np.array(d["t"])
    assert t[-1] == pytest.approx(S.QUICK_DURATION) and np.allclose(np.diff(t), S.FRAME_DT)
    assert all(np.isfinite(d["sim"][k]).all() for k in d["sim"])
    assert d["sim"]["H4"][0] == pytest.approx(0.55, abs=0.005)  # the column, read by the probe standing in it
    assert max(d["sim"]["H3"]) < 0.01  # behind the box: dry until 0.9 s
    assert max(d["sim"]["P1"]) > 1e3  # the surge reached the box
    metrics = {m["name"]: m for m in report["metrics"]}
    for name, m in metrics.items():
        if name.startswith(("H1 ", "H2 ", "escaped", "spheric2 s=")):
            assert m["passed"], m
    if (out / "validation_spheric2.png").exists():
        assert (out / "validation_spheric2.png").stat().st_size < 300_000


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "known gap: P1 at the impact alternates between frames (the water bounces off the box face) and the surge "
    "arrives late; at the quick spacing (0.05 m) the P1 peak is 43.2 kPa at 0.505 s and its total variation "
    "14.9x the measured one (docs/validation.md, SPHERIC Test 2). Remove this mark when the solver passes."))
def test_quick_spheric2_pressure_metrics(quick):
    _, report, _ = quick
    failed = [m for m in report["metrics"] if m["case"] == "spheric2" and not m["passed"]]
    assert not failed, failed
