"""The cubic spline kernel as the solvers evaluate it (``cubic_w_n``, ``cubic_grad_factor_n`` with the
dimension's ``kernel_norms``): normalisation, gradient, and the Warp/numpy twins agree."""

import numpy as np
import pytest
import warp as wp

from warp_pcisph.solvers.pcisph import prototype_neighbors
from warp_pcisph.sph.kernels import cubic_grad_factor_n, cubic_grad_w_np, cubic_w, cubic_w_n, cubic_w_np, kernel_norms


@wp.kernel
def _eval(d: wp.array(dtype=wp.vec3), h: float, wn: float, gn: float, w: wp.array(dtype=float),
          g: wp.array(dtype=wp.vec3), w3: wp.array(dtype=float)):
    i = wp.tid()
    r = wp.length(d[i])
    w[i] = cubic_w_n(r, h, wn)
    g[i] = d[i] * cubic_grad_factor_n(r, h, gn)
    w3[i] = cubic_w(r, h)


def _warp_eval(d: np.ndarray, h: float):
    """W and ∇W at offsets d (n, dim) with the dimension's norms; in 3D also checks the surface's ``cubic_w``."""
    n, dim = d.shape
    d3 = np.zeros((n, 3), np.float32)
    d3[:, :dim] = d
    w, g, w3 = (wp.zeros(n, dtype=float), wp.zeros(n, dtype=wp.vec3), wp.zeros(n, dtype=float))
    wn, gn = kernel_norms(dim, h)
    wp.launch(_eval, dim=n, inputs=[wp.array(d3, dtype=wp.vec3), h, wn, gn, w, g, w3], device="cpu")
    if dim == 3:
        assert np.allclose(w3.numpy(), w.numpy(), rtol=1e-6, atol=0.0)
    return w.numpy().astype(np.float64), g.numpy().astype(np.float64)[:, :dim]


@pytest.mark.parametrize("dim", [2, 3])
def test_kernel_integrates_to_one(device, dim):
    h = 0.04
    n = 200 if dim == 3 else 1000
    c = (np.arange(n) + 0.5) / n * 2 * h - h  # midpoint rule on [-h, h]^dim
    cell = (2 * h / n) ** dim
    grids = np.meshgrid(*([c] * dim), indexing="ij")
    d = np.stack([g.ravel() for g in grids], axis=1)
    w, _ = _warp_eval(d, h)
    assert abs(w.sum() * cell - 1.0) < 1e-3
    assert abs(cubic_w_np(np.linalg.norm(d, axis=1), h, dim).sum() * cell - 1.0) < 1e-3


@pytest.mark.parametrize("dim", [2, 3])
def test_warp_and_numpy_kernels_agree(device, dim):
    rng = np.random.default_rng(1)
    h = 0.05
    d = rng.uniform(-1.1 * h, 1.1 * h, size=(2000, dim))
    w, g = _warp_eval(d, h)
    w_np = cubic_w_np(np.linalg.norm(d, axis=1), h, dim)
    g_np = cubic_grad_w_np(d, h)
    scale = cubic_w_np(0.0, h, dim)
    assert np.max(np.abs(w - w_np)) < 1e-5 * scale
    assert np.max(np.abs(g - g_np)) < 1e-5 * np.abs(g_np).max()
    assert np.all(w[np.linalg.norm(d, axis=1) >= h] == 0.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_gradient_matches_finite_differences(dim):
    rng = np.random.default_rng(2)
    h = 1.0
    d = rng.uniform(-0.9, 0.9, size=(500, dim))
    d = d[(np.linalg.norm(d, axis=1) < 0.95) & (np.linalg.norm(d, axis=1) > 0.05)]
    eps = 1e-6
    fd = np.zeros_like(d)
    for k in range(dim):
        e = np.zeros(dim)
        e[k] = eps
        fd[:, k] = (cubic_w_np(np.linalg.norm(d + e, axis=1), h, dim)
                    - cubic_w_np(np.linalg.norm(d - e, axis=1), h, dim)) / (2 * eps)
    g = cubic_grad_w_np(d, h)
    assert np.max(np.abs(g - fd)) < 1e-6 * np.abs(fd).max() + 1e-8


def test_full_lattice_sums(device):
    """On the spacing-s lattice with h = 2 s: Σ m W = ρ0 (1 - 2.8e-5) and Σ∇W = 0."""
    s = 0.02
    h = 2 * s
    d = prototype_neighbors(s, h)
    assert d.shape[0] == 26  # 6 + 12 + 8 lattice neighbours strictly inside h
    w, g = _warp_eval(d, h)
    rho_over_rho0 = (w.sum() + cubic_w_np(0.0, h)) * s**3
    # closed form: (1 + 6/4 + 12·2(1 - 1/√2)³ + 8·2(1 - √3/2)³) / π = 0.999972
    exact = (1 + 6 / 4 + 24 * (1 - 2**-0.5) ** 3 + 16 * (1 - 3**0.5 / 2) ** 3) / np.pi
    assert abs(rho_over_rho0 - exact) < 1e-6
    assert abs(exact - 1.0) < 3e-5
    assert np.linalg.norm(g.sum(axis=0)) < 1e-6 * np.abs(g).max()
