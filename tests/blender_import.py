"""Run by tests/test_blender.py in a separate process: import a USD file with Blender's
own importer (bpy, File > Import > Universal Scene Description, default options) and print
what arrived as one JSON line. A separate process because bpy carries its own OpenUSD
and a NumPy-1 build; it must not share a process with usd-core.

    python tests/blender_import.py FILE.usd [--guides] FRAME [FRAME ...]

``--guides`` also imports guide-purpose prims (the importer's *Guide* option): the Points twin
of a run with a surface is one.
"""

import json
import sys

import bpy


def main(path: str, frames: list[int], guides: bool) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=path, import_guide=guides)
    scene = bpy.context.scene
    out = {"frame_start": scene.frame_start, "frame_end": scene.frame_end, "fps": scene.render.fps, "objects": {}}
    for o in bpy.data.objects:
        data = o.data
        out["objects"][o.name] = {
            "type": o.type,
            "hide_render": o.hide_render,
            "attributes": (sorted(a.name for a in data.attributes)
                           if data is not None and hasattr(data, "attributes") else []),
            "materials": ([m.name for m in data.materials if m]
                          if data is not None and hasattr(data, "materials") else []),
        }
    water = bpy.data.materials.get("Water")
    bsdf = next((n for n in water.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None) if water else None
    out["water"] = ({i.name: i.default_value for i in bsdf.inputs if i.type == "VALUE"} if bsdf else {})
    out["frames"] = {}
    for k in frames:
        scene.frame_set(k)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        row = {}
        for o in bpy.data.objects:
            if o.type not in ("POINTCLOUD", "MESH"):
                continue
            ev = o.evaluated_get(depsgraph)
            data = ev.data
            n = len(data.points) if o.type == "POINTCLOUD" else len(data.vertices)
            item = {"count": n, "faces": len(data.polygons) if o.type == "MESH" else 0,
                    "world": [list(row) for row in ev.matrix_world]}
            if n:
                flat = [0.0] * (3 * n)
                data.attributes["position"].data.foreach_get("vector", flat)
                item["position_sum"] = [sum(flat[0::3]), sum(flat[1::3]), sum(flat[2::3])]
                for name in ("density", "pressure", "speed"):
                    if name in data.attributes:
                        vals = [0.0] * n
                        data.attributes[name].data.foreach_get("value", vals)
                        item[name + "_sum"] = sum(vals)
            row[o.name] = item
        out["frames"][str(k)] = row
    print("JSON " + json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], [int(a) for a in sys.argv[2:] if a != "--guides"], "--guides" in sys.argv[2:])
