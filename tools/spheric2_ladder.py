"""SPHERIC Test 2 in 3D over its first impact, at several spacings: does P1 converge?

Runs the built-in ``spheric2`` scene (Kleefsman et al. 2005, at the library's defaults, as
``warp-pcisph validate spheric2`` does) for ``--duration`` seconds (default 0.6 s, past the
first impact on the box at 0.415 s) at each ``--spacing``, reads the validation's own
probes at 5 ms frames, and prints per spacing: P1's first-impact peak and its time, P1's
arrival above 1 kPa, its total variation over 0-0.6 s against the measured 5 ms series'
(17.5 kPa), the largest frame-to-frame jump, P2's peak, and when the surge first stands
2 cm high at H1 and H2. Each run's probes go to ``--out``/spheric2_<spacing>.json, and
``--load`` re-reads them instead of running (for the table and the plot only).

    python tools/spheric2_ladder.py --spacing 0.05 0.02 0.01 --threads 2 --plot p1_ladder.png

At 0.01 m the scene has 671,000 water particles and 0.6 s takes about 25 minutes on 2 cores.
docs/validation.md ("SPHERIC Test 2", resolution) quotes these runs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from warp_pcisph.validation import spheric2 as S
from warp_pcisph.validation.reference import load_kleefsman
from warp_pcisph.validation.spheric2_metrics import arrival_time, frame_average, impact_peak, total_variation

SMOOTH_T = 0.6
"""P1's total variation is taken over 0 <= t <= 0.6 s here (the runs stop there) [s]."""
WET = 0.02
"""A height probe counts the surge as arrived once it reads this much water [m]."""


def first_above(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time [s] at which ``y`` reaches ``level`` (nan if never)."""
    k = np.nonzero(y >= level)[0]
    return float(t[k[0]]) if len(k) else float("nan")


def metrics(probes: dict, ref: dict) -> dict:
    """The table's row for one run's probes (frame times [s], heights [m], pressures [Pa])."""
    t = np.asarray(probes["t"])
    rt = np.asarray(ref["t"])
    w = t <= SMOOTH_T + 1e-9
    p1 = np.asarray(probes["P1"])
    p1_exp = frame_average(rt, np.asarray(ref["P1"]), t)
    peak, t_peak = impact_peak(t, p1)
    row = {
        "P1_peak_kPa": peak / 1e3, "P1_peak_t": t_peak, "P1_arrival": arrival_time(t, p1),
        "P1_tv_ratio": total_variation(p1[w]) / total_variation(p1_exp[w]),
        "P1_largest_jump_kPa": float(np.abs(np.diff(p1[w])).max()) / 1e3,
        "P2_peak_kPa": impact_peak(t, np.asarray(probes["P2"]))[0] / 1e3,
    }
    for name in ("H1", "H2"):
        row[f"{name}_wet_t"] = first_above(t, np.asarray(probes[name]), WET)
        row[f"{name}_wet_t_measured"] = first_above(rt, np.asarray(ref[name]), WET)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, nargs="+", default=[0.05, 0.02])
    ap.add_argument("--duration", type=float, default=0.6)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", default=".", help="folder for the probes' JSON files")
    ap.add_argument("--load", action="store_true", help="read the probes' JSON files instead of running")
    ap.add_argument("--plot", default=None, help="write P1 of every spacing against the measurement to this PNG")
    args = ap.parse_args()
    ref = load_kleefsman()
    out = Path(args.out)
    runs = {}
    for s in args.spacing:
        path = out / f"spheric2_{s:g}.json"
        if args.load:
            probes = json.loads(path.read_text())
        else:
            run = S.run_spheric2(s, args.duration, threads=args.threads)
            probes = {k: [float(v) for v in vals] for k, vals in run.extra["probes"].items()}
            path.write_text(json.dumps(probes))
        runs[s] = probes
    print("| spacing | P1 peak | at | P1 > 1 kPa at | P1 total variation / measured (0-0.6 s) | largest jump | P2 peak "
          "| H1 2 cm at | H2 2 cm at |")
    print("|---|---|---|---|---|---|---|---|---|")
    for s, probes in runs.items():
        r = metrics(probes, ref)
        print(f"| {s:g} m | {r['P1_peak_kPa']:.1f} kPa | {r['P1_peak_t']:.3f} s | {r['P1_arrival']:.3f} s "
              f"| {r['P1_tv_ratio']:.2f} | {r['P1_largest_jump_kPa']:.1f} kPa | {r['P2_peak_kPa']:.1f} kPa "
              f"| {r['H1_wet_t']:.3f} s | {r['H2_wet_t']:.3f} s |")
    print(f"measured: P1 11.2 kPa at 0.415 s, above 1 kPa at 0.394 s; H1 2 cm at {r['H1_wet_t_measured']:.3f} s, "
          f"H2 at {r['H2_wet_t_measured']:.3f} s")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 4))
        rt = np.asarray(ref["t"])
        keep = rt <= args.duration
        ax.plot(rt[keep], np.asarray(ref["P1"])[keep] / 1e3, color="0.6", lw=0.8, label="Kleefsman et al. 2005 (1 kHz)")
        for s, probes in runs.items():
            ax.plot(probes["t"], np.asarray(probes["P1"]) / 1e3, marker=".", ms=3, lw=1,
                    label=f"s = {s:g} m (5 ms frames)")
        ax.set_xlim(0.3, args.duration)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("P1 [kPa]")
        ax.set_title("SPHERIC Test 2, sensor P1, 3D, library defaults")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
