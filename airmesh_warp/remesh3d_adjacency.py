"""Face and edge adjacency of the 3D air mesh for the flip remesher (``remesh3d.py``), kept up round by round.

Sorted keys: every tet's four faces and six edges as int64 keys, each with the tet that has it (its owner),
sorted by key. Within one key the owners keep the order they came in (the first build's, then each round's
rewritten tets after the others, in the order of ``face_entries`` / ``edge_entries``): that order fixes which
of a face's two tets comes first and where an edge's ring starts, and so the exact tets a flip makes. A round
deletes the entries of the tets it rewrote and merges in their new ones (a search of the few new keys in the
kept ones), rather than sorting the whole mesh again.

Candidates, in no particular order (the remesher orders the marked ones by key): the interior faces that are
not protected (``pairs``: the face's two tets in key order) and the unprotected edges in 2 to ``max_ring``
tets (``ring_*``). A round drops the candidates that touch a rewritten tet and appends those around the
rewritten tets, so that only those need marking again.
"""

from __future__ import annotations

import numpy as np

from .geometry.tetrahedralize import face_keys

# tet slots: the face opposite slot i, ordered so that (face, t[i]) is an even permutation (kernels.remesh3d)
ORIENTED_FACE = np.array([[1, 3, 2], [0, 2, 3], [0, 3, 1], [0, 1, 2]])
EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


def edge_keys(u: np.ndarray, w: np.ndarray, base: int) -> np.ndarray:
    return np.minimum(u, w) * base + np.maximum(u, w)


def member(sorted_keys: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Whether each of ``keys`` is in the sorted array ``sorted_keys`` (a binary search: np.isin hashes
    both arrays every call)."""
    if len(sorted_keys) == 0:
        return np.zeros(len(keys), bool)
    pos = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
    return sorted_keys[pos] == keys


def packed_face_keys(faces: np.ndarray, base: int) -> np.ndarray:
    """One key per unordered vertex triple (m, 3): its sorted ids (lo, mid, hi) as (lo * base + mid) * base + hi,
    which orders the triples as geometry.tetrahedralize.face_keys does (that packing where base**3 is too big:
    21 bits an id), in fewer bits, so that a key and a position fit in one int64 (_merge)."""
    if base ** 3 >= 1 << 62:
        return face_keys(faces)
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    return (lo * base + (a + b + c - lo - hi)) * base + hi


def edge_entries(tets: np.ndarray, ids: np.ndarray, base: int):
    """The keys of the six edges of tets ``ids`` (tet by tet) and their owners."""
    t = tets[ids]
    return edge_keys(t[:, EDGES[:, 0]].ravel(), t[:, EDGES[:, 1]].ravel(), base), np.repeat(ids, 6)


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


def stable_argsort(keys: np.ndarray, bound: int) -> np.ndarray:
    """np.argsort(keys, kind="stable") for keys in [0, bound), faster (the stable sort is 4x a quicksort
    here): a sort of key * n + index where that fits in int64, else a quicksort with the pairs of equal keys
    put back in order (a run of three equal keys takes the stable sort)."""
    n = len(keys)
    if n < 2:
        return np.arange(n)
    if bound * n < 1 << 62:
        return np.sort(keys * n + np.arange(n)) % n
    order = np.argsort(keys)
    same = keys[order[1:]] == keys[order[:-1]]
    if not same.any():
        return order
    if (same[1:] & same[:-1]).any():
        return np.argsort(keys, kind="stable")
    i = np.flatnonzero(same & (order[1:] < order[:-1]))
    order[i], order[i + 1] = order[i + 1], order[i].copy()
    return order


def _merge(keys, owner, stale, new_keys, new_owner, bound: int):
    """The sorted (keys, owner) without the entries of ``stale`` owners, with (new_keys, new_owner) merged in
    after the kept entries of equal key and in their own order (what a stable sort of the concatenation
    gives). Keys lie in [0, bound); owners in [0, len(stale)). Where they fit, one sort of (key, position,
    owner) packed in one int64, the stale entries sorted last (a fifth of a stable sort and gathers here)."""
    total = len(keys) + len(new_keys)
    at_bits = max(total, 1).bit_length()
    owner_bits = max(len(stale), 1).bit_length()
    if bound << (at_bits + owner_bits) < 1 << 62:
        # (key, position, owner) in one int64: one sort, no gather
        both = (((np.concatenate([keys, new_keys]) << at_bits) | np.arange(total)) << owner_bits) | np.concatenate([owner, new_owner])
        gone = np.flatnonzero(stale[owner])
        both[gone] = 1 << 62
        both.sort()
        both = both[: total - len(gone)]
        return both >> (at_bits + owner_bits), both & ((1 << owner_bits) - 1)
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


class TetAdjacency:
    """The sorted face and edge keys of a tet mesh and its flip candidates (module docstring)."""

    def __init__(self, protected: np.ndarray, base: int, max_ring: int):
        """``protected``: (m, 3) triangles that no flip may remove; ``base``: more than every vertex id."""
        self.base = base
        self.max_ring = max_ring
        self.protected_faces = sorted_unique(self.face_keys_of(protected))
        pe = protected[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        self.protected_edges = sorted_unique(edge_keys(pe[:, 0], pe[:, 1], base))

    def face_keys_of(self, faces: np.ndarray) -> np.ndarray:
        return packed_face_keys(np.asarray(faces, np.int64).reshape(-1, 3), self.base)

    def face_entries(self, tets: np.ndarray, ids: np.ndarray):
        """The keys of the four faces of tets ``ids`` (face slot by face slot) and their owners."""
        faces = tets[ids][:, ORIENTED_FACE].transpose(1, 0, 2)  # (4, m, 3)
        return self.face_keys_of(faces.reshape(-1, 3)), np.tile(ids, 4)

    def rebuild(self, tets: np.ndarray) -> None:
        ids = np.arange(len(tets), dtype=np.int64)
        fk, fo = self.face_entries(tets, ids)
        order = np.argsort(fk)  # quicksort: 3x the stable sort of random keys; a face's two tets in any order
        self.face_keys, self.face_owner = fk[order], fo[order]
        ek, eo = edge_entries(tets, ids, self.base)
        order = np.argsort(ek)
        self.edge_keys, self.edge_owner = ek[order], eo[order]
        self.count = len(tets)
        self._all_candidates()

    def _all_candidates(self) -> None:
        self.pairs, self.pair_keys, self.pair_rank = self._pairs_of(*_runs(self.face_keys))
        self.ring_edges, self.ring_keys, self.ring_degree, self.ring_tets = self._rings_of(*_runs(self.edge_keys))

    def update(self, tets: np.ndarray, changed: np.ndarray):
        """After a round that rewrote the tets ``changed`` (ids >= len(tets) dropped, the others kept): the
        keys and candidates of ``tets``. Returns (kept pairs mask, kept rings mask) over the candidates before:
        the kept ones stay first, in order, then the new ones; None where the candidates were listed anew."""
        k, n = len(tets), max(self.count, len(tets))
        stale = np.zeros(n + 1, bool)  # stale[n] stays False: ring_tets' padding -1 reads it
        stale[changed] = True
        stale[k:n] = True
        fk, fo = self.face_entries(tets, changed)
        self.face_keys, self.face_owner = _merge(self.face_keys, self.face_owner, stale, fk, fo, self.base ** 3)
        ek, eo = edge_entries(tets, changed, self.base)
        self.edge_keys, self.edge_owner = _merge(self.edge_keys, self.edge_owner, stale, ek, eo, self.base * self.base)
        self.count = k
        if 2 * len(changed) > k:  # most of the mesh rewritten: the candidates anew are cheaper than the edits
            self._all_candidates()
            return None

        faces = sorted_unique(fk)
        start = np.searchsorted(self.face_keys, faces, side="left")
        size = np.searchsorted(self.face_keys, faces, side="right") - start
        pairs, keys, rank = self._pairs_of(start, size)
        keep_pairs = ~stale[self.pairs].any(1)
        if len(size) and size.max() > 2:  # a folded mesh: a kept pair may share its face with a new tet
            keep_pairs &= ~member(faces, self.pair_keys)
        self.pairs = np.concatenate([self.pairs[keep_pairs], pairs])
        self.pair_keys = np.concatenate([self.pair_keys[keep_pairs], keys])
        self.pair_rank = np.concatenate([self.pair_rank[keep_pairs], rank])

        edges = sorted_unique(ek)
        start = np.searchsorted(self.edge_keys, edges, side="left")
        ring = self._rings_of(start, np.searchsorted(self.edge_keys, edges, side="right") - start)
        keep_rings = ~stale[self.ring_tets].any(1)
        kept = np.flatnonzero(keep_rings)  # a kept edge that a new tet has too (only in a folded mesh) is redone
        keep_rings[kept[member(edges, self.ring_keys[kept])]] = False
        self.ring_edges = np.concatenate([self.ring_edges[keep_rings], ring[0]])
        self.ring_keys = np.concatenate([self.ring_keys[keep_rings], ring[1]])
        self.ring_degree = np.concatenate([self.ring_degree[keep_rings], ring[2]])
        self.ring_tets = np.concatenate([self.ring_tets[keep_rings], ring[3]])
        return keep_pairs, keep_rings

    def _pairs_of(self, start, size):
        """The candidate pairs of the face runs (start, size): consecutive owners of a run (a run of more than
        two only in a folded mesh), unless the face is protected; their keys and place in the run."""
        many = size >= 2
        start, size = start[many], size[many]
        if np.all(size == 2):
            at, rank = start, np.zeros(len(start), np.int64)
        else:
            count = size - 1
            first = np.repeat(np.cumsum(count) - count, count)
            rank = np.arange(int(count.sum())) - first
            at = np.repeat(start, count) + rank
        key = self.face_keys[at]
        keep = ~member(self.protected_faces, key)
        at, key, rank = at[keep], key[keep], rank[keep]
        return np.stack([self.face_owner[at], self.face_owner[at + 1]], axis=1), key, rank

    def _rings_of(self, start, size):
        """The candidate edges of the edge runs (start, size): in 2 to max_ring tets and not protected; their
        ends, keys, degrees and tets (padded with -1)."""
        sel = (size >= 2) & (size <= self.max_ring)
        start, size = start[sel], size[sel]
        key = self.edge_keys[start]
        keep = ~member(self.protected_edges, key)
        start, size, key = start[keep], size[keep], key[keep]
        slot = np.arange(self.max_ring)
        at = np.minimum(start[:, None] + slot, max(len(self.edge_owner) - 1, 0))
        tets = np.where(slot < size[:, None], self.edge_owner[at], -1) if len(start) else np.zeros((0, self.max_ring), np.int64)
        return np.stack([key // self.base, key % self.base], axis=1), key, size, tets

    def has_face(self, keys: np.ndarray) -> np.ndarray:
        return member(self.face_keys, keys)

    def has_edge(self, keys: np.ndarray) -> np.ndarray:
        return member(self.edge_keys, keys)
