"""Face and edge adjacency of the 3D air mesh for the flip remesher (``remesh3d.py``), kept up round by round.

Sorted keys: every tet's four faces and six edges as int64 keys, each with the tet that has it (its owner),
sorted by key. Within one key the owners keep the order they came in (the first build's, then each round's
rewritten tets after the others, in the order of ``face_entries`` / ``edge_entries``): that order fixes which
of a face's two tets comes first and where an edge's ring starts, and so the exact tets a flip makes. A round
deletes the entries of the tets it rewrote and puts their new ones in (``remesh3d_entries.SortedEntries``: a
sorted base with its deleted entries marked, and a small sorted delta of the entries put in since, so that a
round does not copy the others), or, where it rewrote much of the mesh, sorts (key, place, owner) packed in
one int64 (``_merge``).

Candidates, sorted by key (the order the remesher breaks ties of gain in): the interior faces that are not
protected (``pairs``: the face's two tets in key order) and the unprotected edges in 2 to ``max_ring`` tets
(``ring_*``), each a ``remesh3d_candidates.Candidates`` (a base and a delta, with the marks). A round replaces
the candidates of every face and edge that a rewritten tet had or has, so that only those need marking again;
the others, their tets untouched, keep their marks.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .geometry.tetrahedralize import face_keys
from .kept_buffers import KeptBuffers
from .kernels import remesh3d_adjacency as ka
from .remesh3d_candidates import Candidates
from .remesh3d_entries import SortedEntries, stable_argsort

# tet slots: the face opposite slot i, ordered so that (face, t[i]) is an even permutation (kernels.remesh3d)
ORIENTED_FACE = np.array([[1, 3, 2], [0, 2, 3], [0, 3, 1], [0, 1, 2]])
EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


def edge_keys(u: np.ndarray, w: np.ndarray, base: int) -> np.ndarray:
    return np.minimum(u, w) * base + np.maximum(u, w)


def member(sorted_keys: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Whether each of ``keys`` is in the sorted array ``sorted_keys`` (a binary search: np.isin hashes
    both arrays every call); many unsorted keys are searched in sorted order (2x faster: the searches then
    walk the array in order), and many increasing keys, no fewer than half the sorted ones, are searched for
    the sorted keys instead (3x faster here: numpy's searches of sorted needles)."""
    if len(sorted_keys) == 0:
        return np.zeros(len(keys), bool)
    if len(keys) > 256:
        if 2 * len(keys) >= len(sorted_keys) and (keys[1:] > keys[:-1]).all():
            pos = np.minimum(np.searchsorted(keys, sorted_keys), len(keys) - 1)
            found = np.zeros(len(keys), bool)
            found[pos[keys[pos] == sorted_keys]] = True
            return found
        if not (keys[1:] >= keys[:-1]).all():
            order = np.argsort(keys)
            found = np.empty(len(keys), bool)
            found[order] = member(sorted_keys, keys[order])
            return found
    pos = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
    return sorted_keys[pos] == keys


def packed_face_keys(faces: np.ndarray, base: int) -> np.ndarray:
    """One key per unordered vertex triple (m, 3): its sorted ids (lo, mid, hi) as (lo * base + mid) * base + hi,
    which orders the triples as geometry.tetrahedralize.face_keys does (that packing where base**3 is too big:
    21 bits an id), in fewer bits, so that a key and a position fit in one int64 (_merge)."""
    if base ** 3 >= 1 << 62:
        return face_keys(faces)
    return _pack3(faces[:, 0], faces[:, 1], faces[:, 2], base)


def _pack3(a: np.ndarray, b: np.ndarray, c: np.ndarray, base: int) -> np.ndarray:
    """packed_face_keys of the triples (a, b, c)."""
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    return (lo * base + (a + b + c - lo - hi)) * base + hi


def edge_entries(tets: np.ndarray, ids: np.ndarray, base: int, rows: np.ndarray | None = None):
    """The keys of the six edges of tets ``ids`` (tet by tet; ``rows``: those tets, where they are no longer
    in ``tets``) and their owners."""
    t = np.take(tets, ids, axis=0) if rows is None else rows
    if len(ids) < 500:  # few: the six edges' ends gathered at once (fewer numpy calls)
        a, b = np.take(t, EDGES[:, 0], axis=1), np.take(t, EDGES[:, 1], axis=1)
        return (np.minimum(a, b) * base + np.maximum(a, b)).ravel(), np.repeat(ids, 6)
    t = t.T.copy()  # many: the tets' columns, contiguous (np.take: rows faster than tets[ids])
    return np.stack([edge_keys(t[i], t[j], base) for i, j in EDGES], axis=1).ravel(), np.repeat(ids, 6)


def _runs(keys: np.ndarray):
    """Start and length of every run of equal keys in the sorted ``keys``."""
    if len(keys) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    start = np.flatnonzero(np.concatenate(([True], keys[1:] != keys[:-1])))
    return start, np.diff(np.append(start, len(keys)))


def sorted_unique(keys: np.ndarray) -> np.ndarray:
    """np.unique without its hash table (numpy 2: ten times a sort here)."""
    keys = np.sort(keys)
    return keys[np.concatenate(([True], keys[1:] != keys[:-1]))] if len(keys) else keys


def _on_cpu(a: np.ndarray) -> wp.array:
    """A Warp CPU array over the memory of the int64 numpy array ``a`` (no copy where it is one already)."""
    return wp.array(np.ascontiguousarray(a, np.int64), dtype=wp.int64, device="cpu", copy=False)


def _held(out, keys: np.ndarray, owner: np.ndarray):
    """(keys, owner, kept): Warp arrays of the sorted entries (keys, owner), the kept buffers ``out`` ((wp.array,
    view) each) where the entries are in them (kept True), else Warp arrays over them."""
    if out is not None and all(buf.ptr == a.ctypes.data for (buf, _), a in zip(out, (keys, owner))):
        return out[0][0], out[1][0], True
    return _on_cpu(keys), _on_cpu(owner), False


_PLACES: dict = {}  # owner_bits -> positions << owner_bits, grown as needed (_places)


def _places(n: int, owner_bits: int) -> np.ndarray:
    """np.arange(n) << owner_bits, kept between calls (read only)."""
    a = _PLACES.get(owner_bits)
    if a is None or len(a) < n:
        a = _PLACES[owner_bits] = np.arange(max(n, 16) + n // 4, dtype=np.int64) << owner_bits
        a.setflags(write=False)
    return a[:n]


def _packs(bound: int, total: int, owners: int) -> bool:
    """Whether _merge packs (key, position, owner) of ``total`` entries, keys below ``bound``, in one int64."""
    return bound << (max(total, 1).bit_length() + max(owners, 1).bit_length()) < 1 << 62


def _merge(keys, owner, stale, new_keys, new_owner, bound: int, dead=None, out=None):
    """The sorted (keys, owner) without the entries of ``stale`` owners, with (new_keys, new_owner) merged in
    after the kept entries of equal key and in their own order (what a stable sort of the concatenation
    gives). Keys lie in [0, bound); owners in [0, len(stale)). Where they fit, one sort of (key, position,
    owner) packed in one int64, the stale entries sorted last (a fifth of a stable sort and gathers here);
    there ``keys`` need only be in order within each key (SortedEntries.parts), ``dead`` marks entries to
    drop as well, and ``out`` (two int64 arrays of room for every entry) takes the result (then views of it)."""
    total = len(keys) + len(new_keys)
    at_bits = max(total, 1).bit_length()
    owner_bits = max(len(stale), 1).bit_length()
    if _packs(bound, total, len(stale)):
        # (key, position, owner) in one int64: one sort, no gather; packed in place (no concatenated copies)
        n, shift = len(keys), at_bits + owner_bits
        both = np.empty(total, np.int64)
        np.left_shift(keys, shift, out=both[:n])
        np.left_shift(new_keys, shift, out=both[n:])
        both |= _places(total, owner_bits)
        both[:n] |= owner
        both[n:] |= new_owner
        # the old entries of stale owners (and dead ones) become 1 << 62: sorted last and cut (the maximum with a
        # gathered flag, not a masked assignment: 0.8x the time of that and the sort at 3k tets)
        old = both[:n]
        np.maximum(old, (stale.astype(np.int64) << 62)[owner], out=old)
        if dead is not None:
            np.maximum(old, dead.astype(np.int64) << 62, out=old)
        both.sort()
        both = both[: np.searchsorted(both, 1 << 62)]
        if out is None:
            return both >> shift, both & ((1 << owner_bits) - 1)
        keys_out, owner_out = out[0][: len(both)], out[1][: len(both)]
        np.right_shift(both, shift, out=keys_out)
        np.bitwise_and(both, (1 << owner_bits) - 1, out=owner_out)
        return keys_out, owner_out
    if bound << at_bits < 1 << 62:  # (key, position) packed, the owners gathered
        both = (np.concatenate([keys, new_keys]) << at_bits) | np.arange(total)
        gone = np.flatnonzero(stale[owner] if dead is None else stale[owner] | dead)
        both[gone] = 1 << 62
        both.sort()
        both = both[: total - len(gone)]
        return both >> at_bits, np.concatenate([owner, new_owner])[both & ((1 << at_bits) - 1)]
    if dead is not None:
        raise ValueError("_merge: entries with dead ones need the packed sort (SortedEntries.arrays for the others)")
    keep = ~stale[owner]
    keys, owner = keys[keep], owner[keep]
    order = stable_argsort(new_keys, bound)
    new_keys, new_owner = new_keys[order], new_owner[order]
    at = np.searchsorted(keys, new_keys, side="right") + np.arange(len(new_keys))
    old_at = np.ones(len(keys) + len(new_keys), bool)
    old_at[at] = False
    out_keys, out_owner = np.empty(len(old_at), np.int64), np.empty(len(old_at), np.int64)
    out_keys[at], out_owner[at] = new_keys, new_owner
    out_keys[old_at], out_owner[old_at] = keys, owner
    return out_keys, out_owner


def _merge_into(entries: SortedEntries, stale, new_keys, new_owner, bound: int, out=None):
    """_merge of the sorted entries ``entries``: their base and delta as they are where the packed sort takes
    them (no merge of the delta first), else merged (``out``: _merge's)."""
    total = len(entries.base_keys) + len(entries.delta_keys) + len(new_keys)
    if bound << max(total, 1).bit_length() < 1 << 62:
        keys, owner, dead = entries.parts()
        return _merge(keys, owner, stale, new_keys, new_owner, bound, dead, out)
    return _merge(*entries.arrays(), stale, new_keys, new_owner, bound)


def put_rows(a: np.ndarray, at: np.ndarray, rows: np.ndarray) -> None:
    """a[at] = rows for a C-contiguous a: whole rows put as single items with np.put (a fancy row assignment
    costs 3-4x as much in numpy 2.4 at these sizes)."""
    if a.ndim == 1:
        a[at] = rows
        return
    row = np.dtype((np.void, a.strides[0]))
    np.put(a.view(row).reshape(-1), at, np.ascontiguousarray(rows, a.dtype).view(row).reshape(-1))


class CandidateArrays:
    """The candidate lists (``pair_list``, ``ring_list``) as whole arrays in key order (tests,
    TetRemesher.face_pairs / removals): of the sorted entries here and of the hash tables (remesh3d_hash)."""

    pairs = property(lambda self: self.pair_list.arrays()[1][0])
    pair_keys = property(lambda self: self.pair_list.arrays()[0])
    ring_edges = property(lambda self: self.ring_list.arrays()[1][0])
    ring_degree = property(lambda self: self.ring_list.arrays()[1][1])
    ring_tets = property(lambda self: self.ring_list.arrays()[1][2])
    ring_keys = property(lambda self: self.ring_list.arrays()[0])


class TetAdjacency(CandidateArrays):
    """The sorted face and edge keys of a tet mesh and its flip candidates (module docstring)."""

    # a round that rewrote more than this fraction of the tets lists the candidates anew (at 3k tets the edits
    # cost more than that beyond about an eighth; the flips made are the same either way)
    rebuild_fraction = 0.125

    def __init__(self, protected: np.ndarray, base: int, max_ring: int, kept: KeptBuffers | None = None):
        """``protected``: (m, 3) triangles that no flip may remove; ``base``: more than every vertex id;
        ``kept``: where given (and the packed face keys fit), the keys of a round's tets come from a Warp CPU
        kernel on its buffers (kernels.remesh3d_adjacency.tet_entry_keys: the same keys)."""
        self.base = base
        self.kept = kept if base ** 3 < 1 << 62 else None
        self.max_ring = max_ring
        self.protected_faces = sorted_unique(self.face_keys_of(protected))
        pe = protected[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        self.protected_edges = sorted_unique(edge_keys(pe[:, 0], pe[:, 1], base))
        self.edits = 0  # rounds that edited the lists (rather than listing them anew)
        self.count = self.owners = 0  # tets now; more than every owner of the entries (update)
        self._protected_dev = None  # the protected keys as Warp CPU arrays (_candidates_by_kernels)

    def face_keys_of(self, faces: np.ndarray) -> np.ndarray:
        return packed_face_keys(np.asarray(faces, np.int64).reshape(-1, 3), self.base)

    def face_entries(self, tets: np.ndarray, ids: np.ndarray, rows: np.ndarray | None = None):
        """The keys of the four faces of tets ``ids`` (face slot by face slot; ``rows`` as edge_entries) and
        their owners."""
        t = np.take(tets, ids, axis=0) if rows is None else rows
        if len(ids) < 500 or self.base ** 3 >= 1 << 62:  # few: fewer numpy calls
            faces = np.take(t, ORIENTED_FACE, axis=1).transpose(1, 0, 2)  # (4, m, 3)
            return self.face_keys_of(faces.reshape(-1, 3)), np.tile(ids, 4)
        # many: the tets' columns, contiguous (the face opposite slot i is that of the three other columns)
        t = t.T.copy()
        keys = [_pack3(*(t[j] for j in range(4) if j != i), self.base) for i in range(4)]
        return np.concatenate(keys), np.tile(ids, 4)

    def _entries(self, rows: np.ndarray, ids: np.ndarray, views: bool = False):
        """The face and edge entries (face_entries, edge_entries) of the tets ``rows`` (m, 4) with ids ``ids``;
        ``views``: with ``kept``, the keys as views of its buffers (valid until the next call)."""
        if self.kept is None:
            return (*self.face_entries(None, ids, rows), *edge_entries(None, ids, self.base, rows))
        m = len(ids)
        faces, face_view = self.kept.buffer("face_keys", 4 * m, wp.int64)
        edges, edge_view = self.kept.buffer("edge_keys", 6 * m, wp.int64)
        self.kept.run(ka.tet_entry_keys, m, [self.kept.put("entry_rows", rows, wp.int64, (4,)), m, self.base, faces, edges])
        fk, ek = face_view[: 4 * m], edge_view[: 6 * m]
        return (fk, np.tile(ids, 4), ek, np.repeat(ids, 6)) if views else (fk.copy(), np.tile(ids, 4), ek.copy(), np.repeat(ids, 6))

    def sorted_entries(self, tets: np.ndarray):
        """(faces, edges): every tet's face and edge entries (keys, owners) sorted by key, the order a build
        fixes each key's tets in (also the hash tables', remesh3d_hash)."""
        ids = np.arange(len(tets), dtype=np.int64)
        fk, fo = self.face_entries(tets, ids)
        order = np.argsort(fk)  # quicksort: 3x the stable sort of random keys; a face's two tets in any order
        ek, eo = edge_entries(tets, ids, self.base)
        order_e = np.argsort(ek)
        return (fk[order], fo[order]), (ek[order_e], eo[order_e])

    def rebuild(self, tets: np.ndarray) -> None:
        faces, edges = self.sorted_entries(tets)
        self.faces = SortedEntries(*faces, self.base ** 3)
        self.edges = SortedEntries(*edges, self.base * self.base)
        self.count = self.owners = len(tets)
        self._all_candidates()

    def load(self, faces, edges, k: int, candidates: bool = True) -> None:
        """The face and edge entries (keys, owners) given as they are (sorted by key, each key's owners in their
        order: another adjacency's, remesh3d_switching), every candidate listed anew (``candidates``; else the
        lists are stale until a large round's update lists them)."""
        self.faces = SortedEntries(*faces, self.base ** 3)
        self.edges = SortedEntries(*edges, self.base * self.base)
        self.count = self.owners = k
        if candidates:
            self._all_candidates()

    def _all_candidates(self, face_out=None, edge_out=None) -> None:
        """Every candidate, in key order (pairs of a folded face by their place in its run); with ``kept``, listed
        by two one-thread CPU kernels (kernels.remesh3d_adjacency: one pass over the entries, not numpy's many).
        ``face_out``, ``edge_out``: the kept buffers (wp.array, view) that hold the face and edge entries, where
        they do (update's large round)."""
        fk, fo = self.faces.arrays()
        ek, eo = self.edges.arrays()
        if self.kept is not None:
            (pairs, keys), (ring_edges, ring_keys, degree, tets) = self._candidates_by_kernels(fk, fo, ek, eo, face_out, edge_out)
        else:
            pairs, keys = self._pairs_at(fk, fo, np.flatnonzero(fk[1:] == fk[:-1]))
            ring_edges, ring_keys, degree, tets = self._rings_of(*_runs(ek), ek, eo)
        self.pair_list = Candidates(keys, [pairs], self.base ** 3)
        self.ring_list = Candidates(ring_keys, [ring_edges, degree, tets], self.base * self.base)

    def _candidates_by_kernels(self, fk, fo, ek, eo, face_out=None, edge_out=None):
        """_all_candidates' lists (pairs, keys) and (ends, keys, degrees, tets) from the kernels face_candidates and
        ring_candidates, as views of kept buffers; the entries read where they are (kept buffers ``face_out``,
        ``edge_out`` where those hold them: recorded launches; else Warp arrays over them)."""
        kept, n, m, r = self.kept, len(fk), len(ek), self.max_ring
        if self._protected_dev is None:
            self._protected_dev = (_on_cpu(self.protected_faces.astype(np.int64)), _on_cpu(self.protected_edges.astype(np.int64)))
        faces_dev, edges_dev = self._protected_dev
        pairs, pairs_view = kept.buffer("all_pairs", n, wp.int64, (2,))
        pair_keys, pair_keys_view = kept.buffer("all_pair_keys", n, wp.int64)
        rings = [kept.buffer("all_ring_" + name, m // 2 + 1, wp.int64, tail) for name, tail in (("ends", (2,)), ("keys", ()), ("degree", ()), ("tets", (r,)))]
        (pair_count, pairs_counted), (ring_count, rings_counted) = (kept.buffer(name, 1, wp.int32) for name in ("all_pair_count", "all_ring_count"))
        (face_keys, face_owner, recorded), (edge_keys, edge_owner, edges_recorded) = _held(face_out, fk, fo), _held(edge_out, ek, eo)
        face_args = [face_keys, face_owner, n, faces_dev, len(self.protected_faces), pairs, pair_keys, pair_count]
        ring_args = [edge_keys, edge_owner, m, edges_dev, len(self.protected_edges), self.base, r, *(b for b, _ in rings), ring_count]
        for kernel, args, kept_arrays in ((ka.face_candidates, face_args, recorded), (ka.ring_candidates, ring_args, edges_recorded)):
            if kept_arrays:  # the same arrays every large round: a recorded launch
                kept.run(kernel, 1, args)
            else:
                wp.launch(kernel, dim=1, device="cpu", inputs=args)
        p, q = int(pairs_counted[0]), int(rings_counted[0])
        # views, not copies: the lists' arrays until the next listing writes these buffers again, which replaces
        # the lists (a list edited later grows into arrays of its own: Candidates.replace)
        return (pairs_view[:p], pair_keys_view[:p]), tuple(view[:q] for _, view in rings)

    def update(self, tets: np.ndarray, changed: np.ndarray, gone: np.ndarray, gone_tets: np.ndarray, k_old: int):
        """After a round that rewrote the k_old tets before it into ``tets``: the tets ``changed`` are new,
        ``gone`` the ids whose tets ``gone_tets`` went (the rewritten ones and those past len(tets)), every other
        tet kept its id. Where most of the mesh changed, the candidates are listed anew (returns None); else the
        candidates whose face or edge a rewritten tet had or has are replaced, and this returns the rows of the
        new candidates in the pair and ring lists (they need marking)."""
        k = len(tets)
        large = len(changed) > self.rebuild_fraction * k
        fk, fo, ek, eo = self._entries(np.take(tets, changed, axis=0), changed, views=large)  # a large round reads them once
        self.count = k
        # every owner the entries name, deleted entries' too, is below ``owners``: the most tets since the entries
        # were built (a small round that shrank the count leaves its deleted entries in the base, which _merge reads)
        self.owners = max(self.owners, k, k_old)
        if large:
            stale = np.zeros(self.owners, bool)
            stale[gone] = True
            # with ``kept``, into kept buffers that the listing kernels read as they are (no Warp array made per
            # round, no copy): the entries' arrays until a later large round writes them again, after reading them
            merged = []
            for name, entries, new_keys, new_owner, bound in (("faces", self.faces, fk, fo, self.base ** 3),
                                                             ("edges", self.edges, ek, eo, self.base * self.base)):
                room = len(entries) + entries.dead + len(new_keys)
                out = None
                if self.kept is not None and _packs(bound, room, len(stale)):
                    out = [self.kept.buffer(f"merged_{name}_{part}", room, wp.int64) for part in ("keys", "owner")]
                keys, owner = _merge_into(entries, stale, new_keys, new_owner, bound, None if out is None else [view for _, view in out])
                merged.append((SortedEntries(keys, owner, bound), out))
                if out is not None:
                    merged[-1][0].keys_dev = out[0][0]  # the keys' Warp array (lookup_arrays)
            (self.faces, face_out), (self.edges, edge_out) = merged
            self.owners = k
            self._all_candidates(face_out, edge_out)
            return None
        old_fk, old_fo, old_ek, old_eo = self._entries(gone_tets, gone)
        self.faces.edit(old_fk, old_fo, fk, fo)
        self.edges.edit(old_ek, old_eo, ek, eo)

        faces = sorted_unique(np.concatenate([old_fk, fk]))
        pairs, keys = self._pairs_of(*self.faces.runs(faces))
        new_pairs = self.pair_list.replace(faces, keys, [pairs])
        edges = sorted_unique(np.concatenate([old_ek, ek]))
        ring_edges, keys, degree, ring_tets = self._rings_of(*self.edges.runs(edges))
        new_rings = self.ring_list.replace(edges, keys, [ring_edges, degree, ring_tets])
        self.edits += 1
        return new_pairs, new_rings

    def _pairs_of(self, start, size, keys, owner):
        """The candidate pairs of the face runs (start, size) of the sorted (keys, owner): each two consecutive
        owners of a run (a run of more than two only in a folded mesh), unless the face is protected; their keys."""
        many = size >= 2
        start, size = start[many], size[many]
        if np.all(size == 2):
            return self._pairs_at(keys, owner, start)
        count = size - 1
        return self._pairs_at(keys, owner, np.repeat(start, count) + np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count))

    def _pairs_at(self, keys, owner, at):
        """The pairs (owner[at], owner[at + 1]) whose face keys[at] is not protected, and their keys."""
        key = keys[at]
        at = at[~member(self.protected_faces, key)]
        return np.stack([owner[at], owner[at + 1]], axis=1), keys[at]

    def _rings_of(self, start, size, keys, owner):
        """The candidate edges of the edge runs (start, size) of the sorted (keys, owner): in 2 to max_ring tets
        and not protected; their ends, keys, degrees and tets (padded with -1)."""
        sel = (size >= 2) & (size <= self.max_ring)
        start, size = start[sel], size[sel]
        key = keys[start]
        keep = ~member(self.protected_edges, key)
        start, size, key = start[keep], size[keep], key[keep]
        slot = np.arange(self.max_ring)
        tets = np.take(owner, start[:, None] + slot, mode="clip") if len(start) else np.zeros((0, self.max_ring), np.int64)
        tets[slot >= size[:, None]] = -1
        ends = np.empty((len(key), 2), np.int64)
        np.floor_divide(key, self.base, out=ends[:, 0])
        np.subtract(key, ends[:, 0] * self.base, out=ends[:, 1])
        return ends, key, size, tets

    def lookup_arrays(self):
        """(edge keys, their count, face keys, their count): Warp arrays of every live edge and face key, sorted,
        where the entries are one sorted run in kept buffers (after a large round, until a small one edits them),
        for the round's kernel to search (kernels.remesh3d_round.build_flips); else None (has_edge, has_face)."""
        e, f = self.edges, self.faces
        if e.keys_dev is None or f.keys_dev is None or e.alive is not None or f.alive is not None or len(e.delta_keys) or len(f.delta_keys):
            return None
        return e.keys_dev, len(e.base_keys), f.keys_dev, len(f.base_keys)

    def has_face(self, keys: np.ndarray) -> np.ndarray:
        return self.faces.has(keys)

    def has_edge(self, keys: np.ndarray) -> np.ndarray:
        return self.edges.has(keys)
