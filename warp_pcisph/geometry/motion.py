"""Prescribed motion of obstacles: what a scene gives, its checks, and its evaluation (numpy, no Warp).

A motion is a function of time ``motion(t) -> (translation, rotation)``: the translation T [m]
(3 numbers; 2 in a 2D scene) and a unit quaternion q = (x, y, z, w) [1] (in 2D a rotation
about z: x = y = 0). A point X0 of the obstacle *as placed* is at

    X(t) = c + R(q) (X0 - c) + T

at time t [s], with c the centre of the obstacle's bounding box as placed (:func:`body_center`)
and R(q) the rotation matrix of q. ``motion(0)`` must be the identity ((0, 0, 0), (0, 0, 0, 1)):
place the obstacle where it starts. A motion is any Python callable; the dataclasses here
(:class:`Oscillation`, :class:`Sweep`, :class:`Rocking`, :class:`UsdMotion`) are callables
too, and the only ones a checkpoint can store (a checkpoint refuses a scene with any other).

``Scene.motions`` maps an obstacle's field name (``"obstacles[0]"``, ``"obstacle_meshes[1]"``)
to its motion; the scene's ``add_obstacle_box`` / ``add_obstacle_mesh`` take ``motion=``.
For an obstacle mesh read from USD, ``motion="usd"`` follows the prim's animated transform
(:func:`read_usd_motion`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..util import inputs

IDENTITY = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
UNIT_TOLERANCE = 1e-6
"""A rotation quaternion's norm must be within this of 1 [1] (it is then normalised)."""
SAMPLES_PER_FRAME = 4
"""The build samples a motion this many times per output frame over the scene's duration."""


# -- motions a checkpoint can store --------------------------------------------------------------
@dataclass
class Oscillation:
    """Translation T(t) = amplitude · r(t) sin(2π t / period) [m], no rotation.

    ``ramp`` [s]: r(t) = min(1, t / ramp) (0: r = 1), so that a ramp > 0 starts the obstacle
    without a velocity jump (with ramp = 0 it starts at |amplitude| 2π / period).
    """

    amplitude: tuple = (0.05, 0.0, 0.0)
    period: float = 1.0
    ramp: float = 0.0

    def __call__(self, t: float):
        r = 1.0 if self.ramp <= 0 else min(1.0, t / self.ramp)
        s = r * math.sin(2.0 * math.pi * t / self.period)
        return tuple(float(a) * s for a in self.amplitude), IDENTITY[1]


@dataclass
class Sweep:
    """Constant velocity [m/s] from ``start`` to ``stop`` [s] (``None``: to the end), at rest before and after."""

    velocity: tuple = (0.1, 0.0, 0.0)
    start: float = 0.0
    stop: float | None = None

    def __call__(self, t: float):
        end = math.inf if self.stop is None else self.stop
        span = max(0.0, min(t, end) - self.start)
        return tuple(float(v) * span for v in self.velocity), IDENTITY[1]


@dataclass
class Rocking:
    """Rotation about ``axis`` (through the obstacle's centre) by θ(t) = amplitude_deg · sin(2π t / period) [degrees] (a
    flap)."""

    axis: tuple = (0.0, 0.0, 1.0)
    amplitude_deg: float = 10.0
    period: float = 1.0

    def __call__(self, t: float):
        a = np.asarray(self.axis, dtype=np.float64)
        a = a / np.linalg.norm(a)
        half = 0.5 * math.radians(self.amplitude_deg) * math.sin(2.0 * math.pi * t / self.period)
        return IDENTITY[0], (*(a * math.sin(half)).tolist(), math.cos(half))


@dataclass
class UsdMotion:
    """A USD prim's animated transform, sampled at its time samples (made by :func:`read_usd_motion`).

    ``times`` [s] (time code / timeCodesPerSecond), ``translations`` [m] and ``rotations``
    (quaternions x, y, z, w) of the pose in this module's convention at each sample. Between
    samples the translation is interpolated linearly and the rotation by slerp (USD interpolates
    each xformOp linearly: the same for a translation or a rotation about one axis); before the
    first and after the last sample the pose is held, as USD holds values.
    """

    source: str = ""
    times: tuple = (0.0,)
    translations: tuple = ((0.0, 0.0, 0.0),)
    rotations: tuple = ((0.0, 0.0, 0.0, 1.0),)

    def __call__(self, t: float):
        times = self.times
        if t <= times[0]:
            return self.translations[0], self.rotations[0]
        if t >= times[-1]:
            return self.translations[-1], self.rotations[-1]
        k = int(np.searchsorted(times, t, side="right")) - 1
        f = (t - times[k]) / (times[k + 1] - times[k])
        a, b = np.asarray(self.translations[k]), np.asarray(self.translations[k + 1])
        return tuple(((1 - f) * a + f * b).tolist()), tuple(slerp(self.rotations[k], self.rotations[k + 1], f).tolist())


# -- quaternions ---------------------------------------------------------------------------------
def quat_matrix(q) -> np.ndarray:
    """The rotation matrix (3, 3) of a unit quaternion (x, y, z, w); exactly the identity for (0, 0, 0, 1)."""
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def matrix_quat(m: np.ndarray) -> np.ndarray:
    """A unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i], q[j], q[k] = 0.25 * s, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def slerp(a, b, f: float) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions a (f = 0) and b (f = 1), the short way."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d = float(a @ b)
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        q = a + f * (b - a)
    else:
        th = math.acos(min(1.0, d))
        q = (math.sin((1 - f) * th) * a + math.sin(f * th) * b) / math.sin(th)
    return q / np.linalg.norm(q)


# -- evaluation and checks -----------------------------------------------------------------------
def pose(field: str, motion, t: float, dim: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """``motion(t)`` checked: (translation (3,) [m], unit quaternion (4,)) as float64 arrays.

    Raises :class:`InputError` naming ``field`` (e.g. ``obstacles[0].motion``) when the callable
    fails or returns something else than a finite 3-vector (2D: 2 numbers, or 3 with z = 0) and a
    unit quaternion (2D: about z).
    """
    where = f"{field}({t:g})"
    try:
        out = motion(float(t))
    except Exception as exc:  # the user's callable
        raise InputError(f"{where}: raised {type(exc).__name__}: {exc}") from None
    try:
        tr, q = out
        tr = np.asarray(tr, dtype=np.float64)
        q = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{where}: expected (translation, rotation_quat), got {out!r}") from None
    if dim == 2 and tr.shape == (2,):
        tr = np.append(tr, 0.0)
    if tr.shape != (3,):
        raise InputError(f"{where}: the translation must be {'2 or ' if dim == 2 else ''}3 numbers [m], "
                         f"got shape {tr.shape}: {tr.tolist()!r}")
    if q.shape != (4,):
        raise InputError(f"{where}: the rotation must be a quaternion of 4 numbers (x, y, z, w), "
                         f"got shape {q.shape}: {q.tolist()!r}")
    if not np.isfinite(tr).all():
        raise InputError(f"{where}: the translation is not finite: {tr.tolist()!r}")
    if not np.isfinite(q).all():
        raise InputError(f"{where}: the rotation quaternion is not finite: {q.tolist()!r}")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise InputError(f"{where}: the rotation quaternion must be a unit quaternion (x, y, z, w), "
                         f"got norm {norm:.9g}: {q.tolist()!r}")
    if dim == 2 and (tr[2] != 0.0 or q[0] != 0.0 or q[1] != 0.0):
        raise InputError(f"{where}: a 2D obstacle moves in the z = 0 plane and turns about z "
                         f"(translation z and quaternion x, y = 0), got {tr.tolist()!r}, {q.tolist()!r}")
    return tr, q / norm


def motion_arg(field: str, motion, dim: int):
    """A scene's ``motion=`` argument: ``None``, or a callable that gives the identity at t = 0."""
    if motion is None:
        return None
    if isinstance(motion, str) or not callable(motion):
        raise InputError(f"{field}: expected a callable motion(t) -> (translation, rotation_quat), got {motion!r}")
    tr, q = pose(field, motion, 0.0, dim)
    if np.abs(tr).max() > 1e-12 or abs(abs(q[3]) - 1.0) > 1e-12:
        raise InputError(f"{field}(0): must be the identity ((0, 0, 0), (0, 0, 0, 1)): place the obstacle where it "
                         f"starts; got {tr.tolist()!r}, {q.tolist()!r}")
    return motion


def attach(motions: dict, field: str, motion) -> None:
    """``motions[field] = motion`` unless ``motion`` is ``None`` (a static obstacle)."""
    if motion is not None:
        motions[field] = motion


def body_center(points) -> np.ndarray:
    """The centre c [m] a body turns about: the middle of the bounding box of ``points`` as placed."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return 0.5 * (p.min(axis=0) + p.max(axis=0))


def transform(points: np.ndarray, center: np.ndarray, tr: np.ndarray, q: np.ndarray) -> np.ndarray:
    """X = c + R(q) (X0 - c) + T for rest points X0 (n, 3) [m], float64."""
    return (np.asarray(points, dtype=np.float64) - center) @ quat_matrix(q).T + (center + tr)


def sample_times(duration: float, fps: float) -> np.ndarray:
    """The times [s] the build checks a motion at: :data:`SAMPLES_PER_FRAME` per frame over [0, duration]."""
    n = max(2, int(math.ceil(duration * fps)) * SAMPLES_PER_FRAME + 1)
    return np.linspace(0.0, float(duration), min(n, 100_000))


def check_path(field: str, motion, points, lo, hi, duration: float, fps: float, dim: int) -> None:
    """Refuse a motion that takes the body (its corner ``points`` [m]) out of the box [lo, hi] at a sampled time."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    c = body_center(pts)
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    eps = 1e-6 * max(1.0, float(np.abs(np.concatenate([lo, hi])).max()))
    for t in sample_times(duration, fps):
        x = transform(pts, c, *pose(field, motion, float(t), dim))
        a, b = x.min(axis=0), x.max(axis=0)
        if (a[:dim] < lo[:dim] - eps).any() or (b[:dim] > hi[:dim] + eps).any():
            raise InputError(f"{field}: at t = {t:.4g} s the obstacle reaches [({', '.join(f'{v:.4g}' for v in a)}), "
                             f"({', '.join(f'{v:.4g}' for v in b)})], outside the tank "
                             f"[({', '.join(f'{v:g}' for v in lo)}), ({', '.join(f'{v:g}' for v in hi)})]")


def box_corners(lo, hi) -> np.ndarray:
    """The 8 corners of the box [lo, hi] [m], shape (8, 3)."""
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)],
                    dtype=np.float64)


def check_scene_motions(scene) -> None:
    """``Scene.validate``'s motion part: each key names an existing obstacle, each motion starts at the
    identity and keeps the obstacle inside the tank (or the container's box) at every sampled time."""
    motions = scene.motions
    if not isinstance(motions, dict):
        raise InputError(f"motions: expected a dict of obstacle field names to motions "
                         f"(use motion= of add_obstacle_box / add_obstacle_mesh), got {motions!r}")
    c = scene.container_mesh
    lo, hi = (c.lo, c.hi) if c is not None else (scene.tank.lo, scene.tank.hi)
    for key, motion in motions.items():
        body = obstacle_of(scene, key)
        field = f"{key}.motion"
        motion_arg(field, motion, scene.dim)
        pts = box_corners(body.lo, body.hi) if key.startswith("obstacles[") else body.points
        check_path(field, motion, pts, lo, hi, scene.duration, scene.fps, scene.dim)


def obstacle_of(scene, key: str):
    """The obstacle box or mesh a ``Scene.motions`` key names."""
    for prefix, items in (("obstacles", scene.obstacles), ("obstacle_meshes", scene.obstacle_meshes)):
        for k in range(len(items)):
            if key == f"{prefix}[{k}]":
                return items[k]
    raise InputError(f"motions: {key!r} names no obstacle "
                     f"(expected 'obstacles[k]' or 'obstacle_meshes[k]' of an existing obstacle)")


# -- USD ---------------------------------------------------------------------------------------------
def read_usd_motion(field: str, source: str, translate, rotate_deg, scale) -> UsdMotion:
    """The animated transform of the USD prim ``source`` (``file.usd:/Prim`` or the file's first mesh) as a
    :class:`UsdMotion`.

    The prim's local-to-world transform (its own and its ancestors' xformOps) is read at every
    time sample of any of them, relative to the earliest (where the mesh is placed, as
    :func:`~warp_pcisph.geometry.meshes.read_usd` reads it), scaled by ``metersPerUnit``, and carried through
    the mesh's placement (``scale``, ``rotate_deg``, ``translate``). Time codes map to seconds by the
    stage's ``timeCodesPerSecond``. Refused: a prim without time samples, a transform that scales or
    shears over time, a non-uniform ``scale`` with a rotating prim.
    """
    from pxr import Usd, UsdGeom  # noqa: PLC0415

    from .meshes import find_usd_mesh, rotation_matrix, split_source

    path, prim_path = split_source(str(source))
    stage = Usd.Stage.Open(path)
    prim = find_usd_mesh(stage, prim_path, path, field)
    chain, p = [], prim
    while p and p.IsValid() and not p.IsPseudoRoot():
        if p.IsA(UsdGeom.Xformable):
            chain.append(UsdGeom.Xformable(p))
        p = p.GetParent()
    times = sorted({float(tc) for x in chain for tc in x.GetTimeSamples()})
    if len(times) < 2:
        raise InputError(f"{field}: motion 'usd', but prim {str(prim.GetPath())!r} in '{path}' has no animated "
                         f"transform (time-sampled xformOps)")
    tcps = float(stage.GetTimeCodesPerSecond())
    meters = float(UsdGeom.GetStageMetersPerUnit(stage))
    xf = UsdGeom.Xformable(prim)
    m0 = np.asarray(xf.ComputeLocalToWorldTransform(Usd.TimeCode(times[0])), dtype=np.float64)
    sv = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    rp = rotation_matrix(rotate_deg)
    tp = np.asarray(translate, dtype=np.float64)
    pts = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(Usd.TimeCode.EarliestTime()),
                     dtype=np.float64).reshape(-1, 3)
    world0 = (np.c_[pts, np.ones(len(pts))] @ m0)[:, :3] * meters
    c = body_center((world0 * sv) @ rp.T + tp)
    trs, rots = [], []
    for tc in times:
        rel = np.linalg.inv(m0) @ np.asarray(xf.ComputeLocalToWorldTransform(Usd.TimeCode(tc)), dtype=np.float64)
        a, b = rel[:3, :3].T, rel[3, :3] * meters  # USD matrices act on row vectors
        if np.abs(a @ a.T - np.eye(3)).max() > 1e-5 or np.linalg.det(a) < 0:
            raise InputError(f"{field}: prim {str(prim.GetPath())!r} scales or shears at time code {tc:g}; "
                             f"only rigid motion is supported")
        if np.abs(a - np.eye(3)).max() > 1e-9 and np.ptp(sv) > 0:
            raise InputError(f"{field}.scale: a rotating USD prim needs a uniform scale, got {tuple(sv.tolist())}")
        r = rp @ a @ rp.T  # the rotation in the placed frame
        t = r @ (c - tp) + tp - c + rp @ (sv * b)
        trs.append(tuple(t.tolist()))
        rots.append(tuple(matrix_quat(r).tolist()))
    return UsdMotion(str(source), tuple(tc / tcps for tc in times), tuple(trs), tuple(rots))


def usd_motion_arg(field: str, motion, source, translate, rotate_deg, scale):
    """``add_obstacle_mesh``'s ``motion``: ``"usd"`` reads the source prim's animation; else as :func:`motion_arg`."""
    if isinstance(motion, str):
        text = str(source) if not isinstance(source, (tuple, list)) else ""
        if motion != "usd":
            raise InputError(f"{field}: expected a callable or 'usd', got {motion!r}")
        if not text.lower().split(":")[0].endswith((".usd", ".usda", ".usdc")):
            raise InputError(f"{field}: motion 'usd' needs a USD source (file.usd or file.usd:/Prim), got {source!r}")
        motion = read_usd_motion(field, text, translate, rotate_deg,
                                 inputs.vec3(f"{field}.scale", np.broadcast_to(np.asarray(scale, dtype=float), (3,))))
    return motion_arg(field, motion, 3)
