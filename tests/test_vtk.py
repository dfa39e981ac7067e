"""``warp-pcisph export FILE.usd --vtk DIR``: the VTK series holds, frame by frame, what the USD holds."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402

from test_render import write  # noqa: E402
from warp_pcisph.cli import main  # noqa: E402
from warp_pcisph.export.schema import FLUID_PATH, SURFACE_PATH  # noqa: E402


def usd_frame(stage, k):
    fluid = stage.GetPrimAtPath(FLUID_PATH)
    get = lambda name: np.asarray(fluid.GetAttribute(name).Get(k))  # noqa: E731
    surf = UsdGeom.Mesh(stage.GetPrimAtPath(SURFACE_PATH))
    return {"points": get("positions"), "velocity": get("velocities"), "density": get("primvars:density"),
            "pressure": get("primvars:pressure"), "speed": get("primvars:speed"), "id": get("ids"),
            "surface_points": np.asarray(surf.GetPointsAttr().Get(k)),
            "surface_triangles": len(surf.GetFaceVertexCountsAttr().Get(k))}


def test_vtk_series_matches_the_usd_frame_by_frame(tmp_path, capsys):
    path = tmp_path / "b.usd"
    write(path, surface=True, frames=3)
    assert main(["export", str(path), "--vtk", str(tmp_path / "vtk")]) == 0
    assert "3 frames" in capsys.readouterr().out
    stage = Usd.Stage.Open(str(path))
    for series in ("particles", "surface"):  # ParaView's time series: one file per frame at its time [s]
        rows = ET.parse(tmp_path / "vtk" / f"b_{series}.pvd").getroot().iter("DataSet")
        assert [(float(r.get("timestep")), r.get("file")) for r in rows] == [
            (k / 20.0, f"b_{series}_{k:06d}.vtu") for k in range(3)]
    meshio = pytest.importorskip("meshio")
    for k in range(3):
        want = usd_frame(stage, k)
        got = meshio.read(tmp_path / "vtk" / f"b_particles_{k:06d}.vtu")
        assert len(got.points) == len(want["points"]) == 1200
        assert sorted(got.point_data) == ["density", "id", "pressure", "speed", "velocity"]
        np.testing.assert_array_equal(got.points, want["points"])
        for name in ("velocity", "density", "pressure", "id"):
            np.testing.assert_array_equal(got.point_data[name].reshape(want[name].shape), want[name], err_msg=name)
        np.testing.assert_allclose(got.point_data["speed"].reshape(-1), want["speed"], rtol=1e-6)
        assert got.cells_dict["vertex"].shape == (1200, 1)
        surf = meshio.read(tmp_path / "vtk" / f"b_surface_{k:06d}.vtu")
        np.testing.assert_array_equal(surf.points, want["surface_points"])
        assert len(surf.cells_dict["triangle"]) == want["surface_triangles"] > 0
        assert sorted(surf.point_data) == ["normal", "speed"]


def test_vtk_export_refuses_a_bad_target(tmp_path, capsys):
    path = tmp_path / "b.usd"
    write(path, surface=False, frames=1)
    (tmp_path / "f").write_text("x")
    assert main(["export", str(path), "--vtk", str(tmp_path / "f")]) == 2
    assert main(["export", str(path), "--vtk", str(tmp_path / "no" / "dir")]) == 2
    assert main(["export", str(tmp_path / "missing.usd"), "--vtk", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("warp-pcisph: error: ") for line in err), err
    assert "is not a folder" in err[0] and "does not exist" in err[1] and "does not exist" in err[2]
    assert not (tmp_path / "v").exists()


def test_vtk_files_round_trip_large_and_empty_arrays(tmp_path):
    """Arrays over several zlib blocks come back exactly; an empty piece (every particle gone) is a valid file
    with no points, written uncompressed (meshio itself cannot read a piece without cells)."""
    meshio = pytest.importorskip("meshio")
    from warp_pcisph.export.vtk import BLOCK, vtu_text

    rng = np.random.default_rng(3)
    x = rng.random((BLOCK // 4, 3), dtype=np.float32)  # 3 blocks of positions
    (tmp_path / "big.vtu").write_text(vtu_text(x, {"p": x[:, 0].copy()}))
    got = meshio.read(tmp_path / "big.vtu")
    np.testing.assert_array_equal(got.points, x)
    np.testing.assert_array_equal(got.point_data["p"].reshape(-1), x[:, 0])
    (tmp_path / "empty.vtu").write_text(vtu_text(np.zeros((0, 3), np.float32), {"p": np.zeros(0, np.float32)}))
    root = ET.parse(tmp_path / "empty.vtu").getroot()
    assert root.get("compressor") is None and root.find(".//Piece").get("NumberOfPoints") == "0"
