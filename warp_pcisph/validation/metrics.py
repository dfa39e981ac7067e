"""Metrics of the validation cases: each returns (list of :class:`Metric`, data for the report)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .cases import (DAM_A, DAM_LEVELS, DAM_Z_LIMIT, HYD_AVERAGE_FROM, HYD_DEPTH, HYD_DURATION, HYD_SKIP_SURFACE_LAYERS,
                    REFERENCE_SERIES, RHO0, G, RunData)

# -- tolerances ------------------------------------------------------------------------------
TOL = {
    "surge_mae": 0.2,  # mean |Z/a - Z_ref/a| on the fine run
    "surge2d_mae": 0.1,  # the same for the fine (a/s = 100) true 2D run
    "surge_max_err": 0.5,  # largest |error| of Z/a at any reference time (fine run)
    "surge_refine_gain": 0.0,  # MAE(medium) - MAE(coarse) <= 0: refining from 2M to M improves the agreement
    "surge_convergence_ratio": 0.5,  # |Z(M/2) - Z(M)| / |Z(M) - Z(2M)| <= 0.5: at least first-order convergence
    "pressure_l2": 0.15,  # relative L2 error of binned p below the surface layers
    "frame_pressure_l2": 0.03,  # the last frame's pressure field, particle by particle, below the top 3 layers
    "pressure_slope": 0.10,  # |dp/dy / (-rho0 g) - 1| of a linear fit
    "density_dev": 0.01,  # max |rho_bin / rho0 - 1| below the surface layers
    "rest_speed": 0.02,  # late RMS speed / sqrt(2 g H)
    "unconverged_fraction": 0.001,  # steps that hit max_iterations, fraction of all steps
    "mean_iterations": 10.0,  # mean PCISPH iterations per step
    "ke_ratio": 0.25,  # late-window mean KE / early-window mean KE of the tank at rest
}


@dataclass
class Metric:
    """One measured number with its tolerance.

    ``op`` is ``"<="`` (value must not exceed ``tol``), ``">="`` or ``"=="``.
    """

    case: str
    name: str
    value: float
    tol: float
    op: str = "<="
    unit: str = ""
    note: str = ""

    @property
    def passed(self) -> bool:
        v = self.value
        if v is None or not math.isfinite(v):
            return False
        if self.op == "<=":
            return v <= self.tol
        if self.op == ">=":
            return v >= self.tol
        return v == self.tol

    def to_dict(self) -> dict:
        d = asdict(self)
        d["passed"] = self.passed
        return d


def front_errors(T: np.ndarray, Z: np.ndarray, ref: np.ndarray, z_limit: float = DAM_Z_LIMIT) -> np.ndarray:
    """Errors Z_sim/a - Z_ref/a at the reference times inside the simulated range.

    Returns an array (k, 3) of (T_ref, Z_ref, error); reference points beyond the simulated
    time or with Z_ref > z_limit (the front would feel the far wall) are left out.
    """
    T = np.asarray(T, dtype=np.float64)
    Z = np.asarray(Z, dtype=np.float64)
    ok = np.isfinite(Z)
    T, Z = T[ok], Z[ok]
    rows = []
    for tr, zr in ref:
        if T.size < 2 or tr < T[0] or tr > T[-1] or zr > z_limit:
            continue
        rows.append((tr, zr, float(np.interp(tr, T, Z)) - zr))
    return np.array(rows).reshape(-1, 3)




def front_change(a_run: tuple[np.ndarray, np.ndarray], b_run: tuple[np.ndarray, np.ndarray],
                 t_from: float = 0.5, z_limit: float = DAM_Z_LIMIT, samples: int = 200) -> float:
    """Mean |Z_b/a - Z_a/a| of two simulated fronts (T, Z/a) on a common grid of T.

    The grid runs from ``t_from`` to the first time either front reaches ``z_limit`` (or
    the end of the shorter run). This is how much the front moved when the spacing
    changed, the quantity a self-convergence study compares between levels.
    """
    curves, ends = [], []
    for T, Z in (a_run, b_run):
        ok = np.isfinite(Z)  # frames without a front (none expected) are skipped, as in front_errors
        T, Z = T[ok], Z[ok]
        if T.size < 2:
            return float("nan")
        past = np.nonzero(Z >= z_limit)[0]
        ends.append(T[past[0]] if past.size else T[-1])
        curves.append((T, Z))
    t_to = min(ends)
    if not t_to > t_from:
        return float("nan")
    grid = np.linspace(t_from, t_to, samples)
    za, zb = (np.interp(grid, T, Z) for T, Z in curves)
    return float(np.abs(zb - za).mean())


def surge_metrics(runs: dict[str, RunData | None], ref: dict[str, np.ndarray], a: float = DAM_A,
                  case: str = "surge_front", mae_tol: float | None = None):
    """Metrics of the surge front; returns (metrics, data for the report and plot).

    ``runs`` maps the labels of :data:`DAM_LEVELS` ("coarse", "medium", "fine") to their
    runs; "fine" is required, the others may be missing (then the refinement metrics are
    left out). The fine run must agree with the experiment (MAE, max error); with all three
    levels, the agreement must improve from coarse to medium and the front must converge
    (the change medium -> fine at most half the change coarse -> medium).
    """
    scale = math.sqrt(2 * G / a)
    data: dict = {"series_used": REFERENCE_SERIES, "runs": {}}
    metrics = []
    mae = {}
    curves = {}
    for label, _ in DAM_LEVELS:
        run = runs.get(label)
        if run is None:
            continue
        T = np.asarray(run.frame_t, dtype=np.float64) * scale
        Z = np.asarray(run.front, dtype=np.float64) / a
        curves[label] = (T, Z)
        per = {}
        for series, pts in ref.items():
            e = front_errors(T, Z, pts)
            per[series] = {
                "T": e[:, 0].tolist(), "Z_ref": e[:, 1].tolist(), "error": e[:, 2].tolist(),
                "mae": float(np.abs(e[:, 2]).mean()) if len(e) else float("nan"),
                "max_abs": float(np.abs(e[:, 2]).max()) if len(e) else float("nan"),
                "mean_signed": float(e[:, 2].mean()) if len(e) else float("nan"),
            }
        data["runs"][label] = {"spacing": run.spacing, "a_over_s": a / run.spacing, "fluid_particles": run.fluid_count,
                               "T": T.tolist(), "Z_over_a": Z.tolist(), "errors": per}
        mae[label] = per[REFERENCE_SERIES]["mae"]
        name = f"MAE Z/a vs {REFERENCE_SERIES}, a/s={a / run.spacing:g}"
        if label == "fine":
            metrics.append(Metric(case, name, mae[label], TOL["surge_mae"] if mae_tol is None else mae_tol,
                                  note="mean |Z/a - Z_ref/a| at the reference times"))
            metrics.append(Metric(case, f"max |error| Z/a, a/s={a / run.spacing:g}", per[REFERENCE_SERIES]["max_abs"],
                                  TOL["surge_max_err"]))
        else:
            metrics.append(Metric(case, name, mae[label], float("inf"), note=f"{label} run, reported"))
    if "fine" not in curves:
        raise ValueError("surge_metrics needs the fine run")
    if "coarse" in curves and "medium" in curves:
        metrics.append(Metric(case, "MAE(medium) - MAE(coarse)", mae["medium"] - mae["coarse"],
                              TOL["surge_refine_gain"], note="halving the spacing from 2M to M must improve "
                                                             "the agreement"))
        metrics.append(Metric(case, "MAE(fine) - MAE(medium)", mae["fine"] - mae["medium"], float("inf"),
                              note="reported: once the front has converged this is the model's error, "
                                   "not the spacing's"))
        d1 = front_change(curves["coarse"], curves["medium"])
        d2 = front_change(curves["medium"], curves["fine"])
        ratio = d2 / d1 if d1 > 0 else float("inf")
        metrics.append(Metric(case, "front change M->M/2 over change 2M->M", ratio, TOL["surge_convergence_ratio"],
                              note=f"mean |dZ/a| {d2:.4f} over {d1:.4f}; <= 0.5 is at least first-order convergence"))
        # geometric (Richardson) estimate of the fine front's remaining discretisation error
        est = d2 * ratio / (1.0 - ratio) if ratio < 1 else float("inf")
        order = math.log2(d1 / d2) if d1 > 0 and d2 > 0 else float("nan")
        data["convergence"] = {"change_coarse_medium": d1, "change_medium_fine": d2, "ratio": ratio,
                               "observed_order": order, "fine_error_estimate": est}
    return metrics, data


def hydrostatic_metrics(run: RunData, case: str = "hydrostatic"):
    s = run.spacing
    H = HYD_DEPTH
    x = run.extra["positions"]
    y = x[:, 1]
    p = run.extra["pressure_avg"]
    rho = run.extra["density"]
    nb = int(round(H / s))
    bins = []
    for k in range(nb):
        m = (y >= k * s) & (y < (k + 1) * s) if k < nb - 1 else (y >= k * s)
        if m.sum() == 0:
            continue
        yc = float(y[m].mean())
        bins.append((k, yc, int(m.sum()), float(p[m].mean()), RHO0 * G * (H - yc), float(rho[m].mean())))
    b = np.array(bins)
    below = b[:, 0] < nb - HYD_SKIP_SURFACE_LAYERS
    pb, pref = b[below, 3], b[below, 4]
    l2 = float(np.sqrt(((pb - pref) ** 2).sum() / (pref**2).sum()))
    fit_sel = (y < (nb - HYD_SKIP_SURFACE_LAYERS) * s) & (y >= s)
    slope, icpt = np.polyfit(y[fit_sel], p[fit_sel], 1)
    slope_ratio = float(-slope / (RHO0 * G))
    dens_dev = float(np.abs(b[below, 5] / RHO0 - 1).max())
    rms = run.extra["rms_speed_late"] / math.sqrt(2 * G * H)
    xf, pf = run.extra["last_frame"]
    under = xf[:, 1] < H - 3 * s  # below the top 3 layers
    ref = RHO0 * G * (H - xf[under, 1])
    frame_l2 = float(np.sqrt(((pf[under] - ref) ** 2).sum() / (ref**2).sum()))
    metrics = [
        Metric(case, f"pressure rel. L2 error (below top {HYD_SKIP_SURFACE_LAYERS} layers), s={s:g}", l2,
               TOL["pressure_l2"], note="binned time-averaged p vs rho0 g (H - y)"),
        Metric(case, "last frame's pressure field, rel. L2 error per particle (below top 3 layers)", frame_l2,
               TOL["frame_pressure_l2"], note="Frame.pressure (the primvar) vs rho0 g (H - y)"),
        Metric(case, "|dp/dy / (-rho0 g) - 1| (linear fit)", abs(slope_ratio - 1), TOL["pressure_slope"],
               note=f"fit slope ratio {slope_ratio:.4f}, p = 0 at y = {-icpt / slope:.4f} m (H = {H} m)"),
        Metric(case, "max |rho_bin/rho0 - 1| (below surface layers)", dens_dev, TOL["density_dev"]),
        Metric(case, "late RMS speed / sqrt(2 g H)", rms, TOL["rest_speed"],
               note=f"RMS speed {run.extra['rms_speed_late'] * 1e3:.2f} mm/s over t >= "
                    f"{HYD_AVERAGE_FROM * HYD_DURATION:g} s"),
    ]
    data = {"spacing": s, "depth": H, "fluid_particles": run.fluid_count,
            "bins": [dict(zip(("layer", "y", "n", "p", "p_ref", "rho"), row)) for row in bins],
            "pressure_l2": l2, "frame_pressure_l2": frame_l2, "slope_ratio": slope_ratio,
            "p_zero_at": float(-icpt / slope), "rms_speed_late": run.extra["rms_speed_late"]}
    return metrics, data


def compression_metrics(run: RunData, label: str):
    recs = run.records
    conv = [r for r in recs if r.converged]
    n_unconv = len(recs) - len(conv)
    max_conv = max((r.density_error_max for r in conv), default=0.0)
    metrics = [
        Metric("incompressibility", f"{label}: max compression on converged steps - eta", max_conv - run.eta, 1e-6,
               note=f"max {max_conv * 100:.3f} % vs eta {run.eta * 100:g} % over {len(conv)} converged steps"),
        Metric("incompressibility", f"{label}: steps at max_iterations (fraction)", n_unconv / max(1, len(recs)),
               TOL["unconverged_fraction"], note=f"{n_unconv} of {len(recs)} steps unconverged"),
        Metric("incompressibility", f"{label}: mean iterations per step",
               float(np.mean([r.iterations for r in recs])) if recs else 0.0, TOL["mean_iterations"],
               note=f"min_iterations 3, max seen {max((r.iterations for r in recs), default=0)}"),
    ]
    data = {
        "steps": len(recs), "unconverged_steps": n_unconv, "max_compression_converged": max_conv,
        "max_compression_all": max((r.density_error_max for r in recs), default=0.0),
        "mean_compression_time_avg": float(np.mean([r.density_error_mean for r in recs])) if recs else 0.0,
        "mean_iterations": float(np.mean([r.iterations for r in recs])) if recs else 0.0,
        "max_iterations_seen": int(max((r.iterations for r in recs), default=0)),
        "mean_dt": float(np.mean([r.dt for r in recs])) if recs else 0.0,
        "min_dt": float(min((r.dt for r in recs), default=0.0)),
        "t": [r.t for r in recs], "max": [r.density_error_max for r in recs],
        "mean": [r.density_error_mean for r in recs],
        "iterations": [r.iterations for r in recs], "dt": [r.dt for r in recs],
    }
    return metrics, data


def conservation_metrics(runs: list[tuple[str, RunData]], rest: RunData | None):
    metrics = []
    data = {}
    for label, run in runs:
        counts = np.array(run.frame_counts + [r.fluid_particles for r in run.records])
        escaped = max((r.escaped for r in run.records), default=0)
        nonfinite = max(run.frame_nonfinite, default=0)
        mass0 = run.fluid_count * run.mass
        mass_dev = float(np.abs(counts * run.mass - mass0).max() / mass0)
        metrics += [
            Metric("conservation", f"{label}: particle count change",
                   float(np.abs(counts - run.fluid_count).max()), 0, "=="),
            Metric("conservation", f"{label}: escaped particles (max over steps)", float(escaped), 0, "=="),
            Metric("conservation", f"{label}: non-finite particles (max over frames)", float(nonfinite), 0, "=="),
            Metric("conservation", f"{label}: total mass relative change", mass_dev, 0, "=="),
        ]
        data[label] = {"fluid_particles": run.fluid_count, "mass": mass0, "max_escaped": escaped,
                       "frames": len(run.frame_t)}
    if rest is not None:
        t = np.asarray(rest.frame_t)
        ke = np.asarray(rest.frame_ke)
        T = t[-1]
        early = ke[(t > 0) & (t <= 0.25 * T)].mean()
        late = ke[t >= 0.75 * T].mean()
        ratio = float(late / early) if early > 0 else float("inf")
        metrics.append(Metric("conservation", "tank at rest: late/early mean kinetic energy", ratio, TOL["ke_ratio"],
                              note=f"early {early:.3e} J, late {late:.3e} J"))
        data["kinetic_energy"] = {"t": t.tolist(), "ke": ke.tolist(), "early": float(early), "late": float(late),
                                  "ratio": ratio}
    return metrics, data


