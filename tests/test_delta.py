"""PCISPH scaling factor δ against an independent brute-force evaluation."""

import itertools

import numpy as np

from warp_pcisph.solvers.pcisph import pcisph_delta_dt2
from warp_pcisph.sph.kernels import cubic_w_np


def _brute_force_delta_dt2(s, h, mass, rho0):
    # every lattice point of a 7^3 block (no radius filter), gradient by central differences of W
    eps = 1e-7 * h
    grads = []
    for i, j, k in itertools.product(range(-3, 4), repeat=3):
        if (i, j, k) == (0, 0, 0):
            continue
        d = np.array([i, j, k], dtype=np.float64) * s  # x_i - x_j with x_i at the origin
        g = np.zeros(3)
        for a in range(3):
            e = np.zeros(3)
            e[a] = eps
            g[a] = (cubic_w_np(np.linalg.norm(d + e), h) - cubic_w_np(np.linalg.norm(d - e), h)) / (2 * eps)
        grads.append(g)
    grads = np.array(grads)
    sg = grads.sum(axis=0)
    ss = sum(float(g @ g) for g in grads)
    beta = 2.0 * mass**2 / rho0**2  # β / Δt²
    return -1.0 / (beta * (-(sg @ sg) - ss))


def test_delta_matches_brute_force():
    for s in (0.01, 0.02, 0.05):
        h = 2 * s
        rho0 = 1000.0
        mass = rho0 * s**3
        ours = pcisph_delta_dt2(s, h, mass, rho0)
        ref = _brute_force_delta_dt2(s, h, mass, rho0)
        assert ours > 0
        assert abs(ours - ref) / ref < 1e-6


def test_delta_scaling():
    """δΔt² = -1/(β'(...)) scales as s² for h = 2 s (∇W ~ s⁻⁴, m ~ s³): a unit check."""
    a = pcisph_delta_dt2(0.01, 0.02, 1000 * 0.01**3, 1000.0)
    b = pcisph_delta_dt2(0.02, 0.04, 1000 * 0.02**3, 1000.0)
    assert abs(b / a - 4.0) < 1e-9
