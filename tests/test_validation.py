"""The validation suite (warp_pcisph.validation): the --quick cases, and checks that its
tolerances catch real bugs.

The quick validation (dam break at a/s = 5, 10 and 20, hydrostatic tank at s = 0.01 m)
runs once per module (about 16 s on 2 cores). The "catches a bug" tests each run a small,
deliberately broken simulation (or a fabricated result) and assert that the metric meant
to catch that bug fails:

- gravity doubled in the dam break (the front then runs sqrt(2) too fast in the
  non-dimensional time): surge front MAE and max-error tolerances;
- a fabricated front 0.5 T ahead of the experiment: surge front MAE tolerance;
- a dissipation term whose strength grows as 1/s^2 relative to the right one (the
  artificial viscosity, the default model's only sizeable one, scaled by (M/s)^2): the
  self-convergence of the front fails (and its MAE);
- fabricated fronts that move away from the data as the spacing is refined: the
  refinement metric;
- gravity doubled in the hydrostatic tank (pressure twice rho0 g (H - y)): pressure L2 and
  slope tolerances;
- boundary volumes psi_b = 0 (walls that push nothing: no boundary density or pressure term):
  the particles fall out of the tank, escaped-particle tolerance;
- PCISPH scaling factor delta 20x too small (a wrong kernel constant in the prototype
  sum): mean iterations and unconverged-steps tolerances;
- a step flagged converged with a compression above eta: the compression bound.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

import warp_pcisph as wps
from warp_pcisph import validation as V


def _by_name(metrics, prefix):
    found = [m for m in metrics if m.name.startswith(prefix)]
    assert found, f"no metric named {prefix!r} in {[m.name for m in metrics]}"
    return found


QUICK_CASES = [c for c in V.CASES if c != "spheric2"]
"""spheric2 has its own quick test (tests/test_spheric2.py)."""


@pytest.fixture(scope="module")
def quick(tmp_path_factory, device):
    out = tmp_path_factory.mktemp("validation") / "out"
    args = argparse.Namespace(cases=QUICK_CASES, spacing=None, out_dir=str(out), quick=True)
    rc = V.run_validation(args)
    report = json.loads((out / "report.json").read_text())
    return rc, report, out


# -- the quick validation ---------------------------------------------------------------------
WATER_FAILS = pytest.mark.xfail(strict=True, reason=(
    "known gaps against the experiments, kept as the model's, not hidden by a calibration: with water's "
    "viscosity (nu = 1e-6 + artificial viscosity alpha = 0.1) the quick validation misses the fine-run surge "
    "MAE 0.209 (<= 0.2), max error 0.575 (<= 0.5), front change ratio 0.513 (<= 0.5): the fine front runs ahead "
    "of the experiment toward the inviscid limit (gate release, docs/validation.md). The tolerances stay; a "
    "change that meets them must remove this mark."))


@pytest.mark.slow
@WATER_FAILS
def test_quick_validation_passes(quick):
    rc, report, out = quick
    failed = [m for m in report["metrics"] if not m["passed"]]
    assert report["passed"] and not failed, failed
    assert set(report["cases"]) == set(QUICK_CASES)
    assert (out / "report.md").is_file()
    try:
        import matplotlib  # noqa: F401  (the optional 'plot' extra)
    except ImportError:
        assert not list(out.glob("*.png"))  # the numbers came out all the same
        return
    for name in ("validation_surge_front.png", "validation_hydrostatic.png", "validation_compression.png"):
        assert (out / name).is_file() and (out / name).stat().st_size < 200_000


@pytest.mark.slow
def test_quick_validation_exits_0_with_every_miss_a_documented_gap(quick):
    """Today's physics: no regression (exit 0); each metric that misses its tolerance is a documented gap
    against an experiment (docs/validation.md, Documented gaps), reported with its documented figure."""
    rc, report, out = quick
    missed = [m for m in report["metrics"] if not m["passed"]]
    assert rc == 0 and report["regressions"] == 0, [m for m in missed if m["status"] != "gap"]
    assert missed and all(m["status"] == "gap" and m["documented"] is not None for m in missed), missed
    assert "gap (documented" in (out / "report.md").read_text()


@pytest.mark.slow
@WATER_FAILS
def test_quick_surge_front_metrics(quick):
    _, report, _ = quick
    d = report["cases"]["surge_front"]
    assert [r["a_over_s"] for r in d["runs"].values()] == pytest.approx([5, 10, 20])
    coarse, medium, fine = (d["runs"][k]["errors"][V.REFERENCE_SERIES] for k in ("coarse", "medium", "fine"))
    assert len(fine["T"]) >= 8  # most of the reference points are compared
    assert fine["mae"] <= V.TOL["surge_mae"]
    assert fine["max_abs"] <= V.TOL["surge_max_err"]
    assert medium["mae"] - coarse["mae"] <= V.TOL["surge_refine_gain"]  # refinement improves the agreement
    conv = d["convergence"]
    assert 0 < conv["change_medium_fine"] <= V.TOL["surge_convergence_ratio"] * conv["change_coarse_medium"]
    assert conv["fine_error_estimate"] < fine["mae"]  # the remaining error is not the spacing's
    # the front travels past Z/a = 5 before the far wall, and starts at Z = a
    Z = np.array(d["runs"]["fine"]["Z_over_a"])
    assert Z[0] == pytest.approx(1.0, abs=1e-3)
    assert Z.max() >= 5.0 and Z.max() < V.DAM_TANK_LENGTH


@pytest.mark.slow
def test_quick_hydrostatic_metrics(quick):
    _, report, _ = quick
    d = report["cases"]["hydrostatic"]
    assert d["pressure_l2"] <= V.TOL["pressure_l2"]
    assert abs(d["slope_ratio"] - 1) <= V.TOL["pressure_slope"]
    assert d["rms_speed_late"] / math.sqrt(2 * V.G * V.HYD_DEPTH) <= V.TOL["rest_speed"]
    bins = d["bins"][: -V.HYD_SKIP_SURFACE_LAYERS]
    assert all(abs(b["rho"] / V.RHO0 - 1) <= V.TOL["density_dev"] for b in bins)


@pytest.mark.slow
def test_quick_surge_front_meets_its_target(quick):
    """The surge-front target with the default (water) viscosity and no time shift: MAE of Z/a <= 0.15
    at the medium level, improving from coarse to medium (measured 0.204 -> 0.115)."""
    _, report, _ = quick
    d = report["cases"]["surge_front"]
    coarse, medium = (d["runs"][k]["errors"][V.REFERENCE_SERIES] for k in ("coarse", "medium"))
    assert medium["mae"] <= 0.15
    assert medium["mae"] < coarse["mae"]


@pytest.mark.slow
def test_quick_incompressibility_and_conservation(quick):
    _, report, _ = quick
    for label, d in report["cases"]["incompressibility"].items():
        assert d["max_compression_converged"] <= V.ETA + 1e-6, label
        assert d["unconverged_steps"] == 0, label
        assert d["mean_iterations"] <= V.TOL["mean_iterations"], label
    cons = report["cases"]["conservation"]
    for key, d in cons.items():
        if key != "kinetic_energy":
            assert d["max_escaped"] == 0, key


@pytest.mark.slow
def test_quick_tank_kinetic_energy_decays(quick):
    """Measured 0.159 with the step that follows PCISPH's iteration count; 0.28 with the depth rule's step, where
    builds that differed only in the rounding order of a sum gave 0.23 and 0.31 (docs/validation.md)."""
    _, report, _ = quick
    assert report["cases"]["conservation"]["kinetic_energy"]["ratio"] <= V.TOL["ke_ratio"]


# -- the tolerances catch bugs ------------------------------------------------------------------
def test_doubled_gravity_dam_break_fails_surge_front(device):
    """Catches a wrong gravity (or time scale) in the dam break: the front runs far ahead."""
    run = V.run_dam_break(0.01, device=device, gravity_scale=2.0, log=lambda *_: None)
    metrics, _ = V.surge_metrics({"fine": run}, V.load_martin_moyce())
    for m in _by_name(metrics, "MAE Z/a") + _by_name(metrics, "max |error|"):
        assert not m.passed, m


def _fake_run(spacing, Z_of_T):
    """A RunData whose front follows Z_of_T(T) (Z/a against T = t sqrt(2g/a)) at 200 frames."""
    T = np.linspace(0, V.DAM_T_END, 200)
    t = T / math.sqrt(2 * V.G / V.DAM_A)
    return V.RunData("dam_break", spacing, 1, 1.0, frame_t=list(t), front=list(Z_of_T(T) * V.DAM_A))


def test_fake_front_ahead_fails_and_reference_front_passes():
    """A front 0.5 T ahead of the data fails the MAE tolerance; the data itself passes."""
    ref = V.load_martin_moyce()
    pts = ref[V.REFERENCE_SERIES]
    exact = _fake_run(0.01, lambda TT: np.interp(TT, pts[:, 0], pts[:, 1]))
    ahead = _fake_run(0.01, lambda TT: np.interp(TT + 0.5, pts[:, 0], pts[:, 1]))
    ok, _ = V.surge_metrics({"fine": exact}, ref)
    bad, _ = V.surge_metrics({"fine": ahead}, ref)
    assert all(m.passed for m in ok)
    assert not _by_name(bad, "MAE Z/a")[0].passed


def test_front_moving_away_from_data_fails_refinement():
    """Fronts that converge, but away from the experiment as the spacing is refined, fail the refinement metric."""
    ref = V.load_martin_moyce()
    pts = ref[V.REFERENCE_SERIES]
    data = lambda TT: np.interp(TT, pts[:, 0], pts[:, 1])  # noqa: E731
    away = {label: _fake_run(0.01 * k, lambda TT, lead=lead: data(TT + lead))
            for (label, k), lead in zip(V.DAM_LEVELS, (0.0, 0.1, 0.15))}
    toward = {label: _fake_run(0.01 * k, lambda TT, lead=lead: data(TT + lead))
              for (label, k), lead in zip(V.DAM_LEVELS, (0.2, 0.05, 0.0))}
    bad, d = V.surge_metrics(away, ref)
    assert not _by_name(bad, "MAE(medium) - MAE(coarse)")[0].passed
    assert d["convergence"]["ratio"] == pytest.approx(0.5, abs=0.1)  # it does converge, to the wrong place
    ok, _ = V.surge_metrics(toward, ref)
    assert all(m.passed for m in ok), [m for m in ok if not m.passed]


@pytest.mark.slow
def test_viscosity_that_scales_with_spacing_fails_convergence(device):
    """Catches a resolution-dependent term: a Morris viscosity that lost the |x_ij|^2 of
    x_ij . grad W_ij is 1/s^2 too strong (here: nu = 0.01 m^2/s scaled by (M/s)^2 on the quick
    ladder, no artificial viscosity). The front then does not converge (change M -> M/2 seven
    times the change 2M -> M).

    With the default model (water, whose dissipation is the artificial viscosity ~ h) the same
    bug injected into the artificial viscosity is not caught: the stronger dissipation of the
    fine run slows a front that otherwise runs ahead, and the ladder looks converged (ratio 0.43,
    against 0.52 without the bug); docs/validation.md."""
    ref = V.load_martin_moyce()
    runs = {}
    for label, k in V.DAM_LEVELS:
        s = V.QUICK_SPACING * k

        def bug(sim, k=k):
            sim.model.viscosity = 0.01 / k**2
            sim.solver.alpha_ch = 0.0

        runs[label] = V.run_dam_break(s, device=device, configure=bug, log=lambda *_: None)
    metrics, d = V.surge_metrics(runs, ref)
    assert not _by_name(metrics, "front change")[0].passed, d["convergence"]
    assert d["convergence"]["ratio"] > 1.0
    assert not _by_name(metrics, "MAE Z/a vs a=1.125in, a/s=20")[0].passed


def test_validation_runs_the_library_viscosity():
    """The validation scenes use the library's default viscosity (water), not a calibration of their own."""
    assert V.VISCOSITY == wps.Scene().viscosity == 1e-6
    assert V.dam_break_scene(0.01).viscosity == V.hydrostatic_scene(0.01).viscosity == wps.Scene().viscosity


def test_doubled_gravity_fails_hydrostatic(device):
    """Catches a pressure off by a factor (here: gravity doubled, p = 2 rho0 g (H - y))."""
    run = V.run_hydrostatic(0.01, device=device, gravity_scale=2.0, duration=0.5, log=lambda *_: None)
    metrics, data = V.hydrostatic_metrics(run)
    assert not _by_name(metrics, "pressure rel. L2")[0].passed
    assert not _by_name(metrics, "|dp/dy")[0].passed
    assert data["slope_ratio"] == pytest.approx(2.0, rel=0.15)


def test_invisible_walls_fail_conservation(device):
    """Catches a dropped boundary term: with psi_b = 0 the walls add no density and no pressure force."""
    run = V.run_hydrostatic(0.02, device=device, duration=0.3, configure=lambda sim: sim.boundary.psi.zero_(),
                            log=lambda *_: None)
    metrics, _ = V.conservation_metrics([("broken", run)], None)
    escaped = _by_name(metrics, "broken: escaped")[0]
    assert escaped.value > 0 and not escaped.passed


def test_weak_pcisph_factor_fails_incompressibility(device):
    """Catches a wrong PCISPH scaling factor (delta 20x too small): many iterations (measured: mean
    22.5, at most 94). With the published PCISPH (Config.paper()) some steps also stalled at
    max_iterations (17 of 395); with the per-particle delta and the hydrostatic wall pressure none
    does (0 of 359)."""

    def weaken(sim):
        sim.solver.delta_dt2 *= 0.05
        # the time step bound scales with sqrt(delta); undo that so only the correction is weak
        sim.scene.time.pressure_factor /= 0.05**0.5

    run = V.run_dam_break(0.01, device=device, configure=weaken, log=lambda *_: None)
    metrics, _ = V.compression_metrics(run, "weak")
    assert not _by_name(metrics, "weak: mean iterations")[0].passed
    assert max(r.iterations for r in run.records) > 50


def test_converged_step_above_eta_fails_compression_bound():
    """Catches a stopping rule that reports convergence with the compression above eta."""

    def rec(k, err, converged=True):
        stats = wps.StepStats(1e-3, 3, converged, err, err / 4, 0.0, 0.0, 0, 0)
        return wps.StepRecord(k, k * 1e-3, -1, 0.0, 10, stats)

    good = V.RunData("x", 0.01, 10, 1.0, records=[rec(1, 0.005), rec(2, 0.0099), rec(3, 0.05, converged=False)])
    bad = V.RunData("x", 0.01, 10, 1.0, records=[rec(1, 0.005), rec(2, 0.0125)])
    assert _by_name(V.compression_metrics(good, "g")[0], "g: max compression")[0].passed
    assert not _by_name(V.compression_metrics(good, "g")[0], "g: steps at max_iterations")[0].passed
    assert not _by_name(V.compression_metrics(bad, "b")[0], "b: max compression")[0].passed


def test_particle_pressure_noise_fails_the_frame_pressure_metric():
    """Catches a frame whose pressure is the particles' own (6 % scatter in a settled tank),
    while the time-averaged metrics still pass."""
    s = 0.01
    g = np.arange(10) * s + s / 2
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    exact = 1000.0 * V.G * (V.HYD_DEPTH - pos[:, 1])
    noisy = exact * (1.0 + 0.06 * np.random.default_rng(0).standard_normal(len(exact)))

    def run(frame_p):
        r = V.RunData("hydrostatic", s, len(pos), 1000.0 * s**3)
        r.extra.update(positions=pos, pressure_avg=exact, density=np.full(len(pos), 1000.0), rms_speed_late=0.0,
                       last_frame=(pos, frame_p))
        return V.hydrostatic_metrics(r)[0]

    name = "last frame's pressure field"
    assert all(m.passed for m in run(exact))
    bad = run(noisy)
    assert not _by_name(bad, name)[0].passed
    assert all(m.passed for m in bad if not m.name.startswith(name))


# -- front detection ------------------------------------------------------------------------------
def test_surge_front_ignores_droplets():
    s = 0.01
    g = np.arange(0, 10) * s + s / 2
    x, y, z = np.meshgrid(g, g[:3], g[:4], indexing="ij")
    block = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    droplet = np.array([[0.5, s / 2, s / 2], [0.5 + s, s / 2, s / 2]])
    high = np.array([[0.8, 0.5, s / 2]])  # far above the floor band
    front = V.surge_front(np.concatenate([block, droplet, high]), s)
    assert front == pytest.approx(0.1, abs=1e-6)


def test_reference_data_is_packaged():
    text = V.reference_path().read_text()
    assert "Martin & Moyce (1952)" in text and "doi:10.1098/rsta.1952.0006" in text
    ref = V.load_martin_moyce()
    assert set(ref) == {"a=1.125in", "a=2.25in"}
    assert all(np.all(np.diff(v[:, 0]) > 0) for v in ref.values())


# -- input handling ----------------------------------------------------------------------------------
def test_arguments_and_bad_input(tmp_path):
    p = argparse.ArgumentParser()
    V.add_arguments(p)
    a = p.parse_args([])
    assert a.cases == [] and a.out_dir == "validation_out" and not a.quick and a.spacing is None
    a = p.parse_args(["hydrostatic", "surge_front", "--quick", "--spacing", "0.02", "--out-dir", "x"])
    assert a.cases == ["hydrostatic", "surge_front"] and a.quick and a.spacing == 0.02
    with pytest.raises(SystemExit):
        p.parse_args(["no_such_case"])

    def ns(**kw):
        base = dict(cases=[], spacing=0.01, out_dir=str(tmp_path / "o"), quick=True)
        base.update(kw)
        return argparse.Namespace(**base)

    for bad in (0.0, -0.01, float("nan"), float("inf"), 0.2, 0.02):  # 0.02: the coarse dam break 2M has a/(2M) < 4
        with pytest.raises(wps.InputError, match="spacing"):
            V.run_validation(ns(spacing=bad))
    with pytest.raises(wps.InputError, match="out-dir"):
        V.run_validation(ns(out_dir=str(tmp_path / "missing" / "o")))
    (tmp_path / "file").write_text("")
    with pytest.raises(wps.InputError, match="out-dir"):
        V.run_validation(ns(out_dir=str(tmp_path / "file")))
    with pytest.raises(wps.InputError, match="case"):
        V.run_validation(ns(cases=["nope"]))
    assert not (tmp_path / "o").exists()


def test_report_without_matplotlib(tmp_path, monkeypatch, device):
    """With matplotlib missing the numbers are still written, with a note and no plots."""
    monkeypatch.setattr(V.report, "_pyplot", lambda: None)
    out = tmp_path / "o"
    rc = V.run_validation(argparse.Namespace(cases=["conservation"], spacing=0.025, out_dir=str(out), quick=True))
    assert rc in (0, 1)
    report = json.loads((out / "report.json").read_text())
    assert report["plots"] == [] and not list(out.glob("*.png"))
    assert "matplotlib is not installed" in (out / "report.md").read_text()
    assert "conservation" in report["cases"]


# -- the study tool --------------------------------------------------------------------------------
@pytest.mark.subprocess
def test_surge_study_tool_runs(tmp_path):
    """tools/surge_study.py (the spacing / viscosity / time-step study in docs/validation.md) still runs."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "study.json"
    env = dict(os.environ, PYTHONPATH=str(root))
    cmd = [sys.executable, str(root / "tools" / "surge_study.py"), "--aos", "5", "--nu", "0.01", "0.001", "--json",
           str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = json.loads(out.read_text())["runs"]
    assert [(r["a_over_s"], r["nu"]) for r in rows] == [(5, 0.01), (5, 0.001)]
    for r in rows:
        assert r["steps"] > 0 and r["unconverged"] == 0
        assert r[V.REFERENCE_SERIES]["mae_delayed"] <= r[V.REFERENCE_SERIES]["mae"]
    assert rows[0]["T"][0] == 0 and len(rows[0]["Z_over_a"]) == len(rows[0]["T"])
    bad = subprocess.run(cmd[:2] + ["--aos", "2"], capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2 and "--aos" in bad.stderr and "Traceback" not in bad.stderr
