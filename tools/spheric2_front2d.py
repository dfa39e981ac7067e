"""The SPHERIC Test 2 column as a true 2D dam break: when does the surge reach H1 and H2?

Kleefsman et al. (2005) measured the water height on vertical lines; the data's surge
reaches 2 cm at H1 (x = 1.456 m, 0.536 m in front of the column) at 0.218 s and at H2
(0.960 m) at 0.368 s. In 3D the built-in ``spheric2`` scene arrives later, by a lag that
shrinks with the spacing. This study runs the column (1.228 m wide, 0.55 m high, against the
wall at x = 3.22 m, no box) in 2D at each ``--spacing`` with the library's defaults and
prints, per spacing, when the leading edge on the floor passes H1 and when the water on
the H1 and H2 lines first stands 2 cm high (the top of the particles within one spacing of
the line, plus s/2), read every 5 ms.

    python tools/spheric2_front2d.py --spacing 0.02 0.01 0.005

docs/validation.md ("SPHERIC Test 2", where the surge's lag comes from) quotes these runs.
"""

from __future__ import annotations

import argparse

import numpy as np

import warp_pcisph as wps

H1, H2 = 1.456, 0.960
MEASURED = {"H1": 0.218, "H2": 0.368}
"""First time the measured height exceeds 2 cm [s] (warp_pcisph/data/kleefsman_2005.csv)."""


def run(spacing: float, threads: int | None) -> dict:
    sc = wps.Scene(name="spheric2_column_2d", dim=2, spacing=spacing, duration=0.45, fps=200.0)
    sc.set_tank((0.0, 0.0), (3.22, 1.0))
    sc.add_fluid_block((1.992, 0.0), (3.22, 0.55))
    sim = sc.build(threads=threads)
    rows = []

    def frame(f):
        x = f.positions
        edge = x[x[:, 1] < 3 * spacing, 0].min() - 0.5 * spacing
        heights = []
        for xp in (H1, H2):
            near = np.abs(x[:, 0] - xp) < spacing
            heights.append(x[near, 1].max() + 0.5 * spacing if near.any() else 0.0)
        rows.append((f.time, edge, *heights))

    sim.add_frame_callback(frame)
    sim.run()
    r = np.array(rows)

    def first(mask):
        k = np.nonzero(mask)[0]
        return float(r[k[0], 0]) if k.size else float("nan")

    return {"edge_H1": first(r[:, 1] <= H1), "H1": first(r[:, 2] > 0.02), "H2": first(r[:, 3] > 0.02)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, nargs="+", default=[0.02, 0.01, 0.005])
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args(argv)
    print(f"measured: H1 > 2 cm at {MEASURED['H1']} s, H2 at {MEASURED['H2']} s")
    for s in a.spacing:
        t = run(s, a.threads)
        print(f"2D s = {s:g} m: leading edge at H1 {t['edge_H1']:.3f} s, H1 > 2 cm {t['H1']:.3f} s "
              f"({(t['H1'] - MEASURED['H1']) * 1e3:+.0f} ms), H2 > 2 cm {t['H2']:.3f} s ({(t['H2'] - MEASURED['H2']) * 1e3:+.0f} ms)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
