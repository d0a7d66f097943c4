"""Warp kernels of the 3D remesher's adjacency (``airmesh_warp.remesh3d_adjacency``): the face and edge keys of
the tets a round rewrote, as ``TetAdjacency.face_entries`` / ``edge_entries`` give them, one thread a tet; and
every candidate of the sorted entries (``TetAdjacency._all_candidates``), one thread walking them in key order.

Keys: a face (lo * base + mid) * base + hi of its sorted vertex ids (``remesh3d_adjacency.packed_face_keys``),
an edge lo * base + hi.
"""

import warp as wp


@wp.func
def face_key(a: wp.int64, b: wp.int64, c: wp.int64, base: wp.int64):
    lo = wp.min(wp.min(a, b), c)
    hi = wp.max(wp.max(a, b), c)
    return (lo * base + (a + b + c - lo - hi)) * base + hi


@wp.func
def edge_key(a: wp.int64, b: wp.int64, base: wp.int64):
    return wp.min(a, b) * base + wp.max(a, b)


@wp.kernel
def tet_entry_keys(rows: wp.array2d(dtype=wp.int64), m: int, base: wp.int64, face_keys: wp.array(dtype=wp.int64),
                   edge_keys: wp.array(dtype=wp.int64)):
    """Tet c of the m ``rows``: the key of its face opposite slot s at face_keys[s m + c] (slot by slot), those of
    its edges 01 02 03 12 13 23 at edge_keys[6 c ..] (tet by tet)."""
    c = wp.tid()
    t0 = rows[c, 0]
    t1 = rows[c, 1]
    t2 = rows[c, 2]
    t3 = rows[c, 3]
    face_keys[c] = face_key(t1, t2, t3, base)
    face_keys[m + c] = face_key(t0, t2, t3, base)
    face_keys[2 * m + c] = face_key(t0, t1, t3, base)
    face_keys[3 * m + c] = face_key(t0, t1, t2, base)
    e = 6 * c
    edge_keys[e] = edge_key(t0, t1, base)
    edge_keys[e + 1] = edge_key(t0, t2, base)
    edge_keys[e + 2] = edge_key(t0, t3, base)
    edge_keys[e + 3] = edge_key(t1, t2, base)
    edge_keys[e + 4] = edge_key(t1, t3, base)
    edge_keys[e + 5] = edge_key(t2, t3, base)


@wp.func
def skip_below(sorted_keys: wp.array(dtype=wp.int64), count: int, at: int, key: wp.int64):
    """The first place from ``at`` on where the sorted ``sorted_keys`` (their first ``count``) reach ``key``: the
    protected keys walked along the increasing candidate keys (a binary search each costs more)."""
    p = at
    while p < count and sorted_keys[p] < key:
        p += 1
    return p


@wp.kernel
def face_candidates(keys: wp.array(dtype=wp.int64), owner: wp.array(dtype=wp.int64), n: int, guarded: wp.array(dtype=wp.int64),
                    num_guarded: int, pairs: wp.array2d(dtype=wp.int64), pair_keys: wp.array(dtype=wp.int64),
                    count: wp.array(dtype=wp.int32)):
    """One thread: the candidate pairs of the sorted face entries, in key order (TetAdjacency._all_candidates:
    each two consecutive owners of a key, unless the face is among the sorted ``guarded``, the protected ones);
    their number in count[0]."""
    m = int(0)
    g = int(0)
    for i in range(n - 1):
        k = keys[i]
        if keys[i + 1] == k:
            g = skip_below(guarded, num_guarded, g, k)
            if g >= num_guarded or guarded[g] != k:
                pairs[m, 0] = owner[i]
                pairs[m, 1] = owner[i + 1]
                pair_keys[m] = k
                m += 1
    count[0] = m


@wp.kernel
def ring_candidates(keys: wp.array(dtype=wp.int64), owner: wp.array(dtype=wp.int64), n: int, guarded: wp.array(dtype=wp.int64),
                    num_guarded: int, base: wp.int64, max_ring: int, ends: wp.array2d(dtype=wp.int64),
                    ring_keys: wp.array(dtype=wp.int64), degree: wp.array(dtype=wp.int64), tets: wp.array2d(dtype=wp.int64),
                    count: wp.array(dtype=wp.int32)):
    """One thread: the candidate edges of the sorted edge entries, in key order (TetAdjacency._rings_of of every
    run: in 2 to max_ring tets, not protected; ends, key, degree, tets padded with -1); their number in count[0]."""
    m = int(0)
    g = int(0)
    start = int(0)
    while start < n:
        k = keys[start]
        end = start + 1
        while end < n and keys[end] == k:
            end += 1
        size = end - start
        if size >= 2 and size <= max_ring:
            g = skip_below(guarded, num_guarded, g, k)
            if g >= num_guarded or guarded[g] != k:
                lo = k // base
                ends[m, 0] = lo
                ends[m, 1] = k - lo * base
                ring_keys[m] = k
                degree[m] = wp.int64(size)
                for s in range(max_ring):
                    if s < size:
                        tets[m, s] = owner[start + s]
                    else:
                        tets[m, s] = wp.int64(-1)
                m += 1
        start = end
    count[0] = m
