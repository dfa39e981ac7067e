"""``warp-pcisph validate``: run the simulations the requested cases need, evaluate every
case, write the report.

A case is a :class:`Case`: the runs it reads (keys of :data:`RUNS`) and a function that
turns them into metrics. Runs are shared: ``incompressibility`` and ``conservation`` read
the dam break and tank runs of the other cases. Adding a case means adding one
:class:`Case` to :data:`CASE_LIST` (and its runs to :data:`RUNS` if they are new).
A run gets the :class:`RunOptions` of the invocation (spacings, quick, device, threads).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import InputError, OutputError, SimulationDiverged
from ..solvers import METHODS
from ..util import inputs
from . import spheric2
from .gaps import exit_code, status
from .cases import (DAM2D_AOS, DAM_A, DAM_LEVELS, ETA, FULL_SPACING, HYD2D_LAYERS, HYD_DEPTH, QUICK_SPACING, VISCOSITY,
                    RunData, run_dam_break, run_hydrostatic)
from .metrics import TOL, Metric, compression_metrics, conservation_metrics, hydrostatic_metrics, surge_metrics
from .reference import load_kleefsman, load_martin_moyce
from .report import metrics_table, write_plots, write_report
from .spheric2_metrics import spheric2_metrics

SPHERIC2_MAX_SPACING = 0.08
"""Largest ``--spheric2-spacing`` [m]: the 0.161 m box must be at least 2 spacings high."""


@dataclass(frozen=True)
class RunOptions:
    """What the runs of one ``validate`` invocation share.

    ``spacing`` is M [m] (the tank; the surge-front dam break at 2M, M, M/2),
    ``spheric2_spacing`` the SPHERIC Test 2 spacing [m]; ``quick`` selects the short runs.
    """

    spacing: float
    spheric2_spacing: float
    quick: bool = False
    device: str = "cpu"
    threads: int | None = None
    method: str = "pcisph"

    @property
    def mode(self) -> str:
        """``"quick"`` or ``"full"``."""
        return "quick" if self.quick else "full"


RunFn = Callable[[RunOptions], RunData]


def _spheric2_run(o: RunOptions) -> RunData:
    duration = spheric2.QUICK_DURATION if o.quick else spheric2.FULL_DURATION
    return spheric2.run_spheric2(o.spheric2_spacing, duration, o.device, o.threads, method=o.method)


def _dam2d(level: int) -> RunFn:
    return lambda o: run_dam_break(DAM_A / DAM2D_AOS[o.mode][level], o.device, o.threads, dim=2, method=o.method)


RUNS: dict[str, RunFn] = {
    **{f"dam_{label}": (lambda k: lambda o: run_dam_break(o.spacing * k, o.device, o.threads, method=o.method))(k)
       for label, k in DAM_LEVELS},
    "hydrostatic": lambda o: run_hydrostatic(o.spacing, o.device, o.threads, method=o.method),
    "spheric2": _spheric2_run,
    **{f"dam2d_{label}": _dam2d(k) for k, (label, _) in enumerate(DAM_LEVELS)},
    "hydrostatic_2d": lambda o: run_hydrostatic(HYD_DEPTH / HYD2D_LAYERS[o.mode], o.device, o.threads, dim=2,
                                                method=o.method),
}
"""Every simulation a case can read, by key; ``dam_coarse``/``dam_medium``/``dam_fine`` run the
quasi-2D slab at 2M, M, M/2; ``spheric2`` at ``--spheric2-spacing`` (0.02 m, 1.5 s; --quick 0.05 m, 0.6 s);
``dam2d_*`` the true 2D column at the a/s of :data:`DAM2D_AOS`."""


@dataclass(frozen=True)
class Case:
    """A validation case: the runs it needs and how it turns them into metrics.

    ``evaluate(runs, context)`` gets the runs by key and ``context`` (``{"reference":
    Martin & Moyce data, "quick": bool}``) and returns ``(metrics, data for the report)``.
    """

    name: str
    runs: tuple[str, ...]
    evaluate: Callable[[dict, dict], tuple[list[Metric], dict]]


def _label(run: RunData) -> str:
    name = {"dam_break": "dam break", "dam_break_2d": "dam break 2D"}.get(run.name, run.name)
    return f"{name} s={run.spacing:g}"


def _surge(runs, ctx):
    return surge_metrics({label: runs.get(f"dam_{label}") for label, _ in DAM_LEVELS}, ctx["reference"])


def _surge_2d(runs, ctx):
    metrics, data = surge_metrics({label: runs.get(f"dam2d_{label}") for label, _ in DAM_LEVELS}, ctx["reference"],
                                  case="surge_front_2d", mae_tol=TOL["surge2d_mae"])
    fine = runs["dam2d_fine"]
    for make in (compression_metrics, lambda r, lab: conservation_metrics([(lab, r)], None)):
        m, _ = make(fine, _label(fine))
        metrics += [Metric("surge_front_2d", x.name, x.value, x.tol, x.op, x.unit, x.note) for x in m]
    return metrics, data


def _hydrostatic_2d(runs, ctx):
    run = runs["hydrostatic_2d"]
    metrics, data = hydrostatic_metrics(run, case="hydrostatic_2d")
    for make in (compression_metrics, lambda r, lab: conservation_metrics([(lab, r)], r)):
        m, _ = make(run, _label(run))
        metrics += [Metric("hydrostatic_2d", x.name, x.value, x.tol, x.op, x.unit, x.note) for x in m]
    return metrics, data


def _incompressibility(runs, ctx):
    metrics, data = [], {}
    for run in (runs["dam_fine"], runs["hydrostatic"]):
        m, d = compression_metrics(run, _label(run))
        metrics += m
        data[_label(run)] = d
    return metrics, data


def _conservation(runs, ctx):
    dam, hyd = runs["dam_fine"], runs["hydrostatic"]
    return conservation_metrics([(_label(dam), dam), (_label(hyd), hyd)], hyd)


def _spheric2(runs, ctx):
    metrics, data = spheric2_metrics(runs["spheric2"], load_kleefsman(), quick=ctx["quick"])
    m, data["compression"] = compression_metrics(runs["spheric2"], f"spheric2 s={runs['spheric2'].spacing:g}")
    return metrics + [Metric("spheric2", x.name, x.value, x.tol, x.op, x.unit, x.note) for x in m], data


CASE_LIST: tuple[Case, ...] = (
    Case("surge_front", tuple(f"dam_{label}" for label, _ in DAM_LEVELS), _surge),
    Case("hydrostatic", ("hydrostatic",), lambda runs, ctx: hydrostatic_metrics(runs["hydrostatic"])),
    Case("incompressibility", ("dam_fine", "hydrostatic"), _incompressibility),
    Case("conservation", ("dam_fine", "hydrostatic"), _conservation),
    Case("spheric2", ("spheric2",), _spheric2),
    Case("surge_front_2d", tuple(f"dam2d_{label}" for label, _ in DAM_LEVELS), _surge_2d),
    Case("hydrostatic_2d", ("hydrostatic_2d",), _hydrostatic_2d),
)
CASES = tuple(c.name for c in CASE_LIST)


# -- arguments --------------------------------------------------------------------------------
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
    parser.add_argument("--spheric2-spacing", type=float, metavar="S",
                        help=f"particle spacing [m] of the SPHERIC Test 2 run (default {spheric2.FULL_SPACING:g}, "
                             f"with --quick {spheric2.QUICK_SPACING:g})")
    parser.add_argument("--quick", action="store_true", help="coarse, fast version (about a minute on 2 cores)")
    parser.add_argument("--device", default="cpu", help="Warp device (default: cpu)")
    parser.add_argument("--threads", type=inputs.positive_int_arg, help="CPU worker threads (default: all cores)")
    parser.add_argument("--method", default="pcisph", choices=list(METHODS),
                        help="pressure solver of every run (default: pcisph)")
    parser.add_argument("--strict", action="store_true",
                        help="exit 1 on any metric that misses its tolerance, documented gaps included "
                             "(default: only on a regression against the documented figures)")


def _spacing_arg(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not value > 0 or value == float("inf"):
        raise InputError(f"{name}: must be a finite number > 0, got {value!r}")
    return value


def _check_args(args) -> tuple[list[str], RunOptions, Path]:
    cases = list(getattr(args, "cases", None) or CASES)
    for c in cases:
        if c not in CASES:
            raise InputError(f"cases: unknown case {c!r} (expected {', '.join(CASES)})")
    cases = [c for c in CASES if c in cases]
    quick = bool(getattr(args, "quick", False))
    spacing = getattr(args, "spacing", None)
    if spacing is None:
        spacing = QUICK_SPACING if quick else FULL_SPACING
    spacing = _spacing_arg("--spacing", spacing)
    s2 = getattr(args, "spheric2_spacing", None)
    s2 = _spacing_arg("--spheric2-spacing",
                      (spheric2.QUICK_SPACING if quick else spheric2.FULL_SPACING) if s2 is None else s2)
    if s2 > SPHERIC2_MAX_SPACING:
        raise InputError(f"--spheric2-spacing: must be <= {SPHERIC2_MAX_SPACING:g} m "
                         f"(the box at least 2 spacings high), got {s2!r}")
    # at least 4 particles across the dam column in its coarsest run, and across the pool
    coarsest = max(k for label, k in DAM_LEVELS if label == "fine" or "surge_front" in cases)
    largest = min(DAM_A / 4 / coarsest, HYD_DEPTH / 4)
    if spacing > largest:
        raise InputError(f"--spacing: must be <= {largest:g} m (at least 4 particles across the dam column "
                         f"at {coarsest:g} M and across the pool), got {spacing!r}")
    out = inputs.writable_dir("--out-dir", getattr(args, "out_dir", None) or "validation_out")
    method = getattr(args, "method", None) or "pcisph"
    inputs.choice("--method", method, tuple(METHODS))
    opts = RunOptions(spacing, s2, quick, getattr(args, "device", None) or "cpu", getattr(args, "threads", None),
                      method)
    return cases, opts, out


# -- the driver -------------------------------------------------------------------------------
def _run_all(keys, opts: RunOptions, metrics: list[Metric]) -> dict[str, RunData]:
    """Run each needed simulation once; a diverged run becomes a failing metric and is left out."""
    runs: dict[str, RunData] = {}
    for key in RUNS:
        if key not in keys:
            continue
        try:
            runs[key] = RUNS[key](opts)
        except SimulationDiverged as exc:
            print(f"  {key}: {exc}")
            metrics.append(Metric("run", f"{key} completed (diverged: {exc})", 0.0, 1.0, ">="))
    return runs


def run_validation(args) -> int:
    """Run the requested cases; print the metrics; write the report and plots to ``args.out_dir``.

    Returns 1 when a metric regressed against the figure this version documents (:mod:`.gaps`; with
    ``args.strict``, when any metric misses its tolerance), else 0. Raises :class:`InputError` for bad input.
    """
    cases, opts, out = _check_args(args)
    spacing, quick = opts.spacing, opts.quick
    try:
        out.mkdir(exist_ok=True)
    except OSError as exc:
        raise OutputError.from_os_error(out, exc) from None
    inputs.probe_write("--out-dir", out)  # a read-only mount shows here, not after the runs
    t_start = time.perf_counter()
    ctx = {"reference": load_martin_moyce(), "quick": quick}
    selected = [c for c in CASE_LIST if c.name in cases]
    s2 = f", spheric2 spacing {opts.spheric2_spacing:g} m" if "spheric2" in cases else ""
    print(f"validation ({'quick' if quick else 'full'}, {opts.method}), spacing {spacing:g} m{s2}, "
          f"cases: {', '.join(cases)}")
    metrics: list[Metric] = []
    runs = _run_all({k for c in selected for k in c.runs}, opts, metrics)
    report: dict = {"quick": quick, "method": opts.method, "spacing": spacing,
                    "spheric2_spacing": opts.spheric2_spacing, "eta": ETA, "viscosity": VISCOSITY, "cases": {},
                    "tolerances": TOL}
    for case in selected:
        if all(k in runs for k in case.runs):  # a case whose run diverged has its failing metric already
            m, d = case.evaluate(runs, ctx)
            metrics += m
            report["cases"][case.name] = d
    wall = time.perf_counter() - t_start
    report["runs_wall_s"] = {_label(r): r.wall_s for r in runs.values()}
    report["wall_s"] = wall
    states = [status(m) for m in metrics]
    report["metrics"] = [dict(m.to_dict(), status=st, documented=gap.documented if gap else None)
                         for m, (st, gap) in zip(metrics, states)]
    report["passed"] = all(m.passed for m in metrics)
    report["gaps"] = sum(st == "gap" for st, _ in states)
    report["regressions"] = sum(st == "FAIL" for st, _ in states)
    try:
        plots = write_plots(out, report, ctx["reference"])
    except OSError as exc:
        raise OutputError.from_os_error(out, exc) from None
    report["plots"] = [Path(p).name for p in plots]
    print(metrics_table(metrics))
    if not plots:
        print("(matplotlib is not installed: no plots were written)")
    try:
        write_report(out, report, metrics)
    except OSError as exc:
        raise OutputError.from_os_error(out, exc) from None
    strict = bool(getattr(args, "strict", False))
    if report["passed"]:
        verdict = "all metrics pass"
    elif report["regressions"]:
        verdict = f"{report['regressions']} regression(s) FAIL, {report['gaps']} documented gap(s)"
    else:
        verdict = (f"no regression; {report['gaps']} documented gap(s) against experiment"
                   + (" (--strict: exit 1)" if strict else ""))
    print(f"{verdict} ({wall:.1f} s); report in {out}/report.md")
    return exit_code(metrics, strict)
