"""Surge-front study: the validation dam break over spacing, viscosity and time step.

Runs the ``surge_front`` dam break of :mod:`warp_pcisph.validation` (Martin & Moyce 1952,
n^2 = 2, a = 0.1 m, quasi-2D slab) for every combination of ``--aos`` (a / spacing),
``--nu`` (kinematic viscosity [m^2/s]), ``--pressure-factor`` (``time.pressure_factor``) and
``--viscous-factor`` (``time.viscous_factor``),
and prints one row per run: the mean |error| of Z/a against both experimental series,
the best release delay of the experiment (the shift dT >= 0 of the simulated curve that
minimises that error, and the error after it), steps, mean iterations, the largest
particle speed and wall time. Writes every front curve to ``--json``.

    python tools/surge_study.py --aos 15 30 --nu 0.01 1e-6
    python tools/surge_study.py --aos 30 40 --pressure-factor 0.7 0.35
    python tools/surge_study.py --aos 30 40 --viscous-factor 0.2 0.3 1e9

docs/validation.md quotes the numbers of these runs.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys

import numpy as np

from warp_pcisph import validation as V


def best_delay(T: np.ndarray, Z: np.ndarray, pts: np.ndarray, max_delay: float = 1.0) -> tuple[float, float]:
    """(delay dT, MAE) minimising the mean |error| when the experiment is taken dT later."""
    best = (0.0, float("inf"))
    for d in np.arange(0.0, max_delay + 1e-9, 0.02):
        e = V.front_errors(T + d, Z, pts)
        if len(e):
            m = float(np.abs(e[:, 2]).mean())
            if m < best[1]:
                best = (float(d), m)
    return best


def run_one(aos: float, nu: float, pressure_factor: float | None, viscous_factor: float | None,
            threads: int | None) -> dict:
    spacing = V.DAM_A / aos
    max_speed = []

    def configure(sim):
        sim.model.viscosity = nu
        if pressure_factor is not None:
            sim.scene.time.pressure_factor = pressure_factor
        if viscous_factor is not None:
            sim.scene.time.viscous_factor = viscous_factor
        sim.add_step_callback(lambda rec: max_speed.append(rec.max_speed))

    run = V.run_dam_break(spacing, threads=threads, configure=configure, log=lambda *_: None)
    T = np.asarray(run.frame_t) * math.sqrt(2 * V.G / V.DAM_A)
    Z = np.asarray(run.front) / V.DAM_A
    ref = V.load_martin_moyce()
    row = {"a_over_s": aos, "nu": nu, "pressure_factor": pressure_factor, "viscous_factor": viscous_factor,
           "steps": len(run.records),
           "mean_iterations": float(np.mean([r.iterations for r in run.records])),
           "unconverged": int(sum(not r.converged for r in run.records)),
           "max_speed": float(max(max_speed)), "wall_s": run.wall_s, "T": T.tolist(), "Z_over_a": Z.tolist()}
    for series, pts in ref.items():
        e = V.front_errors(T, Z, pts)
        delay, mae_delayed = best_delay(T, Z, pts)
        row[series] = {"mae": float(np.abs(e[:, 2]).mean()), "delay": delay, "mae_delayed": mae_delayed}
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--aos", type=float, nargs="+", default=[15.0, 30.0], help="a / spacing values (default 15 30)")
    p.add_argument("--nu", type=float, nargs="+", default=[V.VISCOSITY], help="kinematic viscosities [m^2/s]")
    p.add_argument("--pressure-factor", type=float, nargs="+", default=[None],
                   help="time.pressure_factor values (default: the library default)")
    p.add_argument("--viscous-factor", type=float, nargs="+", default=[None],
                   help="time.viscous_factor values (default: the library default)")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--json", default="surge_study.json", help="output file (default surge_study.json)")
    a = p.parse_args(argv)
    for name, values in (("--aos", a.aos), ("--nu", a.nu)):
        bad = [v for v in values if not math.isfinite(v) or v < 0 or (name == "--aos" and v < 4)]
        if bad:
            print(f"surge_study: {name}: bad value {bad[0]!r} (a/s >= 4, nu >= 0)", file=sys.stderr)
            return 2
    rows = []
    series = list(V.load_martin_moyce())
    head = (f"{'a/s':>5} {'nu':>8} {'pf':>5} {'vf':>5} | " + " | ".join(f"{s:>9} MAE  delay  MAE@delay" for s in series)
            + f" | {'steps':>6} {'iter':>5} {'unconv':>6} {'vmax':>6} {'wall':>6}")
    print(head)
    print("-" * len(head))
    for aos, nu, pf, vf in itertools.product(a.aos, a.nu, a.pressure_factor, a.viscous_factor):
        r = run_one(aos, nu, pf, vf, a.threads)
        rows.append(r)
        cols = " | ".join(f"{r[s]['mae']:>13.3f} {r[s]['delay']:>6.2f} {r[s]['mae_delayed']:>10.3f}" for s in series)
        pf_s = "dflt" if pf is None else f"{pf:g}"
        vf_s = "dflt" if vf is None else f"{vf:g}"
        print(f"{aos:>5g} {nu:>8.0e} {pf_s:>5} {vf_s:>5} | {cols} | {r['steps']:>6d} {r['mean_iterations']:>5.2f} "
              f"{r['unconverged']:>6d} {r['max_speed']:>6.2f} {r['wall_s']:>5.1f}s", flush=True)
    with open(a.json, "w") as f:
        json.dump({"runs": rows}, f, indent=1)
    print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
