"""Tests of the streaming USD exporter (warp_pcisph.export.usd), on synthetic frames."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from warp_pcisph.errors import InputError
from warp_pcisph.export.info import describe, format_description
from warp_pcisph.export.schema import FLUID_PATH
from warp_pcisph.export.usd import UsdExporter, check_output_path, speed_colors
from warp_pcisph.util.frame import Box, Frame, SceneGeometry

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom, UsdShade, UsdValidation  # noqa: E402  (after the pxr importorskip)

REPO = pathlib.Path(__file__).resolve().parents[1]
FPS = 25.0
RADIUS = 0.01
N = 300


def make_geometry(boundary: int = 64) -> SceneGeometry:
    rng = np.random.default_rng(7)
    return SceneGeometry(
        name="synthetic",
        tank=Box((0.0, 0.0, 0.0), (1.0, 0.8, 0.5)),
        obstacles=(Box((0.4, 0.0, 0.1), (0.6, 0.2, 0.3)), Box((0.7, 0.0, 0.2), (0.8, 0.1, 0.3))),
        particle_radius=RADIUS,
        boundary_positions=rng.uniform(0, 0.5, (boundary, 3)).astype(np.float32),
        fps=FPS,
    )


class Synthetic:
    """Particles moving with constant, known velocities; rows shuffled differently each frame."""

    def __init__(self, n: int = N, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.n = n
        self.p0 = rng.uniform(0.2, 0.6, (n, 3)).astype(np.float32)  # by particle id
        self.v = rng.normal(0.0, 0.3, (n, 3)).astype(np.float32)
        self.seed = seed

    def expected(self, k: int) -> np.ndarray:
        """Positions by particle id at frame k."""
        return self.p0 + self.v * np.float32(k / FPS)

    def frame(self, k: int) -> Frame:
        order = np.random.default_rng(self.seed * 1000 + k).permutation(self.n).astype(np.int32)
        ids = order  # row i holds particle ids[i]
        return Frame(
            index=k,
            time=k / FPS,
            positions=self.expected(k)[ids],
            velocities=self.v[ids],
            density=(1000.0 + ids * 0.5).astype(np.float32),
            pressure=(ids * float(k + 1)).astype(np.float32),
            ids=ids,
        )


def write(path, frames=range(5), syn: Synthetic | None = None, **kw) -> Synthetic:
    syn = syn or Synthetic()
    with UsdExporter(path, make_geometry(), **kw) as ex:
        for k in frames:
            ex.write_frame(syn.frame(k))
        assert ex.frames_written == len(list(frames))
    return syn


def validate(stage_or_layer) -> tuple[list, list]:
    """Run every registered OpenUSD validator; returns (errors, others)."""
    registry = UsdValidation.ValidationRegistry()
    ctx = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    results = [e for e in ctx.Validate(stage_or_layer) if not e.HasNoError()]
    errors = [e for e in results if e.GetType() == UsdValidation.ValidationErrorType.Error]
    return errors, [e for e in results if e not in errors]


# ---------------------------------------------------------------------- round trip
@pytest.mark.parametrize("ext", [".usd", ".usdc", ".usda"])
def test_round_trip(tmp_path, ext):
    path = tmp_path / f"run{ext}"
    frames = list(range(6))
    syn = write(path, frames)

    head = path.read_bytes()[:8]
    assert head.startswith(b"#usda") if ext == ".usda" else head == b"PXR-USDC"
    clip = tmp_path / f"run{ext}.frames" / "frame.000003.usdc"
    assert clip.read_bytes()[:8] == b"PXR-USDC"  # frame layers are crate for every root format

    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == FPS and stage.GetFramesPerSecond() == FPS
    assert stage.GetStartTimeCode() == 0.0 and stage.GetEndTimeCode() == 5.0
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")

    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath(FLUID_PATH))
    assert inst
    assert inst.GetPositionsAttr().GetTimeSamples() == [float(k) for k in frames]
    proto = inst.GetPrototypesRel().GetTargets()
    assert len(proto) == 1
    sphere = UsdGeom.Sphere(stage.GetPrimAtPath(proto[0]))
    assert sphere.GetRadiusAttr().Get() == pytest.approx(RADIUS)

    pv = UsdGeom.PrimvarsAPI(inst)
    for k in frames:
        fr = syn.frame(k)
        pos = np.asarray(inst.GetPositionsAttr().Get(k))
        vel = np.asarray(inst.GetVelocitiesAttr().Get(k))
        ids = np.asarray(inst.GetIdsAttr().Get(k))
        np.testing.assert_array_equal(pos, fr.positions)
        np.testing.assert_array_equal(vel, fr.velocities)
        np.testing.assert_array_equal(ids, fr.ids)
        assert ids.dtype == np.int64 and len(np.unique(ids)) == N
        # stable ids: the row of particle i follows p0[i] + v[i] t whatever the row order
        by_id = np.empty_like(pos)
        by_id[ids] = pos
        np.testing.assert_allclose(by_id, syn.expected(k), atol=1e-6)
        np.testing.assert_array_equal(np.asarray(inst.GetProtoIndicesAttr().Get(k)), np.zeros(N))
        np.testing.assert_array_equal(np.asarray(pv.GetPrimvar("density").Get(k)), fr.density)
        np.testing.assert_array_equal(np.asarray(pv.GetPrimvar("pressure").Get(k)), fr.pressure)
        speed = np.asarray(pv.GetPrimvar("speed").Get(k))
        np.testing.assert_allclose(speed, np.linalg.norm(fr.velocities, axis=1), rtol=1e-6)
        ext_ = np.asarray(inst.GetExtentAttr().Get(k))
        np.testing.assert_allclose(ext_, [pos.min(0) - RADIUS, pos.max(0) + RADIUS], atol=1e-6)


def test_schema_types_and_primvars(tmp_path):
    path = tmp_path / "types.usd"
    syn = write(path, range(3))
    stage = Usd.Stage.Open(str(path))
    prim = stage.GetPrimAtPath(FLUID_PATH)
    T = Sdf.ValueTypeNames
    types = {
        "positions": T.Point3fArray,
        "velocities": T.Vector3fArray,
        "ids": T.Int64Array,
        "protoIndices": T.IntArray,
        "extent": T.Float3Array,
        "primvars:density": T.FloatArray,
        "primvars:pressure": T.FloatArray,
        "primvars:speed": T.FloatArray,
        "primvars:displayColor": T.Color3fArray,
    }
    for name, t in types.items():
        assert prim.GetAttribute(name).GetTypeName() == t, name
    pv = UsdGeom.PrimvarsAPI(prim)
    for name in ("density", "pressure", "speed", "displayColor"):
        p = pv.GetPrimvar(name)
        assert p.GetInterpolation() == UsdGeom.Tokens.vertex  # per instance for a PointInstancer
        assert len(p.Get(2)) == N
    for name, units in (("density", "kg/m^3"), ("pressure", "Pa"), ("speed", "m/s")):
        assert pv.GetPrimvar(name).GetAttr().GetCustomDataByKey("units") == units
    # what the pressure primvar holds is said in the file (the field, not the particles' own values)
    twin = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/World/FluidPoints"))
    for api in (pv, twin):
        assert "moving-least-squares" in api.GetPrimvar("pressure").GetAttr().GetDocumentation()
    color = pv.GetPrimvar("displayColor")
    meta = color.GetAttr().GetCustomData()
    assert meta["colormap"] == "viridis" and meta["colorBy"] == "primvars:speed"
    vmin, vmax = meta["speedRange"]
    assert vmin == 0.0 and vmax == pytest.approx(np.sqrt(2 * 9.81 * 0.8))
    fr = syn.frame(2)
    expected = speed_colors(np.linalg.norm(fr.velocities, axis=1), vmin, vmax)
    np.testing.assert_allclose(np.asarray(color.Get(2)), expected, atol=1e-6)
    # the colour map is monotone in the green channel and clamps outside the range
    c = speed_colors(np.array([-1.0, 0.0, 0.5, 1.0, 9.0], np.float32), 0.0, 1.0)
    assert np.all(np.diff(c[:, 1]) >= 0) and np.allclose(c[0], c[1]) and np.allclose(c[3], c[4])

    # displayColor is linear: the colour table is matplotlib's sRGB viridis decoded
    from warp_pcisph.export.colormap import VIRIDIS_SRGB, srgb_to_linear

    np.testing.assert_allclose(speed_colors(np.array([0.0, 1.0], np.float32), 0.0, 1.0),
                               srgb_to_linear(VIRIDIS_SRGB[[0, -1]]), atol=1e-6)
    assert srgb_to_linear([0.5])[0] == pytest.approx(0.214, abs=1e-3)

    # static geometry: tank walls (visible: floor, back and both ends), guide outline, one mesh per obstacle
    walls = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Tank/Walls"))
    assert len(walls.GetFaceVertexCountsAttr().Get()) == 4
    wall_pts = np.asarray(walls.GetPointsAttr().Get())
    assert wall_pts[:, 0].max() == pytest.approx(1.0)  # the far wall x = hi is in the mesh
    bound = UsdShade.MaterialBindingAPI(walls.GetPrim()).ComputeBoundMaterial()[0]
    assert bound and bound.GetPath() == Sdf.Path("/World/Looks/Wall")
    outline = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Tank/Outline"))
    assert outline.GetPurposeAttr().Get() == UsdGeom.Tokens.guide
    for i, box in enumerate(make_geometry().obstacles):
        m = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/Obstacles/Obstacle_{i:02d}"))
        pts = np.asarray(m.GetPointsAttr().Get())
        np.testing.assert_allclose(pts.min(0), box.lo)
        np.testing.assert_allclose(pts.max(0), box.hi)
        assert len(m.GetFaceVertexCountsAttr().Get()) == 6
        assert UsdShade.MaterialBindingAPI(m.GetPrim()).ComputeBoundMaterial()[0]
        assert list(m.GetDisplayOpacityAttr().Get()) == [1.0]
        assert not m.GetPointsAttr().GetTimeSamples()  # authored once


def test_subframe_positions_from_velocities(tmp_path):
    """ComputeInstanceTransformsAtTime extrapolates p + v * dt / timeCodesPerSecond."""
    path = tmp_path / "blur.usd"
    syn = write(path, range(4))
    stage = Usd.Stage.Open(str(path))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath(FLUID_PATH))
    for k, frac in ((1, 0.25), (2, 0.5), (3, 0.9)):
        fr = syn.frame(k)
        xf = inst.ComputeInstanceTransformsAtTime(Usd.TimeCode(k + frac), Usd.TimeCode(k))
        got = np.array([np.array(m.ExtractTranslation()) for m in xf])
        want = fr.positions.astype(np.float64) + fr.velocities * (frac / FPS)
        np.testing.assert_allclose(got, want, atol=1e-5)
        assert np.abs(got - fr.positions).max() > 1e-3  # it did move


def test_validators_report_no_errors(tmp_path):
    # control: the validators do flag a stage without the metadata we author
    bare = Usd.Stage.CreateInMemory()
    UsdGeom.Xform.Define(bare, "/World")
    errors, _ = validate(bare)
    assert {e.GetName() for e in errors} >= {"MissingUpAxisMetadata", "MissingMetersPerUnitMetadata"}

    for name, kw in (("inst.usd", {}), ("pts.usda", {"points": True}), ("bnd.usdc", {"boundary_particles": True})):
        path = tmp_path / name
        write(path, range(3), **kw)
        stage = Usd.Stage.Open(str(path))
        errors, others = validate(stage)
        assert not errors, [(e.GetName(), e.GetMessage()) for e in errors]
        # warnings would be allowed (listed here when they appear); none are expected
        assert not others, [(e.GetName(), e.GetMessage()) for e in others]
        frames_dir = tmp_path / (path.name + ".frames")
        for layer_path in [path, *sorted(frames_dir.iterdir())]:
            errors, _ = validate(Sdf.Layer.FindOrOpen(str(layer_path)))
            assert not errors, (layer_path, [(e.GetName(), e.GetMessage()) for e in errors])


def test_points_mode(tmp_path):
    path = tmp_path / "pts.usd"
    syn = write(path, range(3), points=True, boundary_particles=True)
    stage = Usd.Stage.Open(str(path))
    pts = UsdGeom.Points(stage.GetPrimAtPath(FLUID_PATH))
    assert pts and not stage.GetPrimAtPath(FLUID_PATH).IsA(UsdGeom.PointInstancer)
    assert pts.GetWidthsInterpolation() == UsdGeom.Tokens.constant
    assert list(pts.GetWidthsAttr().Get(1)) == pytest.approx([2 * RADIUS])
    fr = syn.frame(2)
    np.testing.assert_array_equal(np.asarray(pts.GetPointsAttr().Get(2)), fr.positions)
    np.testing.assert_array_equal(np.asarray(pts.GetVelocitiesAttr().Get(2)), fr.velocities)
    np.testing.assert_array_equal(np.asarray(pts.GetIdsAttr().Get(2)), fr.ids)
    pv = UsdGeom.PrimvarsAPI(pts)
    for name in ("density", "pressure", "speed", "displayColor"):
        assert pv.GetPrimvar(name).GetInterpolation() == UsdGeom.Tokens.vertex
        assert len(pv.GetPrimvar(name).Get(2)) == N
    boundary = UsdGeom.Points(stage.GetPrimAtPath("/World/Boundary"))
    assert boundary
    np.testing.assert_array_equal(np.asarray(boundary.GetPointsAttr().Get()), make_geometry().boundary_positions)


def test_boundary_particles_instancer(tmp_path):
    path = tmp_path / "b.usd"
    write(path, range(2), boundary_particles=True)
    stage = Usd.Stage.Open(str(path))
    b = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Boundary"))
    assert b
    np.testing.assert_array_equal(np.asarray(b.GetPositionsAttr().Get()), make_geometry().boundary_positions)
    assert not b.GetPositionsAttr().GetTimeSamples()  # static
    assert len(b.GetProtoIndicesAttr().Get()) == 64
    # without the flag there is no boundary prim
    write(tmp_path / "nb.usd", range(1))
    assert not Usd.Stage.Open(str(tmp_path / "nb.usd")).GetPrimAtPath("/World/Boundary")


def test_empty_stage_and_lifecycle(tmp_path):
    path = tmp_path / "empty.usd"
    ex = UsdExporter(path, make_geometry())
    stage = Usd.Stage.Open(str(path))  # valid before any frame
    assert stage.GetDefaultPrim() and stage.GetEndTimeCode() == 0.0
    assert not validate(stage)[0]
    assert describe(path)["frames"] == 0
    ex.write_frame(Synthetic().frame(0))
    with pytest.raises(ValueError, match="frame.index"):
        ex.write_frame(Synthetic().frame(0))  # not increasing
    ex.close()
    ex.close()  # idempotent
    with pytest.raises(RuntimeError):
        ex.write_frame(Synthetic().frame(1))
    assert describe(path)["frames"] == 1


def test_uneven_frame_indices_and_rewrite(tmp_path):
    """Evenly spaced frames use a clip template; others fall back to explicit clip lists."""
    path = tmp_path / "gaps.usd"
    syn = write(path, [0, 2, 4])
    stage = Usd.Stage.Open(str(path))
    clips = Usd.ClipsAPI(stage.GetPrimAtPath(FLUID_PATH))
    assert clips.GetClipTemplateAssetPath() and clips.GetClipTemplateStride() == 2.0
    assert UsdGeom.PointInstancer(clips.GetPrim()).GetPositionsAttr().GetTimeSamples() == [0.0, 2.0, 4.0]
    del clips, stage  # else Usd.Stage.Open below would reuse the cached root layer
    syn = write(path, [0, 1, 3, 7], syn)
    stage = Usd.Stage.Open(str(path))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath(FLUID_PATH))
    assert not Usd.ClipsAPI(inst.GetPrim()).GetClipTemplateAssetPath()
    assert inst.GetPositionsAttr().GetTimeSamples() == [0.0, 1.0, 3.0, 7.0]
    assert stage.GetEndTimeCode() == 7.0
    for k in (0, 1, 3, 7):
        np.testing.assert_array_equal(np.asarray(inst.GetPositionsAttr().Get(k)), syn.frame(k).positions)
    # rewriting the same name removed the first run's frame files
    files = sorted(p.name for p in (tmp_path / "gaps.usd.frames").glob("frame.*.usdc"))
    assert files == [f"frame.{k:06d}.usdc" for k in (0, 1, 3, 7)]
    assert not validate(stage)[0]


# ---------------------------------------------------------------------- interruption
WRITER = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {repo!r}); sys.path.insert(0, {tests!r})
    from test_usd import Synthetic, make_geometry
    from warp_pcisph.export.usd import UsdExporter
    syn = Synthetic()
    ex = UsdExporter({path!r}, make_geometry())
    try:
        for k in range(100000):
            ex.write_frame(syn.frame(k))
            print("frame", k, flush=True)
            time.sleep({sleep})
    except KeyboardInterrupt:
        ex.close()
        print("closed", ex.frames_written, flush=True)
        sys.exit(130)
    """
)


def _default_sigint() -> None:
    """In the child before exec: SIGINT unblocked and at its default. A suite started as a background job of a
    non-interactive shell runs with SIGINT ignored, which survives exec and would keep the interrupt from the writer."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_writer(path, sleep):
    code = WRITER.format(repo=str(REPO), tests=str(REPO / "tests"), path=str(path), sleep=sleep)
    return subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO),
        preexec_fn=_default_sigint,
    )


def _wait_for_frames(proc, count, timeout=60.0):
    seen = []
    deadline = time.monotonic() + timeout
    while len(seen) < count:
        line = proc.stdout.readline()
        if not line or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"writer ended early: {seen} {proc.stderr.read()}")
        seen.append(line)
    return seen


def _check_frames(path, count, syn=None):
    """The stage opens and holds frames 0..count-1 with the right data."""
    syn = syn or Synthetic()
    stage = Usd.Stage.Open(str(path))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath(FLUID_PATH))
    assert inst.GetPositionsAttr().GetTimeSamples() == [float(k) for k in range(count)]
    assert stage.GetEndTimeCode() == float(max(count - 1, 0))
    for k in range(count):
        np.testing.assert_array_equal(np.asarray(inst.GetPositionsAttr().Get(k)), syn.frame(k).positions)
    assert describe(path)["frames"] == count


@pytest.mark.subprocess
def test_sigint_leaves_exactly_finished_frames(tmp_path):
    path = tmp_path / "int.usd"
    proc = _start_writer(path, sleep=0.05)
    seen = _wait_for_frames(proc, 4)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    closed = [ln for ln in out.splitlines() if ln.startswith("closed")]
    written = int(closed[0].split()[1])
    printed = len(seen) + sum(ln.startswith("frame") for ln in out.splitlines())
    # the file holds every frame whose write_frame returned and nothing else; the writer prints
    # "frame k" after the return, so an interrupt that lands between the two leaves one frame
    # written but not printed (a race of this test's writer, not of the exporter)
    assert 4 <= printed <= written <= printed + 1
    _check_frames(path, written)


@pytest.mark.subprocess
@pytest.mark.parametrize("after", [3, 12])
def test_sigkill_leaves_a_valid_file(tmp_path, after):
    """No sleep between frames, so the kill lands anywhere, often mid-write."""
    path = tmp_path / "kill.usd"
    proc = _start_writer(path, sleep=0.0)
    _wait_for_frames(proc, after)
    proc.kill()
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    printed = after + sum(ln.startswith("frame") for ln in out.splitlines())
    count = describe(path)["frames"]
    # the root may already reference the frame whose "frame k" line was not printed yet
    assert printed <= count <= printed + 1
    _check_frames(path, count)
    assert not validate(Usd.Stage.Open(str(path)))[0]


# ---------------------------------------------------------------------- memory
MEMORY = textwrap.dedent(
    """
    import json, resource, sys, tracemalloc
    import numpy as np
    sys.path.insert(0, {repo!r})
    from warp_pcisph.export.usd import UsdExporter
    from warp_pcisph.util.frame import Box, Frame, SceneGeometry
    n, frames = 5000, {frames}
    geom = SceneGeometry("m", Box((0, 0, 0), (1, 1, 1)), (), 0.01, np.zeros((0, 3), np.float32), 30.0)
    rng = np.random.default_rng(0)
    p0 = rng.random((n, 3)).astype(np.float32)
    v = rng.normal(size=(n, 3)).astype(np.float32)
    d = rng.random(n).astype(np.float32)
    ids = np.arange(n, dtype=np.int32)
    tracemalloc.start()
    with UsdExporter({path!r}, geom) as ex:
        for k in range(frames):
            ex.write_frame(Frame(k, k / 30, p0 + v * np.float32(k / 30), v, d * k, d, ids))
            if k == 4:
                warm_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({{"warm_kib": warm_kib, "peak_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                      "traced_peak": tracemalloc.get_traced_memory()[1]}}))
    """
)


def _memory_runs(tmp_path, *frame_counts):
    """Run the writers concurrently (separate processes, so separate peak RSS)."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", MEMORY.format(repo=str(REPO), frames=f, path=str(tmp_path / f"mem{f}.usd"))],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for f in frame_counts
    ]
    results = []
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    return results


@pytest.mark.subprocess
def test_memory_does_not_grow_with_frames(tmp_path):
    """10 vs 400 frames of 5,000 particles.

    One frame is ~60 B/particle in memory (positions, velocities, speed, colour, density,
    pressure, int64 ids, protoIndices) = 0.3 MB, so an exporter that kept every frame's
    layer (or its arrays) would use ~115 MB more for 400 frames than for 10. The bound,
    20 MiB of extra peak RSS, is a sixth of that and well above allocator noise (measured:
    ~1-3 MiB). Python-side allocations (tracemalloc peak) must stay within 2 MiB.
    """
    small, large = _memory_runs(tmp_path, 10, 400)
    growth_mib = (large["peak_kib"] - small["peak_kib"]) / 1024
    assert growth_mib < 20, (small, large)
    assert (large["peak_kib"] - large["warm_kib"]) / 1024 < 20, large
    assert large["traced_peak"] - small["traced_peak"] < 2 * 2**20, (small, large)
    assert describe(tmp_path / "mem400.usd")["frames"] == 400


# ---------------------------------------------------------------------- paths
def test_check_output_path(tmp_path):
    ok = check_output_path(tmp_path / "a.usda")
    assert ok == (tmp_path / "a.usda").absolute()
    for ext in (".usd", ".USDC"):
        assert check_output_path(tmp_path / f"b{ext}").suffix == ext

    with pytest.raises(InputError, match=r"--out: folder '.*/nope' does not exist"):
        check_output_path(tmp_path / "nope" / "x.usd")
    with pytest.raises(InputError, match=r"--out: .*'\.abc'.*\.usd, \.usdc, \.usda"):
        check_output_path(tmp_path / "x.abc")
    with pytest.raises(InputError, match="--out: .*''"):
        check_output_path(tmp_path / "noext")
    with pytest.raises(InputError, match="is a folder"):
        (tmp_path / "dir.usd").mkdir()
        check_output_path(tmp_path / "dir.usd")
    # a path below a regular file can never be created, even by root
    regular = tmp_path / "file.txt"
    regular.write_text("x")
    with pytest.raises(InputError, match=r"--out: folder '.*file.txt'"):
        check_output_path(regular / "x.usd")
    with pytest.raises(InputError, match=r"--out: folder '.*file.txt"):
        check_output_path(regular / "sub" / "x.usd")
    # the exporter validates before writing anything
    with pytest.raises(InputError):
        UsdExporter(tmp_path / "nope" / "x.usd", make_geometry())
    assert not (tmp_path / "nope").exists()


@pytest.mark.subprocess
def test_check_output_path_unwritable(tmp_path, monkeypatch):
    """A read-only folder. Root may write anywhere, so as root the check runs as 'nobody'
    (via setpriv) when that is possible, else the test is skipped."""
    is_root = hasattr(os, "geteuid") and os.geteuid() == 0
    if not is_root:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(InputError, match=r"--out: folder '.*ro' is not writable"):
                check_output_path(ro / "x.usd")
        finally:
            ro.chmod(0o700)
        return
    import shutil
    import tempfile

    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: cannot test an unwritable folder")
    ro = pathlib.Path(tempfile.mkdtemp(prefix="usd_ro_"))
    try:
        ro.chmod(0o555)  # readable and traversable by nobody, writable by root only
        code = (
            f"import sys; sys.path.insert(0, {str(REPO)!r})\n"
            "from warp_pcisph.export.usd import check_output_path\n"
            "from warp_pcisph.errors import InputError\n"
            f"try:\n    check_output_path({str(ro / 'x.usd')!r})\nexcept InputError as e:\n    print(e)\n"
        )
        cmd = [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable, "-c", code]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        if proc.returncode != 0 and ("Permission denied" in proc.stderr or "ModuleNotFoundError" in proc.stderr):
            # 'nobody' cannot read the interpreter's packages (e.g. a virtualenv in a 0700
            # temp folder, as CI makes): check the same branch with the permission faked
            real_access = os.access
            monkeypatch.setattr(os, "access",
                                lambda path, mode: False if pathlib.Path(path) == ro else real_access(path, mode))
            with pytest.raises(InputError) as err:
                check_output_path(ro / "x.usd")
            assert str(err.value) == f"--out: folder '{ro}' is not writable"
            return
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip() == f"--out: folder '{ro}' is not writable"
    finally:
        ro.chmod(0o700)
        ro.rmdir()


# ---------------------------------------------------------------------- describe
def test_describe(tmp_path):
    path = tmp_path / "d.usd"
    syn = write(path, range(5), boundary_particles=True)
    d = describe(path)
    assert d["frames"] == 5 and d["fps"] == FPS and d["time_codes_per_second"] == FPS
    assert d["frame_indices"] == {"first": 0, "last": 4}
    assert d["time_range_s"] == {"start": 0.0, "end": pytest.approx(4 / FPS)}
    assert d["up_axis"] == "Y" and d["meters_per_unit"] == 1.0 and d["default_prim"] == "/World"
    assert d["particles"] == {"min": N, "max": N}
    assert d["fluid"] == {"path": FLUID_PATH, "type": "PointInstancer"}
    assert d["attributes"]["positions"]["type"] == "point3f[]"
    assert d["attributes"]["primvars:displayColor"] == {"type": "color3f[]", "interpolation": "vertex"}
    allpos = np.concatenate([syn.expected(k) for k in range(5)])
    np.testing.assert_allclose(d["bbox"]["min"], allpos.min(0), atol=1e-6)
    np.testing.assert_allclose(d["bbox"]["max"], allpos.max(0), atol=1e-6)
    disk = d["disk"]
    frames_dir = tmp_path / "d.usd.frames"
    assert disk["clip_files"] == 5 and disk["clip_files_missing"] == 0
    assert disk["root_bytes"] == path.stat().st_size
    assert disk["clip_bytes"] == sum(f.stat().st_size for f in frames_dir.glob("frame.*.usdc"))
    on_disk = path.stat().st_size + sum(f.stat().st_size for f in frames_dir.iterdir())
    assert disk["total_bytes"] == on_disk  # root + frames + manifest + boundary
    assert "/World/Boundary" in d["static_prims"] and "/World/Obstacles/Obstacle_01" in d["static_prims"]
    text = format_description(d)
    assert "5 frames (index 0..4) at 25 fps" in text
    assert f"{N} particles per frame" in text and "5 frame files" in text
    json.dumps(d)  # plain data

    with pytest.raises(InputError, match="file: "):
        describe(tmp_path / "missing.usd")


def test_describe_varying_counts(tmp_path):
    path = tmp_path / "v.usda"
    with UsdExporter(path, make_geometry()) as ex:
        for k, n in enumerate((10, 25, 5)):
            s = Synthetic(n, seed=k)
            fr = s.frame(k)
            ex.write_frame(fr)
    d = describe(path)
    assert d["particles"] == {"min": 5, "max": 25} and d["frames"] == 3
    stage = Usd.Stage.Open(str(path))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath(FLUID_PATH))
    assert [len(inst.GetProtoIndicesAttr().Get(k)) for k in range(3)] == [10, 25, 5]
    assert "5..25 particles per frame" in format_description(d)


# ---------------------------------------------------------------------- benchmark tool
@pytest.mark.subprocess
def test_bench_quick(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, str(REPO / "tools" / "bench_usd.py"), "--quick", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=str(REPO),
    )
    assert proc.returncode == 0, proc.stderr
    assert "warp/ours" in proc.stdout
    res = json.loads(out.read_text())["results"]
    assert {(r["writer"], r["particles"]) for r in res} == {(w, n) for w in ("ours", "warp") for n in (500, 2000)}
    for r in res:
        assert r["ms_per_frame"] > 0 and r["bytes_per_particle_frame"] > 0 and r["frames"] == 3
