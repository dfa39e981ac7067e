#!/usr/bin/env python
"""Benchmark the USD exporter against Warp's ``warp.render.UsdRenderer``.

For each particle count, two writers get the same synthetic frames (particles moving
with a fixed velocity inside a 1 m tank, noisy density/pressure so crate cannot compress
them away):

* ``ours``: :class:`warp_pcisph.export.usd.UsdExporter` (PointInstancer, per-frame clip
  layers, root rewritten atomically after every frame: positions, velocities, ids,
  protoIndices, extent, density, pressure, speed, displayColor).
* ``warp``: ``warp.render.UsdRenderer.render_points`` (PointInstancer in one stage held
  in memory until ``save()``: positions and per-instance scales).

Each writer runs in its own subprocess so peak RSS (``ru_maxrss``) growth is its own.
ms/frame includes the writer's final save/close, amortised over the frames.

    python tools/bench_usd.py                      # 27k and 250k particles, 5 frames
    python tools/bench_usd.py --particles 27000 --frames 20 --json bench.json
    python tools/bench_usd.py --quick              # tiny sizes, for tests
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import shutil
import subprocess
import sys
import tempfile
import time

REPO = pathlib.Path(__file__).resolve().parents[1]
FPS = 30.0
RADIUS = 0.005


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _frames(n: int, count: int):
    import numpy as np

    rng = np.random.default_rng(1234)
    p0 = rng.uniform(0.1, 0.9, size=(n, 3)).astype(np.float32)
    v = rng.normal(0.0, 0.5, size=(n, 3)).astype(np.float32)
    ids = np.arange(n, dtype=np.int32)
    for k in range(count):
        t = k / FPS
        yield (
            k,
            t,
            p0 + v * np.float32(t),
            v,
            (1000.0 + rng.normal(0, 5, n)).astype(np.float32),
            rng.uniform(0, 2000, n).astype(np.float32),
            ids,
        )


def _warm_up(folder: str) -> None:
    """Import pxr and load its plugins (schema registry, file formats) before measuring."""
    import numpy as np
    from pxr import Sdf, Usd, UsdGeom, UsdLux, Vt  # noqa: F401

    stage = Usd.Stage.CreateInMemory()
    inst = UsdGeom.PointInstancer.Define(stage, "/W/P")
    UsdGeom.Sphere.Define(stage, "/W/P/S")
    UsdGeom.Mesh.Define(stage, "/W/M")
    UsdLux.DomeLight.Define(stage, "/W/L")
    inst.CreatePositionsAttr().Set(Vt.Vec3fArray.FromNumpy(np.zeros((4, 3), np.float32)), 0.0)
    for ext in (".usda", ".usdc", ".usd"):
        tmp = os.path.join(folder, f".warm{os.getpid()}{ext}")
        stage.GetRootLayer().Export(tmp)
        os.remove(tmp)
    list(_frames(16, 1))


def _worker(kind: str, n: int, frames: int, folder: str) -> dict:
    import numpy as np

    sys.path.insert(0, str(REPO))
    out = pathlib.Path(folder) / f"{kind}_{n}.usd"
    if kind == "ours":
        from warp_pcisph.export.usd import UsdExporter
        from warp_pcisph.util.frame import Box, Frame, SceneGeometry

        geom = SceneGeometry("bench", Box((0, 0, 0), (1, 1, 1)), (), RADIUS, np.zeros((0, 3), np.float32), FPS)
    else:
        import warp

        warp.config.quiet = True
        import warp.render

    _warm_up(folder)
    rss0, peak0 = _rss_mib(), _peak_mib()
    t0 = time.perf_counter()
    write_s = 0.0
    if kind == "ours":
        ex = UsdExporter(out, geom)
        for k, t, p, v, d, pr, ids in _frames(n, frames):
            fr = Frame(k, t, p, v, d, pr, ids)
            t1 = time.perf_counter()
            ex.write_frame(fr)
            write_s += time.perf_counter() - t1
        t1 = time.perf_counter()
        ex.close()
        write_s += time.perf_counter() - t1
        files = [out, *sorted((out.parent / (out.name + ".frames")).iterdir())]
    else:
        r = warp.render.UsdRenderer(str(out), up_axis="Y", fps=int(FPS))
        for k, t, p, v, d, pr, ids in _frames(n, frames):
            t1 = time.perf_counter()
            r.begin_frame(t)
            r.render_points("fluid", p, RADIUS)
            r.end_frame()
            write_s += time.perf_counter() - t1
        t1 = time.perf_counter()
        r.save()
        write_s += time.perf_counter() - t1
        del r
        files = [out]
    total_s = time.perf_counter() - t0
    size = sum(f.stat().st_size for f in files if f.is_file())
    return {
        "writer": kind,
        "particles": n,
        "frames": frames,
        "ms_per_frame": 1e3 * write_s / frames,
        "wall_ms_per_frame": 1e3 * total_s / frames,
        "bytes": size,
        "bytes_per_particle_frame": size / (n * frames),
        "rss_before_mib": rss0,
        "peak_growth_mib": _peak_mib() - peak0 if _peak_mib() > peak0 else _peak_mib() - rss0,
        "peak_rss_mib": _peak_mib(),
    }


def run(particles: list[int], frames: int, folder: str | None = None, writers=("ours", "warp")) -> list[dict]:
    tmp = tempfile.mkdtemp(prefix="bench_usd_") if folder is None else folder
    os.makedirs(tmp, exist_ok=True)
    results = []
    try:
        for n in particles:
            for kind in writers:
                cmd = [sys.executable, __file__, "--worker", kind, "--n", str(n), "--frames", str(frames), "--dir", tmp]
                proc = subprocess.run(cmd, capture_output=True, text=True, cwd=str(REPO))
                if proc.returncode != 0:
                    raise RuntimeError(f"{kind} worker failed (n={n}):\n{proc.stderr[-2000:]}")
                results.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    finally:
        if folder is None:
            shutil.rmtree(tmp, ignore_errors=True)
    by = {(r["particles"], r["writer"]): r for r in results}
    for n in particles:
        ours, warp_ = by.get((n, "ours")), by.get((n, "warp"))
        if ours and warp_:
            ours["warp_over_ours_ms"] = warp_["ms_per_frame"] / max(ours["ms_per_frame"], 1e-9)
    return results


def table(results: list[dict]) -> str:
    head = (f"{'particles':>10} {'writer':>6} {'frames':>6} {'ms/frame':>9} {'B/(p*f)':>8} {'peak +MiB':>9} "
            f"{'warp/ours':>9}")
    lines = [head, "-" * len(head)]
    for r in results:
        ratio = f"{r['warp_over_ours_ms']:.2f}" if "warp_over_ours_ms" in r else ""
        lines.append(
            f"{r['particles']:>10} {r['writer']:>6} {r['frames']:>6} {r['ms_per_frame']:>9.1f} "
            f"{r['bytes_per_particle_frame']:>8.1f} {r['peak_growth_mib']:>9.1f} {ratio:>9}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--particles", type=int, nargs="+", default=[27000, 250000])
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="tiny sizes (500 and 2000 particles, 3 frames)")
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ap.add_argument("--dir", help="keep the written files in this folder")
    ap.add_argument("--writers", nargs="+", default=["ours", "warp"], choices=["ours", "warp"])
    ap.add_argument("--worker", choices=["ours", "warp"], help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(_worker(a.worker, a.n, a.frames, a.dir)))
        return 0
    if a.quick:
        a.particles, a.frames = [500, 2000], 3
    if a.frames < 1 or any(n < 1 for n in a.particles):
        ap.error("--frames and --particles must be >= 1")
    results = run(a.particles, a.frames, a.dir, tuple(a.writers))
    print(table(results))
    if a.json:
        payload = {"fps": FPS, "radius": RADIUS, "python": sys.version.split()[0], "results": results}
        pathlib.Path(a.json).write_text(json.dumps(payload, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
