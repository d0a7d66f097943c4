"""Per-frame metrics of the 3D air mesh (same layout of ``fm`` / ``im`` as ``kernels/metrics.py``),
and the nested-layer order check."""

import warp as wp

from .geometry import air_tet_c, tet_quality
from .metrics import record_air_element, substeps_for


@wp.kernel
def measure_air_tets(
    tets: wp.array(dtype=wp.vec4i),
    rest_c: wp.array(dtype=wp.float32),
    c_min: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    quality: wp.array(dtype=wp.float32),
    fm: wp.array(dtype=wp.float32),
    im: wp.array(dtype=wp.int32),
):
    """Inverted count (C <= 0), minimum tet quality (paper eq. 4) and the largest violation below c_min
    relative to rest."""
    e = wp.tid()
    t = tets[e]
    p1 = x[t[0]]
    p2 = x[t[1]]
    p3 = x[t[2]]
    p4 = x[t[3]]
    c = air_tet_c(p1, p2, p3, p4)
    q = tet_quality(p1, p2, p3, p4)
    scale = wp.length(p2 - p1) * wp.length(p3 - p1) * wp.length(p4 - p1)
    record_air_element(e, c, q, scale, rest_c, c_min, quality, fm, im)


@wp.kernel
def required_substeps_tets(
    tets: wp.array(dtype=wp.vec4i),
    rest_c: wp.array(dtype=wp.float32),
    c_min: wp.array(dtype=wp.float32),
    pressed: float,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    size: wp.array(dtype=wp.float32),
    frame_dt: float,
    travel: float,
    out: wp.array(dtype=wp.int32),
):
    """The 3D required_substeps_triangles: C = 6V, its rate sum grad_i . v_i, the largest |face cross
    product| (twice the largest face area) as the face, so that C / face is the smallest height."""
    e = wp.tid()
    t = tets[e]
    a = x[t[0]]
    b = x[t[1]]
    c = x[t[2]]
    d = x[t[3]]
    va = v[t[0]]
    vb = v[t[1]]
    vc = v[t[2]]
    vd = v[t[3]]
    gb = wp.cross(c - a, d - a)
    gc = wp.cross(d - a, b - a)
    gd = wp.cross(b - a, c - a)
    rate = wp.dot(gb, vb - va) + wp.dot(gc, vc - va) + wp.dot(gd, vd - va)
    face = wp.max(wp.max(wp.length(gb), wp.length(gc)), wp.max(wp.length(gd), wp.length(wp.cross(c - b, d - b))))
    speed = wp.max(wp.max(wp.max(wp.length(vb - va), wp.length(vc - va)), wp.max(wp.length(vd - va), wp.length(vc - vb))),
                   wp.max(wp.length(vd - vb), wp.length(vd - vc)))
    s = wp.min(wp.min(size[t[0]], size[t[1]]), wp.min(size[t[2]], size[t[3]]))
    wp.atomic_max(out, 0, substeps_for(frame_dt, air_tet_c(a, b, c, d), rest_c[e], rate, pressed * c_min[e], face, speed, s, travel))


@wp.kernel
def count_points_not_inside(
    mesh: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    ids: wp.array(dtype=wp.int32),
    max_dist: float,
    count: wp.array(dtype=wp.int32),
):
    """Counts the points x[ids[k]] that are not inside the closed mesh (winding number below 1/2)."""
    k = wp.tid()
    q = wp.mesh_query_point_sign_winding_number(mesh, x[ids[k]], max_dist, 2.0, 0.5)
    if not q.result or q.sign >= 0.0:
        wp.atomic_add(count, 0, 1)


@wp.kernel
def count_points_off_side(
    mesh: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    ids: wp.array(dtype=wp.int32),
    expected: wp.array(dtype=wp.float32),
    max_dist: float,
    count: wp.array(dtype=wp.int32),
):
    """Counts the points x[ids[k]] not on the side ``expected[k]`` (+1 / -1) of an open surface, by the
    normal of its closest point (0 in ``expected``: not checked)."""
    k = wp.tid()
    if expected[k] != 0.0:
        q = wp.mesh_query_point_sign_normal(mesh, x[ids[k]], max_dist)
        if not q.result or q.sign * expected[k] <= 0.0:
            wp.atomic_add(count, 0, 1)
