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
``spheric2``
    SPHERIC Benchmark Test 2 (Kleefsman et al. 2005): the built-in scene ``spheric2`` (a
    0.55 m column breaking against a box) at the library's defaults, its water heights
    H1-H4 and box pressures P1-P8 read at 5 ms frames like the experiment's probes and
    compared with the measurements (heights' MAE, P1's first impact peak and its time,
    P1's smoothness as total variation relative to the measured curve). Full: 0.02 m,
    1.5 s; ``--quick``: 0.05 m, 0.6 s with looser tolerances.

Runs are shared: ``incompressibility`` and ``conservation`` reuse the dam break and
hydrostatic runs of the other cases. ``run_validation`` writes ``report.json``,
``report.md`` and PNG plots (when matplotlib is installed) to ``--out-dir``.

Modules: :mod:`.cases` (scenes, runs and what they record), :mod:`.reference` (published
data), :mod:`.metrics` (each case's metrics against its tolerances), :mod:`.spheric2` and
:mod:`.spheric2_metrics` (SPHERIC Test 2: geometry, probes, run; its metrics), :mod:`.report`
(table, Markdown, plots), :mod:`.driver` (the case registry and ``run_validation``).

Tolerances and what they catch are listed in ``docs/validation.md``; every metric has a
stated tolerance and a status: pass, a documented gap against an experiment (:mod:`.gaps`:
the figure this version documents and why), or a regression. ``validate`` exits 1 on a
regression only (``--strict``: on any miss).
"""

from .cases import (DAM_A, DAM_DEPTH_LAYERS, DAM_LEVELS, DAM_T_END, DAM_TANK_LENGTH, DAM_Z_LIMIT, ETA, FRONT_BAND,
                    FRONT_MIN_NEIGHBORS, FRONT_RADIUS, FULL_SPACING, HYD_AVERAGE_FROM, HYD_DEPTH, HYD_DURATION,
                    HYD_SKIP_SURFACE_LAYERS, HYD_WIDTH, QUICK_SPACING, REFERENCE_SERIES, RHO0, VISCOSITY, G, RunData,
                    dam_break_scene, hydrostatic_scene, run_dam_break, run_hydrostatic, surge_front)
from .driver import CASE_LIST, CASES, RUNS, Case, RunOptions, add_arguments, run_validation
from .metrics import (TOL, Metric, compression_metrics, conservation_metrics, front_change, front_errors,
                      hydrostatic_metrics, surge_metrics)
from .reference import kleefsman_path, load_kleefsman, load_martin_moyce, reference_path
from .report import metrics_table, write_plots, write_report
from .spheric2 import (HEIGHT_PROBES, PRESSURE_SENSORS, read_probes, run_spheric2, sensor_pressure, spheric2_scene,
                       water_height)
from .spheric2_metrics import TOL_FULL as SPHERIC2_TOL_FULL
from .spheric2_metrics import TOL_QUICK as SPHERIC2_TOL_QUICK
from .spheric2_metrics import total_variation

__all__ = [
    "DAM_A", "DAM_DEPTH_LAYERS", "DAM_LEVELS", "DAM_T_END", "DAM_TANK_LENGTH", "DAM_Z_LIMIT", "ETA", "FRONT_BAND",
    "FRONT_MIN_NEIGHBORS", "FRONT_RADIUS", "FULL_SPACING", "G", "HYD_AVERAGE_FROM", "HYD_DEPTH", "HYD_DURATION",
    "HYD_SKIP_SURFACE_LAYERS", "HYD_WIDTH", "QUICK_SPACING", "REFERENCE_SERIES", "RHO0", "VISCOSITY",
    "CASES", "CASE_LIST", "HEIGHT_PROBES", "PRESSURE_SENSORS", "RUNS", "SPHERIC2_TOL_FULL", "SPHERIC2_TOL_QUICK", "TOL",
    "Case", "Metric", "RunData", "RunOptions", "add_arguments", "compression_metrics", "conservation_metrics",
    "dam_break_scene", "front_change", "front_errors", "hydrostatic_metrics", "hydrostatic_scene", "kleefsman_path",
    "load_kleefsman", "load_martin_moyce", "metrics_table", "read_probes", "reference_path", "run_dam_break",
    "run_hydrostatic", "run_spheric2", "run_validation", "sensor_pressure", "spheric2_scene",
    "surge_front", "surge_metrics", "total_variation", "water_height", "write_plots", "write_report",
]
