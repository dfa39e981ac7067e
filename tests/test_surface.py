"""Tests of the free-surface reconstruction (warp_pcisph.surface) on particles at rest."""

from __future__ import annotations

import numpy as np
import pytest

from warp_pcisph.surface import SurfaceMesh, SurfaceReconstructor, boundary_edge_count, mesh_volume

S = 0.02  # particle spacing [m]


def lattice_sphere(radius_in_spacings: float, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Lattice points of spacing S inside a sphere (a drop of water at rest)."""
    m = int(np.ceil(radius_in_spacings)) + 1
    g = np.arange(-m, m + 1) * S
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x = x[np.linalg.norm(x, axis=1) <= radius_in_spacings * S]
    return (x + np.asarray(center)).astype(np.float32)


def lattice_block(nx: int, ny: int, nz: int, lo=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The filling of a tank corner [lo, lo + (nx, ny, nz) S] at rest, as the scenes sample it."""
    axes = [(np.arange(k) + 0.5) * S + o for k, o in zip((nx, ny, nz), lo)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)


def nearest_distance(points: np.ndarray, particles: np.ndarray) -> np.ndarray:
    out = np.empty(len(points))
    for a in range(0, len(points), 2048):
        d = np.linalg.norm(points[a : a + 2048, None, :] - particles[None, :, :], axis=2)
        out[a : a + 2048] = d.min(axis=1)
    return out


def check_surface(mesh: SurfaceMesh, particles: np.ndarray, volume_tol: float = 0.05) -> float:
    """The properties every reconstruction must have; returns the relative volume error."""
    n = len(particles)
    assert mesh.triangle_count > 0
    assert mesh.face_vertex_indices.dtype == np.int32 and mesh.face_vertex_indices.shape[1] == 3
    assert mesh.points.dtype == np.float32 and mesh.points.shape == (mesh.vertex_count, 3)
    assert mesh.face_vertex_indices.min() >= 0 and mesh.face_vertex_indices.max() < mesh.vertex_count
    # closed: every edge shared by exactly two triangles
    assert boundary_edge_count(mesh.face_vertex_indices) == 0
    assert mesh.is_closed()
    # encloses the fluid volume N s^3 (positive: outward winding)
    err = mesh.volume() / (n * S**3) - 1.0
    assert abs(err) < volume_tol, f"volume error {err:+.3%}"
    # every vertex within one spacing of a particle
    dist = nearest_distance(mesh.points, particles)
    assert dist.max() < S, f"a vertex lies {dist.max() / S:.2f} spacings from the nearest particle"
    # unit normals
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-5)
    return err


def test_sphere_of_water_at_rest(device):
    x = lattice_sphere(8.0, center=(0.3, 0.4, 0.5))
    mesh = SurfaceReconstructor(S).reconstruct(x)
    err = check_surface(mesh, x)
    assert abs(err) < 0.03
    # normals point away from the centre
    radial = mesh.points - np.array([0.3, 0.4, 0.5], dtype=np.float32)
    cos = np.einsum("ij,ij->i", radial, mesh.normals) / np.linalg.norm(radial, axis=1)
    assert cos.min() > 0.8
    # the surface is round: radius spread small after smoothing
    r = np.linalg.norm(radial, axis=1)
    assert r.std() / r.mean() < 0.02


def test_block_of_water_at_rest(device):
    x = lattice_block(14, 10, 12, lo=(0.0031, -0.0007, 0.0113))  # off the grid lattice
    mesh = SurfaceReconstructor(S).reconstruct(x)
    err = check_surface(mesh, x)
    assert abs(err) < 0.03


@pytest.mark.parametrize("cell,smoothing", [(0.25, 10), (0.5, 0), (1.0, 5)])
def test_parameters_keep_the_guarantees(device, cell, smoothing):
    x = lattice_sphere(6.0)
    rec = SurfaceReconstructor(S, cell=cell, smoothing=smoothing)
    mesh = rec.reconstruct(x)
    check_surface(mesh, x, volume_tol=0.05)
    assert rec.last_stats["triangles"] == mesh.triangle_count


def test_finer_cells_give_more_triangles(device):
    x = lattice_sphere(6.0)
    coarse = SurfaceReconstructor(S, cell=0.5).reconstruct(x).triangle_count
    fine = SurfaceReconstructor(S, cell=0.25).reconstruct(x).triangle_count
    assert 3.0 < fine / coarse < 5.0


def test_isolated_drops_and_thin_sheets_keep_a_surface(device):
    rec = SurfaceReconstructor(S)
    one = rec.reconstruct(np.array([[0.1, 0.2, 0.3]], dtype=np.float32))
    assert one.triangle_count > 0 and one.is_closed()
    assert 0.1 * S**3 < one.volume() < 2.0 * S**3
    sheet = lattice_block(20, 2, 20)  # two particle layers
    mesh = rec.reconstruct(sheet)
    check_surface(mesh, sheet, volume_tol=0.05)


def test_two_drops_make_two_closed_shells(device):
    a = lattice_sphere(5.0, center=(0.0, 0.0, 0.0))
    b = lattice_sphere(5.0, center=(0.5, 0.0, 0.0))
    x = np.concatenate([a, b])
    mesh = SurfaceReconstructor(S).reconstruct(x)
    check_surface(mesh, x)
    left = mesh.points[:, 0] < 0.25
    faces_left = left[mesh.face_vertex_indices].all(axis=1)
    assert np.all(left[mesh.face_vertex_indices].any(axis=1) == faces_left)  # no triangle between the drops
    v_left = mesh_volume(mesh.points, mesh.face_vertex_indices[faces_left])
    assert v_left == pytest.approx(mesh.volume() / 2, rel=1e-3)


def test_speed_is_interpolated_from_the_particles(device):
    x = lattice_sphere(7.0)
    rec = SurfaceReconstructor(S)
    v = np.tile(np.array([[0.3, -0.4, 1.2]], dtype=np.float32), (len(x), 1))
    mesh = rec.reconstruct(x, v)
    np.testing.assert_allclose(mesh.speed, 1.3, rtol=1e-4)
    # a linear speed field |v| = 1 + 5 x: vertices get about the field at their place
    v = np.zeros_like(x)
    v[:, 1] = 1.0 + 5.0 * x[:, 0]
    mesh = rec.reconstruct(x, v)
    expected = 1.0 + 5.0 * mesh.points[:, 0]
    assert np.abs(mesh.speed - expected).max() < 5.0 * S  # the gradient times one spacing
    assert SurfaceReconstructor(S).reconstruct(x).speed.max() == 0.0  # no velocities: zeros


def test_reuse_is_deterministic_and_threads_agree(device):
    big = lattice_sphere(8.0)
    small = lattice_sphere(4.0, center=(1.0, 1.0, 1.0))
    rec = SurfaceReconstructor(S)
    first = rec.reconstruct(big)
    rec.reconstruct(small)
    again = rec.reconstruct(big)
    np.testing.assert_array_equal(first.points, again.points)
    np.testing.assert_array_equal(first.face_vertex_indices, again.face_vertex_indices)
    # the slab scheduling of the splat: a long block so that there are enough slabs
    slab = lattice_block(60, 8, 8)
    one = SurfaceReconstructor(S, cell=0.5).reconstruct(slab)
    rec2 = SurfaceReconstructor(S, cell=0.5, threads=2)
    assert len(rec2._splat_phases(np.repeat(np.arange(12), 10), 8 * rec2.cell)) == 2
    two = rec2.reconstruct(slab)
    rec2.close()
    assert two.triangle_count == one.triangle_count
    assert two.volume() == pytest.approx(one.volume(), rel=1e-5)


def test_no_particles_and_bad_input(device):
    rec = SurfaceReconstructor(S)
    empty = rec.reconstruct(np.zeros((0, 3), dtype=np.float32))
    assert empty.triangle_count == 0 and empty.vertex_count == 0 and empty.volume() == 0.0
    with pytest.raises(ValueError, match="finite"):
        rec.reconstruct(np.array([[0.0, np.nan, 0.0]], dtype=np.float32))
    with pytest.raises(ValueError, match="velocities"):
        rec.reconstruct(np.zeros((3, 3), dtype=np.float32), np.zeros((2, 3), dtype=np.float32))
    for kw in ({"cell": 0.0}, {"iso": 1.5}, {"iso": -1}, {"smoothing": -1}, {"smoothing": 1.5}, {"threads": 0},
               {"smoothing_lambda": 1.0}, {"support": float("nan")}):
        with pytest.raises(ValueError):
            SurfaceReconstructor(S, **kw)
    with pytest.raises(ValueError):
        SurfaceReconstructor(0.0)
