"""Validation suite: the solver against experiment and analytic solutions.

Cases (``warp-pcisph validate [CASE ...] [--quick] [--spacing M] [--out-dir DIR]``):

``surge_front``
    Dam break surge front Z(t) against Martin & Moyce (1952), column width a = 0.1 m,
    height 2a (n^2 = 2), in a quasi-2D tank (4 spacings deep, free-slip side walls) of
    length 8a. Run at three resolutions (spacing 2M, M and M/2); the error of Z/a is
    taken at every reference time T = t sqrt(2g/a) (the simulated curve interpolated).
    The agreement must improve from 2M to M, and the simulated front itself must
    converge: the change from M to M/2 must be at most half the change from 2M to M.
``hydrostatic``
    A pool of depth H = 0.1 m at rest in a 0.1 m x 0.1 m tank; after settling the pressure,
    averaged over the last quarter of the run, binned by height, against rho0 g (H - y);
    the density against rho0; the remaining speeds.
``incompressibility``
    Over the (fine) dam break and the hydrostatic run: max and mean compression against
    eta on every step, iterations and dt, steps that hit ``max_iterations``.
``conservation``
    Particle count, escaped particles, total mass; the kinetic energy of the tank at rest
    must decay.

Runs are shared: ``incompressibility`` and ``conservation`` reuse the dam break and
hydrostatic runs of the other cases. ``run_validation`` writes ``report.json``,
``report.md`` and PNG plots (when matplotlib is installed) to ``--out-dir``.

Tolerances and what they catch are listed in ``docs/validation.md``; every metric has a
stated tolerance and a pass/fail.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import InputError, SimulationDiverged

CASES = ("surge_front", "hydrostatic", "incompressibility", "conservation")

G = 9.81
"""Gravity used by every validation scene and its reference solutions [m/s^2]."""
RHO0 = 1000.0
VISCOSITY = 0.01
"""Kinematic viscosity of the validation scenes [m^2/s] (SPlisHSPlasH's standard 0.01, set
explicitly so that a change of the library default does not change the validation)."""
ETA = 0.01
"""PCISPH compression bound of the validation runs [1]."""
# -- surge front set-up --------------------------------------------------------------------
DAM_A = 0.1
"""Column width a [m]; the column is a wide and 2a high."""
DAM_TANK_LENGTH = 8.0
"""Tank length in units of a; reference points are used while Z/a <= DAM_Z_LIMIT."""
DAM_Z_LIMIT = 6.5
DAM_T_END = 5.5
"""Simulated time in units of sqrt(a / 2g)."""
DAM_DEPTH_LAYERS = 4
"""Tank depth (z) in spacings: a quasi-2D slab between free-slip walls."""
FRONT_BAND = 3.0
"""The front is sought among particles within this many spacings of the floor."""
FRONT_RADIUS = 2.0
FRONT_MIN_NEIGHBORS = 4
"""A front particle needs this many other particles within FRONT_RADIUS spacings (a droplet does not count)."""
REFERENCE_SERIES = "a=1.125in"
"""The Martin & Moyce series the pass/fail uses (the other is reported too)."""

# -- hydrostatic set-up ----------------------------------------------------------------------
HYD_DEPTH = 0.1
HYD_WIDTH = 0.1
HYD_DURATION = 1.0
HYD_AVERAGE_FROM = 0.75
"""Pressure and speeds are averaged over t >= HYD_AVERAGE_FROM * duration."""
HYD_SKIP_SURFACE_LAYERS = 2
"""Layers under the free surface left out of the pressure and density errors (their kernel support is cut by the surface)."""

QUICK_SPACING = 0.01
"""--quick: the tank at 0.01 m, the dam break at a/s = 5, 10 and 20."""
FULL_SPACING = DAM_A / 15
"""The tank at a/15, the dam break at a/s = 7.5, 15 and 30 (a/s = 40 gives the same front
to 0.003 in Z/a at 2.5x the cost; docs/validation.md)."""
DAM_LEVELS = (("coarse", 2.0), ("medium", 1.0), ("fine", 0.5))
"""The dam-break resolutions: label and spacing in units of M (``--spacing``)."""

# -- tolerances ------------------------------------------------------------------------------
TOL = {
    "surge_mae": 0.2,  # mean |Z/a - Z_ref/a| on the fine run
    "surge_max_err": 0.5,  # largest |error| of Z/a at any reference time (fine run)
    "surge_refine_gain": 0.0,  # MAE(medium) - MAE(coarse) <= 0: refining from 2M to M improves the agreement
    "surge_convergence_ratio": 0.5,  # |Z(M/2) - Z(M)| / |Z(M) - Z(2M)| <= 0.5: at least first-order convergence
    "pressure_l2": 0.15,  # relative L2 error of binned p below the surface layers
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


# -- reference data ----------------------------------------------------------------------------
def reference_path() -> Path:
    return Path(__file__).resolve().parent / "data" / "martin_moyce_1952.csv"


def load_martin_moyce(path: Path | None = None) -> dict[str, np.ndarray]:
    """Martin & Moyce (1952) surge front, n^2 = 2: {series: array (k, 2) of (T, Z/a)}."""
    path = Path(path) if path is not None else reference_path()
    out: dict[str, list] = {}
    with open(path, newline="") as f:
        rows = [line for line in f if not line.startswith("#")]
    for row in csv.DictReader(rows):
        out.setdefault(row["series"], []).append((float(row["T"]), float(row["Z_over_a"])))
    return {k: np.array(sorted(v)) for k, v in out.items()}


# -- helpers ---------------------------------------------------------------------------------
def surge_front(positions: np.ndarray, spacing: float, floor: float = 0.0) -> float:
    """Surge front position [m]: the leading edge of the fluid on the floor.

    The largest x among particles within FRONT_BAND spacings of the floor that have at
    least FRONT_MIN_NEIGHBORS other particles within FRONT_RADIUS spacings (isolated
    droplets do not count), plus half a spacing (a particle stands for a cube of side s,
    so the initial column's front is at x = a exactly).
    """
    x = np.asarray(positions, dtype=np.float64)
    band = np.where(x[:, 1] < floor + FRONT_BAND * spacing)[0]
    if band.size == 0:
        return float("nan")
    order = band[np.argsort(-x[band, 0])]
    r2 = (FRONT_RADIUS * spacing) ** 2
    for i in order:
        d2 = ((x - x[i]) ** 2).sum(axis=1)
        if int((d2 < r2).sum()) - 1 >= FRONT_MIN_NEIGHBORS:
            return float(x[i, 0] + 0.5 * spacing)
    return float("nan")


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


@dataclass
class RunData:
    """What the cases read from one simulation run."""

    name: str
    spacing: float
    fluid_count: int
    mass: float
    records: list = field(default_factory=list)  # StepRecord
    frame_t: list = field(default_factory=list)
    frame_counts: list = field(default_factory=list)
    frame_ke: list = field(default_factory=list)
    frame_nonfinite: list = field(default_factory=list)
    front: list = field(default_factory=list)  # surge front [m] per frame (dam break)
    extra: dict = field(default_factory=dict)
    wall_s: float = 0.0
    eta: float = ETA
    max_iterations: int = 100


def _frame_recorder(run: RunData, spacing: float, front: bool):
    def cb(f):
        v = f.velocities.astype(np.float64)
        run.frame_t.append(float(f.time))
        run.frame_counts.append(int(f.positions.shape[0]))
        run.frame_ke.append(0.5 * run.mass * float((v * v).sum()))
        run.frame_nonfinite.append(int((~np.isfinite(f.positions)).any(axis=1).sum()))
        if front:
            run.front.append(surge_front(f.positions, spacing))

    return cb


def dam_break_scene(spacing: float, a: float = DAM_A, gravity_scale: float = 1.0):
    from .scene import Scene

    t_end = DAM_T_END * math.sqrt(a / (2 * G))
    depth = DAM_DEPTH_LAYERS * spacing
    sc = Scene(name="validation_dam_break", spacing=spacing, viscosity=VISCOSITY, rest_density=RHO0,
               gravity=(0.0, -G * gravity_scale, 0.0), duration=t_end, fps=20.0 / math.sqrt(a / (2 * G)))
    sc.pcisph.eta = ETA
    sc.set_tank((0.0, 0.0, 0.0), (DAM_TANK_LENGTH * a, 2.5 * a, depth))
    sc.add_fluid_block((0.0, 0.0, 0.0), (a, 2 * a, depth))
    return sc


def hydrostatic_scene(spacing: float, gravity_scale: float = 1.0, duration: float = HYD_DURATION):
    from .scene import Scene

    sc = Scene(name="validation_hydrostatic", spacing=spacing, viscosity=VISCOSITY, rest_density=RHO0,
               gravity=(0.0, -G * gravity_scale, 0.0), duration=duration, fps=30.0)
    sc.pcisph.eta = ETA
    sc.set_tank((0.0, 0.0, 0.0), (HYD_WIDTH, 1.5 * HYD_DEPTH, HYD_WIDTH))
    sc.add_fluid_block((0.0, 0.0, 0.0), (HYD_WIDTH, HYD_DEPTH, HYD_WIDTH))
    return sc


Configure = Callable[[object], None]


def run_dam_break(spacing: float, device: str = "cpu", threads: int | None = None,
                  configure: Configure | None = None, gravity_scale: float = 1.0, log=print) -> RunData:
    """The surge-front dam break at ``spacing``; ``configure(sim)`` may modify the built simulation (tests)."""
    sc = dam_break_scene(spacing, gravity_scale=gravity_scale)
    sim = sc.build(device=device, threads=threads)
    if configure is not None:
        configure(sim)
    run = RunData("dam_break", spacing, sim.model.fluid_count, sim.model.mass, eta=sc.pcisph.eta,
                  max_iterations=sc.pcisph.max_iterations)
    sim.add_step_callback(run.records.append)
    sim.add_frame_callback(_frame_recorder(run, spacing, front=True))
    t0 = time.perf_counter()
    try:
        summary = sim.run()
    finally:
        run.wall_s = time.perf_counter() - t0
        sim.close()
    run.extra["summary"] = asdict(summary)
    log(f"  dam break s = {spacing:g} m: {summary.line()}")
    return run


def run_hydrostatic(spacing: float, device: str = "cpu", threads: int | None = None,
                    configure: Configure | None = None, gravity_scale: float = 1.0,
                    duration: float = HYD_DURATION, log=print) -> RunData:
    """The tank at rest; pressure and speeds are averaged per particle over the last quarter."""
    sc = hydrostatic_scene(spacing, gravity_scale=gravity_scale, duration=duration)
    sim = sc.build(device=device, threads=threads)
    if configure is not None:
        configure(sim)
    n = sim.model.fluid_count
    run = RunData("hydrostatic", spacing, n, sim.model.mass, eta=sc.pcisph.eta, max_iterations=sc.pcisph.max_iterations)
    sim.add_frame_callback(_frame_recorder(run, spacing, front=False))
    p_sum = np.zeros(n)
    v2_sum = 0.0
    count = 0
    t_avg = HYD_AVERAGE_FROM * duration
    end = sc.frame_count - 1
    t0 = time.perf_counter()
    try:
        sim.run(duration=0.0)  # emit frame 0
        while sim.frame < end:
            rec = sim.step()
            run.records.append(rec)
            if sim.time >= t_avg - 1e-9:
                ids = sim.state.ids.numpy()
                p = np.empty(n)
                p[ids] = sim.state.p.numpy()  # the pressure that acted in this step
                p_sum += p
                v = sim.state.v.numpy().astype(np.float64)
                v2_sum += float((v * v).sum(axis=1).mean())
                count += 1
        summary = sim.summary()
        run.extra["positions"] = sim.positions().astype(np.float64)
        run.extra["density"] = sim.density().astype(np.float64)
    finally:
        run.wall_s = time.perf_counter() - t0
        sim.close()
    run.extra["pressure_avg"] = p_sum / max(count, 1)
    run.extra["rms_speed_late"] = math.sqrt(v2_sum / max(count, 1))
    run.extra["summary"] = asdict(summary)
    log(f"  hydrostatic s = {spacing:g} m: {summary.line()}")
    return run


# -- case evaluation ----------------------------------------------------------------------------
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


def surge_metrics(runs: dict[str, RunData | None], ref: dict[str, np.ndarray], a: float = DAM_A):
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
            metrics.append(Metric("surge_front", name, mae[label], TOL["surge_mae"],
                                  note="mean |Z/a - Z_ref/a| at the reference times"))
            metrics.append(Metric("surge_front", f"max |error| Z/a, a/s={a / run.spacing:g}", per[REFERENCE_SERIES]["max_abs"],
                                  TOL["surge_max_err"]))
        else:
            metrics.append(Metric("surge_front", name, mae[label], float("inf"), note=f"{label} run, reported"))
    if "fine" not in curves:
        raise ValueError("surge_metrics needs the fine run")
    if "coarse" in curves and "medium" in curves:
        metrics.append(Metric("surge_front", "MAE(medium) - MAE(coarse)", mae["medium"] - mae["coarse"], TOL["surge_refine_gain"],
                              note="halving the spacing from 2M to M must improve the agreement"))
        metrics.append(Metric("surge_front", "MAE(fine) - MAE(medium)", mae["fine"] - mae["medium"], float("inf"),
                              note="reported: once the front has converged this is the model's error, not the spacing's"))
        d1 = front_change(curves["coarse"], curves["medium"])
        d2 = front_change(curves["medium"], curves["fine"])
        ratio = d2 / d1 if d1 > 0 else float("inf")
        metrics.append(Metric("surge_front", "front change M->M/2 over change 2M->M", ratio, TOL["surge_convergence_ratio"],
                              note=f"mean |dZ/a| {d2:.4f} over {d1:.4f}; <= 0.5 is at least first-order convergence"))
        # geometric (Richardson) estimate of the fine front's remaining discretisation error
        est = d2 * ratio / (1.0 - ratio) if ratio < 1 else float("inf")
        order = math.log2(d1 / d2) if d1 > 0 and d2 > 0 else float("nan")
        data["convergence"] = {"change_coarse_medium": d1, "change_medium_fine": d2, "ratio": ratio,
                               "observed_order": order, "fine_error_estimate": est}
    return metrics, data


def hydrostatic_metrics(run: RunData):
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
    metrics = [
        Metric("hydrostatic", f"pressure rel. L2 error (below top {HYD_SKIP_SURFACE_LAYERS} layers), s={s:g}", l2, TOL["pressure_l2"],
               note="binned time-averaged p vs rho0 g (H - y)"),
        Metric("hydrostatic", "|dp/dy / (-rho0 g) - 1| (linear fit)", abs(slope_ratio - 1), TOL["pressure_slope"],
               note=f"fit slope ratio {slope_ratio:.4f}, p = 0 at y = {-icpt / slope:.4f} m (H = {H} m)"),
        Metric("hydrostatic", "max |rho_bin/rho0 - 1| (below surface layers)", dens_dev, TOL["density_dev"]),
        Metric("hydrostatic", "late RMS speed / sqrt(2 g H)", rms, TOL["rest_speed"],
               note=f"RMS speed {run.extra['rms_speed_late'] * 1e3:.2f} mm/s over t >= {HYD_AVERAGE_FROM * HYD_DURATION:g} s"),
    ]
    data = {"spacing": s, "depth": H, "fluid_particles": run.fluid_count,
            "bins": [dict(zip(("layer", "y", "n", "p", "p_ref", "rho"), row)) for row in bins],
            "pressure_l2": l2, "slope_ratio": slope_ratio, "p_zero_at": float(-icpt / slope), "rms_speed_late": run.extra["rms_speed_late"]}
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
        Metric("incompressibility", f"{label}: mean iterations per step", float(np.mean([r.iterations for r in recs])) if recs else 0.0,
               TOL["mean_iterations"], note=f"min_iterations 3, max seen {max((r.iterations for r in recs), default=0)}"),
    ]
    data = {
        "steps": len(recs), "unconverged_steps": n_unconv, "max_compression_converged": max_conv,
        "max_compression_all": max((r.density_error_max for r in recs), default=0.0),
        "mean_compression_time_avg": float(np.mean([r.density_error_mean for r in recs])) if recs else 0.0,
        "mean_iterations": float(np.mean([r.iterations for r in recs])) if recs else 0.0,
        "max_iterations_seen": int(max((r.iterations for r in recs), default=0)),
        "mean_dt": float(np.mean([r.dt for r in recs])) if recs else 0.0,
        "min_dt": float(min((r.dt for r in recs), default=0.0)),
        "t": [r.t for r in recs], "max": [r.density_error_max for r in recs], "mean": [r.density_error_mean for r in recs],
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
            Metric("conservation", f"{label}: particle count change", float(np.abs(counts - run.fluid_count).max()), 0, "=="),
            Metric("conservation", f"{label}: escaped particles (max over steps)", float(escaped), 0, "=="),
            Metric("conservation", f"{label}: non-finite particles (max over frames)", float(nonfinite), 0, "=="),
            Metric("conservation", f"{label}: total mass relative change", mass_dev, 0, "=="),
        ]
        data[label] = {"fluid_particles": run.fluid_count, "mass": mass0, "max_escaped": escaped, "frames": len(run.frame_t)}
    if rest is not None:
        t = np.asarray(rest.frame_t)
        ke = np.asarray(rest.frame_ke)
        T = t[-1]
        early = ke[(t > 0) & (t <= 0.25 * T)].mean()
        late = ke[t >= 0.75 * T].mean()
        ratio = float(late / early) if early > 0 else float("inf")
        metrics.append(Metric("conservation", "tank at rest: late/early mean kinetic energy", ratio, TOL["ke_ratio"],
                              note=f"early {early:.3e} J, late {late:.3e} J"))
        data["kinetic_energy"] = {"t": t.tolist(), "ke": ke.tolist(), "early": float(early), "late": float(late), "ratio": ratio}
    return metrics, data


# -- plots -------------------------------------------------------------------------------------
def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:  # pragma: no cover - depends on the installation
        return None
    return plt


def write_plots(out_dir: Path, report: dict, ref: dict[str, np.ndarray], dpi: int = 90) -> list[str]:
    """PNG plots of the cases present in ``report``; [] with no matplotlib."""
    plt = _pyplot()
    if plt is None:
        return []
    written = []
    cases = report["cases"]
    if "surge_front" in cases:
        d = cases["surge_front"]
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for series, pts in ref.items():
            ax.plot(pts[:, 0], pts[:, 1], "o" if series == REFERENCE_SERIES else "s", mfc="none", label=f"Martin & Moyce {series}")
        for label, run in d["runs"].items():
            ax.plot(run["T"], run["Z_over_a"], "-", label=f"PCISPH a/s = {run['a_over_s']:g}")
        ax.set_xlabel("T = t sqrt(2g/a)")
        ax.set_ylabel("Z / a")
        ax.set_xlim(0, DAM_T_END)
        ax.set_ylim(0.8, DAM_TANK_LENGTH)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("Dam break surge front (n^2 = 2)")
        fig.tight_layout()
        written.append(_save(fig, out_dir / "validation_surge_front.png", dpi, plt))
    if "hydrostatic" in cases:
        d = cases["hydrostatic"]
        b = d["bins"]
        y = np.array([r["y"] for r in b])
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(7, 4), sharey=True)
        yy = np.linspace(0, d["depth"], 20)
        a1.plot(RHO0 * G * (d["depth"] - yy), yy, "k-", label="rho0 g (H - y)")
        a1.plot([r["p"] for r in b], y, "o", label=f"PCISPH, s = {d['spacing']:g} m")
        a1.set_xlabel("pressure [Pa]")
        a1.set_ylabel("y [m]")
        a1.legend(fontsize=8)
        a1.grid(alpha=0.3)
        a2.axvline(RHO0, color="k")
        a2.plot([r["rho"] for r in b], y, "o")
        a2.set_xlabel("density [kg/m^3]")
        a2.grid(alpha=0.3)
        fig.suptitle("Hydrostatic tank, time-averaged layer means")
        fig.tight_layout()
        written.append(_save(fig, out_dir / "validation_hydrostatic.png", dpi, plt))
    if "incompressibility" in cases:
        d = cases["incompressibility"]
        fig, axes = plt.subplots(3, 1, figsize=(6, 6), sharex=True)
        for label, run in d.items():
            t = np.array(run["t"])
            axes[0].plot(t, np.array(run["max"]) * 100, lw=0.8, label=f"{label} max")
            axes[0].plot(t, np.array(run["mean"]) * 100, lw=0.8, label=f"{label} mean")
            axes[1].plot(t, run["iterations"], lw=0.8, label=label)
            axes[2].plot(t, np.array(run["dt"]) * 1e3, lw=0.8, label=label)
        eta = report.get("eta", ETA)
        axes[0].axhline(eta * 100, color="k", ls="--", label="eta")
        axes[0].set_ylabel("compression [%]")
        axes[0].legend(fontsize=7, ncol=3)
        axes[1].set_ylabel("iterations")
        axes[2].set_ylabel("dt [ms]")
        axes[2].set_xlabel("t [s]")
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.suptitle("PCISPH compression, iterations and time step")
        fig.tight_layout()
        written.append(_save(fig, out_dir / "validation_compression.png", dpi, plt))
    if "conservation" in cases and "kinetic_energy" in cases["conservation"]:
        d = cases["conservation"]["kinetic_energy"]
        fig, ax = plt.subplots(figsize=(5.5, 3.2))
        ax.semilogy(d["t"][1:], d["ke"][1:], "-")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("kinetic energy [J]")
        ax.set_title("Hydrostatic tank: kinetic energy")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        written.append(_save(fig, out_dir / "validation_kinetic_energy.png", dpi, plt))
    return written


def _save(fig, path: Path, dpi: int, plt) -> str:
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return str(path)


# -- command line ---------------------------------------------------------------------------------
def _case_name(text: str) -> str:
    if text not in CASES:
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(CASES)})")
    return text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``validate`` arguments to ``parser``."""
    # the choices are checked by the type: argparse rejects an empty list against
    # ``choices`` for nargs="*" on some Python versions
    parser.add_argument("cases", nargs="*", type=_case_name, metavar="CASE",
                        help=f"cases to run (default: all), from: {', '.join(CASES)}")
    parser.add_argument("--spacing", type=float, metavar="M",
                        help=f"particle spacing M [m] of the tank at rest; the dam break runs at 2M, M and M/2 "
                             f"(default {FULL_SPACING:g}, with --quick {QUICK_SPACING:g})")
    parser.add_argument("--out-dir", default="validation_out", metavar="DIR",
                        help="where report.json, report.md and the plots go (default: validation_out)")
    parser.add_argument("--quick", action="store_true", help="coarse, fast version (about a minute on 2 cores)")


def _check_args(args) -> tuple[list[str], float, Path]:
    cases = list(getattr(args, "cases", None) or CASES)
    for c in cases:
        if c not in CASES:
            raise InputError(f"cases: unknown case {c!r} (expected {', '.join(CASES)})")
    cases = [c for c in CASES if c in cases]
    quick = bool(getattr(args, "quick", False))
    spacing = getattr(args, "spacing", None)
    if spacing is None:
        spacing = QUICK_SPACING if quick else FULL_SPACING
    try:
        spacing = float(spacing)
    except (TypeError, ValueError):
        raise InputError(f"--spacing: expected a number, got {spacing!r}") from None
    if not math.isfinite(spacing) or spacing <= 0:
        raise InputError(f"--spacing: must be a finite number > 0, got {spacing!r}")
    # at least 4 particles across the dam column in its coarsest run, and across the pool
    coarsest = max(k for label, k in DAM_LEVELS if label == "fine" or "surge_front" in cases)
    largest = min(DAM_A / 4 / coarsest, HYD_DEPTH / 4)
    if spacing > largest:
        raise InputError(f"--spacing: must be <= {largest:g} m (at least 4 particles across the dam column "
                         f"at {coarsest:g} M and across the pool), got {spacing!r}")
    out = Path(getattr(args, "out_dir", None) or "validation_out")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out-dir: {str(out)!r} exists and is not a directory")
    parent = out.resolve().parent
    if not parent.is_dir():
        raise InputError(f"--out-dir: parent directory {str(parent)!r} does not exist")
    return cases, spacing, out


def _fmt(v: float) -> str:
    if v is None or not math.isfinite(v):
        return str(v)
    if v == 0 or 1e-3 <= abs(v) < 1e4:
        return f"{v:.4g}"
    return f"{v:.3e}"


def metrics_table(metrics: list[Metric]) -> str:
    """Markdown table of the metrics."""
    lines = ["| case | metric | value | tolerance | result |", "|---|---|---|---|---|"]
    for m in metrics:
        tol = "reported" if m.tol == float("inf") else f"{m.op} {_fmt(m.tol)}"
        note = f" ({m.note})" if m.note else ""
        lines.append(f"| {m.case} | {m.name}{note} | {_fmt(m.value)} | {tol} | {'pass' if m.passed else '**FAIL**'} |")
    return "\n".join(lines)


def run_validation(args) -> int:
    """Run the requested cases; print the metrics; write the report and plots to ``args.out_dir``.

    Returns 0 when every metric passes, 1 otherwise. Raises :class:`InputError` for bad input.
    """
    cases, spacing, out = _check_args(args)
    device = getattr(args, "device", None) or "cpu"
    threads = getattr(args, "threads", None)
    quick = bool(getattr(args, "quick", False))
    out.mkdir(exist_ok=True)
    t_start = time.perf_counter()
    ref = load_martin_moyce()

    need_dam_levels = "surge_front" in cases  # coarse and medium: only the surge front needs them
    need_dam_fine = bool({"surge_front", "incompressibility", "conservation"} & set(cases))
    need_hyd = bool({"hydrostatic", "incompressibility", "conservation"} & set(cases))
    print(f"validation ({'quick' if quick else 'full'}), spacing {spacing:g} m, cases: {', '.join(cases)}")
    metrics: list[Metric] = []
    diverged: list[str] = []

    def guarded(fn, label, *a):
        try:
            return fn(*a)
        except SimulationDiverged as exc:
            print(f"  {label}: {exc}")
            diverged.append(label)
            metrics.append(Metric("run", f"{label} completed (diverged: {exc})", 0.0, 1.0, ">="))
            return None

    dams: dict[str, RunData | None] = {}
    for label, factor in DAM_LEVELS:
        if label == "fine" and need_dam_fine or label != "fine" and need_dam_levels:
            s_level = spacing * factor
            dams[label] = guarded(run_dam_break, f"dam break s={s_level:g}", s_level, device, threads)
    dam_fine = dams.get("fine")
    hyd = guarded(run_hydrostatic, f"hydrostatic s={spacing:g}", spacing, device, threads) if need_hyd else None
    if any(r is None for r in dams.values()):
        cases = [c for c in cases if c not in ("surge_front", "incompressibility", "conservation")]
    if need_hyd and hyd is None:
        cases = [c for c in cases if c not in ("hydrostatic", "incompressibility", "conservation")]

    report: dict = {"quick": quick, "spacing": spacing, "eta": ETA, "viscosity": VISCOSITY, "cases": {}, "tolerances": TOL}
    if "surge_front" in cases:
        m, d = surge_metrics(dams, ref)
        metrics += m
        report["cases"]["surge_front"] = d
    if "hydrostatic" in cases:
        m, d = hydrostatic_metrics(hyd)
        metrics += m
        report["cases"]["hydrostatic"] = d
    if "incompressibility" in cases:
        report["cases"]["incompressibility"] = {}
        for label, run in ((f"dam break s={dam_fine.spacing:g}", dam_fine), (f"hydrostatic s={hyd.spacing:g}", hyd)):
            m, d = compression_metrics(run, label)
            metrics += m
            report["cases"]["incompressibility"][label] = d
    if "conservation" in cases:
        m, d = conservation_metrics([(f"dam break s={dam_fine.spacing:g}", dam_fine), (f"hydrostatic s={hyd.spacing:g}", hyd)], hyd)
        metrics += m
        report["cases"]["conservation"] = d

    wall = time.perf_counter() - t_start
    report["runs_wall_s"] = {r.name + f" s={r.spacing:g}": r.wall_s for r in (*dams.values(), hyd) if r is not None}
    report["wall_s"] = wall
    report["metrics"] = [m.to_dict() for m in metrics]
    report["passed"] = all(m.passed for m in metrics)
    plots = write_plots(out, report, ref)
    report["plots"] = [Path(p).name for p in plots]
    table = metrics_table(metrics)
    print(table)
    note = "" if plots else "\n(matplotlib is not installed: no plots were written)\n"
    if not plots:
        print(note.strip())
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float))
    md = [f"# warp-pcisph validation ({'quick' if quick else 'full'})", "",
          f"Spacing M = {spacing:g} m (dam break at {', '.join(f'{spacing * k:g}' for _, k in DAM_LEVELS)} m), eta {ETA:g}, viscosity {VISCOSITY:g} m^2/s, wall time {wall:.1f} s.", "",
          table, "", note]
    if "surge_front" in report["cases"]:
        md += ["## Surge front errors (Z/a, simulated - reference)", ""]
        for label, run in report["cases"]["surge_front"]["runs"].items():
            for series, e in run["errors"].items():
                pts = ", ".join(f"T={t:.2f}: {err:+.3f}" for t, err in zip(e["T"], e["error"]))
                md.append(f"- {label} (a/s = {run['a_over_s']:g}) vs {series}: MAE {e['mae']:.3f}, mean {e['mean_signed']:+.3f}; {pts}")
        md.append("")
        conv = report["cases"]["surge_front"].get("convergence")
        if conv:
            md += [f"Self-convergence of the simulated front: mean |dZ/a| coarse -> medium {conv['change_coarse_medium']:.4f}, "
                   f"medium -> fine {conv['change_medium_fine']:.4f} (ratio {conv['ratio']:.2f}, observed order "
                   f"{conv['observed_order']:.2f}); estimated remaining discretisation error of the fine front "
                   f"{conv['fine_error_estimate']:.4f} in Z/a.", ""]
    md += [f"![{p}]({p})" for p in report["plots"]]
    (out / "report.md").write_text("\n".join(md) + "\n")
    passed = report["passed"]
    print(f"{'all metrics pass' if passed else 'some metrics FAIL'} ({wall:.1f} s); report in {out}/report.md")
    return 0 if passed else 1
