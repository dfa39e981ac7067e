"""Tank-at-rest study: issue 10's targets for the built-in ``hydrostatic_tank``.

Two measurements, each printed as a table and written to ``--json``:

- ``rest``: the tank at ``--spacing`` (default 0.025 m, the scene's) for ``--duration`` s
  (default 2). At the last frame: the single-frame pressure's relative L2 error against
  ρ0 g (H − y) for particles below the top 3 layers (H: the initial fluid height), the
  median and largest speed; the drift of the mean speed over the last second (a linear fit
  of the frames' mean speeds against time) and the L2 at a few earlier frames.
- ``dt``: the tank at ``--sweep-spacing`` (default 0.05 m) for 0.02 s with a fixed step of
  1e-5, 1e-4, 1e-3 s and the adaptive one: the largest particle speed over the run.

Options of the scene are set with ``--set FIELD=VALUE`` (dotted, a Python literal), e.g.
``--set settle=0.3 --set pcisph.warm_start=0.5``; every run of the invocation gets them.

    python tools/tank_study.py rest dt --set settle=0.3 --json out.json

docs/validation.md ("Physics (issue 10)") and docs/physics_log_issue10.md quote these runs.
"""

from __future__ import annotations

import argparse
import ast
import json
import time

import numpy as np

import warp_pcisph as wps

TARGETS = {"l2": 0.03, "median": 0.001, "max": 0.010, "sweep_max": 0.010}


def _apply(scene, settings: list[str]):
    for item in settings:
        key, _, value = item.partition("=")
        *path, last = key.strip().split(".")
        obj = scene
        for name in path:
            obj = getattr(obj, name)
        if not hasattr(obj, last):
            raise SystemExit(f"--set {item}: no field {key!r}")
        try:
            val = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            val = value
        setattr(obj, last, val)
    return scene


def pressure_l2(frame, depth: float, spacing: float) -> float:
    """Relative L2 error of one frame's pressure against ρ0 g (H − y), below the top 3 layers."""
    y = frame.positions[:, 1]
    sel = y < depth - 3 * spacing
    ref = 1000.0 * 9.81 * (depth - y[sel])
    return float(np.sqrt(((frame.pressure[sel] - ref) ** 2).sum() / (ref**2).sum()))


def run_rest(spacing: float, duration: float, settings: list[str], threads: int,
             scene: str = "hydrostatic_tank") -> dict:
    sc = _apply(wps.load_scene(scene), settings)
    sc.spacing, sc.duration = spacing, duration
    sim = sc.build(threads=threads)
    depth = float(sim.model.initial_positions[:, 1].max() + 0.5 * spacing)
    frames = []
    x0 = sim.positions()  # t = 0, after any settling
    sim.add_frame_callback(lambda f: frames.append((f.time, pressure_l2(f, depth, spacing),
                                                    float(np.linalg.norm(f.velocities, axis=1).mean()))))
    recs = []
    sim.add_step_callback(recs.append)
    t0 = time.process_time()
    sim.run()
    cpu = time.process_time() - t0
    speed = np.linalg.norm(sim.velocities(), axis=1)
    t = np.array([f[0] for f in frames])
    mean = np.array([f[2] for f in frames])
    late = t >= duration - 1.0 - 1e-9
    drift = float(np.polyfit(t[late], mean[late], 1)[0]) if late.sum() > 2 else float("nan")
    l2_at = {f"{tt:.2f}": l2 for tt, l2, _ in frames
             if any(abs(tt - q) < 0.5 / sc.fps for q in (0.1, 0.3, 0.5, 1.0, 1.5))}
    disp = sim.positions() - x0  # both in id order: the creep since t = 0
    return {"spacing": spacing, "duration": duration, "settings": settings, "l2": frames[-1][1],
            "median": float(np.median(speed)), "max": float(speed.max()), "drift": drift, "l2_at": l2_at,
            "rms_disp": float(np.sqrt((disp**2).sum(axis=1).mean())), "settle_steps": sim.settle_steps,
            "steps": len(recs), "iterations": float(np.mean([r.iterations for r in recs])), "cpu_s": cpu,
            "vmax_run": float(max(r.max_speed for r in recs))}


def run_sweep(spacing: float, settings: list[str], threads: int) -> list[dict]:
    rows = []
    for dt in (1e-5, 1e-4, 1e-3, None):
        sc = _apply(wps.load_scene("hydrostatic_tank"), settings)
        sc.spacing, sc.duration, sc.fps = spacing, 0.02, 100.0
        sc.time.dt = dt
        sim = sc.build(threads=threads)
        vmax = []
        sim.add_step_callback(lambda r: vmax.append(r.max_speed))
        sim.run()
        rows.append({"dt": dt, "max": float(max(vmax)), "steps": len(vmax)})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", nargs="+", choices=("rest", "dt"))
    ap.add_argument("--scene", default="hydrostatic_tank",
                    help="the rest run's scene (hydrostatic_cylinder, hydrostatic_tank_2d: the same measures)")
    ap.add_argument("--spacing", type=float, default=0.025)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--sweep-spacing", type=float, default=0.05)
    ap.add_argument("--set", dest="settings", action="append", default=[], metavar="FIELD=VALUE")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    out: dict = {"settings": a.settings}
    label = " ".join(a.settings) or "defaults"
    if "rest" in a.what:
        r = run_rest(a.spacing, a.duration, a.settings, a.threads, a.scene)
        out["rest"] = r
        print(f"rest {a.scene} [{label}] s={a.spacing} {a.duration} s: L2 {r['l2'] * 100:.2f} % (<= 3), "
              f"median {r['median'] * 1e3:.2f} mm/s (<= 1), "
              f"max {r['max'] * 1e3:.2f} mm/s (<= 10), drift {r['drift'] * 1e3:+.2f} mm/s per s, "
              f"rms disp since t = 0 {r['rms_disp'] * 1e3:.2f} mm, "
              f"{r['steps']} steps {r['iterations']:.2f} it, cpu {r['cpu_s']:.1f} s")
        print("   L2 at t: " + ", ".join(f"{k}: {v * 100:.2f} %" for k, v in r["l2_at"].items()))
    if "dt" in a.what:
        rows = run_sweep(a.sweep_spacing, a.settings, a.threads)
        out["dt"] = rows
        print(f"dt sweep [{label}] s={a.sweep_spacing}, max speed over 0.02 s (<= 10 mm/s): "
              + ", ".join(f"{r['dt'] or 'adaptive'}: {r['max'] * 1e3:.2f} mm/s" for r in rows))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
