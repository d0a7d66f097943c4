"""One projection of a single air element by its solver kernel, shared by the 2D and 3D constraint tests
(imported as ``projection``: pytest puts tests/ on the path)."""

import numpy as np
import warp as wp

from airmesh_warp.kernel_args import fill, launch_of, unilateral_of
from airmesh_warp.kernels import constraints as ck
from airmesh_warp.kernels.particle_state import Particles


def project_air_once(device, p, w, c_min, mass_ratio=0.0):
    """Positions p (3 corners: an air triangle, 4: an air tet) with inverse masses w after one gs projection."""
    n = len(p)
    kernel, dtype = (ck.solve_air_triangles, wp.vec3i) if n == 3 else (ck.solve_air_tets, wp.vec4i)
    x = wp.array(np.asarray(p, np.float32), dtype=wp.vec3, device=device)
    launch = launch_of(wp.array([0], dtype=wp.int32, device=device), wp.array([0, 1], dtype=wp.int32, device=device), 0, 1, ck.GS)
    elements = wp.array([list(range(n))], dtype=dtype, device=device)
    air = unilateral_of(wp.array([c_min], dtype=wp.float32, device=device), mass_ratio, wp.zeros(n, dtype=wp.vec3, device=device))
    particles = fill(Particles(), inv_mass=wp.array(np.asarray(w, np.float32), device=device), x=x, delta=wp.zeros(n, dtype=wp.vec3, device=device),
                     count=wp.zeros(n, dtype=wp.int32, device=device))
    wp.launch(kernel, dim=1, inputs=[launch, elements, air, particles], device=device)
    return x.numpy().astype(np.float64)
