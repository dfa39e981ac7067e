#!/usr/bin/env python3
"""Final positions of the built-in scenes after a short run, for comparing two revisions bit for bit.

    PYTHONPATH=TREE python tools/regress_positions.py OUT.npz [--cases NAME,...]
    python tools/regress_positions.py --compare A.npz B.npz

Each case loads a built-in scene through the public API (``load_scene``), shortens it (and its
settling), picks the method and thread count, runs it and stores the positions and velocities in
id order. ``--compare`` reports, per case, whether the two files' arrays are ``np.array_equal``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

# name: (scene, method, threads, duration [s], settle duration [s], spacing or None)
CASES = {
    "dam_break_pcisph_t1": ("dam_break", "pcisph", 1, 0.1, None, 0.05),
    "dam_break_pcisph_t2": ("dam_break", "pcisph", 2, 0.1, None, 0.05),
    "dam_break_wcsph_t1": ("dam_break", "wcsph", 1, 0.05, None, 0.05),
    "dam_break_wcsph_t2": ("dam_break", "wcsph", 2, 0.05, None, 0.05),
    "dam_break_2d_t2": ("dam_break_2d", "pcisph", 2, 0.1, None, 0.02),
    "obstacle_t2": ("obstacle", "pcisph", 2, 0.1, None, None),
    "mesh_obstacle_t1": ("mesh_obstacle", "pcisph", 1, 0.1, None, None),
    "paddle_pcisph_t1": ("paddle", "pcisph", 1, 0.1, None, None),
    "paddle_pcisph_t2": ("paddle", "pcisph", 2, 0.1, None, None),
    "paddle_wcsph_t2": ("paddle", "wcsph", 2, 0.05, None, None),
    "glass_t2": ("glass", "pcisph", 2, 0.3, None, 0.015),
    "hydrostatic_tank_t2": ("hydrostatic_tank", "pcisph", 2, 0.1, 0.1, 0.05),
    "hydrostatic_tank_2d_t1": ("hydrostatic_tank_2d", "pcisph", 1, 0.1, 0.1, 0.02),
    "hydrostatic_cylinder_t2": ("hydrostatic_cylinder", "pcisph", 2, 0.1, 0.1, 0.05),
    "spheric2_t2": ("spheric2", "pcisph", 2, 0.1, None, 0.05),
}


def run_case(name: str) -> dict[str, np.ndarray]:
    import warp_pcisph as wps

    scene_name, method, threads, duration, settle, spacing = CASES[name]
    scene = wps.load_scene(scene_name)
    scene.method = method
    scene.duration = duration
    if spacing is not None:
        scene.spacing = spacing
    if settle is not None:
        scene.settle.duration = settle
    sim = scene.build(device="cpu", threads=threads)
    try:
        sim.run()
        return {f"{name}/x": sim.positions(), f"{name}/v": sim.velocities(), f"{name}/ids": sim.ids()}
    finally:
        sim.close()


def compare(a: str, b: str) -> int:
    fa, fb = np.load(a), np.load(b)
    bad = 0
    for key in sorted(set(fa.files) | set(fb.files)):
        if key not in fa.files or key not in fb.files:
            print(f"{key}: only in {'B' if key not in fa.files else 'A'}")
            bad += 1
            continue
        same = np.array_equal(fa[key], fb[key])
        bad += not same
        verdict = ('equal' if same else
                   'DIFFERENT (max |d| = %.3g)' % float(np.abs(fa[key].astype(float) - fb[key].astype(float)).max())
                   if fa[key].shape == fb[key].shape else 'DIFFERENT shape')
        print(f"{key}: {verdict}")
    print(f"{len(set(fa.files) | set(fb.files)) - bad} equal, {bad} different")
    return 1 if bad else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", nargs="?")
    p.add_argument("--cases", default=",".join(CASES))
    p.add_argument("--compare", nargs=2, metavar=("A", "B"))
    args = p.parse_args(argv)
    if args.compare:
        return compare(*args.compare)
    arrays: dict[str, np.ndarray] = {}
    for name in args.cases.split(","):
        arrays.update(run_case(name))
        print(name, "done", flush=True)
    np.savez(args.out, **arrays)
    return 0


if __name__ == "__main__":
    sys.exit(main())
