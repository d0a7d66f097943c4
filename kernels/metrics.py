"""Per-frame metrics, computed on the device so that one small read-back serves a frame: one generic kernel
for air triangles (2D) and air tets (3D), each element kind with its own ``air_measures`` / ``closing``."""

from typing import Any

import warp as wp

from .geometry import air_tet_c, air_triangle_c, air_triangle_grad1, air_triangle_grad2, air_triangle_grad3, tet_quality, triangle_quality

# Layout of the float metrics array: [min_quality, max_air_violation, max_distance_violation]
# and of the int one: [inverted_count, first_non_finite_particle, uncertain_count]
NO_PARTICLE = wp.constant(2147483647)
# The float filter of the exact sign check: an element whose C (float32) exceeds this fraction of the product
# of its edge lengths (Hadamard's bound on |C|) is positive for certain. The rounding of C in float32 is a few
# units of 2^-24 of that product (Shewchuk's orient bound, FMA contraction included); the rest (uncertain,
# counted in im[2]) the host decides exactly (Simulation.exact_inverted). A tet's scale: the product of its three
# edge lengths from p1.
SIGN_FILTER = wp.constant(1.0e-5)
# below this product of edge lengths float32 products may underflow: always uncertain
SIGN_FILTER_TINY = wp.constant(1.0e-30)


@wp.kernel
def reset_metrics(fm: wp.array(dtype=wp.float32), im: wp.array(dtype=wp.int32)):
    """Replica r's (thread r's) slots fm[3r:3r+3], im[3r:3r+3], and the slot after the replicas' where im has one
    (the next frame's substep bound launched with these metrics: substeps.BoundAhead, no memset of its own)."""
    r = 3 * wp.tid()
    if r == 0 and im.shape[0] % 3 == 1:
        im[im.shape[0] - 1] = 0
    fm[r] = 1.0e30
    fm[r + 1] = 0.0
    fm[r + 2] = 0.0
    im[r] = 0
    im[r + 1] = NO_PARTICLE
    im[r + 2] = 0


@wp.func
def slot(replica: wp.array(dtype=wp.int32), k: int):
    """Where element or particle k's replica keeps its metrics in fm / im: 3 * replica[k]; 0 for a single run
    (``replica`` empty)."""
    if replica.shape[0] == 0:
        return 0
    return 3 * replica[k]


@wp.func
def air_measures(t: wp.vec3i, x: wp.array(dtype=wp.vec3)):
    """An air triangle's C = 2A, its quality and the product of its edge lengths from p1 (the sign filter's
    scale: Hadamard's bound on |C|)."""
    p1, p2, p3 = x[t[0]], x[t[1]], x[t[2]]
    return air_triangle_c(p1, p2, p3), triangle_quality(p1, p2, p3), wp.length(p2 - p1) * wp.length(p3 - p1)


@wp.func
def air_measures(t: wp.vec4i, x: wp.array(dtype=wp.vec3)):
    """An air tet's C = 6V, its quality (paper eq. 4) and the product of its edge lengths from p1."""
    a, b, c, d = x[t[0]], x[t[1]], x[t[2]], x[t[3]]
    return air_tet_c(a, b, c, d), tet_quality(a, b, c, d), wp.length(b - a) * wp.length(c - a) * wp.length(d - a)


@wp.kernel
def measure_air(
    elements: wp.array(dtype=Any),
    rest_c: wp.array(dtype=wp.float32),
    c_min: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    replica: wp.array(dtype=wp.int32),
    quality: wp.array(dtype=wp.float32),
    fm: wp.array(dtype=wp.float32),
    im: wp.array(dtype=wp.int32),
):
    """Per air element (triangles or tets): its quality; the minimum quality, the inverted count (C <= 0 in
    float32), the count of elements whose sign float32 cannot decide (SIGN_FILTER) and the largest violation
    below c_min relative to rest, each in its replica's slots (``slot``)."""
    e = wp.tid()
    r = slot(replica, e)
    c, q, scale = air_measures(elements[e], x)
    quality[e] = q
    wp.atomic_min(fm, r, q)
    if c <= 0.0:
        wp.atomic_add(im, r, 1)
    if c <= SIGN_FILTER * scale or scale < SIGN_FILTER_TINY or not wp.isfinite(c):
        wp.atomic_add(im, r + 2, 1)
    violation = (c_min[e] - c) / rest_c[e]
    if violation > 0.0:
        wp.atomic_max(fm, r + 1, violation)




@wp.func
def substeps_for(frame_dt: float, c: float, rest_c: float, c_rate: float, pressed: float, face: float, speed: float, size: float,
                 travel: float):
    """Substeps that keep an air element (constraint value c, rest value rest_c, rate of change c_rate, largest
    face ``face``: c / face is its smallest height) from closing by more than ``travel`` times the largest of
    its height, its height at rest and its objects' ``size`` in one substep, and its vertices' relative
    ``speed`` from carrying one more than ``travel`` times that size (size > 0). Pressed elements (c below
    ``pressed``: contacts the constraints hold every substep) count only by the second. (Against the current
    height alone, a gap about to close would ask for ever more substeps in the frame before the contact.)"""
    n = float(0.0)
    if c > pressed and c_rate < 0.0:
        room = travel * wp.max(wp.max(c, rest_c), face * size)
        if room > 0.0:
            n = frame_dt * (-c_rate) / room
    if size > 0.0:
        n = wp.max(n, frame_dt * speed / (travel * size))
    if not wp.isfinite(n):
        return 0
    return int(wp.ceil(wp.min(n, 1.0e6)))


@wp.func
def closing(t: wp.vec3i, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), size: wp.array(dtype=wp.float32)):
    """What substeps_for reads of an air triangle: C = 2A, its rate sum grad_i . v_i, the longest edge as the
    face (so that C / face is the smallest altitude), the largest relative speed of two corners, the smallest
    size of their objects."""
    p1, p2, p3 = x[t[0]], x[t[1]], x[t[2]]
    v1, v2, v3 = v[t[0]], v[t[1]], v[t[2]]
    rate = wp.dot(air_triangle_grad1(p1, p2, p3), v1) + wp.dot(air_triangle_grad2(p1, p2, p3), v2) + wp.dot(air_triangle_grad3(p1, p2, p3), v3)
    face = wp.max(wp.max(wp.length(p2 - p1), wp.length(p3 - p2)), wp.length(p1 - p3))
    speed = wp.max(wp.max(wp.length(v2 - v1), wp.length(v3 - v2)), wp.length(v1 - v3))
    s = wp.min(wp.min(size[t[0]], size[t[1]]), size[t[2]])
    return air_triangle_c(p1, p2, p3), rate, face, speed, s


@wp.func
def closing(t: wp.vec4i, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), size: wp.array(dtype=wp.float32)):
    """The same for an air tet: C = 6V, its rate, the largest |face cross product| (twice the largest face
    area) as the face, so that C / face is the smallest height."""
    a, b, c, d = x[t[0]], x[t[1]], x[t[2]], x[t[3]]
    va, vb, vc, vd = v[t[0]], v[t[1]], v[t[2]], v[t[3]]
    gb = wp.cross(c - a, d - a)
    gc = wp.cross(d - a, b - a)
    gd = wp.cross(b - a, c - a)
    rate = wp.dot(gb, vb - va) + wp.dot(gc, vc - va) + wp.dot(gd, vd - va)
    face = wp.max(wp.max(wp.length(gb), wp.length(gc)), wp.max(wp.length(gd), wp.length(wp.cross(c - b, d - b))))
    speed = wp.max(wp.max(wp.max(wp.length(vb - va), wp.length(vc - va)), wp.max(wp.length(vd - va), wp.length(vc - vb))),
                   wp.max(wp.length(vd - vb), wp.length(vd - vc)))
    s = wp.min(wp.min(size[t[0]], size[t[1]]), wp.min(size[t[2]], size[t[3]]))
    return air_tet_c(a, b, c, d), rate, face, speed, s


@wp.kernel
def required_substeps(
    elements: wp.array(dtype=Any),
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
    """out[0] = max over the air elements (triangles or tets) of substeps_for."""
    e = wp.tid()
    c, rate, face, speed, s = closing(elements[e], x, v, size)
    wp.atomic_max(out, 0, substeps_for(frame_dt, c, rest_c[e], rate, pressed * c_min[e], face, speed, s, travel))


@wp.kernel
def measure_distances(
    pairs: wp.array(dtype=wp.vec2i),
    rest: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    replica: wp.array(dtype=wp.int32),
    fm: wp.array(dtype=wp.float32),
):
    """Largest relative edge-length error |l - l_rest| / l_rest (per replica, ``slot``)."""
    e = wp.tid()
    length = wp.length(x[pairs[e][0]] - x[pairs[e][1]])
    wp.atomic_max(fm, slot(replica, e) + 2, wp.abs(length - rest[e]) / rest[e])


@wp.kernel
def find_non_finite(
    x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), replica: wp.array(dtype=wp.int32), first: wp.array(dtype=wp.int32),
    im: wp.array(dtype=wp.int32),
):
    """Records the lowest index of a particle whose position or velocity is not finite, counted from its replica's
    first particle ``first[replica[i]]`` (a single run: ``replica`` and ``first`` empty)."""
    i = wp.tid()
    p = x[i]
    u = v[i]
    s = p[0] + p[1] + p[2] + u[0] + u[1] + u[2]
    if not wp.isfinite(s):
        if replica.shape[0] == 0:
            wp.atomic_min(im, 1, i)
        else:
            wp.atomic_min(im, 3 * replica[i] + 1, i - first[replica[i]])


# One concrete overload per element kind, picked by dimension (simulation.py, substeps.py): a launch of the
# generic kernel would resolve its overload from the arguments on every call.
measure_air_triangles = wp.overload(measure_air, {"elements": wp.array(dtype=wp.vec3i)})
measure_air_tets = wp.overload(measure_air, {"elements": wp.array(dtype=wp.vec4i)})
required_substeps_triangles = wp.overload(required_substeps, {"elements": wp.array(dtype=wp.vec3i)})
required_substeps_tets = wp.overload(required_substeps, {"elements": wp.array(dtype=wp.vec4i)})
