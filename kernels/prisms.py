"""Air tets projected a prism at a time: ``gs`` on GPUs for layered 3D air (airmesh_warp/prisms.py).

A layered air gap is made of prisms, each split into three tets over the prism's six vertices. Colored
as prisms (no two of a color share a moving vertex), the air needs about half the colors it needs as tets
(a sheet vertex is in up to 36 tets but in 12 prisms), so a sweep takes half the launches. A thread loads
its prism's six vertices once, projects its three tets one after another on those copies (Gauss-Seidel
inside the prism), and writes them back: one chain of dependent loads, as for a single tet. Each tet's
projection is constraints3d.solve_air_tets' (the same mass-ratio limit, step and gradients).
"""

import warp as wp

from .constraints import limit_mass_ratios
from .constraints3d import air_tet_grad1, air_tet_grad2, air_tet_grad3, air_tet_grad4, air_tet_step, det3

vec6i = wp.types.vector(length=6, dtype=wp.int32)
vec6 = wp.types.vector(length=6, dtype=wp.float32)
mat63 = wp.types.matrix(shape=(6, 3), dtype=wp.float32)


@wp.kernel
def solve_air_prisms(
    order: wp.array(dtype=wp.int32),
    first: int,
    stop: int,
    prism_vertices: wp.array(dtype=vec6i),
    prism_tets: wp.array(dtype=wp.vec3i),
    tet_local: wp.array(dtype=wp.vec4i),
    c_min: wp.array(dtype=wp.float32),
    mass_ratio: float,
    inv_mass: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    push: wp.array(dtype=wp.float32),
):
    """Prisms order[first:stop] (one color): each thread one prism (vertices < 0 and tets < 0 are absent)."""
    tid = wp.tid()
    if tid >= stop - first:
        return
    pr = order[first + tid]
    v = prism_vertices[pr]
    p = mat63()
    pushed = vec6()
    moved = vec6()  # 1 where a tet moved the vertex: only those are written back
    for k in range(6):
        if v[k] >= 0:
            p[k] = x[v[k]]
    tets = prism_tets[pr]
    for j in range(3):
        e = tets[j]
        if e < 0:
            continue
        l = tet_local[e]
        p1 = wp.vec3(p[l[0]])
        p2 = wp.vec3(p[l[1]])
        p3 = wp.vec3(p[l[2]])
        p4 = wp.vec3(p[l[3]])
        if det3(p2 - p1, p3 - p1, p4 - p1) >= c_min[e]:
            continue
        w1 = inv_mass[v[l[0]]]  # loaded only for a tet to project, as solve_air_tets does
        w2 = inv_mass[v[l[1]]]
        w3 = inv_mass[v[l[2]]]
        w4 = inv_mass[v[l[3]]]
        w1, w2, w3, w4 = limit_mass_ratios(w1, w2, w3, w4, mass_ratio)
        s = air_tet_step(p1, p2, p3, p4, w1, w2, w3, w4, c_min[e])
        if s > 0.0:
            # gradients at the positions before this tet's move, as solve_air_tets takes them
            d1 = air_tet_grad1(p1, p2, p3, p4) * (s * w1)
            d2 = air_tet_grad2(p1, p2, p3, p4) * (s * w2)
            d3 = air_tet_grad3(p1, p2, p3, p4) * (s * w3)
            d4 = air_tet_grad4(p1, p2, p3, p4) * (s * w4)
            if w1 > 0.0:
                p[l[0]] = p1 + d1
                pushed[l[0]] = pushed[l[0]] + wp.length(d1)
                moved[l[0]] = 1.0
            if w2 > 0.0:
                p[l[1]] = p2 + d2
                pushed[l[1]] = pushed[l[1]] + wp.length(d2)
                moved[l[1]] = 1.0
            if w3 > 0.0:
                p[l[2]] = p3 + d3
                pushed[l[2]] = pushed[l[2]] + wp.length(d3)
                moved[l[2]] = 1.0
            if w4 > 0.0:
                p[l[3]] = p4 + d4
                pushed[l[3]] = pushed[l[3]] + wp.length(d4)
                moved[l[3]] = 1.0
    for k in range(6):
        if moved[k] > 0.0:
            x[v[k]] = wp.vec3(p[k])
            if push.shape[0] > 0:
                push[v[k]] = push[v[k]] + pushed[k]
