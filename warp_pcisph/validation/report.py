"""The validation report: Markdown table, report files and plots (matplotlib optional)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .cases import DAM_T_END, DAM_TANK_LENGTH, ETA, REFERENCE_SERIES, RHO0, G
from .metrics import Metric


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:  # pragma: no cover - depends on the installation
        return None
    return plt


def write_plots(out_dir: Path, report: dict, ref: dict[str, np.ndarray], dpi: int = 90) -> list[str]:
    """PNG plots of the cases present in ``report``; [] with no matplotlib."""
    plt = _pyplot()
    if plt is None:
        return []
    written = []
    cases = report["cases"]
    if "surge_front" in cases or "surge_front_2d" in cases:
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for series, pts in ref.items():
            ax.plot(pts[:, 0], pts[:, 1], "o" if series == REFERENCE_SERIES else "s", mfc="none",
                    label=f"Martin & Moyce {series}")
        for case, style, kind in (("surge_front", "-", "slab"), ("surge_front_2d", "--", "2D")):
            for label, run in cases.get(case, {"runs": {}})["runs"].items():
                ax.plot(run["T"], run["Z_over_a"], style, label=f"PCISPH {kind} a/s = {run['a_over_s']:g}")
        ax.set_xlabel("T = t sqrt(2g/a)")
        ax.set_ylabel("Z / a")
        ax.set_xlim(0, DAM_T_END)
        ax.set_ylim(0.8, DAM_TANK_LENGTH)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("Dam break surge front (n^2 = 2)")
        fig.tight_layout()
        written.append(_save(fig, out_dir / "validation_surge_front.png", dpi, plt))
    if "hydrostatic" in cases:
        d = cases["hydrostatic"]
        b = d["bins"]
        y = np.array([r["y"] for r in b])
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(7, 4), sharey=True)
        yy = np.linspace(0, d["depth"], 20)
        a1.plot(RHO0 * G * (d["depth"] - yy), yy, "k-", label="rho0 g (H - y)")
        a1.plot([r["p"] for r in b], y, "o", label=f"PCISPH, s = {d['spacing']:g} m")
        a1.set_xlabel("pressure [Pa]")
        a1.set_ylabel("y [m]")
        a1.legend(fontsize=8)
        a1.grid(alpha=0.3)
        a2.axvline(RHO0, color="k")
        a2.plot([r["rho"] for r in b], y, "o")
        a2.set_xlabel("density [kg/m^3]")
        a2.grid(alpha=0.3)
        fig.suptitle("Hydrostatic tank, time-averaged layer means")
        fig.tight_layout()
        written.append(_save(fig, out_dir / "validation_hydrostatic.png", dpi, plt))
    if "incompressibility" in cases:
        d = cases["incompressibility"]
        fig, axes = plt.subplots(3, 1, figsize=(6, 6), sharex=True)
        for label, run in d.items():
            t = np.array(run["t"])
            axes[0].plot(t, np.array(run["max"]) * 100, lw=0.8, label=f"{label} max")
            axes[0].plot(t, np.array(run["mean"]) * 100, lw=0.8, label=f"{label} mean")
            axes[1].plot(t, run["iterations"], lw=0.8, label=label)
            axes[2].plot(t, np.array(run["dt"]) * 1e3, lw=0.8, label=label)
        eta = report.get("eta", ETA)
        axes[0].axhline(eta * 100, color="k", ls="--", label="eta")
        axes[0].set_ylabel("compression [%]")
        axes[0].legend(fontsize=7, ncol=3)
        axes[1].set_ylabel("iterations")
        axes[2].set_ylabel("dt [ms]")
        axes[2].set_xlabel("t [s]")
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.suptitle("PCISPH compression, iterations and time step")
        fig.tight_layout()
        written.append(_save(fig, out_dir / "validation_compression.png", dpi, plt))
    if "conservation" in cases and "kinetic_energy" in cases["conservation"]:
        d = cases["conservation"]["kinetic_energy"]
        fig, ax = plt.subplots(figsize=(5.5, 3.2))
        ax.semilogy(d["t"][1:], d["ke"][1:], "-")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("kinetic energy [J]")
        ax.set_title("Hydrostatic tank: kinetic energy")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        written.append(_save(fig, out_dir / "validation_kinetic_energy.png", dpi, plt))
    if "spheric2" in cases:
        written.append(_spheric2_plot(cases["spheric2"], out_dir / "validation_spheric2.png", dpi, plt))
    return written


def _spheric2_plot(d: dict, path: Path, dpi: int, plt) -> str:
    """Every SPHERIC Test 2 probe against the measurement: H1-H4 [m], P1-P8 [kPa]."""
    t = np.array(d["t"])
    fig, axes = plt.subplots(3, 4, figsize=(13, 7.5), sharex=True)
    names = ["H1", "H2", "H3", "H4", "P1", "P2", "P3", "P4", "P5", "P6", "P7", "P8"]
    for ax, name in zip(axes.ravel(), names):
        scale = 1.0 if name[0] == "H" else 1e-3
        ax.plot(t, np.array(d["exp"][name]) * scale, "k-", lw=1.0, label="Kleefsman et al. 2005 (5 ms mean)")
        ax.plot(t, np.array(d["sim"][name]) * scale, "-", color="C3", lw=1.0, label=f"PCISPH s = {d['spacing']:g} m")
        ax.set_title(f"{name}: MAE {d['mae'][name] * (1e2 if name[0] == 'H' else 1e-3):.2f} "
                     f"{'cm' if name[0] == 'H' else 'kPa'}", fontsize=9)
        ax.set_ylabel("height [m]" if name[0] == "H" else "pressure [kPa]", fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"SPHERIC Test 2 (dam break against a box), frames every 5 ms, nu = {d['viscosity']:g} m^2/s")
    fig.tight_layout()
    return _save(fig, path, dpi, plt)


def _save(fig, path: Path, dpi: int, plt) -> str:
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return str(path)


def _fmt(v: float) -> str:
    if v is None or not math.isfinite(v):
        return str(v)
    if v == 0 or 1e-3 <= abs(v) < 1e4:
        return f"{v:.4g}"
    return f"{v:.3e}"


def metrics_table(metrics: list[Metric]) -> str:
    """Markdown table of the metrics: value, tolerance and status (``pass``; ``gap``: a documented miss
    against an experiment, with its documented figure; ``FAIL``: a regression), then one line per gap or
    regression saying why and where it is documented."""
    from .gaps import DOC, status

    lines = ["| case | metric | value | tolerance | status |", "|---|---|---|---|---|"]
    notes = []
    for m in metrics:
        tol = "reported" if m.tol == float("inf") else f"{m.op} {_fmt(m.tol)}"
        note = f" ({m.note})" if m.note else ""
        state, gap = status(m)
        shown = {"pass": "pass", "gap": f"gap (documented {_fmt(gap.documented) if gap else ''})",
                 "FAIL": "**FAIL** (regression)"}[state]
        lines.append(f"| {m.case} | {m.name}{note} | {_fmt(m.value)} | {tol} | {shown} |")
        if state == "gap":
            notes.append(f"- gap: {m.case} / {m.name}: {_fmt(m.value)}, documented {_fmt(gap.documented)} "
                         f"(a regression beyond {_fmt(gap.limit(m.op))}): {gap.reason}. See {DOC}")
        elif state == "FAIL":
            why = (f"worse than the documented {_fmt(gap.documented)} by more than {gap.margin:.0%}" if gap
                   else "misses its tolerance and no gap is documented for it")
            notes.append(f"- FAIL: {m.case} / {m.name}: {_fmt(m.value)} {why}. See {DOC}")
    return "\n".join(lines + ([""] + notes if notes else []))




def write_report(out: Path, report: dict, metrics: list[Metric]) -> None:
    """``report.json`` and ``report.md`` in ``out``."""
    import json

    from .cases import DAM_LEVELS, VISCOSITY

    spacing = report["spacing"]
    table = metrics_table(metrics)
    note = "" if report["plots"] else "\n(matplotlib is not installed: no plots were written)\n"
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float))
    md = [f"# warp-pcisph validation ({'quick' if report['quick'] else 'full'}, {report.get('method', 'pcisph')})", "",
          f"Spacing M = {spacing:g} m (dam break at {', '.join(f'{spacing * k:g}' for _, k in DAM_LEVELS)} m), "
          f"eta {ETA:g}, viscosity {VISCOSITY:g} m^2/s, wall time {report['wall_s']:.1f} s.", "",
          table, "", note]
    for case, title in (("surge_front", "quasi-2D slab"), ("surge_front_2d", "true 2D")):
        if case in report["cases"]:
            md += _surge_section(report["cases"][case], title)
    if "surge_front" in report["cases"] and "surge_front_2d" in report["cases"]:
        md += _side_by_side(report["cases"]["surge_front"], report["cases"]["surge_front_2d"])
    if "spheric2" in report["cases"]:
        md += _spheric2_section(report["cases"]["spheric2"])
    md += [f"![{p}]({p})" for p in report["plots"]]
    (out / "report.md").write_text("\n".join(md) + "\n")


def _side_by_side(slab: dict, flat: dict) -> list[str]:
    """The slab and the true 2D ladder in one table: a/s and MAE against the pass/fail series per level."""
    md = ["## Surge front: quasi-2D slab and true 2D side by side", "",
          "| level | slab a/s | slab MAE | 2D a/s | 2D MAE |", "|---|---|---|---|---|"]
    for label in ("coarse", "medium", "fine"):
        a, b = slab["runs"].get(label), flat["runs"].get(label)
        cells = [f"{r['a_over_s']:g} | {r['errors'][REFERENCE_SERIES]['mae']:.3f}" if r else "- | -" for r in (a, b)]
        md.append(f"| {label} | {cells[0]} | {cells[1]} |")
    for name, d in (("slab", slab), ("2D", flat)):
        conv = d.get("convergence")
        if conv:
            md.append(f"\nObserved order of convergence of the {name} front: {conv['observed_order']:.2f}.")
    return md + [""]


def _surge_section(d: dict, title: str = "quasi-2D slab") -> list[str]:
    md = [f"## Surge front errors, {title} (Z/a, simulated - reference)", ""]
    for label, run in d["runs"].items():
        for series, e in run["errors"].items():
            pts = ", ".join(f"T={t:.2f}: {err:+.3f}" for t, err in zip(e["T"], e["error"]))
            md.append(f"- {label} (a/s = {run['a_over_s']:g}) vs {series}: MAE {e['mae']:.3f}, "
                      f"mean {e['mean_signed']:+.3f}; {pts}")
    md.append("")
    conv = d.get("convergence")
    if conv:
        md += [f"Self-convergence of the simulated front: mean |dZ/a| coarse -> medium "
               f"{conv['change_coarse_medium']:.4f}, medium -> fine {conv['change_medium_fine']:.4f} (ratio "
               f"{conv['ratio']:.2f}, observed order {conv['observed_order']:.2f}); estimated remaining discretisation "
               f"error of the fine front {conv['fine_error_estimate']:.4f} in Z/a.", ""]
    return md


def _spheric2_section(d: dict) -> list[str]:
    mae = d["mae"]
    heights = ", ".join(f"{k} {mae[k] * 100:.2f} cm" for k in ("H1", "H2", "H3", "H4"))
    pressures = ", ".join(f"{k} {mae[k] / 1e3:.2f} kPa" for k in mae if k.startswith("P"))
    return ["## SPHERIC Test 2 (Kleefsman et al. 2005)", "",
            f"Spacing {d['spacing']:g} m ({d['fluid_particles']} water particles), {d['duration']:g} s, "
            f"{d['steps']} steps, nu = {d['viscosity']:g} m^2/s, largest particle speed {d['max_speed']:.2f} m/s, "
            f"{'quick' if d['quick'] else 'full'} tolerances {d['tolerances']}.", "",
            f"Mean absolute error over the run: {heights}; {pressures}.", ""]
