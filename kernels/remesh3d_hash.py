"""Warp CPU kernels of the 3D remesher's hashed adjacency (``airmesh_warp.remesh3d_hash``): open-addressing tables
face key -> tets and edge key -> tets, edited in place by a round's rewritten tets, and the candidate rows (one a
table slot) of the faces and edges whose tets changed.

A table slot: its key (-1: empty; a key stays once put in, with no tets where they went: no tombstones) and a row
of int32 (one or two cache lines: count, stamp of the last round that touched it, whether the key is protected, then
its tets in the order they came: a tet that goes is taken out, the others keep their order, the order the sorted
entries of ``remesh3d_adjacency`` keep). The edits run as one thread: a round's must come in order (the order of a
key's tets fixes the flips).
"""

import warp as wp

from .remesh3d_adjacency import edge_key, face_key

# status bits (status[0]): a slot's tets outgrew its row; the table is more than three quarters full of keys; a tet to take
# out was not there
OVERFLOW = wp.constant(1)
CROWDED = wp.constant(2)
MISSING = wp.constant(4)
# a slot's row: its count, stamp, guard (protected), then its tets
COUNT = wp.constant(0)
STAMP = wp.constant(1)
GUARD = wp.constant(2)
FIRST = wp.constant(3)


@wp.func
def slot_of(keys: wp.array(dtype=wp.int64), mask: wp.int64, key: wp.int64):
    """The slot holding ``key``, or the empty slot where it would go (linear probing; splitmix64's mixing, so that
    the packed keys' low bits spread)."""
    h = wp.uint64(key)
    h = (h ^ (h >> wp.uint64(30))) * ((wp.uint64(0xBF58476D) << wp.uint64(32)) | wp.uint64(0x1CE4E5B9))
    h = (h ^ (h >> wp.uint64(27))) * ((wp.uint64(0x94D049BB) << wp.uint64(32)) | wp.uint64(0x133111EB))
    h = h ^ (h >> wp.uint64(31))
    s = wp.int64(h & wp.uint64(mask))
    while keys[s] != key and keys[s] != wp.int64(-1):
        s = (s + wp.int64(1)) & mask
    return s


@wp.func
def touch(rows: wp.array2d(dtype=wp.int32), s: wp.int64, round_id: int, dirty: wp.array(dtype=wp.int64),
          num_dirty: wp.array(dtype=wp.int32), which: int):
    """Slot s listed once a round among the dirty slots (num_dirty[which] of them)."""
    if rows[s, STAMP] != round_id:
        rows[s, STAMP] = round_id
        dirty[num_dirty[which]] = s
        num_dirty[which] = num_dirty[which] + 1


@wp.func
def take_out(keys: wp.array(dtype=wp.int64), rows: wp.array2d(dtype=wp.int32), mask: wp.int64, key: wp.int64, tet: int):
    """Tet ``tet`` taken out of key's slot (the others keep their order); the slot, or -1 where it was not there."""
    s = slot_of(keys, mask, key)
    if keys[s] != key:
        return wp.int64(-1)
    end = FIRST + rows[s, COUNT]
    j = int(FIRST)
    while j < end and rows[s, j] != tet:
        j += 1
    if j == end:
        return wp.int64(-1)
    while j < end - 1:
        rows[s, j] = rows[s, j + 1]
        j += 1
    rows[s, COUNT] = end - 1 - FIRST
    return s


@wp.func
def put_key(keys: wp.array(dtype=wp.int64), rows: wp.array2d(dtype=wp.int32), used: wp.array(dtype=wp.int32), which: int,
            mask: wp.int64, key: wp.int64, status: wp.array(dtype=wp.int32)):
    """key's slot (the key put in where new, with no tets)."""
    s = slot_of(keys, mask, key)
    if keys[s] != key:
        keys[s] = key
        rows[s, COUNT] = 0
        used[which] = used[which] + 1
        if wp.int64(4 * used[which]) > wp.int64(3) * mask:
            status[0] = status[0] | CROWDED
    return s


@wp.func
def put_in(keys: wp.array(dtype=wp.int64), rows: wp.array2d(dtype=wp.int32), used: wp.array(dtype=wp.int32), which: int,
           mask: wp.int64, key: wp.int64, tet: int, status: wp.array(dtype=wp.int32)):
    """Tet ``tet`` put in after key's others (the key put in where new); its slot."""
    s = put_key(keys, rows, used, which, mask, key, status)
    n = rows[s, COUNT]
    if FIRST + n >= rows.shape[1]:
        status[0] = status[0] | OVERFLOW
    else:
        rows[s, FIRST + n] = tet
        rows[s, COUNT] = n + 1
    return s


@wp.func
def tet_face(t0: wp.int64, t1: wp.int64, t2: wp.int64, t3: wp.int64, f: int, base: wp.int64):
    """The key of the face opposite slot f."""
    if f == 0:
        return face_key(t1, t2, t3, base)
    if f == 1:
        return face_key(t0, t2, t3, base)
    if f == 2:
        return face_key(t0, t1, t3, base)
    return face_key(t0, t1, t2, base)


@wp.func
def tet_edge(t0: wp.int64, t1: wp.int64, t2: wp.int64, t3: wp.int64, e: int, base: wp.int64):
    """The key of edge e (01 02 03 12 13 23)."""
    if e == 0:
        return edge_key(t0, t1, base)
    if e == 1:
        return edge_key(t0, t2, base)
    if e == 2:
        return edge_key(t0, t3, base)
    if e == 3:
        return edge_key(t1, t2, base)
    if e == 4:
        return edge_key(t1, t3, base)
    return edge_key(t2, t3, base)


@wp.func
def face_row(s: wp.int64, rows: wp.array2d(dtype=wp.int32), live: wp.array(dtype=wp.uint8), pairs: wp.array2d(dtype=wp.int32),
             gains: wp.array(dtype=float)):
    """The pair candidate of face slot s made again: live where the face has two tets and is not protected (a
    folded face, with three tets or more, is none), its tets in their order; its gain reset. Whether it is live."""
    live[s] = wp.uint8(0)
    gains[s] = 0.0
    if rows[s, COUNT] == 2 and rows[s, GUARD] == 0:
        live[s] = wp.uint8(1)
        pairs[s, 0] = rows[s, FIRST]
        pairs[s, 1] = rows[s, FIRST + 1]
        return True
    return False


@wp.func
def edge_row(s: wp.int64, keys: wp.array(dtype=wp.int64), rows: wp.array2d(dtype=wp.int32), base: wp.int64, max_ring: int,
             live: wp.array(dtype=wp.uint8), ends: wp.array2d(dtype=wp.int32), degree: wp.array(dtype=wp.int32),
             ring_tets: wp.array2d(dtype=wp.int32), gains: wp.array(dtype=float), walked: wp.array(dtype=wp.int32)):
    """The ring candidate of edge slot s made again: live where the edge is in 2 to max_ring tets and not
    protected, its ends, degree and tets (padded with -1); its gain and walk reset (RING_UNWALKED). Whether it
    is live."""
    n = rows[s, COUNT]
    live[s] = wp.uint8(0)
    gains[s] = 0.0
    walked[s] = 0
    if n < 2 or n > max_ring or rows[s, GUARD] != 0:
        return False
    live[s] = wp.uint8(1)
    k = keys[s]
    lo = k // base
    ends[s, 0] = int(lo)
    ends[s, 1] = int(k - lo * base)
    degree[s] = n
    for j in range(max_ring):
        if j < n:
            ring_tets[s, j] = rows[s, FIRST + j]
        else:
            ring_tets[s, j] = -1
    return True


@wp.struct
class Tables:
    """The two tables, the candidates kept on their slots, and the counters the kernels share."""

    face_keys: wp.array(dtype=wp.int64)
    face_rows: wp.array2d(dtype=wp.int32)
    face_mask: wp.int64
    edge_keys: wp.array(dtype=wp.int64)
    edge_rows: wp.array2d(dtype=wp.int32)
    edge_mask: wp.int64
    pair_live: wp.array(dtype=wp.uint8)
    pairs: wp.array2d(dtype=wp.int32)
    pair_gains: wp.array(dtype=float)
    ring_live: wp.array(dtype=wp.uint8)
    ring_ends: wp.array2d(dtype=wp.int32)
    ring_degree: wp.array(dtype=wp.int32)
    ring_tets: wp.array2d(dtype=wp.int32)
    ring_gains: wp.array(dtype=float)
    ring_walked: wp.array(dtype=wp.int32)
    used: wp.array(dtype=wp.int32)  # keys in each table
    status: wp.array(dtype=wp.int32)


@wp.kernel
def edit_tables(t: Tables, old_rows: wp.array2d(dtype=wp.int64), old_ids: wp.array(dtype=wp.int64), n_old: int,
                new_rows: wp.array2d(dtype=wp.int64), new_ids: wp.array(dtype=wp.int64), n_new: int, base: wp.int64,
                round_id: int, max_ring: int, face_dirty: wp.array(dtype=wp.int64), edge_dirty: wp.array(dtype=wp.int64),
                counts: wp.array(dtype=wp.int32)):
    """One thread: the faces and edges of the tets ``old_rows`` (ids ``old_ids``) taken out, then those of
    ``new_rows`` put in, faces slot by slot (every tet's face opposite slot 0, then 1, ...), edges tet by tet (the
    orders of TetAdjacency.face_entries / edge_entries); then the candidates of every slot touched made again, the
    live ones listed in face_dirty / edge_dirty (counts[0] / [1] of them). t.status[0]: OVERFLOW, CROWDED,
    MISSING."""
    counts[0] = 0
    counts[1] = 0
    for c in range(n_old):
        t0 = old_rows[c, 0]
        t1 = old_rows[c, 1]
        t2 = old_rows[c, 2]
        t3 = old_rows[c, 3]
        tet = int(old_ids[c])
        for f in range(4):
            s = take_out(t.face_keys, t.face_rows, t.face_mask, tet_face(t0, t1, t2, t3, f, base), tet)
            if s < wp.int64(0):
                t.status[0] = t.status[0] | MISSING
            else:
                touch(t.face_rows, s, round_id, face_dirty, counts, 0)
        for e in range(6):
            s = take_out(t.edge_keys, t.edge_rows, t.edge_mask, tet_edge(t0, t1, t2, t3, e, base), tet)
            if s < wp.int64(0):
                t.status[0] = t.status[0] | MISSING
            else:
                touch(t.edge_rows, s, round_id, edge_dirty, counts, 1)
    for f in range(4):
        for c in range(n_new):
            s = put_in(t.face_keys, t.face_rows, t.used, 0, t.face_mask,
                       tet_face(new_rows[c, 0], new_rows[c, 1], new_rows[c, 2], new_rows[c, 3], f, base), int(new_ids[c]), t.status)
            touch(t.face_rows, s, round_id, face_dirty, counts, 0)
    for c in range(n_new):
        t0 = new_rows[c, 0]
        t1 = new_rows[c, 1]
        t2 = new_rows[c, 2]
        t3 = new_rows[c, 3]
        tet = int(new_ids[c])
        for e in range(6):
            s = put_in(t.edge_keys, t.edge_rows, t.used, 1, t.edge_mask, tet_edge(t0, t1, t2, t3, e, base), tet, t.status)
            touch(t.edge_rows, s, round_id, edge_dirty, counts, 1)
    listed = int(0)
    for i in range(counts[0]):
        s = face_dirty[i]
        if face_row(s, t.face_rows, t.pair_live, t.pairs, t.pair_gains):
            face_dirty[listed] = s
            listed += 1
    counts[0] = listed
    listed = int(0)
    for i in range(counts[1]):
        s = edge_dirty[i]
        if edge_row(s, t.edge_keys, t.edge_rows, base, max_ring, t.ring_live, t.ring_ends, t.ring_degree, t.ring_tets, t.ring_gains,
                    t.ring_walked):
            edge_dirty[listed] = s
            listed += 1
    counts[1] = listed


@wp.kernel
def build_tables(t: Tables, face_keys_in: wp.array(dtype=wp.int64), face_owner: wp.array(dtype=wp.int64), n_faces: int,
                 edge_keys_in: wp.array(dtype=wp.int64), edge_owner: wp.array(dtype=wp.int64), n_edges: int,
                 guarded_faces: wp.array(dtype=wp.int64), n_guarded_faces: int, guarded_edges: wp.array(dtype=wp.int64),
                 n_guarded_edges: int, base: wp.int64, max_ring: int):
    """One thread: the entries put in, in their order (tables built from sorted entries, or from the tables before
    with each key's tets in order), the protected keys marked, every slot's candidate made."""
    for i in range(n_faces):
        put_in(t.face_keys, t.face_rows, t.used, 0, t.face_mask, face_keys_in[i], int(face_owner[i]), t.status)
    for i in range(n_edges):
        put_in(t.edge_keys, t.edge_rows, t.used, 1, t.edge_mask, edge_keys_in[i], int(edge_owner[i]), t.status)
    for i in range(n_guarded_faces):
        s = put_key(t.face_keys, t.face_rows, t.used, 0, t.face_mask, guarded_faces[i], t.status)
        t.face_rows[s, GUARD] = 1
    for i in range(n_guarded_edges):
        s = put_key(t.edge_keys, t.edge_rows, t.used, 1, t.edge_mask, guarded_edges[i], t.status)
        t.edge_rows[s, GUARD] = 1
    for i in range(int(t.face_mask) + 1):
        s = wp.int64(i)
        if t.face_keys[s] >= wp.int64(0):
            face_row(s, t.face_rows, t.pair_live, t.pairs, t.pair_gains)
    for i in range(int(t.edge_mask) + 1):
        s = wp.int64(i)
        if t.edge_keys[s] >= wp.int64(0):
            edge_row(s, t.edge_keys, t.edge_rows, base, max_ring, t.ring_live, t.ring_ends, t.ring_degree, t.ring_tets, t.ring_gains,
                     t.ring_walked)


@wp.kernel
def has_keys(query: wp.array(dtype=wp.int64), keys: wp.array(dtype=wp.int64), rows: wp.array2d(dtype=wp.int32), mask: wp.int64,
             found: wp.array(dtype=wp.uint8)):
    """Whether query[i] is a key with a tet."""
    i = wp.tid()
    s = slot_of(keys, mask, query[i])
    found[i] = wp.uint8(0)
    if keys[s] == query[i] and rows[s, COUNT] > 0:
        found[i] = wp.uint8(1)
