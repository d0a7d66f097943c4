"""Warp CPU kernels of the 3D remesher's hashed adjacency (``airmesh_warp.remesh3d_hash``): open-addressing tables
face key -> tets and edge key -> tets, edited in place by a round's rewritten tets, and the candidate rows (one a
table slot) of the faces and edges whose tets changed.

A table slot is a row of int32, half a cache line (faces) or one (edges), so that an edit touches one line: its
key in two halves (high half -1: empty; a key stays once put in, with no tets where they went: no tombstones), its
count, the stamp of the last round that touched it, whether the key is protected, its candidate row, then its tets
in the order they came (a tet that goes is taken out, the others keep their order: the order the sorted entries of
``remesh3d_adjacency`` keep). The edits run as one thread: a round's must come in order (the order of a
key's tets fixes the flips).
"""

import warp as wp

from .remesh3d_adjacency import edge_key, face_key

wp.set_module_options({"enable_backward": False})  # forward only: no gradients through the tables

# status bits (status[0]): a slot's tets outgrew its row; the table is more than three quarters full of keys; a tet to take
# out was not there
OVERFLOW = wp.constant(1)
CROWDED = wp.constant(2)
MISSING = wp.constant(4)
# a slot's row: its key's low and high halves, count, stamp, guard (protected), candidate row (-1: none yet), then
# its tets
KEY_LO = wp.constant(0)
KEY_HI = wp.constant(1)
COUNT = wp.constant(2)
STAMP = wp.constant(3)
GUARD = wp.constant(4)
ROW = wp.constant(5)
FIRST = wp.constant(6)


@wp.func
def key_at(rows: wp.array2d(dtype=wp.int32), s: wp.int64):
    return (wp.int64(rows[s, KEY_HI]) << wp.int64(32)) | wp.int64(wp.uint32(rows[s, KEY_LO]))


@wp.func
def slot_of(rows: wp.array2d(dtype=wp.int32), mask: wp.int64, key: wp.int64):
    """The slot holding ``key``, or the empty slot where it would go (linear probing; splitmix64's mixing, so that
    the packed keys' low bits spread)."""
    h = wp.uint64(key)
    h = (h ^ (h >> wp.uint64(30))) * ((wp.uint64(0xBF58476D) << wp.uint64(32)) | wp.uint64(0x1CE4E5B9))
    h = (h ^ (h >> wp.uint64(27))) * ((wp.uint64(0x94D049BB) << wp.uint64(32)) | wp.uint64(0x133111EB))
    h = h ^ (h >> wp.uint64(31))
    s = wp.int64(h & wp.uint64(mask))
    lo = wp.int32(wp.uint32(wp.uint64(key) & wp.uint64(0xFFFFFFFF)))
    hi = wp.int32(key >> wp.int64(32))
    while (rows[s, KEY_LO] != lo or rows[s, KEY_HI] != hi) and rows[s, KEY_HI] != -1:
        s = (s + wp.int64(1)) & mask
    return s


@wp.func
def holds(rows: wp.array2d(dtype=wp.int32), s: wp.int64):
    """Whether slot s, slot_of's for a key, holds it (else it is the empty slot where it would go)."""
    return rows[s, KEY_HI] != -1


@wp.func
def touch(rows: wp.array2d(dtype=wp.int32), s: wp.int64, round_id: int, dirty: wp.array(dtype=wp.int64),
          num_dirty: wp.array(dtype=wp.int32), which: int):
    """Slot s listed once a round among the dirty slots (num_dirty[which] of them)."""
    if rows[s, STAMP] != round_id:
        rows[s, STAMP] = round_id
        dirty[num_dirty[which]] = s
        num_dirty[which] = num_dirty[which] + 1


@wp.func
def take_out(rows: wp.array2d(dtype=wp.int32), mask: wp.int64, key: wp.int64, tet: int):
    """Tet ``tet`` taken out of key's slot (the others keep their order); the slot, or -1 where it was not there."""
    s = slot_of(rows, mask, key)
    if not holds(rows, s):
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
def put_key(rows: wp.array2d(dtype=wp.int32), used: wp.array(dtype=wp.int32), which: int, mask: wp.int64, key: wp.int64,
            status: wp.array(dtype=wp.int32)):
    """key's slot (the key put in where new, with no tets)."""
    s = slot_of(rows, mask, key)
    if not holds(rows, s):
        rows[s, KEY_LO] = wp.int32(wp.uint32(wp.uint64(key) & wp.uint64(0xFFFFFFFF)))
        rows[s, KEY_HI] = wp.int32(key >> wp.int64(32))
        rows[s, COUNT] = 0
        rows[s, ROW] = -1
        used[which] = used[which] + 1
        if wp.int64(4 * used[which]) > wp.int64(3) * mask:
            status[0] = status[0] | CROWDED
    return s


@wp.func
def put_in(rows: wp.array2d(dtype=wp.int32), used: wp.array(dtype=wp.int32), which: int, mask: wp.int64, key: wp.int64, tet: int,
           status: wp.array(dtype=wp.int32), spill: wp.array2d(dtype=wp.int64), spilled: wp.array(dtype=wp.int32)):
    """Tet ``tet`` put in after key's others (the key put in where new); its slot. Where the slot's row is full,
    the tet is listed in ``spill`` (table, slot, tet: the order they came) and status[0] gets OVERFLOW, so that
    the host builds the tables again with wider rows and every key's tets in order."""
    s = put_key(rows, used, which, mask, key, status)
    n = rows[s, COUNT]
    if FIRST + n >= rows.shape[1]:
        status[0] = status[0] | OVERFLOW
        i = spilled[0]
        if i < spill.shape[0]:
            spill[i, 0] = wp.int64(which)
            spill[i, 1] = s
            spill[i, 2] = wp.int64(tet)
        spilled[0] = i + 1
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


@wp.struct
class Tables:
    """The two tables, the candidates of their slots (compact rows: a slot's row is given the first time it is a
    candidate and kept, live or not, until the tables are built again), and the counters the kernels share."""

    face_rows: wp.array2d(dtype=wp.int32)
    face_mask: wp.int64
    edge_rows: wp.array2d(dtype=wp.int32)
    edge_mask: wp.int64
    pair_live: wp.array(dtype=wp.uint8)
    pair_keys: wp.array(dtype=wp.int64)
    pairs: wp.array2d(dtype=wp.int32)
    pair_gains: wp.array(dtype=float)
    ring_live: wp.array(dtype=wp.uint8)
    ring_keys: wp.array(dtype=wp.int64)
    ring_ends: wp.array2d(dtype=wp.int32)
    ring_degree: wp.array(dtype=wp.int32)
    ring_tets: wp.array2d(dtype=wp.int32)
    ring_gains: wp.array(dtype=float)
    ring_walked: wp.array(dtype=wp.int32)
    used: wp.array(dtype=wp.int32)  # keys in each table
    rows_used: wp.array(dtype=wp.int32)  # candidate rows given out in each list
    status: wp.array(dtype=wp.int32)
    spill: wp.array2d(dtype=wp.int64)  # tets that found their slot's row full (put_in)
    spilled: wp.array(dtype=wp.int32)


@wp.func
def face_row(t: Tables, s: wp.int64):
    """The pair candidate of face slot s made again: live where the face has two tets and is not protected (a
    folded face, with three tets or more, is none), its tets in their order; its gain reset. Its row, or -1 where
    it is not live."""
    r = t.face_rows[s, ROW]
    if t.face_rows[s, COUNT] == 2 and t.face_rows[s, GUARD] == 0:
        if r < 0:
            r = t.rows_used[0]
            t.rows_used[0] = r + 1
            t.face_rows[s, ROW] = r
            t.pair_keys[r] = key_at(t.face_rows, s)
        t.pair_live[r] = wp.uint8(1)
        t.pair_gains[r] = 0.0
        t.pairs[r, 0] = t.face_rows[s, FIRST]
        t.pairs[r, 1] = t.face_rows[s, FIRST + 1]
        return r
    if r >= 0:
        t.pair_live[r] = wp.uint8(0)
        t.pair_gains[r] = 0.0
    return -1


@wp.func
def edge_row(t: Tables, s: wp.int64, base: wp.int64, max_ring: int):
    """The ring candidate of edge slot s made again: live where the edge is in 2 to max_ring tets and not
    protected, its ends, degree and tets (padded with -1); its gain and walk reset (RING_UNWALKED). Its row, or -1
    where it is not live."""
    r = t.edge_rows[s, ROW]
    n = t.edge_rows[s, COUNT]
    if n < 2 or n > max_ring or t.edge_rows[s, GUARD] != 0:
        if r >= 0:
            t.ring_live[r] = wp.uint8(0)
            t.ring_gains[r] = 0.0
        return -1
    k = key_at(t.edge_rows, s)
    if r < 0:
        r = t.rows_used[1]
        t.rows_used[1] = r + 1
        t.edge_rows[s, ROW] = r
        t.ring_keys[r] = k
    t.ring_live[r] = wp.uint8(1)
    t.ring_gains[r] = 0.0
    t.ring_walked[r] = 0
    lo = k // base
    t.ring_ends[r, 0] = int(lo)
    t.ring_ends[r, 1] = int(k - lo * base)
    t.ring_degree[r] = n
    for j in range(max_ring):
        if j < n:
            t.ring_tets[r, j] = t.edge_rows[s, FIRST + j]
        else:
            t.ring_tets[r, j] = -1
    return r


@wp.kernel
def edit_tables(t: Tables, old_rows: wp.array2d(dtype=wp.int64), old_ids: wp.array(dtype=wp.int64), n_old: int,
                new_rows: wp.array2d(dtype=wp.int64), new_ids: wp.array(dtype=wp.int64), n_new: int, base: wp.int64,
                round_id: int, max_ring: int, face_dirty: wp.array(dtype=wp.int64), edge_dirty: wp.array(dtype=wp.int64),
                counts: wp.array(dtype=wp.int32)):
    """One thread: the faces and edges of the tets ``old_rows`` (ids ``old_ids``) taken out, then those of
    ``new_rows`` put in, faces slot by slot (every tet's face opposite slot 0, then 1, ...), edges tet by tet (the
    orders of TetAdjacency.face_entries / edge_entries); then the candidates of every slot touched made again, the
    rows of the live ones listed in face_dirty / edge_dirty (counts[0] / [1] of them). t.status[0]: OVERFLOW, CROWDED,
    MISSING."""
    counts[0] = 0
    counts[1] = 0
    t.spilled[0] = 0
    for c in range(n_old):
        t0 = old_rows[c, 0]
        t1 = old_rows[c, 1]
        t2 = old_rows[c, 2]
        t3 = old_rows[c, 3]
        tet = int(old_ids[c])
        for f in range(4):
            s = take_out(t.face_rows, t.face_mask, tet_face(t0, t1, t2, t3, f, base), tet)
            if s < wp.int64(0):
                t.status[0] = t.status[0] | MISSING
            else:
                touch(t.face_rows, s, round_id, face_dirty, counts, 0)
        for e in range(6):
            s = take_out(t.edge_rows, t.edge_mask, tet_edge(t0, t1, t2, t3, e, base), tet)
            if s < wp.int64(0):
                t.status[0] = t.status[0] | MISSING
            else:
                touch(t.edge_rows, s, round_id, edge_dirty, counts, 1)
    for f in range(4):
        for c in range(n_new):
            s = put_in(t.face_rows, t.used, 0, t.face_mask,
                       tet_face(new_rows[c, 0], new_rows[c, 1], new_rows[c, 2], new_rows[c, 3], f, base), int(new_ids[c]), t.status,
                       t.spill, t.spilled)
            touch(t.face_rows, s, round_id, face_dirty, counts, 0)
    for c in range(n_new):
        t0 = new_rows[c, 0]
        t1 = new_rows[c, 1]
        t2 = new_rows[c, 2]
        t3 = new_rows[c, 3]
        tet = int(new_ids[c])
        for e in range(6):
            s = put_in(t.edge_rows, t.used, 1, t.edge_mask, tet_edge(t0, t1, t2, t3, e, base), tet, t.status, t.spill, t.spilled)
            touch(t.edge_rows, s, round_id, edge_dirty, counts, 1)
    listed = int(0)
    for i in range(counts[0]):
        r = face_row(t, face_dirty[i])
        if r >= 0:
            face_dirty[listed] = wp.int64(r)
            listed += 1
    counts[0] = listed
    listed = int(0)
    for i in range(counts[1]):
        r = edge_row(t, edge_dirty[i], base, max_ring)
        if r >= 0:
            edge_dirty[listed] = wp.int64(r)
            listed += 1
    counts[1] = listed


@wp.kernel
def build_tables(t: Tables, face_keys_in: wp.array(dtype=wp.int64), face_owner: wp.array(dtype=wp.int64), n_faces: int,
                 edge_keys_in: wp.array(dtype=wp.int64), edge_owner: wp.array(dtype=wp.int64), n_edges: int,
                 guarded_faces: wp.array(dtype=wp.int64), n_guarded_faces: int, guarded_edges: wp.array(dtype=wp.int64),
                 n_guarded_edges: int, base: wp.int64, max_ring: int):
    """One thread: the entries (sorted by key) put in, in their order (the sorted entries, or the tables before:
    each key's tets in order), the protected keys marked, every key's candidate made (the rows in key order)."""
    for i in range(n_faces):
        put_in(t.face_rows, t.used, 0, t.face_mask, face_keys_in[i], int(face_owner[i]), t.status, t.spill, t.spilled)
    for i in range(n_edges):
        put_in(t.edge_rows, t.used, 1, t.edge_mask, edge_keys_in[i], int(edge_owner[i]), t.status, t.spill, t.spilled)
    for i in range(n_guarded_faces):
        s = put_key(t.face_rows, t.used, 0, t.face_mask, guarded_faces[i], t.status)
        t.face_rows[s, GUARD] = 1
    for i in range(n_guarded_edges):
        s = put_key(t.edge_rows, t.used, 1, t.edge_mask, guarded_edges[i], t.status)
        t.edge_rows[s, GUARD] = 1
    for i in range(n_faces):
        if i == 0 or face_keys_in[i] != face_keys_in[i - 1]:
            face_row(t, slot_of(t.face_rows, t.face_mask, face_keys_in[i]))
    for i in range(n_edges):
        if i == 0 or edge_keys_in[i] != edge_keys_in[i - 1]:
            edge_row(t, slot_of(t.edge_rows, t.edge_mask, edge_keys_in[i]), base, max_ring)


@wp.kernel
def has_keys(query: wp.array(dtype=wp.int64), rows: wp.array2d(dtype=wp.int32), mask: wp.int64, found: wp.array(dtype=wp.uint8)):
    """Whether query[i] is a key with a tet."""
    i = wp.tid()
    s = slot_of(rows, mask, query[i])
    found[i] = wp.uint8(0)
    if holds(rows, s) and rows[s, COUNT] > 0:
        found[i] = wp.uint8(1)
