"""SPHERIC Benchmark Test 2: a dam break against a box, with the experiment's probes.

K. M. T. Kleefsman, G. Fekken, A. E. P. Veldman, B. Iwanowski, B. Buchner (2005), "A
Volume-of-Fluid based simulation method for wave impact problems", J. Comput. Phys.
206:363-393 (the MARIN experiment; measurements in ``warp_pcisph/data/kleefsman_2005.csv``).

The run is the built-in scene ``spheric2`` (``scenes/spheric2.py``) at the library's
defaults; only the spacing, the duration and the frame rate (one frame every
:data:`FRAME_DT`) are set here. At every frame the probes are read from the frame's
particles, the way the experiment measured:

- a **height probe** is a vertical line (x, z). :func:`water_height` integrates the
  kernel-interpolated fluid fraction along it, from below the floor up to the first gap
  in the water (spray above a gap does not count);
- a **pressure sensor** is a point on a face of the box. :func:`sensor_pressure` takes
  the Shepard (kernel-weighted) average of the fluid pressure in front of the face, each
  particle's pressure carried to the sensor hydrostatically; it is normalised by the
  larger of the sensor's fluid fraction and the fraction it would have fully wetted
  (:func:`wet_fraction`, from the walls around it), so that the missing neighbours behind
  the walls do not lower the reading.

Positions are in the project's frame (README of the data): x from the wall behind the box
(x = 0) to the wall behind the water (x = 3.22 m), y up, z across the tank. Probes are
matched to the data by position, not by name.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from ..sph.kernels import cubic_w_np
from .cases import Configure, RunData, _frame_recorder, timed_run

# -- geometry (metres) ------------------------------------------------------------------------------
TANK = ((0.0, 0.0, 0.0), (3.22, 1.0, 1.0))
"""Inner walls of the tank [m]."""
WATER = ((1.992, 0.0, 0.0), (3.22, 0.55, 1.0))
"""The water column at t = 0 [m]."""
BOX = ((0.6635, 0.0, 0.2985), (0.8245, 0.161, 0.7015))
"""The box on the floor, 0.161 x 0.161 x 0.403 m [m]."""
PROBE_Z = 0.5
"""Every probe and sensor sits on the tank's centre plane z = 0.5 m."""
HEIGHT_PROBES = {"H1": 1.456, "H2": 0.960, "H3": 0.464, "H4": 2.606}
"""x [m] of each vertical height probe, by the data file's column label."""
_FRONT, _TOP = BOX[1][0], BOX[1][1]
PRESSURE_SENSORS = {
    **{f"P{k + 1}": ((_FRONT, 0.021 + 0.04 * k, PROBE_Z), (1.0, 0.0, 0.0)) for k in range(4)},
    **{f"P{k + 5}": ((_FRONT - 0.021 - 0.04 * k, _TOP, PROBE_Z), (0.0, 1.0, 0.0)) for k in range(4)},
}
"""Sensor -> (point on the box face [m], outward normal of that face): P1-P4 on the face
towards the water (x = 0.8245 m, y = 0.021-0.141 m), P5-P8 on the top (y = 0.161 m, from
the front edge back)."""

# -- sampling ---------------------------------------------------------------------------------------
FRAME_DT = 0.005
"""Probes are read once per output frame, every 5 ms [s] (the experiment sampled at 1 ms)."""
FULL_SPACING = 0.02
"""Spacing of the full run [m] (82,350 water particles; the sampled column is 0.54 m high, floor(0.55 / s) layers)."""
QUICK_SPACING = 0.05
"""Spacing of ``--quick`` [m] (5,280 water particles; the box is 3 spacings high)."""
FULL_DURATION = 1.5
"""Simulated time of the full run [s]: the heights are compared over 0-1.5 s."""
QUICK_DURATION = 0.6
"""Simulated time of ``--quick`` [s]: past the first impact on the box (0.415 s)."""
PHI_GAP = 0.05
"""A height probe stops at the first point above the floor whose fluid fraction is below this [1]."""
PHI_WET = 0.5
"""Fluid fraction at a point on a flat wall with water filling the half space in front of it [1]
(the continuum value; the initial lattice gives 0.50 to within 0.1 %)."""


def _kernel_weights(positions: np.ndarray, point, spacing: float, mask=None,
                    dim: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the particles within the support h = 2 s of ``point`` and their W [1/m^dim]."""
    h = 2.0 * spacing
    d = positions - np.asarray(point, dtype=np.float64)
    near = (np.abs(d) < h).all(axis=1)
    if mask is not None:
        near &= mask
    idx = np.nonzero(near)[0]
    r = np.sqrt((d[idx] ** 2).sum(axis=1))
    return idx, cubic_w_np(r, h, dim)


def fluid_fraction_line(positions: np.ndarray, x: float, z: float, ys: np.ndarray, spacing: float) -> np.ndarray:
    """Kernel-interpolated fluid fraction phi(y) = sum_j V_j W(|(x, y, z) - x_j|, h) [1] at the heights ``ys`` [m].

    V_j = s^3 is the rest volume of a particle (the solver holds the density within eta of
    rho0), h = 2 s the kernel support.
    """
    h = 2.0 * spacing
    p = np.asarray(positions, dtype=np.float64)
    lateral2 = (p[:, 0] - x) ** 2 + (p[:, 2] - z) ** 2
    col = p[lateral2 < h * h]
    if col.shape[0] == 0:
        return np.zeros(len(ys))
    dy = np.asarray(ys, dtype=np.float64)[:, None] - col[None, :, 1]
    r = np.sqrt(dy * dy + lateral2[lateral2 < h * h][None, :])
    return spacing**3 * cubic_w_np(r, h).sum(axis=1)


def water_height(positions: np.ndarray, x: float, z: float, spacing: float, floor: float = 0.0) -> float:
    """Height [m] of the water surface above ``floor`` read by a vertical probe at (x, z).

    H = integral of phi(y) dy from one kernel support below the floor up to the first height
    y >= floor where phi < :data:`PHI_GAP`. For a flat layer of depth H on a lattice this
    returns H (each particle contributes s^3 times the integral of W along the line, and
    the lattice sums those to s per layer); water above a gap (spray, a jet that has left
    the surface) is not counted, as a wetted-length probe would not count it. phi is
    sampled every s/4 and integrated with the trapezoidal rule.
    """
    p = np.asarray(positions, dtype=np.float64)
    h = 2.0 * spacing
    near = p[(p[:, 0] - x) ** 2 + (p[:, 2] - z) ** 2 < h * h]
    if near.shape[0] == 0:
        return 0.0
    ys = np.arange(floor - h, near[:, 1].max() + h + spacing / 4, spacing / 4)
    phi = fluid_fraction_line(near, x, z, ys, spacing)
    gap = np.nonzero((ys >= floor) & (phi < PHI_GAP))[0]
    end = gap[0] + 1 if gap.size else len(ys)
    phi, ys = phi[:end], ys[:end]
    return float((0.5 * (phi[1:] + phi[:-1]) * np.diff(ys)).sum())


def wet_fraction(point, normal, spacing: float, tank=TANK, solids=(BOX,), fine: int = 8, dim: int = 3) -> float:
    """Fluid fraction [1] at ``point`` if water filled every place it can reach around it.

    That is the integral of W(|x - x_s|, h = 2 s) over the part of the support that lies
    inside the tank, outside the ``solids`` and in front of the face ((x - x_s) . n >= 0),
    by the midpoint rule on cells of side s / ``fine``. It is 1/2 on a flat wall and less
    where another wall cuts the support (P1, 0.021 m above the floor: 0.48 at s = 0.02 m, 0.37 at 0.05 m).
    ``dim`` = 2: the support is a disc in the plane z = ``point``'s z (boxes keep their z extent).
    """
    h = 2.0 * spacing
    c = spacing / fine
    k = (np.arange(-int(round(h / c)), int(round(h / c))) + 0.5) * c
    gx, gy, gz = np.meshgrid(k, k, k if dim == 3 else np.zeros(1), indexing="ij")
    x = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1) + np.asarray(point, dtype=np.float64)
    keep = (x - np.asarray(point, dtype=np.float64)) @ np.asarray(normal, dtype=np.float64) >= 0.0
    keep &= ((x > np.asarray(tank[0])) & (x < np.asarray(tank[1]))).all(axis=1)
    for lo, hi in solids:
        keep &= ~((x > np.asarray(lo)) & (x < np.asarray(hi))).all(axis=1)
    r = np.sqrt(((x[keep] - np.asarray(point, dtype=np.float64)) ** 2).sum(axis=1))
    return float(c**dim * cubic_w_np(r, h, dim).sum())


def sensor_pressure(positions: np.ndarray, pressure: np.ndarray, point, normal, spacing: float,
                    rest_density: float, gravity, wet: float = PHI_WET, dim: int = 3) -> float:
    """Gauge pressure [Pa] at ``point`` on a solid face with outward ``normal``.

    p_s = sum_j V_j W_sj (p_j + rho0 g . (x_s - x_j)) / max(phi_s, wet), over the fluid
    particles j within the support h = 2 s of the sensor and in front of the face
    ((x_j - x_s) . n >= 0), V_j = s^dim and phi_s = sum_j V_j W_sj the fluid fraction at the
    sensor. Each particle's pressure is carried to the sensor with the hydrostatic
    gradient (the wall-pressure extrapolation of Adami et al. 2012, J. Comput. Phys. 231, for a wall at rest).

    The normalisation is Shepard's, corrected for the walls: at a sensor, fluid can only
    fill the part of the support that the walls leave open, whose fluid fraction is
    ``wet`` (:func:`wet_fraction`; 1/2 on a flat wall, the default). A wetted sensor
    (phi_s >= wet) therefore divides by its own phi_s, a plain Shepard average whose
    missing neighbours behind the walls do not lower the reading; a sensor that is partly
    dry (phi_s < wet) reads proportionally less, like a sensor only partly covered; a dry
    one reads 0.
    """
    p = np.asarray(positions, dtype=np.float64)
    xs = np.asarray(point, dtype=np.float64)
    front = (p - xs) @ np.asarray(normal, dtype=np.float64) >= 0.0
    idx, w = _kernel_weights(p, xs, spacing, front, dim)
    if idx.size == 0:
        return 0.0
    g = np.asarray(gravity, dtype=np.float64)
    carried = np.asarray(pressure, dtype=np.float64)[idx] + rest_density * ((xs - p[idx]) @ g)
    vw = spacing**dim * w
    return float((vw * carried).sum() / max(float(vw.sum()), wet))


def read_probes(frame, spacing: float, rest_density: float, gravity, wet: dict | None = None) -> dict[str, float]:
    """Every height probe [m] and pressure sensor [Pa] of one :class:`~warp_pcisph.util.frame.Frame`.

    ``wet`` maps sensors to their :func:`wet_fraction` (computed here when not given). Sensors
    average the particles' own pressures (``frame.particle_pressure`` where the frame has them),
    not the fitted field, which would smooth twice.
    """
    wet = wet or {name: wet_fraction(point, normal, spacing) for name, (point, normal) in PRESSURE_SENSORS.items()}
    x = frame.positions.astype(np.float64)
    pressure = frame.pressure if frame.particle_pressure is None else frame.particle_pressure
    out = {name: water_height(x, px, PROBE_Z, spacing) for name, px in HEIGHT_PROBES.items()}
    for name, (point, normal) in PRESSURE_SENSORS.items():
        out[name] = sensor_pressure(x, pressure, point, normal, spacing, rest_density, gravity, wet[name])
    return out


def spheric2_scene(spacing: float, duration: float):
    """The built-in scene ``spheric2`` at ``spacing`` [m] for ``duration`` [s], a frame every FRAME_DT.

    Nothing else is changed: material, solver and time step are the library's defaults.
    """
    from ..sim.scripts import load_scene

    sc = load_scene("spheric2")
    sc.spacing = float(spacing)
    sc.duration = float(duration)
    sc.fps = 1.0 / FRAME_DT
    return sc


def run_spheric2(spacing: float, duration: float, device: str = "cpu", threads: int | None = None,
                 configure: Configure | None = None, log=print, method: str = "pcisph") -> RunData:
    """Run SPHERIC Test 2 with ``method``; ``run.extra["probes"]``: {"t": frame times [s], "H1".. [m], "P1".. [Pa]}."""
    sc = spheric2_scene(spacing, duration)
    sc.method = method
    sim = sc.build(device=device, threads=threads)
    sim.check_results = False  # escapes and unconverged steps are measured, not a reason to stop
    if configure is not None:
        configure(sim)
    cfg = sc.solver_config()
    run = RunData("spheric2", spacing, sim.model.fluid_count, sim.model.mass,
                  eta=getattr(cfg, "eta", 0.0), max_iterations=getattr(cfg, "max_iterations", 0))
    probes: dict[str, list] = {"t": [], **{k: [] for k in (*HEIGHT_PROBES, *PRESSURE_SENSORS)}}
    record_frame = _frame_recorder(run, spacing, front=False)
    rho0, g = sim.model.rest_density, sim.model.gravity
    wet = {name: wet_fraction(point, normal, spacing) for name, (point, normal) in PRESSURE_SENSORS.items()}

    def on_frame(f):
        record_frame(f)
        probes["t"].append(float(f.time))
        for k, v in read_probes(f, spacing, rho0, g, wet).items():
            probes[k].append(v)

    sim.add_step_callback(run.records.append)
    sim.add_frame_callback(on_frame)
    summary = timed_run(sim, run)
    run.extra["probes"] = probes
    run.extra["wet_fraction"] = wet
    run.extra["summary"] = asdict(summary)
    run.extra["viscosity"] = sim.model.viscosity
    log(f"  spheric2 s = {spacing:g} m: {summary.line()}")
    return run
