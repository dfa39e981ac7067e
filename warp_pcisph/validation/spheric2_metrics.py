"""Metrics of the SPHERIC Test 2 case: the probes of a run against Kleefsman et al. (2005).

The simulation is read at 5 ms frames. The measurement (1 kHz) is compared as a 5 ms
series too: at each frame time t_k, the mean of the samples with |t - t_k| <= 2.5 ms (a
box filter the width of a frame, which also averages out the sensors' +-50 Pa noise).

- **Heights**: mean absolute error over the frames with t <= :data:`HEIGHT_WINDOW`
  (H1, H2 against a tolerance, H3, H4 reported).
- **P1's first impact**: the largest P1 over t <= :data:`IMPACT_WINDOW` (the first impact,
  measured 11.2 kPa at 0.415 s from the raw 1 kHz series, and its decay), its value
  relative to the measured peak and its time.
- **P1's smoothness**: the total variation of P1 over t <= :data:`SMOOTH_WINDOW`,
  sum_k |P1(t_k+1) - P1(t_k)|, divided by that of the measured 5 ms series (24.4 kPa over
  0-1 s). A curve with one impact peak and a slow decay, like the measurement, gives a
  ratio near 1; frame-to-frame jumps of the size the 2 cm run shows (20 -> 0.3 -> 10 kPa)
  give a ratio of 10 or more. The largest single frame-to-frame jump relative to the
  measured peak is reported beside it (the measured 5 ms series: 3.6 kPa, 0.32).
- P1's arrival (first frame above 1 kPa; measured 0.394 s), P2's peak and the mean
  absolute error of every sensor are reported without a tolerance.

Tolerances (:data:`TOL_FULL`) are the targets for the full run (spacing <= 0.02
m, 1.5 s). ``--quick`` (spacing 0.05 m, 0.6 s) uses :data:`TOL_QUICK`, looser, because at
0.05 m the box is 3 spacings high and the kernel (support 0.1 m) averages a sensor over
most of the face; the quick case shows that the run, the probes and the comparison work
and catches gross errors, it is not evidence of agreement.
"""

from __future__ import annotations

import numpy as np

from .metrics import Metric
from .spheric2 import HEIGHT_PROBES, PRESSURE_SENSORS

HEIGHT_WINDOW = 1.5
"""Heights are compared over 0 <= t <= 1.5 s [s]."""
IMPACT_WINDOW = 0.6
"""P1's first impact peak is the largest P1 over t <= 0.6 s [s]."""
SMOOTH_WINDOW = 1.0
"""P1's total variation is taken over t <= 1.0 s [s]."""
ARRIVAL_PRESSURE = 1000.0
"""P1 "arrives" at the first frame above this [Pa] (the measurement: 0.394 s)."""

TOL_FULL = {"height_mae": 0.02, "peak_rel": 0.20, "peak_dt": 0.010, "tv_ratio": 2.0}
"""Full run: H1/H2 MAE [m]; |P1 peak / measured - 1|; |t_peak - measured| [s]; TV ratio [1]."""
TOL_QUICK = {"height_mae": 0.04, "peak_rel": 0.50, "peak_dt": 0.030, "tv_ratio": 3.0}
"""--quick (0.05 m, 0.6 s): the same metrics, looser (see the module's docstring)."""


def frame_average(t_ref: np.ndarray, y_ref: np.ndarray, t: np.ndarray, half_width: float = 0.0025) -> np.ndarray:
    """Mean of ``y_ref`` over |t_ref - t_k| <= half_width [s] at every time t_k of ``t`` (NaN where none)."""
    t_ref = np.asarray(t_ref, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(np.asarray(y_ref, dtype=np.float64))])
    t = np.asarray(t, dtype=np.float64)
    lo = np.searchsorted(t_ref, t - half_width - 1e-12, side="left")
    hi = np.searchsorted(t_ref, t + half_width + 1e-12, side="right")
    n = hi - lo
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (c[hi] - c[lo]) / np.maximum(n, 1), np.nan)


def total_variation(y: np.ndarray) -> float:
    """sum_k |y_k+1 - y_k| of a sampled curve (in y's unit)."""
    y = np.asarray(y, dtype=np.float64)
    return float(np.abs(np.diff(y)).sum()) if y.size > 1 else 0.0


def _window(t: np.ndarray, t_max: float) -> np.ndarray:
    return t <= t_max + 1e-9


def impact_peak(t: np.ndarray, p: np.ndarray, window: float = IMPACT_WINDOW) -> tuple[float, float]:
    """(largest p [Pa], its time [s]) over t <= window (NaN samples skipped)."""
    m = _window(t, window) & np.isfinite(p)
    if not m.any():
        return float("nan"), float("nan")
    k = int(np.argmax(p[m]))
    return float(p[m][k]), float(t[m][k])


def arrival_time(t: np.ndarray, p: np.ndarray, level: float = ARRIVAL_PRESSURE) -> float:
    """First time [s] p exceeds ``level``; NaN if it never does."""
    above = np.nonzero(p > level)[0]
    return float(t[above[0]]) if above.size else float("nan")


def _series(probes: dict, ref: dict) -> tuple[np.ndarray, dict, dict]:
    t = np.asarray(probes["t"], dtype=np.float64)
    names = (*HEIGHT_PROBES, *PRESSURE_SENSORS)
    sim = {k: np.asarray(probes[k], dtype=np.float64) for k in names}
    exp = {k: frame_average(ref["t"], ref[k], t) for k in names}
    return t, sim, exp


def spheric2_metrics(run, ref: dict, quick: bool = False):
    """Metrics of a SPHERIC Test 2 run against the measurements ``ref`` (:func:`~.reference.load_kleefsman`).

    Returns (metrics, data for the report and plots). ``quick`` selects :data:`TOL_QUICK`.
    """
    tol = TOL_QUICK if quick else TOL_FULL
    label = f"s={run.spacing:g}"
    t, sim, exp = _series(run.extra["probes"], ref)
    t_end = float(t[-1])
    metrics: list[Metric] = []
    mae = {}
    hw = _window(t, HEIGHT_WINDOW)
    for k in HEIGHT_PROBES:
        mae[k] = float(np.nanmean(np.abs(sim[k][hw] - exp[k][hw])))
        x = HEIGHT_PROBES[k]
        metrics.append(Metric("spheric2", f"{k} (x={x:g} m) MAE over 0-{min(HEIGHT_WINDOW, t_end):g} s, {label}",
                              mae[k], tol["height_mae"] if k in ("H1", "H2") else float("inf"), unit="m",
                              note="water height at 5 ms frames vs 5 ms means of the data"))
    for k in PRESSURE_SENSORS:
        mae[k] = float(np.nanmean(np.abs(sim[k] - exp[k])))
    metrics += _p1_metrics(t, sim["P1"], exp["P1"], ref, tol, label)
    peak2, t2 = impact_peak(t, sim["P2"])
    ref2, tr2 = impact_peak(ref["t"], ref["P2"])
    metrics.append(Metric("spheric2", f"P2 peak / measured - 1, {label}", peak2 / ref2 - 1.0, float("inf"),
                          note=f"{peak2 / 1e3:.2f} kPa at {t2:.3f} s vs {ref2 / 1e3:.2f} kPa at {tr2:.3f} s"))
    escaped = max((r.escaped for r in run.records), default=0)
    metrics.append(Metric("spheric2", f"escaped particles (max over steps), {label}", float(escaped), 0, "=="))
    data = {"spacing": run.spacing, "fluid_particles": run.fluid_count, "duration": t_end, "quick": quick,
            "viscosity": run.extra.get("viscosity"), "tolerances": tol, "mae": mae, "t": t.tolist(),
            "sim": {k: v.tolist() for k, v in sim.items()}, "exp": {k: v.tolist() for k, v in exp.items()},
            "steps": len(run.records), "wall_s": run.wall_s, "wet_fraction": run.extra.get("wet_fraction"),
            "max_speed": max((r.max_speed for r in run.records), default=0.0)}
    return metrics, data


def _p1_metrics(t, p1, p1_exp, ref, tol, label) -> list[Metric]:
    peak, t_peak = impact_peak(t, p1)
    ref_peak, ref_t = impact_peak(ref["t"], ref["P1"])  # the raw 1 kHz series: 11.24 kPa at 0.415 s
    sw = _window(t, SMOOTH_WINDOW)
    tv_sim, tv_exp = total_variation(p1[sw]), total_variation(p1_exp[sw])
    jump = float(np.abs(np.diff(p1[sw])).max()) if sw.sum() > 1 else 0.0
    jump_exp = float(np.abs(np.diff(p1_exp[sw])).max()) if sw.sum() > 1 else 0.0
    t_arr, t_arr_ref = arrival_time(t, p1), arrival_time(ref["t"], ref["P1"])
    window = f"0-{min(SMOOTH_WINDOW, float(t[-1])):g} s"
    return [
        Metric("spheric2", f"|P1 first-impact peak / measured - 1|, {label}", abs(peak / ref_peak - 1.0),
               tol["peak_rel"], note=f"{peak / 1e3:.2f} kPa vs {ref_peak / 1e3:.2f} kPa "
                                     f"(largest P1 over t <= {IMPACT_WINDOW:g} s)"),
        Metric("spheric2", f"|P1 peak time - measured|, {label}", abs(t_peak - ref_t), tol["peak_dt"], unit="s",
               note=f"{t_peak:.3f} s vs {ref_t:.3f} s"),
        Metric("spheric2", f"P1 total variation / measured ({window}), {label}",
               tv_sim / tv_exp if tv_exp > 0 else float("inf"), tol["tv_ratio"],
               note=f"{tv_sim / 1e3:.1f} kPa vs {tv_exp / 1e3:.1f} kPa; frame-to-frame jumps raise it"),
        Metric("spheric2", f"P1 largest frame-to-frame jump / measured peak ({window}), {label}", jump / ref_peak,
               float("inf"), note=f"{jump / 1e3:.2f} kPa; measured 5 ms series {jump_exp / 1e3:.2f} kPa "
                                  f"({jump_exp / ref_peak:.2f})"),
        Metric("spheric2", f"P1 arrival (first frame > {ARRIVAL_PRESSURE / 1e3:g} kPa) - measured, {label}",
               t_arr - t_arr_ref, float("inf"), unit="s", note=f"{t_arr:.3f} s vs {t_arr_ref:.3f} s"),
    ]
