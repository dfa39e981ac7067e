#!/usr/bin/env python3
"""Before/after timing of two git revisions in one invocation (the hot-path rule).

Checks each revision out into a temporary worktree and runs ``warp-pcisph bench``'s
``dam_break`` case from each, alternating A, B, A, B, ... so that both see the same machine
load (the order flips every round: A B, B A, ...); prints every run, the median wall time per
simulated second of each revision and their ratio, and writes JSON.

    python tools/bench_revisions.py BEFORE AFTER [--repeats 3] [--threads 2] [--spacing 0.02] [--duration 0.5]

AFTER may be ``WORKTREE`` for the uncommitted working tree.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_case(tree: Path, spec: dict, timeout: float) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    # older trees
    module = "warp_pcisph.cli.bench" if (tree / "warp_pcisph" / "cli" / "bench.py").exists() else "warp_pcisph.bench"
    cmd = [sys.executable, "-m", module, "--child", json.dumps(spec)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree, timeout=timeout)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("BENCH_ROW ")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return {"error": f"exit {proc.returncode}: {tail}"}
    return json.loads(lines[-1][len("BENCH_ROW "):])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--spacing", type=float, default=0.02)
    p.add_argument("--duration", type=float, default=0.5)
    p.add_argument("--json", default="bench_revisions.json")
    p.add_argument("--timeout", type=float, default=1800.0)
    args = p.parse_args(argv)
    spec = {"kind": "dam", "name": "dam_break", "method": "pcisph", "threads": args.threads, "spacing": args.spacing,
            "duration": args.duration, "stiffness": 1000.0}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {}
        for label, rev in (("before", args.before), ("after", args.after)):
            if rev == "WORKTREE":
                trees[label] = ROOT
                continue
            path = Path(tmp) / label
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), rev], check=True,
                           capture_output=True)
            trees[label] = path
        try:
            for tree in trees.values():  # compile each revision's kernels outside the timing
                run_case(tree, {**spec, "duration": 1 / 30}, args.timeout)
            rows = {"before": [], "after": []}
            for k in range(args.repeats):
                order = list(trees.items()) if k % 2 == 0 else list(trees.items())[::-1]
                for label, tree in order:
                    r = run_case(tree, spec, args.timeout)
                    rows[label].append(r)
                    print(f"{label:6s} #{k}: " + (r["error"] if "error" in r else
                          f"{r['wall_per_simulated_s']:.2f} s/sim-s, {r['steps']} steps, "
                          f"{r['mean_iterations']:.2f} it, {r['wall_per_step_ms']:.1f} ms/step"), flush=True)
        finally:
            for label, tree in trees.items():
                if tree != ROOT:
                    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                                   capture_output=True)
    ok = {k: [r["wall_per_simulated_s"] for r in v if "error" not in r] for k, v in rows.items()}
    med = {k: statistics.median(v) for k, v in ok.items()}
    best = {k: min(v) for k, v in ok.items()}
    ratio = med["after"] / med["before"]
    print(f"median wall per simulated second: before {med['before']:.2f} s, after {med['after']:.2f} s; "
          f"after/before {ratio:.3f}")
    # on a shared machine other load only ever adds time, so the fastest run is the least disturbed one
    print(f"fastest run: before {best['before']:.2f} s, after {best['after']:.2f} s; "
          f"after/before {best['after'] / best['before']:.3f}")
    Path(args.json).write_text(json.dumps({"before": args.before, "after": args.after, "spec": spec, "rows": rows,
                                           "median_wall_per_simulated_s": med, "fastest_wall_per_simulated_s": best,
                                           "after_over_before": ratio,
                                           "fastest_after_over_before": best["after"] / best["before"]}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
