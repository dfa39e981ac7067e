"""VTK files of a finished run for ParaView (``warp-pcisph export FILE.usd --vtk DIR``).

Per frame k: ``NAME_particles_K.vtu`` (every particle as a vertex cell, with the point data
``velocity`` [m/s], ``speed`` [m/s], ``density`` [kg/m^3], ``pressure`` [Pa] and ``id``) and, when the
file has a free surface, ``NAME_surface_K.vtu`` (its triangles, with ``normal`` and ``speed``); a
``.pvd`` collection per series (``NAME_particles.pvd``, ``NAME_surface.pvd``) gives ParaView the
frames' times [s]. VTK XML UnstructuredGrid files with zlib-compressed base64 binary arrays, written by
this module (the format needs no library); meshio and ParaView read them. Coordinates are the USD's (Y up, metres).
"""

from __future__ import annotations

import base64
import os
import pathlib
import zlib
from xml.sax.saxutils import quoteattr

import numpy as np

from ..errors import InputError, OutputError
from .schema import SURFACE_PATH, pxr

VTK_VERTEX = 1
VTK_TRIANGLE = 5
_TYPES = {np.dtype(np.float32): "Float32", np.dtype(np.float64): "Float64", np.dtype(np.int32): "Int32",
          np.dtype(np.int64): "Int64", np.dtype(np.uint8): "UInt8"}


BLOCK = 1 << 16
"""Bytes per zlib block of an array (VTK's compressed layout)."""


def _array(name: str, values: np.ndarray, compress: bool = True) -> str:
    """A ``DataArray`` in VTK's inline binary form, zlib-compressed (``vtkZLibDataCompressor``): base64 of
    the UInt32 header (block count, block size, size of the last partial block, compressed sizes), then
    base64 of the compressed blocks; uncompressed: base64 of the UInt32 byte count and the data."""
    v = np.ascontiguousarray(values)
    if v.dtype not in _TYPES:
        v = v.astype(np.float32)
    comps = 1 if v.ndim == 1 else v.shape[1]
    raw = v.astype(v.dtype.newbyteorder("<"), copy=False).tobytes()
    if compress:
        blocks = [zlib.compress(raw[i:i + BLOCK], 6) for i in range(0, len(raw), BLOCK)]
        header = np.array([len(blocks), BLOCK, len(raw) % BLOCK, *map(len, blocks)], dtype="<u4")
        data = base64.b64encode(header.tobytes()).decode("ascii") + base64.b64encode(b"".join(blocks)).decode("ascii")
    else:
        data = base64.b64encode(np.uint32(len(raw)).tobytes() + raw).decode("ascii")
    return (f'<DataArray type="{_TYPES[v.dtype]}" Name={quoteattr(name)} NumberOfComponents="{comps}" '
            f'format="binary">{data}</DataArray>')


def vtu_text(points: np.ndarray, point_data: dict[str, np.ndarray], triangles: np.ndarray | None = None) -> str:
    """The XML of a VTK UnstructuredGrid: ``points`` (n, 3); vertex cells, or ``triangles`` (m, 3)."""
    pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
    n = len(pts)
    if triangles is None:
        conn, offsets, types = np.arange(n, dtype=np.int64), np.arange(1, n + 1, dtype=np.int64), VTK_VERTEX
    else:
        tri = np.ascontiguousarray(triangles, dtype=np.int64).reshape(-1, 3)
        conn, offsets, types = tri.reshape(-1), 3 * np.arange(1, len(tri) + 1, dtype=np.int64), VTK_TRIANGLE
    cells = len(offsets)
    z = n > 0 and cells > 0  # compressed, except an empty piece (readers differ on zero blocks)
    pd = "".join(_array(k, np.asarray(v), z) for k, v in point_data.items())
    comp = ' compressor="vtkZLibDataCompressor"' if z else ""
    return ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
            f'header_type="UInt32"{comp}><UnstructuredGrid><Piece NumberOfPoints="{n}" NumberOfCells="{cells}">'
            f'<PointData>{pd}</PointData><Points>{_array("Points", pts, z)}</Points><Cells>'
            f'{_array("connectivity", conn, z)}{_array("offsets", offsets, z)}'
            f'{_array("types", np.full(cells, types, np.uint8), z)}</Cells></Piece></UnstructuredGrid></VTKFile>\n')


def pvd_text(entries: list[tuple[float, str]]) -> str:
    """A ParaView collection of ``(time [s], file name)`` entries."""
    rows = "".join(f'<DataSet timestep="{t!r}" part="0" file={quoteattr(f)}/>' for t, f in entries)
    return ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">'
            f"<Collection>{rows}</Collection></VTKFile>\n")


def _write(path: pathlib.Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError.from_os_error(path, exc) from None


def _surface_at(surface, k: int):
    pts = surface.GetAttribute("points").Get(k)
    idx = surface.GetAttribute("faceVertexIndices").Get(k)
    if pts is None or idx is None or len(pts) == 0:
        return None
    data = {}
    for name, attr in (("normal", "normals"), ("speed", "primvars:speed")):
        v = surface.GetAttribute(attr).Get(k)
        if v is not None and len(v) == len(pts):
            data[name] = np.asarray(v, np.float32)
    return np.asarray(pts, np.float32), np.asarray(idx, np.int64).reshape(-1, 3), data


def export_vtk(usd, out_dir) -> dict:
    """Write the VTK series of the USD file ``usd`` into the folder ``out_dir`` (created if missing; its
    parent must exist). Returns ``{"frames", "particles": pvd path, "surface": pvd path or None}``."""
    from .cache import open_cache, read_frames

    _, _, _, UsdGeom, _ = pxr()
    stage, fluid = open_cache(usd)
    out = pathlib.Path(os.fspath(out_dir))
    if out.exists() and not out.is_dir():
        raise InputError(f"--vtk: '{out}' exists and is not a folder")
    if not out.parent.resolve().is_dir():
        raise InputError(f"--vtk: folder '{out.parent}' does not exist")
    try:
        out.mkdir(exist_ok=True)
    except OSError as exc:
        raise OutputError.from_os_error(out, exc) from None
    name = pathlib.Path(os.fspath(usd)).name.split(".")[0]
    surface = stage.GetPrimAtPath(SURFACE_PATH)
    surface = surface if surface and surface.IsA(UsdGeom.Mesh) else None
    parts, surfs = [], []
    for frame in read_frames(stage, fluid):
        k = frame.index
        v = np.asarray(frame.velocities, np.float32)
        data = {"velocity": v, "speed": np.linalg.norm(v, axis=1).astype(np.float32),
                "density": frame.density, "pressure": frame.pressure, "id": np.asarray(frame.ids, np.int32)}
        f = f"{name}_particles_{k:06d}.vtu"
        _write(out / f, vtu_text(frame.positions, data))
        parts.append((float(frame.time), f))
        mesh = _surface_at(surface, k) if surface is not None else None
        if mesh is not None:
            f = f"{name}_surface_{k:06d}.vtu"
            _write(out / f, vtu_text(mesh[0], mesh[2], mesh[1]))
            surfs.append((float(frame.time), f))
    _write(out / f"{name}_particles.pvd", pvd_text(parts))
    if surfs:
        _write(out / f"{name}_surface.pvd", pvd_text(surfs))
    return {"frames": len(parts), "particles": out / f"{name}_particles.pvd",
            "surface": out / f"{name}_surface.pvd" if surfs else None}
