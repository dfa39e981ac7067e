"""The preview's ray caster: one ray per pixel against one ``wp.Mesh`` holding the water surface, the tank's
walls and the obstacles, shaded on the CPU (or a CUDA device) with no renderer installed.

Shading (linear RGB): the water is a dielectric seen from outside, Schlick's Fresnel term with F0 = 0.02
(water, n = 1.33) mixing a deep blue body colour lit by the sun (Lambert) with the sky's gradient
reflected, plus a Blinn-Phong highlight; faster water (the surface's ``speed`` per vertex) whitens towards
foam. Walls are drawn only where their inner face looks at the camera (a cut-away: the near walls do
not hide the water); walls and obstacles are Lambert-shaded.
"""

import warp as wp

KIND_WATER = 0
KIND_WALL = 1
KIND_OBSTACLE = 2

SKY_TOP = wp.constant(wp.vec3(0.20, 0.28, 0.40))
SKY_BOTTOM = wp.constant(wp.vec3(0.05, 0.05, 0.06))
WATER_BODY = wp.constant(wp.vec3(0.02, 0.14, 0.26))
FOAM = wp.constant(wp.vec3(0.85, 0.9, 0.95))
WALL = wp.constant(wp.vec3(0.55, 0.55, 0.58))
OBSTACLE = wp.constant(wp.vec3(0.52, 0.18, 0.05))


@wp.func
def sky(d: wp.vec3, up: wp.vec3):
    s = wp.clamp(0.5 + 0.5 * wp.dot(d, up), 0.0, 1.0)
    return SKY_BOTTOM * (1.0 - s) + SKY_TOP * s


@wp.func
def shade_water(d: wp.vec3, n: wp.vec3, light: wp.vec3, up: wp.vec3, foam: float):
    cos_i = wp.clamp(-wp.dot(d, n), 0.0, 1.0)
    f = 0.02 + 0.98 * wp.pow(1.0 - cos_i, 5.0)
    r = d - 2.0 * wp.dot(d, n) * n
    lambert = wp.max(wp.dot(n, light), 0.0)
    body = WATER_BODY * (0.35 + 0.65 * lambert) * (1.0 - foam) + FOAM * (0.3 + 0.7 * lambert) * foam
    h = wp.normalize(light - d)
    spec = wp.pow(wp.max(wp.dot(n, h), 0.0), 120.0) * 1.5
    return body * (1.0 - f) + sky(r, up) * f + wp.vec3(spec, spec, spec)


@wp.kernel
def trace_kernel(offset: int, chunk: int, mesh: wp.uint64, kinds: wp.array(dtype=wp.int32),
                 normals: wp.array(dtype=wp.vec3), foam: wp.array(dtype=wp.float32),
                 indices: wp.array(dtype=wp.int32), origin: wp.vec3, rays: wp.array(dtype=wp.vec3),
                 light: wp.vec3, up: wp.vec3, color: wp.array(dtype=wp.vec3), depth: wp.array(dtype=wp.float32)):
    i = wp.tid() + offset
    d = rays[i]
    col = sky(d, up)
    dist = float(1.0e30)
    start = origin
    travelled = float(0.0)
    for _hop in range(6):  # skip walls seen from outside (their back faces)
        q = wp.mesh_query_ray(mesh, start, d, 1.0e6)
        if not q.result:
            break
        kind = kinds[q.face]
        fn = wp.normalize(q.normal)
        if kind == 1 and wp.dot(fn, d) > 0.0:
            travelled = travelled + q.t + 1.0e-5
            start = start + d * (q.t + 1.0e-5)
            continue
        dist = travelled + q.t
        if kind == 0:
            a = indices[3 * q.face]
            b = indices[3 * q.face + 1]
            c = indices[3 * q.face + 2]
            w = 1.0 - q.u - q.v
            n = wp.normalize(normals[a] * q.u + normals[b] * q.v + normals[c] * w)
            if wp.dot(n, d) > 0.0:
                n = -n
            fm = foam[a] * q.u + foam[b] * q.v + foam[c] * w
            col = shade_water(d, n, light, up, fm)
        else:
            if wp.dot(fn, d) > 0.0:
                fn = -fn
            lambert = wp.max(wp.dot(fn, light), 0.0)
            base = WALL
            if kind == 2:
                base = OBSTACLE
            col = base * (0.3 + 0.7 * lambert)
        break
    color[i] = col
    depth[i] = dist
