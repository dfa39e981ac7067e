#!/usr/bin/env python3
"""Per-phase profile of PCISPH steps, and the streaming ceiling of a pass over the neighbour lists.

Runs the dam break (3D canonical by default, or the 2D column of the validation with ``--dim 2``)
for a warm-up, then times ``--steps`` steps with every chunked launch timed by kernel, the
hash-grid builds and the host reads of reductions; "host, other" is the
step's wall time less all of them (Python between launches). Then it times three loops over the
step's lists, each as one chunked launch: ``stream`` reads only the lists (index and gradient factor
per pair, the ceiling set by memory bandwidth), ``stream_x`` adds the neighbour's position (the
ceiling of a pass that gathers one vec3 per pair), to compare with the solver's pressure-force pass.

    python tools/profile_step.py [--dim 3] [--spacing 0.02] [--threads 2] [--warmup 0.1] [--steps 40]
"""

from __future__ import annotations

import argparse
import collections
import json
import time

import warp as wp


@wp.kernel
def stream_lists(offset: int, chunk: int, fluid: wp.array(dtype=wp.int32), grad: wp.array(dtype=wp.float32),
                 count: wp.array(dtype=wp.int32), slots: int, out: wp.array(dtype=wp.float32)):
    i = wp.tid() + offset
    s = float(0.0)
    for k in range(count[i]):
        s += grad[i * slots + k] * float(fluid[i * slots + k])
    out[i] = s


@wp.kernel
def stream_lists_x(offset: int, chunk: int, fluid: wp.array(dtype=wp.int32), grad: wp.array(dtype=wp.float32),
                   count: wp.array(dtype=wp.int32), slots: int, x: wp.array(dtype=wp.vec3),
                   out: wp.array(dtype=wp.vec3)):
    i = wp.tid() + offset
    xi = x[i]
    a = wp.vec3(0.0, 0.0, 0.0)
    for k in range(count[i]):
        a += (xi - x[fluid[i * slots + k]]) * grad[i * slots + k]
    out[i] = a


def _scene(args):
    if args.dim == 2:
        from warp_pcisph.validation.cases import dam_break_scene

        sc = dam_break_scene(args.spacing, a=args.a, dim=2)
    else:
        from warp_pcisph.sim.scripts import load_scene

        sc = load_scene("dam_break")
        sc.spacing, sc.fps = args.spacing, 30.0
        sc.pcisph.eta = 0.01
    sc.duration = 10.0
    return sc


def profile(args) -> dict:
    from warp_pcisph.sph import launcher as L

    wp.config.log_level = 40
    wp.init()
    sim = _scene(args).build(threads=args.threads)
    while sim.time < args.warmup:
        sim.step()
    times = collections.defaultdict(float)
    calls = collections.Counter()

    def timed(name, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            times[name(a) if callable(name) else name] += time.perf_counter() - t0
            calls[name(a) if callable(name) else name] += 1
            return out
        return wrapper

    launch = L.Launcher.launch
    L.Launcher.launch = timed(lambda a: a[1].func.__name__, launch)
    build = wp.HashGrid.build
    wp.HashGrid.build = timed("hash-grid build", build)
    numpy = wp.array.numpy
    wp.array.numpy = timed("host reads", numpy)
    iters, wall = 0, 0.0
    try:
        for _ in range(args.steps):
            t0 = time.perf_counter()
            rec = sim.step()
            wall += time.perf_counter() - t0
            iters += rec.iterations
    finally:
        L.Launcher.launch, wp.HashGrid.build, wp.array.numpy = launch, build, numpy
    phases = {k: 1e3 * v / args.steps for k, v in sorted(times.items(), key=lambda kv: -kv[1])}
    counted = sum(times.values())
    phases["host, other"] = 1e3 * (wall - counted) / args.steps
    nl, n = sim.solver.neighbors.lists, sim.state.particle_count
    out_f = wp.zeros(n, dtype=wp.float32)
    out_v = wp.zeros(n, dtype=wp.vec3)
    loops = {}
    for name, kern, inputs in (
            ("stream", stream_lists, [nl.fluid, nl.fluid_grad, nl.fluid_count, nl.fluid_slots, out_f]),
            ("stream_x", stream_lists_x,
             [nl.fluid, nl.fluid_grad, nl.fluid_count, nl.fluid_slots, sim.state.x, out_v])):
        best = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            sim.launcher.launch(kern, n, inputs)
            best.append(time.perf_counter() - t0)
        loops[name] = 1e3 * sorted(best)[len(best) // 2]
    pairs = int(nl.fluid_count.numpy()[:n].sum())
    row = {"dim": args.dim, "threads": sim.launcher.threads, "fluid_particles": n, "fluid_pairs": pairs,
           "steps": args.steps, "mean_iterations": iters / args.steps, "ms_per_step": 1e3 * wall / args.steps,
           "phases_ms": phases, "calls_per_step": {k: v / args.steps for k, v in calls.items()},
           "stream_ms": loops, "list_bytes_per_pair": 8}
    sim.close()
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dim", type=int, default=3, choices=(2, 3))
    p.add_argument("--spacing", type=float, default=None, help="3D: 0.02 m; 2D: a / 100")
    p.add_argument("--a", type=float, default=0.1, help="2D column width [m]")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--warmup", type=float, default=0.1, help="simulated time before the timed steps [s]")
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--repeats", type=int, default=9)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if args.spacing is None:
        args.spacing = 0.02 if args.dim == 3 else args.a / 100.0
    row = profile(args)
    print(json.dumps(row, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(row, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
