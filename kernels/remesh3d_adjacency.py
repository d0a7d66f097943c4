"""Warp kernels of the 3D remesher's adjacency (``airmesh_warp.remesh3d_adjacency``): the face and edge keys of
the tets a round rewrote, as ``TetAdjacency.face_entries`` / ``edge_entries`` give them, one thread a tet.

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
