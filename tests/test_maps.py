"""Density maps of mesh solids (boundary/maps.py) against a brute-force quadrature and the exact flat wall.

The reference integrates over the kernel's support ball from x along N quasi-uniform directions
(a randomly rotated Fibonacci sphere): every ray's exact intervals inside the solid (the test
solids are convex polyhedra, or differences and complements of them, so the intervals come
from slab clipping), with the radial integrals of W r², W' r² and W' r³ tabulated on 200,001
radii. Its own error, at a point on a flat face (its worst case): 1.5e-4 in Λ at 20,000
directions. Errors are maxima over random points in the band |Φ| < h + 2 cell, relative to
max Λ = 1 and max |∇Λ| = 1.4/h (a flat wall at d = 0), with h = 2 s = 0.04 m.

Measured max errors, Λ / ∇Λ (map_lambda, the Hermite interpolation), by node spacing:

=============  ===================  ===================  ===================
case           cell = h/4 = s/2     cell = h/6 = s/3     cell = h/8 = s/4
=============  ===================  ===================  ===================
box            8.6e-4 / 0.76 %      2.2e-4 / 0.27 %      6.1e-5 / 0.10 %
cylinder       1.6e-3 / 1.08 %      3.5e-4 / 0.31 %      2.8e-4 / 0.12 %
wedge          1.1e-3 / 0.96 %      2.3e-4 / 0.32 %      1.7e-4 / 0.13 %
rotated wedge  1.1e-3 / 1.28 %      2.8e-4 / 0.37 %      2.2e-4 / 0.13 %
container      8.1e-4 / 0.76 %      2.2e-4 / 0.27 %      9.4e-5 / 0.10 %
glass          1.5e-3 / 1.13 %      2.6e-4 / 0.34 %      8.6e-5 / 0.17 %
=============  ===================  ===================  ===================

So Λ meets 0.5 % from s/2 on, ∇Λ from s/3 on: the tests run at s/3. Q (trilinear), of max |Q| = 1/2:
3.2e-2 (s/2), 1.4e-2 (s/3), 8.4e-3 (s/4). Plain trilinear interpolation (map_lambda_linear) at s/3: Λ 1.5 %,
∇Λ 3.4-5.0 %; at s/2: 3-7 % and 8-10 %. The stored nodes alone (the quadrature) are within 3.3e-6 (Λ),
1.7e-5 (∇Λ, of max) and 1.2e-5 (Q) of the reference: the interpolation is the whole error. (At the glass's
worst nodes the 6e-5 left at 40,000 directions fell to 1e-6 with the reference at 640,000.)
"""

import math
from pathlib import Path

import numpy as np
import pytest

from warp_pcisph.boundary import maps
from warp_pcisph.geometry.meshes import edge_counts, place, read_obj, rotation_matrix
from warp_pcisph.geometry.shapes import box_mesh, cylinder_mesh, drinking_glass_mesh
from warp_pcisph.sph.kernels import cubic_w_np

H = 0.04
CELL = H / 6.0
GMAX = 1.4 / H
"""max |∇Λ| [1/m]: a flat wall at distance 0, 2π ∫_0^h W r dr."""
TOL = 0.005
DOWN = (0.0, -1.0, 0.0)
INF = np.inf
TRAPEZOID = getattr(np, "trapezoid", None) or np.trapz  # numpy 1 (the blender extra pins numpy<2) has only trapz


# -- the reference --------------------------------------------------------------------------------
def fib_dirs(n, rng):
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = math.pi * (1.0 + 5.0**0.5) * k
    r = np.sqrt(1.0 - z * z)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1) @ q.T


def radial_tables(h, n=200001):
    r = np.linspace(0.0, h, n)
    q = r / h
    w = cubic_w_np(r, h)
    dw = np.where(q <= 0.5, 48.0 / (math.pi * h**4) * (3.0 * q * q - 2.0 * q), -48.0 / (math.pi * h**4) * (1 - q) ** 2)

    def cum(f):
        return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(r))])

    return r, cum(w * r * r), cum(dw * r * r), cum(dw * r**3)


def convex_planes(points, tris):
    """(n, c) with n·y <= c inside, one per face of a convex outward-wound mesh."""
    a, b, c = (points[tris[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    planes = np.concatenate([n, np.einsum("ij,ij->i", n, a)[:, None]], axis=1)
    return planes[np.unique(np.round(planes, 9), axis=0, return_index=True)[1]]  # one per plane of coplanar faces


def convex_interval(x, d, planes, h):
    """Ray parameters [a, b] (a >= b: empty) of x (P, 3) + t d (D, 3) inside n·y <= c, planes clipping within h only."""
    a = np.zeros((len(x), len(d)))
    b = np.full((len(x), len(d)), INF)
    for row in planes:
        n, c = row[:3], row[3]
        rhs = c - x @ n
        if rhs.min() > h:
            continue  # every point lies deeper than h inside this plane
        nd = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = rhs[:, None] / nd[None, :]
        b = np.where(nd[None, :] > 0, np.minimum(b, t), b)
        a = np.where(nd[None, :] < 0, np.maximum(a, t), a)
        b = np.where((nd[None, :] == 0) & (rhs[:, None] < 0), -INF, b)
    return a, b


def difference(outer, inner):
    """Solid intervals of a convex ``outer`` minus a convex ``inner`` (either a (planes) array)."""
    def pieces(x, d, h):
        a1, b1 = convex_interval(x, d, outer, h)
        if inner is None:
            return [(a1, b1)]
        a2, b2 = convex_interval(x, d, inner, h)
        empty = a2 >= b2
        return [(a1, np.where(empty, b1, np.minimum(b1, a2))), (np.where(empty, INF, np.maximum(a1, b2)), b1)]
    return pieces


def complement(planes):
    def pieces(x, d, h):
        a, b = convex_interval(x, d, planes, h)
        empty = a >= b
        return [(np.zeros_like(a), np.where(empty, INF, a)), (np.where(empty, INF, b), np.full_like(b, INF))]
    return pieces


def reference(x, pieces, h=H, ndir=20000, gdir=None, chunk=10, seed=0, axis=None):
    """(Λ (P,), ∇Λ (P, 3), Q (P, 3)) at the points ``x`` of the solid whose ray intervals ``pieces`` gives.
    Chunks of nearby points (by angle about the vertical line through ``axis`` (x, z), else in lexical order) share
    the planes that clip within h."""
    rng = np.random.default_rng(seed)
    r, tg, tj, tl = radial_tables(h)
    w = 4.0 * math.pi / ndir
    if axis is not None:
        ang = np.arctan2(x[:, 2] - axis[1], x[:, 0] - axis[0])
        order = np.lexsort((x[:, 1], np.round(ang * 12.0)))
    else:
        order = np.lexsort((x[:, 2], np.round(x[:, 1] / h), np.round(x[:, 0] / h)))
    lam, grad, mom = np.zeros(len(x)), np.zeros((len(x), 3)), np.zeros((len(x), 3))
    for k in range(0, len(x), chunk):
        sel = order[k:k + chunk]
        d = fib_dirs(ndir, rng)
        sj, sl = 0.0, 0.0
        for a, b in pieces(x[sel], d, h):
            a = np.clip(a, 0.0, h)
            b = np.maximum(np.clip(b, 0.0, h), a)
            lam[sel] += w * (np.interp(b, r, tg) - np.interp(a, r, tg)).sum(axis=1)
            sj = sj + np.interp(b, r, tj) - np.interp(a, r, tj)
            sl = sl + np.interp(b, r, tl) - np.interp(a, r, tl)
        grad[sel] = -w * sj @ d
        if gdir is not None:
            mom[sel] = -w * (sl * (d @ np.asarray(gdir))[None, :]) @ d
    return lam, grad, mom


def half_space(d):
    """Λ at distance d [m] (>= 0) from a flat wall: 2π ∫_d^h W(r) r (r - d) dr."""
    r = np.linspace(d, H, 20001)
    return 2.0 * math.pi * TRAPEZOID(cubic_w_np(r, H) * r * (r - d), r)


# -- helpers --------------------------------------------------------------------------------------
def band_points(dmap, lo, hi, n, seed=1, margin=0.06):
    rng = np.random.default_rng(seed)
    x = rng.uniform(np.asarray(lo) - margin, np.asarray(hi) + margin, size=(40 * n, 3))
    _, phi, _ = maps.sample(dmap, x)
    return x[np.abs(phi[:, 0]) < H + 2.0 * CELL][:n]


def errors(dmap, x, pieces, rot=None, gdir=None, axis=None):
    """(max |ΔΛ|, max |Δ∇Λ| / GMAX, max |ΔQ|) of the map at ``x`` (rotated by ``rot`` for the query)."""
    lam_ref, grad_ref, mom_ref = reference(x, pieces, gdir=gdir, axis=axis)
    xq = x if rot is None else x @ rot.T
    lam, _, mom = maps.sample(dmap, xq)
    grad = lam[:, 1:] if rot is None else lam[:, 1:] @ rot  # back into the reference frame
    mom = mom if rot is None else mom @ rot
    return (float(np.abs(lam[:, 0] - lam_ref).max()), float(np.linalg.norm(grad - grad_ref, axis=1).max() / GMAX),
            float(np.linalg.norm(mom - mom_ref, axis=1).max()))


BOX = ((0.0, 0.0, 0.0), (0.2, 0.15, 0.1))


@pytest.fixture(scope="module")
def box_map(device):
    pts, tris = box_mesh(*BOX)
    return maps.build_mesh_map(pts, tris, H, CELL, False, device, gravity_dir=DOWN, cache_dir=False)


# -- tests ----------------------------------------------------------------------------------------
def test_flat_face_is_exact(box_map):
    """Along the normal of a face, far from its edges: Λ = Λ_half(d) outside, 1 - Λ_half(-d) inside, ∇Λ normal.
    Measured: at the 2,448 stored nodes over the face's middle 4.3e-7 in Λ and 1.5e-6 (of max) in ∇Λ, i.e. float32
    round-off (the quadrature is exact here); on a line across the face after interpolation 1.3e-4."""
    d = np.linspace(-0.045, 0.045, 37)
    x = np.stack([np.full_like(d, 0.1), np.full_like(d, 0.075), 0.1 + d], axis=1)
    lam, phi, _ = maps.sample(box_map, x)
    exact = np.array([half_space(v) if v >= 0 else 1.0 - half_space(-v) for v in d])
    assert np.abs(lam[:, 0] - exact).max() < 2e-4
    assert np.abs(lam[:, 1:3]).max() < 1e-3 * GMAX
    assert np.abs(phi[:, 0] - d).max() < 1e-5 and np.allclose(phi[:, 3], 1.0, atol=1e-4)


def test_box_against_reference(box_map):
    """Box 0.2 x 0.15 x 0.1 m, 300 points: Λ 2.2e-4, ∇Λ 0.27 %."""
    x = band_points(box_map, *BOX, 300)
    el, eg, _ = errors(box_map, x, difference(convex_planes(*box_mesh(*BOX)), None))
    assert el < TOL and eg < TOL, (el, eg)


def test_stored_nodes_match_the_reference(box_map):
    """The quadrature alone, at 200 stored nodes: Λ 3.3e-6, ∇Λ 1.7e-5 of max, Q 1.2e-5 (40,000 directions);
    Q interpolated trilinearly: 1.3e-2 (of max |Q| = 1/2) at random points."""
    a = box_map.arrays
    rng = np.random.default_rng(3)
    idx = rng.choice(box_map.nodes, 3000, replace=False)
    idx = idx[np.abs(a["phi"][idx, 0]) < H][:200]
    ijk = a["blocks"][idx // 729] * 8 + np.stack([idx % 9, (idx // 9) % 9, (idx % 729) // 81], axis=1)
    x = a["origin"] + CELL * ijk
    lam, grad, mom = reference(x, difference(convex_planes(*box_mesh(*BOX)), None), gdir=DOWN, ndir=40000)
    assert np.abs(a["lam"][idx, 0] - lam).max() < 5e-5
    assert np.linalg.norm(a["lam"][idx, 1:] - grad, axis=1).max() < 2e-4 * GMAX
    assert np.linalg.norm(a["mom"][idx] - mom, axis=1).max() < 2e-4


CYL = ((0.1, 0.0, 0.1), 0.06, 0.12)


def test_cylinder_against_reference(device):
    """cylinder_mesh r = 0.06 m, 0.12 m high, 48 sides (fan caps), 250 points: Λ 3.5e-4, ∇Λ 0.31 %."""
    pts, tris = cylinder_mesh(*CYL)
    dmap = maps.build_mesh_map(pts, tris, H, CELL, False, device, cache_dir=False)
    x = band_points(dmap, pts.min(axis=0), pts.max(axis=0), 250)
    el, eg, _ = errors(dmap, x, difference(convex_planes(pts, tris), None), axis=(0.1, 0.1))
    assert el < TOL and eg < TOL, (el, eg)


def wedge():
    pts, tris = read_obj(Path(maps.__file__).parents[1] / "data" / "wedge.obj")
    return place("wedge", (pts, tris))


def test_wedge_and_its_moment_against_reference(device):
    """data/wedge.obj (a 34° ramp edge, 0.3 x 0.2 x 0.3 m), 250 points: Λ 2.3e-4, ∇Λ 0.32 %, Q 1.4e-2."""
    m = wedge()
    dmap = maps.build_mesh_map(m.points, m.triangles, H, CELL, False, device, gravity_dir=DOWN, cache_dir=False)
    x = band_points(dmap, m.lo, m.hi, 250)
    el, eg, eq = errors(dmap, x, difference(convex_planes(m.points, m.triangles), None), gdir=DOWN)
    assert el < TOL and eg < TOL and eq < 0.02, (el, eg, eq)


def test_rotated_wedge_gives_rotated_values(device):
    """The wedge built rotated by (30°, 50°, -20°) and queried at rotated points: the same Λ and rotated ∇Λ, against
    the unrotated reference: Λ 2.8e-4, ∇Λ 0.37 %."""
    m = wedge()
    rot = rotation_matrix((30.0, 50.0, -20.0))
    dmap = maps.build_mesh_map(m.points @ rot.T, m.triangles, H, CELL, False, device, cache_dir=False)
    flat = maps.build_mesh_map(m.points, m.triangles, H, CELL, False, device, cache_dir=False)
    x = band_points(flat, m.lo, m.hi, 200, seed=5)
    el, eg, _ = errors(dmap, x, difference(convex_planes(m.points, m.triangles), None), rot=rot)
    assert el < TOL and eg < TOL, (el, eg)


def test_container_against_reference(device):
    """A box container (the solid is outside the mesh), 250 points: Λ 2.2e-4, ∇Λ 0.27 %, Q 1.3e-2;
    deep in the wall Λ = 1, ∇Λ = 0, Q = ĝ."""
    pts, tris = box_mesh(*BOX)
    dmap = maps.build_mesh_map(pts, tris, H, CELL, True, device, gravity_dir=DOWN, cache_dir=False)
    x = band_points(dmap, *BOX, 250)
    el, eg, eq = errors(dmap, x, complement(convex_planes(pts, tris)), gdir=DOWN)
    assert el < TOL and eg < TOL and eq < 0.02, (el, eg, eq)
    far = [[0.1, 0.075, 0.05], [0.1, 0.075, 0.5], [5.0, 5.0, 5.0], [-1e10, 0.0, 3e9]]
    lam, phi, mom = maps.sample(dmap, np.array(far))
    assert np.allclose(lam, [[0, 0, 0, 0]] + [[1, 0, 0, 0]] * 3, atol=1e-6)
    assert phi[0, 0] > 0.04 and phi[1, 0] < -0.04 and phi[2, 0] == phi[3, 0] == -maps.FAR
    assert np.allclose(mom[1:], [[0, -1.0, 0]] * 3, atol=1e-6) and np.allclose(mom[0], 0, atol=1e-6)


GLASS = ((0.12, 0.0, 0.12), 0.1, 0.15, 0.01, 0.015)


def test_glass_against_reference(device):
    """drinking_glass_mesh r = 0.1 m, 0.15 m high, 1 cm walls (thinner than h) and a 1.5 cm base, 250 points in
    the band, in the cup and outside: Λ 2.6e-4, ∇Λ 0.34 %."""
    (cx, cy, cz), radius, height, wall, base = GLASS
    pts, tris = drinking_glass_mesh(*GLASS)
    dmap = maps.build_mesh_map(pts, tris, H, CELL, False, device, cache_dir=False)
    x = band_points(dmap, pts.min(axis=0), pts.max(axis=0), 250)
    opts, otris = cylinder_mesh((cx, cy, cz), radius, height)
    ipts, itris = cylinder_mesh((cx, cy + base, cz), radius - wall, height)  # the cavity, past the rim
    el, eg, _ = errors(dmap, x, difference(convex_planes(opts, otris), convex_planes(ipts, itris)), axis=(cx, cz))
    inside = np.hypot(x[:, 0] - cx, x[:, 2] - cz) < radius - wall
    assert inside.sum() > 30 and (~inside).sum() > 30
    assert el < TOL and eg < TOL, (el, eg)


def test_thin_walls_keep_their_sign(device):
    """The glass at cell = h/4 has nodes midway in its 1 cm walls, where a closest-face sign test can pick the far
    face: every stored Λ stays in [0, 1] and every node inside the wall has Φ < 0."""
    (cx, cy, cz), radius, height, wall, base = GLASS
    pts, tris = drinking_glass_mesh(*GLASS)
    dmap = maps.build_mesh_map(pts, tris, H, H / 4, False, device, cache_dir=False)
    a = dmap.arrays
    assert a["lam"][:, 0].min() > -1e-3 and a["lam"][:, 0].max() < 1.0 + 1e-3
    idx = np.arange(dmap.nodes)
    ijk = a["blocks"][idx // 729] * 8 + np.stack([idx % 9, (idx // 9) % 9, (idx % 729) // 81], axis=1)
    x = a["origin"] + (H / 4) * ijk
    r = np.hypot(x[:, 0] - cx, x[:, 2] - cz)
    in_wall = (r > radius - wall + 1e-3) & (r < radius * math.cos(math.pi / 48) - 1e-3) & (x[:, 1] > cy + 0.02)
    in_wall &= x[:, 1] < cy + height - 0.002
    assert in_wall.sum() > 100 and (a["phi"][in_wall, 0] < 0).all()


def test_glass_mesh_is_a_closed_outward_solid():
    pts, tris = drinking_glass_mesh((0.0, 0.0, 0.0), 0.05, 0.1, 0.005, 0.01, segments=32)
    assert edge_counts(tris) == (0, 0)
    a, b, c = (pts[tris[:, k]] for k in range(3))
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0  # > 0: outward-wound
    ring = 0.5 * 32 * math.sin(2 * math.pi / 32)  # area of the unit 32-gon
    assert volume == pytest.approx(ring * (0.05**2 * 0.1 - 0.045**2 * 0.09), rel=1e-9)
    m = place("glass", (pts, tris))
    assert m.closed and m.volume() == pytest.approx(volume, rel=1e-12)
    with pytest.raises(ValueError):
        drinking_glass_mesh((0.0, 0.0, 0.0), 0.05, 0.1, 0.06, 0.01)


def test_cache_hit_gives_identical_arrays(device, tmp_path):
    m = wedge()
    seen = []
    first = maps.build_mesh_map(m.points, m.triangles, H, H / 4, False, device, gravity_dir=DOWN, cache_dir=tmp_path,
                                progress=seen.append)
    again = maps.build_mesh_map(m.points, m.triangles, H, H / 4, False, device, gravity_dir=DOWN, cache_dir=tmp_path)
    assert not first.cached and again.cached and again.build_seconds == first.build_seconds
    assert sorted(first.arrays) == sorted(again.arrays)
    for k, v in first.arrays.items():
        assert np.array_equal(v, again.arrays[k]), k
    assert [p.suffix for p in tmp_path.iterdir()] == [".npz"]  # no temporary file left behind
    other = maps.build_mesh_map(m.points, m.triangles, H, H / 4, False, device, cache_dir=tmp_path)  # no ĝ
    assert not other.cached and other.data.has_mom == 0 and len(list(tmp_path.iterdir())) == 2
    assert all(0.0 < f <= 1.0 for f in seen)
    for path in tmp_path.glob("*.npz"):
        path.write_bytes(path.read_bytes()[:1000])  # a truncated file: rebuilt, not read
    assert not maps.build_mesh_map(m.points, m.triangles, H, H / 4, False, device, cache_dir=tmp_path).cached
    assert first.nbytes == sum(first.arrays[k].nbytes for k in ("table", "lam", "phi", "mom"))
    assert first.band_nodes < first.nodes


def test_progress_is_reported(device, monkeypatch):
    from warp_pcisph.boundary import map_host

    monkeypatch.setattr(map_host, "PROGRESS_AFTER", 0.0)
    monkeypatch.setattr(map_host, "CHUNK_BLOCKS", 4)
    seen = []
    pts, tris = box_mesh(*BOX)
    maps.build_mesh_map(pts, tris, H, H / 2, False, device, cache_dir=False, progress=seen.append)
    assert len(seen) > 2 and seen == sorted(seen) and seen[-1] == 1.0
