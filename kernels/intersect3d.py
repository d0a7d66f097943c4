"""Broad phase and certified "apart" filter of the independent triangle-triangle intersection check.

:func:`collect_undecided_pairs` queries a ``wp.Bvh`` over the triangles' (outward-padded, float32)
boxes with each triangle's own box: of the pairs ``(i, j)``, ``i < j``, whose boxes overlap (closed
test), that share no vertex and pass the owner filter, it emits every one with ``prefilter = 0`` (the
reference path), and with ``prefilter = 1`` those a float64 filter cannot prove apart: a pair is dropped
only when a separating axis is CERTIFIED (:func:`certainly_apart`), so every dropped pair is one the
exact narrow phase (``airmesh_warp.geometry.intersections3d``, host) would also call apart. It writes ``pairs[k]`` for ``k = atomic_add(count, 0, 1)`` while ``k < capacity``;
``count[0]`` ends as the total, so the caller reruns with a larger buffer when it exceeds the
capacity (the order of the rows is arbitrary on CUDA; the caller sorts).
"""

import warp as wp

# No FMA contraction in this module: the filter's error bound below is the textbook one for
# separately rounded operations (a fused multiply-add only removes roundings, so the bound would
# hold anyway; this keeps CPU and CUDA bit-identical).
wp.set_module_options({"fuse_fp": False})

# The filter's bound: 16 u (u = 2**-53) times the largest |n|.|d| sum, plus an absolute 2**-999.
SEP_REL = wp.constant(wp.float64(2.0**-49))
SEP_ABS = wp.constant(wp.float64(2.0**-999))
# Coordinates up to 2**200 in magnitude: no intermediate below can overflow (see certainly_apart).
COORD_MAX = wp.constant(wp.float64(2.0**200))


@wp.func
def _shares_vertex(a0: int, a1: int, a2: int, b0: int, b1: int, b2: int):
    if a0 == b0 or a0 == b1 or a0 == b2:
        return True
    if a1 == b0 or a1 == b1 or a1 == b2:
        return True
    if a2 == b0 or a2 == b1 or a2 == b2:
        return True
    return False


@wp.func
def _in_range(p: wp.vec3d):
    # written so that NaN fails too
    return wp.abs(p[0]) <= COORD_MAX and wp.abs(p[1]) <= COORD_MAX and wp.abs(p[2]) <= COORD_MAX


@wp.func
def _proj(n: wp.vec3d, d: wp.vec3d):
    """fl(n.d) (left to right) and fl(|n0||d0| + |n1||d1| + |n2||d2|)."""
    s = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
    m = wp.abs(n[0]) * wp.abs(d[0]) + wp.abs(n[1]) * wp.abs(d[1]) + wp.abs(n[2]) * wp.abs(d[2])
    return s, m


@wp.func
def _separates(n: wp.vec3d, a1: wp.vec3d, a2: wp.vec3d, b0: wp.vec3d, b1: wp.vec3d, b2: wp.vec3d):
    """Certified: along ``n`` all of A lies strictly below all of B, or strictly above.

    Arguments are the rounded differences ``d = fl(v - A0)`` (A0 itself projects to exactly 0).
    Error of one projection against t(v) = n.(v - A0) (exact, for the float vector n, which needs
    no accuracy: any n that separates proves the closed triangles disjoint): one rounding in d and
    three in the dot product give |fl(s) - t| <= (u + g3 (1 + u)) sum |n_k||v_k - A0_k|, g3 = 3u/(1-3u),
    i.e. <= 4.01 u m with m = fl(sum |n_k||d_k|); underflow adds at most a few 2**-1075 (sums that
    underflow are exact). Two projections and the rounding of the final difference and bound stay
    below 16 u max(m) + 2**-999 (a factor 2 of slack). No overflow: |coordinates| <= 2**200 makes
    |d| <= 2**202, |n| < 2**609 (an in-plane axis) and |s|, m < 2**812, so no NaN either.
    """
    sa1, ma1 = _proj(n, a1)
    sa2, ma2 = _proj(n, a2)
    sb0, mb0 = _proj(n, b0)
    sb1, mb1 = _proj(n, b1)
    sb2, mb2 = _proj(n, b2)
    lo_a = wp.min(wp.float64(0.0), wp.min(sa1, sa2))
    hi_a = wp.max(wp.float64(0.0), wp.max(sa1, sa2))
    lo_b = wp.min(sb0, wp.min(sb1, sb2))
    hi_b = wp.max(sb0, wp.max(sb1, sb2))
    mm = wp.max(wp.max(ma1, ma2), wp.max(mb0, wp.max(mb1, mb2)))
    err = SEP_REL * mm + SEP_ABS
    return lo_b - hi_a > err or lo_a - hi_b > err


@wp.func
def certainly_apart(A0: wp.vec3d, A1: wp.vec3d, A2: wp.vec3d, B0: wp.vec3d, B1: wp.vec3d, B2: wp.vec3d):
    """True only when the closed triangles are certainly disjoint (False: undecided).

    Separating axis candidates, cheapest and most often decisive first: the two normals (stacked
    layers), the in-plane edge normals (neighbours in one nearly flat sheet), the 9 edge-edge
    cross products (crossing, non-coplanar triangles).
    """
    if not (_in_range(A0) and _in_range(A1) and _in_range(A2) and _in_range(B0) and _in_range(B1) and _in_range(B2)):
        return False
    a1 = A1 - A0
    a2 = A2 - A0
    b0 = B0 - A0
    b1 = B1 - A0
    b2 = B2 - A0
    ea0 = a1
    ea1 = a2 - a1
    ea2 = -a2
    eb0 = b1 - b0
    eb1 = b2 - b1
    eb2 = b0 - b2
    na = wp.cross(ea0, a2)
    nb = wp.cross(eb0, b2 - b0)
    if _separates(na, a1, a2, b0, b1, b2) or _separates(nb, a1, a2, b0, b1, b2):
        return True
    if _separates(wp.cross(na, ea0), a1, a2, b0, b1, b2) or _separates(wp.cross(na, ea1), a1, a2, b0, b1, b2):
        return True
    if _separates(wp.cross(na, ea2), a1, a2, b0, b1, b2) or _separates(wp.cross(nb, eb0), a1, a2, b0, b1, b2):
        return True
    if _separates(wp.cross(nb, eb1), a1, a2, b0, b1, b2) or _separates(wp.cross(nb, eb2), a1, a2, b0, b1, b2):
        return True
    for k in range(3):
        ea = ea0
        if k == 1:
            ea = ea1
        elif k == 2:
            ea = ea2
        if _separates(wp.cross(ea, eb0), a1, a2, b0, b1, b2) or _separates(wp.cross(ea, eb1), a1, a2, b0, b1, b2):
            return True
        if _separates(wp.cross(ea, eb2), a1, a2, b0, b1, b2):
            return True
    return False


@wp.func
def emit_pair(count: wp.array[wp.int32], pairs: wp.array2d[wp.int32], capacity: int, i: int, j: int):
    """Appends the pair (i, j) at ``atomic_add(count, 0, 1)`` while it fits; ``count[0]`` ends as the total."""
    k = wp.atomic_add(count, 0, 1)
    if k < capacity:
        pairs[k, 0] = i
        pairs[k, 1] = j


@wp.kernel
def collect_undecided_pairs(
    bvh: wp.uint64,
    lowers: wp.array[wp.vec3],
    uppers: wp.array[wp.vec3],
    tris: wp.array2d[wp.int32],
    owner: wp.array[wp.int32],
    x: wp.array[wp.vec3d],
    same_owner: int,
    prefilter: int,
    capacity: int,
    count: wp.array[wp.int32],
    pairs: wp.array2d[wp.int32],
):
    i = wp.tid()
    a0 = tris[i, 0]
    a1 = tris[i, 1]
    a2 = tris[i, 2]
    oi = owner[i]
    A0 = x[a0]
    A1 = x[a1]
    A2 = x[a2]
    query = wp.bvh_query_aabb(bvh, lowers[i], uppers[i])
    j = int(0)
    while wp.bvh_query_next(query, j):
        if j > i:
            if same_owner != 0 or owner[j] != oi:
                b0 = tris[j, 0]
                b1 = tris[j, 1]
                b2 = tris[j, 2]
                if not _shares_vertex(a0, a1, a2, b0, b1, b2):
                    if prefilter == 0 or not certainly_apart(A0, A1, A2, x[b0], x[b1], x[b2]):
                        emit_pair(count, pairs, capacity, i, j)


@wp.kernel
def boxes_and_float64(
    x: wp.array[wp.vec3],
    tris: wp.array2d[wp.int32],
    lowers: wp.array[wp.vec3],
    uppers: wp.array[wp.vec3],
    x64: wp.array[wp.vec3d],
    count: wp.array[wp.int32],
):
    """One launch of max(vertices, triangles) threads: thread t converts vertex t to float64 (exact), sets
    ``count[1] = 1`` when a coordinate is not finite, and writes triangle t's box (exact: the min and max of
    float32 coordinates need no rounding)."""
    t = wp.tid()
    if t < x.shape[0]:
        p = x[t]
        if not (wp.isfinite(p[0]) and wp.isfinite(p[1]) and wp.isfinite(p[2])):
            count[1] = 1
        x64[t] = wp.vec3d(wp.float64(p[0]), wp.float64(p[1]), wp.float64(p[2]))
    if t < tris.shape[0]:
        p0 = x[tris[t, 0]]
        p1 = x[tris[t, 1]]
        p2 = x[tris[t, 2]]
        lowers[t] = wp.min(p0, wp.min(p1, p2))
        uppers[t] = wp.max(p0, wp.max(p1, p2))
