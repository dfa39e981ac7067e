"""The SPHERIC Test 2 column as a true 2D dam break: when does the surge reach H1 and H2, and what does P1 read?

Kleefsman et al. (2005) measured the water height on vertical lines; the data's surge
reaches 2 cm at H1 (x = 1.456 m, 0.536 m in front of the column) at 0.218 s and at H2
(0.960 m) at 0.368 s. In 3D the built-in ``spheric2`` scene arrives later, by a lag that
shrinks with the spacing. This study runs the column (1.228 m wide, 0.55 m high, against the
wall at x = 3.22 m, no box) in 2D at each ``--spacing`` with the library's defaults and
prints, per spacing, when the leading edge on the floor passes H1 and when the water on
the H1 and H2 lines first stands 2 cm high (the top of the particles within one spacing of
the line, plus s/2), read every 5 ms.

With ``--box`` the box stands on the floor (its 2D section, 0.161 m square) and the sensor
P1 (on its face, 0.021 m up) is read every 5 ms over 0.6 s with the 3D validation's own
sensor in 2D (:func:`~warp_pcisph.validation.spheric2.sensor_pressure` and
:func:`~warp_pcisph.validation.spheric2.wet_fraction` with ``dim=2``). It prints P1's peak,
its arrival above 1 kPa and its total variation over the measured one (0-0.6 s, the data
at the same 5 ms instants).

    python tools/spheric2_front2d.py --spacing 0.02 0.01 0.005
    python tools/spheric2_front2d.py --box --spacing 0.02 0.01 0.005 0.0025

docs/validation.md ("SPHERIC Test 2", where the surge's lag comes from) quotes these runs.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import warp_pcisph as wps
from warp_pcisph.validation import spheric2 as S
from warp_pcisph.validation.reference import load_kleefsman
from warp_pcisph.validation.spheric2_metrics import total_variation

H1, H2 = 1.456, 0.960
BOX = ((0.6635, 0.0), (0.8245, 0.161))
P1_POINT = (0.8245, 0.021, 0.0)
"""The sensor P1 on the box's face towards the water [m]."""
MEASURED = {"H1": 0.218, "H2": 0.368}
"""First time the measured height exceeds 2 cm [s] (warp_pcisph/data/kleefsman_2005.csv)."""


def sensor_p1(x: np.ndarray, p: np.ndarray, spacing: float, wet: float) -> float:
    """P1 [Pa] from one frame's particles (positions [m], their own pressures [Pa]): the 3D
    validation's sensor (:func:`warp_pcisph.validation.spheric2.sensor_pressure`) in 2D."""
    return S.sensor_pressure(x, p, P1_POINT, (1.0, 0.0, 0.0), spacing, 1000.0, (0.0, -9.81, 0.0), wet, dim=2)


def run(spacing: float, threads: int | None, box: bool = False) -> dict:
    sc = wps.Scene(name="spheric2_column_2d", dim=2, spacing=spacing, duration=0.6 if box else 0.45, fps=200.0)
    sc.set_tank((0.0, 0.0), (3.22, 1.0))
    sc.add_fluid_block((1.992, 0.0), (3.22, 0.55))
    if box:
        sc.add_obstacle_box(*BOX)
    sim = sc.build(threads=threads)
    # the fully wetted fraction: the disc in front of the face, inside the tank, outside the box
    wet = S.wet_fraction(P1_POINT, (1.0, 0.0, 0.0), spacing, tank=((0.0, 0.0, -1.0), (3.22, 1.0, 1.0)),
                         solids=(((*BOX[0], -1.0), (*BOX[1], 1.0)),), dim=2)
    rows = []

    def frame(f):
        x = f.positions
        edge = x[x[:, 1] < 3 * spacing, 0].min() - 0.5 * spacing
        heights = []
        for xp in (H1, H2):
            near = np.abs(x[:, 0] - xp) < spacing
            heights.append(x[near, 1].max() + 0.5 * spacing if near.any() else 0.0)
        p1 = sensor_p1(x.astype(np.float64), f.particle_pressure.astype(np.float64), spacing, wet) if box else 0.0
        rows.append((f.time, edge, *heights, p1))

    sim.add_frame_callback(frame)
    sim.run()
    r = np.array(rows)

    def first(mask):
        k = np.nonzero(mask)[0]
        return float(r[k[0], 0]) if k.size else float("nan")

    out = {"edge_H1": first(r[:, 1] <= H1), "H1": first(r[:, 2] > 0.02), "H2": first(r[:, 3] > 0.02)}
    if box:
        k = int(np.argmax(r[:, 4]))
        out.update(p1_peak=float(r[k, 4]), p1_peak_t=float(r[k, 0]), p1_arrival=first(r[:, 4] > 1000.0),
                   p1_tv=total_variation(r[:, 4]), p1=r[:, 4].tolist(), t=r[:, 0].tolist())
    return out


def measured_p1_tv() -> tuple[float, float]:
    """(P1 peak [Pa], total variation [Pa]) of the data over 0-0.6 s at the 5 ms frame instants."""
    ref = load_kleefsman()
    t, p = np.asarray(ref["t"]), np.asarray(ref["P1"])
    at = (t <= 0.6 + 1e-9) & (np.abs(np.round(t / 0.005) * 0.005 - t) < 1e-4)
    return float(p[t <= 0.6].max()), total_variation(p[at])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, nargs="+", default=[0.02, 0.01, 0.005])
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--box", action="store_true", help="with the box, and read P1 (0.6 s)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    print(f"measured: H1 > 2 cm at {MEASURED['H1']} s, H2 at {MEASURED['H2']} s")
    peak, tv = measured_p1_tv()
    if a.box:
        print(f"measured P1: peak {peak / 1e3:.1f} kPa at 0.415 s, above 1 kPa at 0.394 s, "
              f"total variation (0-0.6 s, 5 ms) {tv / 1e3:.1f} kPa")
    runs = {}
    for s in a.spacing:
        t = runs[s] = run(s, a.threads, a.box)
        line = (f"2D s = {s:g} m: leading edge at H1 {t['edge_H1']:.3f} s, H1 > 2 cm {t['H1']:.3f} s "
                f"({(t['H1'] - MEASURED['H1']) * 1e3:+.0f} ms), H2 > 2 cm {t['H2']:.3f} s "
                f"({(t['H2'] - MEASURED['H2']) * 1e3:+.0f} ms)")
        if a.box:
            line += (f"; P1 peak {t['p1_peak'] / 1e3:.1f} kPa at {t['p1_peak_t']:.3f} s, "
                     f"above 1 kPa at {t['p1_arrival']:.3f} s, "
                     f"total variation {t['p1_tv'] / tv:.1f}x the measured")
        print(line, flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(runs, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
