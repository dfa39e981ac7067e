"""Benchmarks: ``warp-pcisph bench`` prints a table and writes JSON.

Cases (all run in the same invocation, so their ratios are comparable on a shared machine):

* ``dam_break``: the canonical dam break (tank [0,1.6]x[0,0.67]x[0,0.6] m, water
  [0,0.6]^3 m, spacing 0.02 m, 27,000 fluid particles, 0.5 s, η = 1 % on the max
  compression) with PCISPH on 1 thread and on all threads, then with DFSPH on all threads.
* ``wcsph``: the WCSPH baseline on the same scene at the same accuracy (a stiffness whose
  max compression also stays near 1 %, Δt from the CFL rule with the speed of sound),
  against PCISPH at the same spacing (0.03 m by default, see DEFAULT_WCSPH_SPACING).
* ``scaling``: time per particle-step of a block of water at rest from ~10k to ~1M particles.
* ``dam_break_2d``: the true 2D dam break of the validation (Martin & Moyce's column, a wide
  and 2a high, in a tank 8a long) at a/s = 100 (20,000 particles) for 1 s with PCISPH: at
  a = 0.3 m (``--a-2d``; the column 0.6 m high, the height of the canonical dam break), and
  at the validation's a = 0.1 m (row ``dam_break_2d_a0.1``). A simulated second costs
  more on the smaller column: at a fixed a/s every step covers the same fraction of
  √(a/g), so a second is about √3 times as many steps at a = 0.1 m. Then PCISPH against WCSPH
  over the collapse of the a = 0.1 m column (``--wcsph-2d-duration``) at a stiffness whose
  max compression also stays near 1 % (``--wcsph-2d-stiffness``).

The side-by-side with SPlisHSPlasH needs a source checkout with SPlisHSPlasH's headless
driver beside it: ``python tools/bench_splishsplash.py`` (docs/performance.md).

Every case runs in its own subprocess, so peak memory (ru_maxrss) is per case; bytes per
particle are the growth of the resident set over the process before the scene was built,
divided by fluid + boundary particles.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

from ..errors import EXIT_FAIL, EXIT_OK, InputError, OutputError
from ..util import inputs

CASES = ("dam_break", "wcsph", "scaling", "dam_break_2d")
DEFAULT_WCSPH_STIFFNESS = 400_000.0
"""k = c0^2 [m^2/s^2] of WCSPH in the equal-accuracy case. Measured max compression over the
0.5 s dam break at spacing 0.03 m: k = 2,500: 12.0 %; 5,000: 7.1 %; 10,000: 5.1 %;
250,000: 1.17 % (c ~ k^-0.46), so about 350,000 reaches 1 %; the impact on the far wall
sets it, the collapse alone would need only k ~ 600."""
DEFAULT_WCSPH_2D_STIFFNESS = 280.0
"""k [m^2/s^2] of WCSPH in the 2D pair, chosen for equal max compression with PCISPH: over the
0.15 s collapse of the 2D column at a/s = 100 (20,000 particles, s = 1 mm, threads 1) PCISPH holds
0.860 %; WCSPH at k = 190 / 280 / 330 / 1000 reaches 1.25 / 0.849 / 0.728 / 0.40 % (6,753 steps at
k = 280 against PCISPH's 1,658). c0 = sqrt(280) = 16.7 m/s, about 8x the collapse's fastest flow."""
DEFAULT_A_2D = 0.3
"""Column width a [m] of the 2D 1-second case: 2a = 0.6 m, the water height of the canonical
dam break (3D benchmark) and of the built-in ``dam_break_2d`` scene."""
DEFAULT_WCSPH_SPACING = 0.03
"""Spacing [m] of the WCSPH comparison: at 1 % WCSPH needs ~20 us steps, which at 0.02 m would
take about 25 minutes; PCISPH runs at the same spacing in the same benchmark for the ratio."""


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# -- one case, in a child process ------------------------------------------------------------
def _dam_break_scene(spacing: float, duration: float, method: str, stiffness: float):
    from ..sim.scripts import load_scene

    sc = load_scene("dam_break")
    sc.spacing = spacing
    sc.duration = duration
    sc.fps = 30.0
    sc.method = method
    sc.wcsph.stiffness = stiffness
    sc.pcisph.eta = 0.01
    sc.dfsph.eta = 0.01
    return sc


def _block_scene(particles: int, spacing: float):
    from ..sim.scene import Scene

    side = max(2, round(particles ** (1 / 3)))
    length = side * spacing
    sc = Scene(name=f"block_{side}", spacing=spacing, duration=1.0, fps=30.0)
    sc.set_tank((0.0, 0.0, 0.0), (length, length * 1.2, length))
    sc.add_fluid_block((0.0, 0.0, 0.0), (length, length, length))
    return sc


def run_case(spec: dict) -> dict:
    """Run one benchmark case in this process and return its row."""
    import warp as wp

    wp.config.log_level = 40
    wp.init()
    rss0 = _rss_mib()
    kind = spec["kind"]
    if kind == "scaling":
        sc = _block_scene(spec["particles"], spec["spacing"])
    elif kind == "dam2d":
        from ..validation.cases import DAM_A, dam_break_scene

        a = spec.get("a", DAM_A)
        sc = dam_break_scene(a / spec["a_over_s"], a=a, dim=2)
        sc.duration, sc.method, sc.wcsph.stiffness = spec["duration"], spec["method"], spec["stiffness"]
    else:
        sc = _dam_break_scene(spec["spacing"], spec["duration"], spec["method"], spec["stiffness"])
    sim = sc.build(device=spec.get("device", "cpu"), threads=spec["threads"])
    loops = 0
    recs = []

    def on_step(r):
        recs.append(r)

    sim.add_step_callback(on_step)
    # compile / load kernels and fill caches outside the timing
    sim.step()
    warm = len(recs)
    t0 = time.perf_counter()
    if kind == "scaling":
        for _ in range(spec["steps"]):
            sim.step()
    else:
        sim.run()
    wall = time.perf_counter() - t0
    timed = recs[warm:]
    nb = sim.solver.neighbors
    pairs = int(nb.lists.fluid_count.numpy().sum()) + int(nb.lists.boundary_count.numpy().sum())
    for r in timed:
        # list build + non-pressure forces + two loops per PCISPH iteration (WCSPH: one pressure loop)
        loops += 2 + (2 * r.iterations if r.iterations else 1) + 2 * r.divergence_iterations
    steps = len(timed)
    n_all = sim.model.fluid_count + sim.boundary.count
    converged = [r.density_error_max for r in timed if r.converged]
    simulated = sum(r.dt for r in timed)
    peak = _peak_rss_mib()
    row = {
        "case": spec["name"],
        "method": sc.method,
        "threads": sim.launcher.threads,
        "fluid_particles": sim.model.fluid_count,
        "boundary_particles": sim.boundary.count,
        "steps": steps,
        "simulated_s": simulated,
        "mean_dt_ms": 1e3 * simulated / max(steps, 1),
        "mean_iterations": sum(r.iterations for r in timed) / max(steps, 1),
        "mean_divergence_iterations": sum(r.divergence_iterations for r in timed) / max(steps, 1),
        "max_compression_pct": 100 * max(converged, default=float("nan")),
        "step_max_compression_mean_pct": 100 * sum(r.density_error_max for r in timed) / max(steps, 1),
        "mean_compression_pct": 100 * sum(r.density_error_mean for r in timed) / max(steps, 1),
        "unconverged_steps": sum(1 for r in timed if not r.converged),
        "escaped": max((r.escaped for r in timed), default=0),
        "wall_s": wall,
        "wall_per_simulated_s": wall / simulated if simulated else float("nan"),
        "wall_per_step_ms": 1e3 * wall / max(steps, 1),
        "ns_per_particle_step": 1e9 * wall / max(steps, 1) / sim.model.fluid_count,
        "pairs_per_s": pairs * loops / wall if wall else float("nan"),
        "peak_rss_mib": peak,
        "bytes_per_particle": (peak - rss0) * 2**20 / n_all,
    }
    if kind == "dam2d":
        row["column_width_m"] = a
    sim.close()
    return row


def _child(spec: dict, timeout: float) -> dict:
    cmd = [sys.executable, "-m", "warp_pcisph.cli.bench", "--child", json.dumps(spec)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("BENCH_ROW ")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return {"case": spec["name"], "error": f"exit {proc.returncode}: {tail}"}
    return json.loads(lines[-1][len("BENCH_ROW "):])


# -- the command -------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("cases", nargs="*", metavar="CASE", help=f"cases to run (default all): {', '.join(CASES)}")
    p.add_argument("--quick", action="store_true", help="tiny sizes, a few seconds: checks that the benchmark runs")
    p.add_argument("--threads", type=int, default=None,
                   help="thread count of the 'all threads' runs (default: every core)")
    p.add_argument("--spacing", type=float, default=0.02, help="dam break spacing [m] (default 0.02)")
    p.add_argument("--duration", type=float, default=0.5, help="dam break simulated time [s] (default 0.5)")
    p.add_argument("--wcsph-stiffness", type=float, default=DEFAULT_WCSPH_STIFFNESS, help="WCSPH k = c0^2 [m^2/s^2]")
    p.add_argument("--wcsph-spacing", type=float, default=DEFAULT_WCSPH_SPACING,
                   help="spacing of the WCSPH comparison [m]")
    p.add_argument("--sizes", default="10000,100000,1000000", help="particle counts of the scaling case")
    p.add_argument("--aos-2d", type=float, default=100.0,
                   help="a/s of the 2D dam break (default 100: 20,000 particles)")
    p.add_argument("--a-2d", type=float, default=DEFAULT_A_2D,
                   help=f"column width a of the 2D 1-second case [m] (default {DEFAULT_A_2D:g}: 0.6 m high)")
    p.add_argument("--duration-2d", type=float, default=1.0, help="simulated time of the 2D PCISPH run [s] (default 1)")
    p.add_argument("--wcsph-2d-duration", type=float, default=0.15,
                   help="simulated time of the 2D PCISPH/WCSPH pair [s]")
    p.add_argument("--wcsph-2d-stiffness", type=float, default=DEFAULT_WCSPH_2D_STIFFNESS,
                   help="2D WCSPH k = c0^2 [m^2/s^2]")
    p.add_argument("--json", default="bench.json", help="where to write the results (default bench.json)")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds allowed per case")


def _check(args) -> list[str]:
    cases = list(args.cases) or list(CASES)
    for c in cases:
        if c not in CASES:
            raise InputError(f"case: unknown benchmark case {c!r} (expected {', '.join(CASES)})")
    inputs.positive("--spacing", args.spacing)
    inputs.positive("--duration", args.duration)
    inputs.positive("--wcsph-stiffness", args.wcsph_stiffness)
    inputs.positive("--wcsph-spacing", args.wcsph_spacing)
    for name in ("aos_2d", "a_2d", "duration_2d", "wcsph_2d_duration", "wcsph_2d_stiffness"):
        inputs.positive("--" + name.replace("_", "-"), getattr(args, name))
    if args.threads is not None:
        inputs.threads("--threads", args.threads)
    try:
        sizes = [int(s) for s in str(args.sizes).split(",") if s.strip()]
    except ValueError:
        raise InputError(f"--sizes: expected comma-separated integers, got {args.sizes!r}") from None
    if not sizes or min(sizes) < 8:
        raise InputError(f"--sizes: expected particle counts >= 8, got {args.sizes!r}")
    args.size_list = sizes
    # before the benchmark runs, not after
    inputs.probe_write("--json", inputs.writable_file("--json", args.json).parent)
    return cases


def _fmt(v, digits=3) -> str:
    if isinstance(v, float):
        if v != v:
            return "-"
        if abs(v) >= 1e5:
            return f"{v:.3g}"
        return f"{v:.{digits}g}" if abs(v) < 1 else f"{v:,.{max(0, digits - len(str(int(abs(v)))))}f}"
    return str(v)


COLUMNS = [
    ("case", "case"), ("method", "method"), ("threads", "thr"), ("fluid_particles", "fluid"),
    ("boundary_particles", "bnd"), ("steps", "steps"), ("mean_dt_ms", "dt ms"), ("mean_iterations", "iter"),
    ("mean_divergence_iterations", "div iter"),
    ("unconverged_steps", "unconv."), ("max_compression_pct", "max comp %"),
    ("step_max_compression_mean_pct", "step max comp, mean %"), ("mean_compression_pct", "mean comp %"),
    ("wall_s", "wall s"), ("wall_per_simulated_s", "wall/sim s"), ("wall_per_step_ms", "ms/step"),
    ("ns_per_particle_step", "ns/particle-step"), ("pairs_per_s", "pairs/s"), ("peak_rss_mib", "peak MiB"),
    ("bytes_per_particle", "B/particle"),
]


def format_table(rows: list[dict]) -> str:
    head = "| " + " | ".join(h for _, h in COLUMNS) + " |"
    sep = "|" + "|".join("---" for _ in COLUMNS) + "|"
    lines = [head, sep]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['case']} | error: {r['error']} |")
            continue
        lines.append("| " + " | ".join(_fmt(r.get(k, float("nan"))) for k, _ in COLUMNS) + " |")
    return "\n".join(lines)


def run_bench(args) -> int:
    from ..sph.launcher import default_thread_count

    cases = _check(args)
    threads = args.threads or default_thread_count()
    quick = args.quick
    spacing = 0.1 if quick else args.spacing
    duration = 0.05 if quick else args.duration
    sizes = [300, 2000] if quick else args.size_list
    rows: list[dict] = []
    ratios: dict[str, float] = {}

    def emit(row):
        rows.append(row)
        print(format_table([row]).splitlines()[-1], flush=True)

    # compile (or load) the kernels once, so that no case's timing or peak memory includes it
    _child({"kind": "scaling", "name": "warm-up", "particles": 300, "spacing": 0.02, "steps": 1, "threads": 1},
           args.timeout)
    print(format_table([]))
    base = {"spacing": spacing, "duration": duration, "stiffness": args.wcsph_stiffness}
    if "dam_break" in cases:
        one = _child({**base, "kind": "dam", "name": "dam_break", "method": "pcisph", "threads": 1}, args.timeout)
        emit(one)
        if threads > 1:
            many = _child({**base, "kind": "dam", "name": "dam_break", "method": "pcisph", "threads": threads},
                          args.timeout)
            emit(many)
            if "error" not in one and "error" not in many:
                ratios["threads_speedup"] = one["wall_s"] / many["wall_s"]
        df = _child({**base, "kind": "dam", "name": "dam_break", "method": "dfsph", "threads": threads}, args.timeout)
        emit(df)
        ref = many if threads > 1 else one
        if "error" not in df and "error" not in ref:
            ratios["dfsph_over_pcisph_wall"] = df["wall_s"] / ref["wall_s"]
    if "wcsph" in cases:
        wbase = {**base, "spacing": 0.1 if quick else args.wcsph_spacing}
        if quick:
            wbase["stiffness"] = 2000.0
        pci = _child({**wbase, "kind": "dam", "name": "wcsph_vs_pcisph", "method": "pcisph", "threads": threads},
                     args.timeout)
        emit(pci)
        wc = _child({**wbase, "kind": "dam", "name": "wcsph_vs_pcisph", "method": "wcsph", "threads": threads},
                    args.timeout)
        emit(wc)
        if "error" not in wc and "error" not in pci:
            ratios["pcisph_over_wcsph_speedup"] = wc["wall_s"] / pci["wall_s"]
    if "scaling" in cases:
        scal = []
        for n in sizes:
            r = _child({"kind": "scaling", "name": f"scaling_{n}", "particles": n, "spacing": 0.02,
                        "steps": 3 if quick else 5, "threads": threads}, args.timeout)
            emit(r)
            if "error" not in r:
                scal.append(r)
        if len(scal) >= 2:
            per = [r["ns_per_particle_step"] for r in scal]
            ratios["scaling_max_over_min_time_per_particle_step"] = max(per) / min(per)
    if "dam_break_2d" in cases:
        _bench_2d(args, threads, quick, emit, ratios)
    print()
    for k, v in ratios.items():
        print(f"{k}: {v:.2f}")
    import platform

    machine = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
               "python": platform.python_version()}
    try:
        import warp

        machine["warp"] = warp.__version__
    except Exception:  # pragma: no cover
        pass
    try:
        Path(args.json).write_text(json.dumps({"machine": machine, "quick": quick, "rows": rows, "ratios": ratios},
                                              indent=2, default=str))
    except OSError as exc:
        raise OutputError.from_os_error(args.json, exc) from None
    print(f"wrote {args.json}")
    return EXIT_OK if all("error" not in r for r in rows) else EXIT_FAIL


def _bench_2d(args, threads: int, quick: bool, emit, ratios: dict) -> None:
    """The 2D rows: PCISPH for ``--duration-2d`` at a = ``--a-2d`` and at the validation's
    a = 0.1 m, then PCISPH and WCSPH over the collapse of the a = 0.1 m column."""
    from ..validation.cases import DAM_A

    aos = 10.0 if quick else args.aos_2d
    base = {"kind": "dam2d", "a_over_s": aos, "a": DAM_A, "threads": threads, "stiffness": args.wcsph_2d_stiffness}
    second = {**base, "method": "pcisph", "duration": 0.05 if quick else args.duration_2d}
    big = _child({**second, "name": "dam_break_2d", "a": args.a_2d}, args.timeout)
    emit(big)
    small = _child({**second, "name": f"dam_break_2d_a{DAM_A:g}"}, args.timeout)
    emit(small)
    if "error" not in big and "error" not in small:
        ratios[f"dam_break_2d_a{DAM_A:g}_over_a{args.a_2d:g}_wall_per_simulated_s"] = (small["wall_per_simulated_s"]
                                                                                      / big["wall_per_simulated_s"])
    dur = 0.02 if quick else args.wcsph_2d_duration
    pci = _child({**base, "name": "wcsph_vs_pcisph_2d", "method": "pcisph", "duration": dur}, args.timeout)
    emit(pci)
    wc = _child({**base, "name": "wcsph_vs_pcisph_2d", "method": "wcsph", "duration": dur}, args.timeout)
    emit(wc)
    if "error" not in wc and "error" not in pci:
        ratios["pcisph_over_wcsph_speedup_2d"] = wc["wall_s"] / pci["wall_s"]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--child":
        row = run_case(json.loads(argv[1]))
        print("BENCH_ROW " + json.dumps(row), flush=True)
        return 0
    p = argparse.ArgumentParser(prog="warp-pcisph bench")
    add_arguments(p)
    return run_bench(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
