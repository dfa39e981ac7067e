#!/usr/bin/env python3
"""warp-pcisph against SPlisHSPlasH on the canonical dam break, side by side in one run.

Needs a source checkout with ``../shared/anchors/splishsplash`` (SPlisHSPlasH's headless
driver; its README has the setup command), so it lives here and not in the installed
``warp-pcisph bench``. For each thread count (1 and all cores) and each method (PCISPH, then
DFSPH) it runs our dam break (``warp_pcisph.cli.bench`` case ``dam_break``) and SPlisHSPlasH
2.19's same method (maxError 1 %; its DFSPH with its other defaults: maxErrorV 0.1 %, the
divergence solve on) timed with ``--light`` (solver only), then one SPlisHSPlasH PCISPH run
with its per-step statistics for its compression; prints one table and the wall-time ratios
and writes JSON. "max comp %" is the largest per-step max compression over converged steps;
"step max comp, mean %" averages the per-step max over steps (the figure the
SPlisHSPlasH driver reports).

    python tools/bench_splishsplash.py [--threads N] [--duration S] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from warp_pcisph.cli import bench


def find_anchor(explicit: str | None) -> Path | None:
    """The SPlisHSPlasH anchor folder (run.sh, run_sph.py), or None."""
    root = Path(__file__).resolve().parents[1]
    cands = [Path(explicit)] if explicit else [root.parent / "shared" / "anchors" / "splishsplash",
                                              Path.cwd().parent / "shared" / "anchors" / "splishsplash"]
    for c in cands:
        if (c / "run.sh").is_file() and (c / "run_sph.py").is_file():
            return c
    return None


SPH_METHODS = {"pcisph": 1, "dfsph": 4}
"""Our method name -> SPlisHSPlasH's ``simulationMethod`` (the anchor driver's ``--method``)."""


def run_splishsplash(anchor: Path, threads: int, stop_at: float, timeout: float, light: bool = True,
                     method: str = "pcisph") -> dict:
    """One SPlisHSPlasH run of ``method`` (maxError 1 %) through the anchor's run.sh; returns a table row."""
    out = (Path(os.environ.get("TMPDIR", "/tmp"))
           / f"warp_pcisph_bench_sph_{os.getpid()}_{threads}_{int(light)}_{method}")
    shutil.rmtree(out, ignore_errors=True)
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    cmd = ["bash", str(anchor / "run.sh"), str(out), "--method", str(SPH_METHODS[method]), "--max-error", "1.0",
           "--stop-at", str(stop_at)]
    if light:
        cmd.append("--light")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    summary = out / "summary.json"
    if proc.returncode != 0 or not summary.is_file():
        tail = (proc.stderr.strip().splitlines() or proc.stdout.strip().splitlines() or ["no output"])[-1]
        return {"case": "splishsplash", "threads": threads, "error": f"exit {proc.returncode}: {tail}"}
    sm = json.loads(summary.read_text())
    rss = float("nan")
    tv = out / "time_v.txt"
    if tv.is_file():
        m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", tv.read_text())
        if m:
            rss = int(m.group(1)) / 1024.0
    steps = int(sm["steps"])
    sim_t = float(sm["t_end"])
    wall = float(sm["wall_runSimulation_s"])
    fluid = int(sm["n_fluid"])
    bnd = int(sm.get("n_boundary_particles") or 0)
    return {
        "case": "splishsplash" + ("" if light else " (with stats)"),
        "method": f"SPlisHSPlasH 2.19 {method.upper()}",
        "threads": threads,
        "fluid_particles": fluid,
        "boundary_particles": bnd,
        "steps": steps,
        "simulated_s": sim_t,
        "mean_dt_ms": 1e3 * sim_t / steps,
        "mean_iterations": float(sm["mean_iterations"]),
        "mean_divergence_iterations": float(sm.get("mean_iterations_V") or 0.0),
        "max_compression_pct": float("nan"),
        "step_max_compression_mean_pct": float(sm.get("mean_rho_err_max_pct", float("nan"))),
        "mean_compression_pct": float(sm.get("mean_rho_err_pos_pct", float("nan"))),
        "escaped": int(sm.get("n_outside_tank_end", 0)),
        "wall_s": wall,
        "wall_per_simulated_s": wall / sim_t,
        "wall_per_step_ms": 1e3 * wall / steps,
        "ns_per_particle_step": 1e9 * wall / steps / fluid,
        "peak_rss_mib": rss,
        "bytes_per_particle": rss * 2**20 / (fluid + bnd) if rss == rss else float("nan"),
    }


def main(argv=None) -> int:
    from warp_pcisph.sph.launcher import default_thread_count

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=None,
                   help="thread count of the 'all threads' runs (default: every core)")
    p.add_argument("--spacing", type=float, default=0.02, help="dam break spacing [m] (default 0.02, as the anchor)")
    p.add_argument("--duration", type=float, default=0.5, help="simulated time [s] (default 0.5)")
    p.add_argument("--anchor", default=None, help="SPlisHSPlasH anchor folder (default ../shared/anchors/splishsplash)")
    p.add_argument("--json", default="bench_splishsplash.json", help="where to write the results")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds allowed per run")
    args = p.parse_args(argv)
    anchor = find_anchor(args.anchor)
    if anchor is None:
        print("bench_splishsplash: no anchor folder found (pass --anchor DIR)", file=sys.stderr)
        return 2
    threads = args.threads or default_thread_count()
    bench._child({"kind": "scaling", "name": "warm-up", "particles": 300, "spacing": 0.02, "steps": 1, "threads": 1},
                 args.timeout)
    rows, ratios = [], {}
    print(bench.format_table([]))
    for t in sorted({1, threads}):
        for method in SPH_METHODS:
            ours = bench._child({"kind": "dam", "name": "dam_break", "method": method, "threads": t,
                                 "spacing": args.spacing, "duration": args.duration,
                                 "stiffness": bench.DEFAULT_WCSPH_STIFFNESS}, args.timeout)
            theirs = run_splishsplash(anchor, t, args.duration, args.timeout, light=True, method=method)
            for row in (ours, theirs):
                rows.append(row)
                print(bench.format_table([row]).splitlines()[-1], flush=True)
            if "error" not in ours and "error" not in theirs:
                suffix = "" if method == "pcisph" else f"_{method}"
                ratios[f"splishsplash_over_ours_wall_{t}_threads{suffix}"] = theirs["wall_s"] / ours["wall_s"]
    row = run_splishsplash(anchor, threads, args.duration, args.timeout, light=False)
    rows.append(row)
    print(bench.format_table([row]).splitlines()[-1], flush=True)
    print()
    for k, v in ratios.items():
        print(f"{k}: {v:.2f}")
    Path(args.json).write_text(json.dumps({"rows": rows, "ratios": ratios}, indent=2, default=str))
    print(f"wrote {args.json}")
    return 0 if all("error" not in r for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
