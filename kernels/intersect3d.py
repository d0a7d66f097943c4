"""Triangle-triangle intersection kernels (independent collision check, no use of the air mesh).

Candidates come from a ``wp.Bvh`` over float32 triangle boxes (padded outwards); each candidate
pair is tested with ``wp.intersect_tri_tri`` on float64 (``vec3d``) coordinates that are first
translated to the pair's box corner and scaled by its size, so that the test's absolute
coplanarity threshold (1e-6 on the plane distances, Moeller's ``EPSILON``) acts as a relative one.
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


@wp.func
def _pair_intersects(pts: wp.array[wp.vec3d], tris: wp.array2d[wp.int32], i: int, j: int):
    v0 = pts[tris[i, 0]]
    v1 = pts[tris[i, 1]]
    v2 = pts[tris[i, 2]]
    u0 = pts[tris[j, 0]]
    u1 = pts[tris[j, 1]]
    u2 = pts[tris[j, 2]]
    lo = wp.min(wp.min(wp.min(v0, v1), wp.min(v2, u0)), wp.min(u1, u2))
    hi = wp.max(wp.max(wp.max(v0, v1), wp.max(v2, u0)), wp.max(u1, u2))
    ext = hi - lo
    s = wp.max(wp.max(ext[0], ext[1]), ext[2])
    if s <= wp.float64(0.0):
        return 1
    inv = wp.float64(1.0) / s
    return wp.intersect_tri_tri(
        (v0 - lo) * inv, (v1 - lo) * inv, (v2 - lo) * inv, (u0 - lo) * inv, (u1 - lo) * inv, (u2 - lo) * inv
    )


@wp.func
def _accept(owner: wp.array[wp.int32], i: int, j: int, same_owner: int):
    if same_owner == 0 and owner[i] == owner[j]:
        return False
    return True


@wp.kernel
def count_tri_pairs(
    bvh: wp.uint64,
    lowers: wp.array[wp.vec3],
    uppers: wp.array[wp.vec3],
    pts: wp.array[wp.vec3d],
    tris: wp.array2d[wp.int32],
    owner: wp.array[wp.int32],
    same_owner: int,
    counts: wp.array[wp.int32],
):
    i = wp.tid()
    query = wp.bvh_query_aabb(bvh, lowers[i], uppers[i])
    j = int(0)
    n = int(0)
    while wp.bvh_query_next(query, j):
        if j > i:
            if not _shares_vertex(tris[i, 0], tris[i, 1], tris[i, 2], tris[j, 0], tris[j, 1], tris[j, 2]):
                if _accept(owner, i, j, same_owner):
                    if _pair_intersects(pts, tris, i, j) != 0:
                        n += 1
    counts[i] = n


@wp.kernel
def write_tri_pairs(
    bvh: wp.uint64,
    lowers: wp.array[wp.vec3],
    uppers: wp.array[wp.vec3],
    pts: wp.array[wp.vec3d],
    tris: wp.array2d[wp.int32],
    owner: wp.array[wp.int32],
    same_owner: int,
    offsets: wp.array[wp.int32],
    pairs: wp.array2d[wp.int32],
):
    i = wp.tid()
    query = wp.bvh_query_aabb(bvh, lowers[i], uppers[i])
    j = int(0)
    k = offsets[i]
    while wp.bvh_query_next(query, j):
        if j > i:
            if not _shares_vertex(tris[i, 0], tris[i, 1], tris[i, 2], tris[j, 0], tris[j, 1], tris[j, 2]):
                if _accept(owner, i, j, same_owner):
                    if _pair_intersects(pts, tris, i, j) != 0:
                        pairs[k, 0] = i
                        pairs[k, 1] = j
                        k += 1
