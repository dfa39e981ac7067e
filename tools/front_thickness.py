"""Surge fronts by water depth: is the 2D front's lead over Martin & Moyce the thin film at its tip?

The validation's front (:func:`warp_pcisph.validation.cases.surge_front`) is the leading
particle near the floor with a few neighbours, a definition in units of the spacing, so a
finer run could count a thinner film. This study runs the true 2D validation dam break
(a = 0.1 m, n² = 2) at each ``--aos`` and reads every frame's front both ways: the
validation's, and for each ``--thickness`` d (in units of a) the right edge of the last
column, 2 s wide, whose water depth (particle area per width) is at least d. It prints the
mean |error| of Z/a against the a = 1.125 in series and the front's slope dZ/dT over
T = 2.5-4.5 (experiment 1.36, Ritter 2.0); ``--json`` keeps the errors.

    python tools/front_thickness.py --aos 25 50 100 --thickness 0.01 0.02 0.04

docs/validation.md ("2D", what the lead is made of) quotes these runs.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from warp_pcisph.validation import cases as C
from warp_pcisph.validation.metrics import front_errors
from warp_pcisph.validation.reference import load_martin_moyce


def depth_front(x: np.ndarray, spacing: float, depth: float) -> float:
    """Right edge [m] of the last column (width 2 s) holding at least ``depth`` [m] of water (2D: area / width)."""
    w = 2.0 * spacing
    col = np.floor(x[:, 0] / w).astype(int)
    d = np.bincount(col) * spacing * spacing / w
    wet = np.nonzero(d >= depth)[0]
    return float((wet.max() + 1) * w) if wet.size else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--aos", type=float, nargs="+", default=[25.0, 50.0, 100.0])
    ap.add_argument("--thickness", type=float, nargs="+", default=[0.01, 0.02, 0.04],
                    help="depth thresholds in units of a")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    ref = load_martin_moyce()[C.REFERENCE_SERIES]
    out = {}
    for aos in a.aos:
        s = C.DAM_A / aos
        sim = C.dam_break_scene(s, dim=2).build(threads=a.threads)
        rows = []
        sim.add_frame_callback(lambda f: rows.append([f.time, C.surge_front(f.positions, s)]
                                                     + [depth_front(f.positions.astype(np.float64), s, d * C.DAM_A)
                                                        for d in a.thickness]))
        sim.run()
        r = np.array(rows)
        T = r[:, 0] * math.sqrt(2.0 * C.G / C.DAM_A)
        late = (T > 2.5) & (T < 4.5)
        cells = []
        out[aos] = {}
        for k, label in enumerate(["default"] + [f"d={d:g}a" for d in a.thickness]):
            Z = r[:, k + 1] / C.DAM_A
            e = front_errors(T, Z, ref)[:, 2]
            slope = float(np.polyfit(T[late], Z[late], 1)[0])
            out[aos][label] = {"mae": float(np.abs(e).mean()), "signed_errors": e.tolist(), "slope": slope}
            cells.append(f"{label}: MAE {np.abs(e).mean():.3f}, slope {slope:.2f}")
        print(f"a/s {aos:5.0f} | " + " | ".join(cells), flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
