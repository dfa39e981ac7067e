"""Side-by-side: warp_pcisph.surface vs splashsurf on the same particle frames.

    python tools/surface_compare.py                       # simulate the canonical dam break
                                                          # (0.02 m, 27k particles) to t = 0.3 s
    python tools/surface_compare.py --usd run.usd --frames 3 9 --cells 0.5 0.25 --json cmp.json

Both get the same positions, particle radius s/2, kernel support 2 s (splashsurf:
smoothing length 2 radii), iso level 0.6 of the colour field and the same marching-cubes
cell (ours: ``cell`` spacings; splashsurf: ``cube_size = 2 cell`` radii). splashsurf runs
with 25 smoothing iterations and normals (the settings quoted in issue 14), ours with its
defaults. For each frame and cell it reports the median wall time of ``--repeat`` runs
(in this process, one after the other, so machine load hits both alike), triangles,
enclosed volume against N s^3, closedness (edges not shared by exactly two triangles),
the largest vertex distance to a particle, and the mean angle between neighbouring
faces' normals (lower is smoother). pysplashsurf is optional: without it only ours runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import warp as wp  # noqa: E402

from warp_pcisph.surface import SurfaceReconstructor, boundary_edge_count, mesh_volume


@wp.kernel
def _nearest(grid: wp.uint64, particles: wp.array(dtype=wp.vec3), points: wp.array(dtype=wp.vec3), radius: float,
             out: wp.array(dtype=float)):
    i = wp.tid()
    p = points[i]
    best = radius
    q = wp.hash_grid_query(grid, p, radius)
    j = int(0)
    while wp.hash_grid_query_next(q, j):
        best = wp.min(best, wp.length(p - particles[j]))
    out[i] = best


def max_vertex_distance(points: np.ndarray, particles: np.ndarray, spacing: float) -> float:
    """Largest distance from a vertex to its nearest particle [spacings] (capped at 3)."""
    if len(points) == 0:
        return 0.0
    radius = 3.0 * spacing
    grid = wp.HashGrid(128, 128, 128, device="cpu")
    xp = wp.array(np.ascontiguousarray(particles, dtype=np.float32), dtype=wp.vec3, device="cpu")
    grid.build(xp, radius)
    pts = wp.array(np.ascontiguousarray(points, dtype=np.float32), dtype=wp.vec3, device="cpu")
    out = wp.zeros(len(points), dtype=float, device="cpu")
    wp.launch(_nearest, dim=len(points), inputs=[grid.id, xp, pts, radius, out], device="cpu")
    return float(out.numpy().max() / spacing)


def mean_normal_angle(points: np.ndarray, faces: np.ndarray) -> float:
    """Mean angle [deg] between the normals of triangles sharing an edge (manifold edges only)."""
    p = np.asarray(points, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return 0.0
    n = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    key = e[:, 0] * (int(f.max()) + 1) + e[:, 1]
    face = np.tile(np.arange(len(f)), 3)
    order = np.argsort(key, kind="stable")
    key, face = key[order], face[order]
    pair = np.flatnonzero(key[1:] == key[:-1])
    cos = np.einsum("ij,ij->i", n[face[pair]], n[face[pair + 1]])
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).mean())


def quality(points, faces, particles, spacing) -> dict:
    n = len(particles)
    return {
        "triangles": int(len(faces)),
        "vertices": int(len(points)),
        "volume_error": mesh_volume(points, faces) / (n * spacing**3) - 1.0,
        "open_edges": boundary_edge_count(faces),
        "max_vertex_distance_s": max_vertex_distance(points, particles, spacing),
        "mean_normal_angle_deg": mean_normal_angle(points, faces),
    }


def run_ours(x, v, spacing, cell, repeat, threads) -> dict:
    rec = SurfaceReconstructor(spacing, cell=cell, threads=threads)
    rec.reconstruct(x, v)  # warm-up (compiles once per process)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        mesh = rec.reconstruct(x, v)
        times.append(time.perf_counter() - t)
    rec.close()
    out = {"tool": "warp-pcisph",
           "settings": f"cell {cell} s, iso {rec.iso}, Taubin x{rec.smoothing}, threads {threads}",
           "time_s": statistics.median(times), "times_s": times, "stages_s": rec.last_timings}
    out.update(quality(mesh.points, mesh.face_vertex_indices, x, spacing))
    return out


def run_splashsurf(x, spacing, cell, repeat) -> dict | None:
    try:
        import pysplashsurf  # noqa: PLC0415
    except ImportError:
        return None
    kw = dict(
        particle_radius=spacing / 2, rest_density=1000.0, smoothing_length=2.0, cube_size=2.0 * cell,
        iso_surface_threshold=0.6, mesh_smoothing_iters=25, compute_normals=True,
    )
    xd = np.ascontiguousarray(x, dtype=np.float64)
    pysplashsurf.reconstruction_pipeline(xd, **kw)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        res = pysplashsurf.reconstruction_pipeline(xd, **kw)
        times.append(time.perf_counter() - t)
    mesh = res[0].mesh
    pts, faces = np.asarray(mesh.vertices), np.asarray(mesh.triangles).astype(np.int64)
    out = {"tool": "splashsurf", "settings": f"cube {2 * cell} r, iso 0.6, smoothing 25 + normals, all cores",
           "time_s": statistics.median(times), "times_s": times}
    out.update(quality(pts, faces, x, spacing))
    return out


def dam_break_frame(spacing: float, t_end: float, threads: int):
    import warp_pcisph as wps  # noqa: PLC0415

    scene = wps.load_scene("dam_break")
    scene.spacing = spacing
    sim = scene.build(device="cpu", threads=threads)
    t = time.perf_counter()
    sim.run(duration=t_end)
    wall = time.perf_counter() - t
    frames = round(t_end * scene.fps)
    return [("dam_break t=%.2f" % t_end, sim.positions(), sim.velocities())], wall / max(frames, 1)


def usd_frames(path: str, frames: list[int]):
    from pxr import Usd, UsdGeom  # noqa: PLC0415

    stage = Usd.Stage.Open(path)
    prim = stage.GetPrimAtPath("/World/Fluid")
    pos = "points" if prim.IsA(UsdGeom.Points) else "positions"
    radius = float(stage.GetRootLayer().customLayerData.get("particleRadius"))
    if not frames:
        frames = [int(stage.GetEndTimeCode())]
    out = []
    for k in frames:
        x = np.asarray(prim.GetAttribute(pos).Get(k), dtype=np.float32)
        v = np.asarray(prim.GetAttribute("velocities").Get(k), dtype=np.float32)
        out.append((f"{os.path.basename(path)} frame {k}", x, v))
    return out, 2.0 * radius


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--usd", help="particle cache written by warp-pcisph (default: simulate the dam break)")
    ap.add_argument("--frames", type=int, nargs="*", default=[], help="frame indices of --usd (default: the last)")
    ap.add_argument("--spacing", type=float, default=0.02, help="dam break spacing [m] when simulating")
    ap.add_argument("--time", type=float, default=0.3, help="dam break time [s] when simulating")
    ap.add_argument("--cells", type=float, nargs="+", default=[0.5, 0.25], help="cell sizes [spacings]")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="threads for ours")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    wp.config.quiet = True
    sim_per_frame = None
    if args.usd:
        frames, spacing = usd_frames(args.usd, args.frames)
    else:
        spacing = args.spacing
        frames, sim_per_frame = dam_break_frame(spacing, args.time, args.threads)
    rows = []
    for name, x, v in frames:
        for cell in args.cells:
            for r in (run_ours(x, v, spacing, cell, args.repeat, args.threads),
                      run_splashsurf(x, spacing, cell, args.repeat)):
                if r is not None:
                    r.update(frame=name, particles=int(len(x)), cell=cell)
                    rows.append(r)
    head = (f"{'frame':<22} {'cell':>5} {'tool':<12} {'ms/frame':>9} {'triangles':>10} {'volume err':>10} "
            f"{'open edges':>10} {'max dist':>9} {'angle':>6}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['frame']:<22} {r['cell']:>5} {r['tool']:<12} {r['time_s'] * 1e3:>9.0f} {r['triangles']:>10,} "
            f"{r['volume_error']:>+10.2%} {r['open_edges']:>10} {r['max_vertex_distance_s']:>8.2f}s "
            f"{r['mean_normal_angle_deg']:>5.1f}°"
        )
    if sim_per_frame is not None:
        print(f"simulation: {sim_per_frame * 1e3:.0f} ms per frame ({args.threads} threads) "
              f"at {len(frames[0][1]):,} particles")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"spacing": spacing, "simulation_s_per_frame": sim_per_frame, "rows": rows}, fh, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
