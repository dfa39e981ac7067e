"""Neighbour lists equal brute force (negative coordinates too), and reordering keeps ids."""

import numpy as np

import warp_pcisph as wps


def _scene(lo=(-0.5, -0.3, -0.4), hi=(0.1, 0.2, 0.3), spacing=0.03):
    sc = wps.Scene(name="nbr", spacing=spacing, duration=0.1, fps=10)
    sc.set_tank(lo, hi)
    sc.add_fluid_block(lo, (hi[0], lo[1] + 0.6 * (hi[1] - lo[1]), hi[2]))
    return sc


def _jitter(sim, seed=0):
    rng = np.random.default_rng(seed)
    x = sim.state.x.numpy()
    x = x + rng.uniform(-0.3, 0.3, size=x.shape).astype(np.float32) * sim.model.spacing
    sim.state.x.assign(x)
    sim.state.version += 1
    return x


def _lists(sim):
    nb = sim.solver.neighbors
    nb.update(sim.state)
    n = sim.state.particle_count
    nl = nb.lists
    cf, cb = nl.fluid_count.numpy(), nl.boundary_count.numpy()
    lf = nl.fluid.numpy().reshape(n, nl.fluid_slots)
    lb = nl.boundary.numpy().reshape(n, nl.boundary_slots)
    return [set(lf[i, : cf[i]].tolist()) for i in range(n)], [set(lb[i, : cb[i]].tolist()) for i in range(n)]


def _brute(x, xb, h):
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    db2 = ((x[:, None, :] - xb[None, :, :]) ** 2).sum(-1)
    return [set(np.nonzero(r < h * h)[0].tolist()) for r in d2], [set(np.nonzero(r < h * h)[0].tolist()) for r in db2]


def _assert_equal_lists(got, ref, x, other, h):
    # pairs within float32 rounding of h may go either way; anything else must match exactly
    for i, (g, r) in enumerate(zip(got, ref)):
        for j in g ^ r:
            dist = np.linalg.norm(x[i].astype(np.float64) - other[j])
            assert abs(dist - h) < 1e-6, (i, j, dist, h)


def test_lists_match_brute_force_at_negative_coordinates(device):
    sim = _scene().build(threads=1)
    x = _jitter(sim)
    xb = sim.boundary.positions.astype(np.float64)
    assert x[:, 0].min() < -0.4 and x[:, 1].min() < -0.25  # really in negative space
    lf, lb = _lists(sim)
    rf, rb = _brute(x.astype(np.float64), xb, sim.model.h)
    _assert_equal_lists(lf, rf, x, x.astype(np.float64), sim.model.h)
    _assert_equal_lists(lb, rb, x, xb, sim.model.h)
    counts = np.array([len(s) for s in rf])
    assert counts.mean() > 15  # a real neighbourhood, not a trivial case
    assert sum(len(s) for s in rb) > 1000


def test_reordering_keeps_ids_and_lists(device):
    sim = _scene(spacing=0.04).build(threads=1)
    _jitter(sim, seed=3)
    before = sim.positions()
    ids_before = sim.storage_ids()
    sim.solver.neighbors.reorder(sim.state)
    ids_after = sim.storage_ids()
    assert not np.array_equal(ids_before, ids_after)  # the jitter made the order change
    assert np.array_equal(np.sort(ids_after), np.arange(sim.model.fluid_count))
    np.testing.assert_array_equal(sim.positions(), before)  # same particle, same place
    x = sim.state.x.numpy()
    lf, lb = _lists(sim)
    rf, rb = _brute(x.astype(np.float64), sim.boundary.positions.astype(np.float64), sim.model.h)
    _assert_equal_lists(lf, rf, x, x.astype(np.float64), sim.model.h)


def test_lists_grow_when_a_particle_has_more_neighbours_than_slots(device):
    sim = _scene(spacing=0.04).build(threads=1)
    nb = sim.solver.neighbors
    x = sim.state.x.numpy()
    x[:80] = x[0] + np.random.default_rng(0).uniform(-0.2, 0.2, size=(80, 3)).astype(np.float32) * sim.model.spacing
    sim.state.x.assign(x)
    sim.state.version += 1
    lf, _ = _lists(sim)
    assert nb.grown >= 1 and nb.lists.fluid_slots >= 79
    assert len(lf[0]) >= 79
