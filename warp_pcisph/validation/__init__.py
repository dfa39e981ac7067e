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

Modules: :mod:`.cases` (scenes, runs and what they record), :mod:`.reference` (published
data), :mod:`.metrics` (each case's metrics against its tolerances), :mod:`.report`
(table, Markdown, plots), :mod:`.driver` (the case registry and ``run_validation``).

Tolerances and what they catch are listed in ``docs/validation.md``; every metric has a
stated tolerance and a pass/fail.
"""

from .cases import (  # the scenes' constants are part of the package's interface
    DAM_A, DAM_DEPTH_LAYERS, DAM_LEVELS, DAM_T_END, DAM_TANK_LENGTH, DAM_Z_LIMIT, ETA, FRONT_BAND, FRONT_MIN_NEIGHBORS,
    FRONT_RADIUS, FULL_SPACING, G, HYD_AVERAGE_FROM, HYD_DEPTH, HYD_DURATION, HYD_SKIP_SURFACE_LAYERS, HYD_WIDTH,
    QUICK_SPACING, REFERENCE_SERIES, RHO0, VISCOSITY, RunData, dam_break_scene, hydrostatic_scene, run_dam_break,
    run_hydrostatic, surge_front,
)
from .driver import CASE_LIST, CASES, RUNS, Case, add_arguments, run_validation
from .metrics import TOL, Metric, compression_metrics, conservation_metrics, front_change, front_errors, hydrostatic_metrics, surge_metrics
from .reference import load_martin_moyce, reference_path
from .report import metrics_table, write_plots, write_report

__all__ = [
    "DAM_A", "DAM_DEPTH_LAYERS", "DAM_LEVELS", "DAM_T_END", "DAM_TANK_LENGTH", "DAM_Z_LIMIT", "ETA", "FRONT_BAND",
    "FRONT_MIN_NEIGHBORS", "FRONT_RADIUS", "FULL_SPACING", "G", "HYD_AVERAGE_FROM", "HYD_DEPTH", "HYD_DURATION",
    "HYD_SKIP_SURFACE_LAYERS", "HYD_WIDTH", "QUICK_SPACING", "REFERENCE_SERIES", "RHO0", "VISCOSITY",
    "CASES", "CASE_LIST", "RUNS", "TOL", "Case", "Metric", "RunData", "add_arguments", "compression_metrics",
    "conservation_metrics", "dam_break_scene", "front_change", "front_errors", "hydrostatic_metrics",
    "hydrostatic_scene", "load_martin_moyce", "metrics_table", "reference_path", "run_dam_break",
    "run_hydrostatic", "run_validation", "surge_front", "surge_metrics", "write_plots", "write_report",
]
