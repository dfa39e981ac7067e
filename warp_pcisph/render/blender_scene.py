"""Run inside Blender's Python (the ``bpy`` module) in a child process, never imported by the package:
import a warp-pcisph USD with Blender's own importer, add a camera and a light, and save a .blend
or render frames. A child process because bpy bundles its own OpenUSD, which must not share a
process with usd-core.

    python blender_scene.py JSON

JSON holds ``usd`` (the file), ``fps`` and ``frames`` ([first, last]) read from the stage by the
caller, ``mode`` (``"plain"``: the default import with only a camera and a sun added; ``"ready"``:
also the points hidden, the scene's frame rate, the Cycles water material), ``blend`` (a .blend to
save, or null), ``render`` (null, or ``{"path", "frames", "width", "height", "samples"}``). It prints
one line ``JSON {...}`` with what it did.
"""

import json
import math
import sys

import bpy
from mathutils import Vector

WATER = {"Transmission Weight": 1.0, "IOR": 1.33, "Roughness": 0.02, "Alpha": 1.0,
         "Base Color": (0.55, 0.82, 0.95, 1.0)}
"""The Principled BSDF inputs of clear water in Cycles/EEVEE: full transmission, the IOR of water (1.33),
a smooth surface, tinted blue-green as deep water is. UsdPreviewSurface has no transmission input, so the
USD material carries the IOR and a low opacity; Blender maps opacity to Alpha."""


SKY = (0.32, 0.36, 0.42)
"""The 'ready' scene's uniform world colour (linear): a pale overcast sky instead of Blender's dark grey."""


def set_world(color) -> None:
    """A uniform world colour (linear RGB), on the world's Background node when it has one."""
    world = bpy.context.scene.world
    world.color = color
    nodes = world.node_tree.nodes if world.node_tree else []
    for n in nodes:
        if n.type == "BACKGROUND":
            n.inputs["Color"].default_value = (*color, 1.0)


def import_usd(path: str, guides: bool) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.world = bpy.data.worlds.new("World")
    set_world((0.0509, 0.0509, 0.0509))  # what a new Blender file has: a uniform dark-grey world
    bpy.ops.wm.usd_import(filepath=path, import_guide=guides)


def scene_bounds():
    """World-space box of every imported mesh (the tank, obstacles, the surface at the current frame)."""
    lo, hi = Vector((math.inf,) * 3), Vector((-math.inf,) * 3)
    for o in bpy.data.objects:
        if o.type != "MESH":
            continue
        for c in o.bound_box:
            w = o.matrix_world @ Vector(c)
            lo = Vector(map(min, lo, w))
            hi = Vector(map(max, hi, w))
    if not math.isfinite(lo.x):
        lo, hi = Vector((-1.0, -1.0, -1.0)), Vector((1.0, 1.0, 1.0))
    return lo, hi


def add_camera_and_light(aspect: float) -> None:
    """A camera in front of the tank's open side (Blender -y), raised 25 degrees and turned 20, that fits the
    scene's bounding sphere; a sun from above and behind the camera."""
    lo, hi = scene_bounds()
    centre, radius = (lo + hi) / 2, max((hi - lo).length / 2, 1e-3)
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.lens = 40.0
    fov = cam_data.angle_y if aspect >= 1 else cam_data.angle_x
    dist = 1.05 * radius / math.sin(fov / 2)
    el, az = math.radians(25.0), math.radians(-20.0)
    direction = Vector((math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)))
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = centre + dist * direction
    cam.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    cam_data.clip_end = 100.0 * dist
    bpy.context.scene.collection.objects.link(cam)
    bpy.context.scene.camera = cam
    sun_data = bpy.data.lights.new("Sun", "SUN")
    sun_data.energy = 3.0
    sun_data.angle = math.radians(5.0)
    sun = bpy.data.objects.new("Sun", sun_data)
    sun.rotation_euler = (math.radians(40.0), 0.0, math.radians(-30.0))
    bpy.context.scene.collection.objects.link(sun)


def make_ready(fps: float, frames, guides) -> dict:
    """The scene's frame rate and range, the guide prims (``guides``: the points, the tank's outline) hidden
    from the render and the viewport (their attributes stay on the objects), the imported Water material
    turned into clear water (:data:`WATER`)."""
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = fps_pair(fps)
    scene.frame_start, scene.frame_end = int(frames[0]), int(frames[1])
    hidden = []
    for o in bpy.data.objects:
        if o.name.split(".")[0] in guides:
            o.hide_render = True
            o.hide_viewport = True
            hidden.append(o.name)
    set_world(SKY)  # something for the water to refract and reflect
    water = bpy.data.materials.get("Water")
    if water is not None:
        bsdf = next((n for n in water.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None)
        for name, value in WATER.items():
            if bsdf is not None and name in bsdf.inputs:
                bsdf.inputs[name].default_value = value
        water.surface_render_method = "DITHERED"
    return {"hidden": hidden}


def fps_pair(fps: float):
    """Blender's (fps, fps_base) for a rate: integers exactly, others as round(1000 fps) / 1000."""
    if abs(fps - round(fps)) < 1e-9:
        return int(round(fps)), 1.0
    return int(round(fps * 1000)), 1000.0


def set_output(spec) -> None:
    scene = bpy.context.scene
    r = scene.render
    r.engine = "CYCLES"
    scene.cycles.samples = int(spec["samples"])
    scene.cycles.device = "CPU"
    # refraction through a surface lit by a small sun: no caustics, clamped indirect light, denoised where
    # Blender was built with OpenImageDenoise (few samples otherwise leave fireflies)
    scene.cycles.caustics_refractive = False
    scene.cycles.caustics_reflective = False
    scene.cycles.sample_clamp_indirect = 2.0
    scene.cycles.blur_glossy = 1.0
    scene.cycles.use_denoising = bool(getattr(bpy.app.build_options, "openimagedenoise", False))
    r.resolution_x, r.resolution_y, r.resolution_percentage = int(spec["width"]), int(spec["height"]), 100
    r.filepath = spec["path"]
    if spec["path"].lower().endswith(".mp4"):
        if hasattr(r.image_settings, "media_type"):  # Blender 5: a movie is a media type before a format
            r.image_settings.media_type = "VIDEO"
        r.image_settings.file_format = "FFMPEG"
        r.ffmpeg.format = "MPEG4"
        r.ffmpeg.codec = "H264"
        r.ffmpeg.constant_rate_factor = "HIGH"
    else:
        r.image_settings.file_format = "PNG"


def main(cfg: dict) -> dict:
    import_usd(cfg["usd"], guides=cfg["mode"] == "ready")
    out = {"objects": sorted(o.name for o in bpy.data.objects)}
    if cfg["mode"] == "ready":
        out.update(make_ready(cfg["fps"], cfg["frames"], set(cfg.get("hide", []))))
    spec = cfg.get("render")
    width, height = (spec["width"], spec["height"]) if spec else (1280, 720)
    add_camera_and_light(width / height)
    if cfg.get("blend"):
        bpy.ops.wm.save_as_mainfile(filepath=cfg["blend"])
    if spec:
        set_output(spec)
        scene = bpy.context.scene
        first, last = spec["frames"]
        if spec["path"].lower().endswith(".mp4") or "#" in spec["path"]:
            scene.frame_start, scene.frame_end = int(first), int(last)
            bpy.ops.render.render(animation=True)
        else:
            scene.frame_set(int(first))
            bpy.ops.render.render(write_still=True)
    scene = bpy.context.scene
    out.update(fps=scene.render.fps / scene.render.fps_base, frame_start=scene.frame_start, frame_end=scene.frame_end)
    return out


if __name__ == "__main__":  # bpy: script JSON; the blender executable: blender ... --python script -- JSON
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    print("JSON " + json.dumps(main(json.loads(args[0]))))
