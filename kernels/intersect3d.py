"""Broad phase of the independent triangle-triangle intersection check (no use of the air mesh).

:func:`collect_candidate_pairs` queries a ``wp.Bvh`` over the triangles' (outward-padded, float32)
boxes with each triangle's own box and emits EVERY pair ``(i, j)``, ``i < j``, whose boxes overlap
(closed test), that shares no vertex and passes the owner filter. No geometric decision is taken
here: the exact narrow phase runs on the host (``airmesh_warp.intersections3d``). Pairs go to
``pairs[k]`` for ``k = atomic_add(count, 0, 1)`` while ``k < capacity``; ``count[0]`` ends as the
total number of candidates, so the caller reruns with a larger buffer when it exceeds the capacity
(the order of the rows is arbitrary on CUDA; the caller sorts).
"""

import warp as wp


@wp.func
def _shares_vertex(a0: int, a1: int, a2: int, b0: int, b1: int, b2: int):
    if a0 == b0 or a0 == b1 or a0 == b2:
        return True
    if a1 == b0 or a1 == b1 or a1 == b2:
        return True
    if a2 == b0 or a2 == b1 or a2 == b2:
        return True
    return False


@wp.kernel
def collect_candidate_pairs(
    bvh: wp.uint64,
    lowers: wp.array[wp.vec3],
    uppers: wp.array[wp.vec3],
    tris: wp.array2d[wp.int32],
    owner: wp.array[wp.int32],
    same_owner: int,
    capacity: int,
    count: wp.array[wp.int32],
    pairs: wp.array2d[wp.int32],
):
    i = wp.tid()
    a0 = tris[i, 0]
    a1 = tris[i, 1]
    a2 = tris[i, 2]
    oi = owner[i]
    query = wp.bvh_query_aabb(bvh, lowers[i], uppers[i])
    j = int(0)
    while wp.bvh_query_next(query, j):
        if j > i:
            if same_owner != 0 or owner[j] != oi:
                if not _shares_vertex(a0, a1, a2, tris[j, 0], tris[j, 1], tris[j, 2]):
                    k = wp.atomic_add(count, 0, 1)
                    if k < capacity:
                        pairs[k, 0] = i
                        pairs[k, 1] = j
