"""Broad phase and certified "apart" filter of the independent 2D segment-segment intersection check.

:func:`collect_undecided_segment_pairs` queries a ``wp.Bvh`` over the segments' boxes (float32 x and y,
exact for float32 positions; z is the segment's group, so that the replicas of a batch, which overlap in
space, never meet) with each segment's own box: of the pairs ``(i, j)``, ``i < j``, whose boxes overlap
(closed test) and that pass the owner rule of ``geometry/intersections.py``, it emits those a float64
separating-axis filter cannot prove apart. A pair is dropped only when a separating axis is CERTIFIED
(:func:`segments_certainly_apart`), so every dropped pair is one the exact test on the host would also call
apart; the host decides the emitted ones exactly. It writes ``pairs[k]`` for ``k = atomic_add(count, 0, 1)``
while ``k < capacity``; ``count[0]`` ends as the total, so the caller reruns with a larger buffer when it
exceeds the capacity (the order of the rows is arbitrary on CUDA; the caller sorts).
"""

import warp as wp

from .intersect3d import COORD_MAX, SEP_ABS, SEP_REL, emit_pair

# As in intersect3d.py: the error bound is the one for separately rounded operations.
wp.set_module_options({"fuse_fp": False})

# a segment that is not checked (its group not wanted, or a coordinate not finite) parks its box here, below
# every checked group's z (0, 1, 2, ...), so that no query meets it and the tree's bounds stay finite
PARKED_Z = wp.constant(-1.0)


@wp.func
def _in_range(p: wp.vec2d):
    # written so that NaN fails too
    return wp.abs(p[0]) <= COORD_MAX and wp.abs(p[1]) <= COORD_MAX


@wp.func
def _proj(n: wp.vec2d, d: wp.vec2d):
    """fl(n.d) and fl(|n0||d0| + |n1||d1|)."""
    s = n[0] * d[0] + n[1] * d[1]
    m = wp.abs(n[0]) * wp.abs(d[0]) + wp.abs(n[1]) * wp.abs(d[1])
    return s, m


@wp.func
def _separates(n: wp.vec2d, a1: wp.vec2d, b0: wp.vec2d, b1: wp.vec2d):
    """Certified: along ``n`` segment A (0 and ``a1``) lies strictly below segment B (``b0``, ``b1``), or
    strictly above. Arguments are the rounded differences ``d = fl(v - A0)``.

    One projection's error against the exact n.(v - A0): one rounding in each component of d, two products
    and one sum, at most (u + g2 (1 + u)) sum |n_k||v_k - A0_k| <= 3.01 u m, m = fl(sum |n_k||d_k|), plus a
    few 2**-1075 of underflow. The bound used, 16 u max(m) + 2**-999 for the difference of two projections,
    is intersect3d.py's (it covers that with room to spare). No overflow: |coordinates| <= 2**200.
    """
    sa1, ma1 = _proj(n, a1)
    sb0, mb0 = _proj(n, b0)
    sb1, mb1 = _proj(n, b1)
    lo_a = wp.min(wp.float64(0.0), sa1)
    hi_a = wp.max(wp.float64(0.0), sa1)
    lo_b = wp.min(sb0, sb1)
    hi_b = wp.max(sb0, sb1)
    err = SEP_REL * wp.max(ma1, wp.max(mb0, mb1)) + SEP_ABS
    return lo_b - hi_a > err or lo_a - hi_b > err


@wp.func
def segments_certainly_apart(A0: wp.vec2d, A1: wp.vec2d, B0: wp.vec2d, B1: wp.vec2d):
    """True only when the closed segments are certainly disjoint (False: undecided).

    Axes: each segment's normal (crossing or side by side) and direction (collinear, end to end); any
    vector that separates proves the segments disjoint, so the rounded axes need no accuracy.
    """
    if not (_in_range(A0) and _in_range(A1) and _in_range(B0) and _in_range(B1)):
        return False
    a1 = A1 - A0
    b0 = B0 - A0
    b1 = B1 - A0
    eb = b1 - b0
    if _separates(wp.vec2d(-a1[1], a1[0]), a1, b0, b1) or _separates(wp.vec2d(-eb[1], eb[0]), a1, b0, b1):
        return True
    return _separates(a1, a1, b0, b1) or _separates(eb, a1, b0, b1)


@wp.kernel
def segment_boxes(
    x: wp.array[wp.vec3],
    segments: wp.array2d[wp.int32],
    group: wp.array[wp.int32],
    wanted: wp.array[wp.int32],
    lowers: wp.array[wp.vec3],
    uppers: wp.array[wp.vec3],
    flags: wp.array[wp.int32],
):
    """Per segment: its box (exact: min and max of float32 coordinates), at z = its group; a segment of a
    group not wanted, or with a coordinate that is not finite (then ``flags[1 + group] = 1``), parks its box."""
    s = wp.tid()
    g = group[s]
    p = x[segments[s, 0]]
    q = x[segments[s, 1]]
    finite = wp.isfinite(p[0]) and wp.isfinite(p[1]) and wp.isfinite(q[0]) and wp.isfinite(q[1])
    if wanted[g] == 0 or not finite:
        if wanted[g] != 0:
            flags[1 + g] = 1
        lowers[s] = wp.vec3(0.0, 0.0, PARKED_Z)
        uppers[s] = wp.vec3(0.0, 0.0, PARKED_Z)
        return
    z = float(g)
    lowers[s] = wp.vec3(wp.min(p[0], q[0]), wp.min(p[1], q[1]), z)
    uppers[s] = wp.vec3(wp.max(p[0], q[0]), wp.max(p[1], q[1]), z)


@wp.func
def _point(x: wp.array[wp.vec3], v: int):
    p = x[v]
    return wp.vec2d(wp.float64(p[0]), wp.float64(p[1]))  # float32 -> float64: exact


@wp.kernel
def collect_undecided_segment_pairs(
    bvh: wp.uint64,
    lowers: wp.array[wp.vec3],
    uppers: wp.array[wp.vec3],
    segments: wp.array2d[wp.int32],
    owner: wp.array[wp.int32],
    thin: wp.array[wp.int32],
    x: wp.array[wp.vec3],
    prefilter: int,
    capacity: int,
    count: wp.array[wp.int32],
    pairs: wp.array2d[wp.int32],
):
    i = wp.tid()
    lo = lowers[i]
    if lo[2] < 0.0:  # parked
        return
    a0 = segments[i, 0]
    a1 = segments[i, 1]
    oi = owner[i]
    A0 = _point(x, a0)
    A1 = _point(x, a1)
    query = wp.bvh_query_aabb(bvh, lo, uppers[i])
    j = int(0)
    while wp.bvh_query_next(query, j):
        if j > i:
            b0 = segments[j, 0]
            b1 = segments[j, 1]
            # the owner rule: one owner's segments meet only within a thin owner (a strand), and not where
            # they share a vertex (its neighbours)
            keep = owner[j] != oi
            if not keep and thin[oi] != 0:
                keep = not (a0 == b0 or a0 == b1 or a1 == b0 or a1 == b1)
            if keep:
                if prefilter == 0 or not segments_certainly_apart(A0, A1, _point(x, b0), _point(x, b1)):
                    emit_pair(count, pairs, capacity, i, j)
