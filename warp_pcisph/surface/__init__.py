"""Free-surface reconstruction: particle positions -> a closed, smooth triangle mesh.

Pipeline (Warp kernels on the reconstructor's device; the host reads a few counts per
frame to size the outputs):

1. **Sparse blocks.** The grid has cells of width ``c = cell * spacing`` on a lattice
   anchored at the world origin (a still fluid samples the same nodes every frame),
   stored as blocks of 8 x 8 x 8 nodes. A coarse table over the particles' bounding box
   maps block coordinates to storage; only blocks within the kernel support of some
   particle get storage. Nothing is allocated or evaluated elsewhere in the tank.
2. **Particle volumes.** ``V_i = s^3 / phi_i`` with ``phi_i = sum_j s^3 W_ij`` the
   fluid fraction at the particle (a hash-grid neighbour query): 1 in the bulk, 1/W(0) s^-3
   for a lone particle. This is splashsurf's normalisation (V = m / rho_i); it keeps a
   surface around drops and thin sheets, which ``normalize=False`` (V = s^3) loses.
3. **Colour field.** Every particle adds ``V_i W(|x - x_i|, h)`` (cubic spline of
   :mod:`warp_pcisph.sph.kernels`, support ``h = support * spacing``, default 2 s as in
   the solver) to the nodes within its support; the same pass accumulates the
   speed-weighted field and the unnormalised fluid fraction.
4. **Marching cubes** on the cells the iso level crosses (case tables of Lorensen &
   Cline 1987 as shipped in :class:`warp.geometry.IsoSurfaceMarchingCubes`), one vertex
   per crossed grid edge shared by the four cells around it, so the mesh is closed and
   manifold (the field is zero on the padded border of the stored region). Vertex speed
   is the speed-weighted field over the field, interpolated along the edge.
5. **Smoothing**: ``smoothing`` iterations of the umbrella Laplacian (two steps of
   ``lambda`` each), weighted per vertex by the fluid fraction so that lone particles and
   small drops keep their shape (the idea of splashsurf's smoothing weights, Löschner et
   al. 2023), then every vertex moves along its normal by the same distance so that the
   mesh encloses the raw marching-cubes volume again. ``taubin=True`` uses Taubin's
   lambda/mu filter (Taubin 1995) instead: no shrinkage, but the grid's staircase
   partly survives. Finally area-weighted vertex normals.

The pipeline is splashsurf's (https://splashsurf.physics-simulation.org: per-particle
volumes, cubic spline, iso 0.6, marching cubes, Laplacian smoothing); with the same
settings it gives the same triangle count on the canonical dam break (see
``tools/surface_compare.py``). The anisotropic kernels of Yu & Turk (2013), which would
flatten surfaces and keep thin sheets at coarser grids, are not implemented.

Cost: the splat dominates, about ``4/3 pi (h/c)^3`` node updates per particle. With
``threads > 1`` it runs on groups of x-slabs, alternating even and odd groups, so that
concurrent launches never write the same node; the other stages are linear in the number
of surface cells and run chunked. Buffers are kept between calls and only grow; all
kernels are module-level, compiled once per process.
"""

from .mesh import SurfaceMesh, boundary_edge_count, mesh_volume
from .reconstructor import SurfaceReconstructor

__all__ = ["SurfaceMesh", "SurfaceReconstructor", "mesh_volume", "boundary_edge_count"]
