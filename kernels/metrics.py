"""Per-frame metrics, computed on the device so that one small read-back serves a frame."""

import warp as wp

from .geometry import air_triangle_c, triangle_quality

# Layout of the float metrics array: [min_quality, max_air_violation, max_distance_violation]
# and of the int one: [inverted_count, first_non_finite_particle]
NO_PARTICLE = wp.constant(2147483647)


@wp.kernel
def reset_metrics(fm: wp.array(dtype=wp.float32), im: wp.array(dtype=wp.int32)):
    fm[0] = 1.0e30
    fm[1] = 0.0
    fm[2] = 0.0
    im[0] = 0
    im[1] = NO_PARTICLE


@wp.func
def record_air_element(
    e: int, c: float, q: float, rest_c: wp.array(dtype=wp.float32), c_min: wp.array(dtype=wp.float32),
    quality: wp.array(dtype=wp.float32), fm: wp.array(dtype=wp.float32), im: wp.array(dtype=wp.int32),
):
    """Adds air element e (constraint value c, quality q) to the frame's metrics: its quality, the minimum
    quality, the inverted count (c <= 0) and the largest violation below c_min relative to rest."""
    quality[e] = q
    wp.atomic_min(fm, 0, q)
    if c <= 0.0:
        wp.atomic_add(im, 0, 1)
    violation = (c_min[e] - c) / rest_c[e]
    if violation > 0.0:
        wp.atomic_max(fm, 1, violation)


@wp.kernel
def measure_air_triangles(
    tris: wp.array(dtype=wp.vec3i),
    rest_c: wp.array(dtype=wp.float32),
    c_min: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    quality: wp.array(dtype=wp.float32),
    fm: wp.array(dtype=wp.float32),
    im: wp.array(dtype=wp.int32),
):
    """Inverted count (C <= 0), minimum quality and the largest violation below c_min relative to rest."""
    e = wp.tid()
    t = tris[e]
    p1 = x[t[0]]
    p2 = x[t[1]]
    p3 = x[t[2]]
    c = air_triangle_c(p1, p2, p3)
    q = triangle_quality(p1, p2, p3)
    record_air_element(e, c, q, rest_c, c_min, quality, fm, im)


@wp.kernel
def measure_distances(
    pairs: wp.array(dtype=wp.vec2i),
    rest: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    fm: wp.array(dtype=wp.float32),
):
    """Largest relative edge-length error |l - l_rest| / l_rest."""
    e = wp.tid()
    length = wp.length(x[pairs[e][0]] - x[pairs[e][1]])
    wp.atomic_max(fm, 2, wp.abs(length - rest[e]) / rest[e])


@wp.kernel
def find_non_finite(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), im: wp.array(dtype=wp.int32)):
    """Records the lowest index of a particle whose position or velocity is not finite."""
    i = wp.tid()
    p = x[i]
    u = v[i]
    s = p[0] + p[1] + p[2] + u[0] + u[1] + u[2]
    if not wp.isfinite(s):
        wp.atomic_min(im, 1, i)
