"""The 3D remesher's face and edge adjacency on hash tables edited in place by Warp CPU kernels
(``kernels/remesh3d_hash.py``): TetAdjacency's interface (``remesh3d_adjacency``), which holds it during runs of
small rounds on the CPU (``remesh3d_switching``; alone with ``TetRemesher(adjacency="hashed")``). Other devices keep
the sorted entries: the kernels need a CPU compiler and run as one thread.

Two open-addressing tables, face key -> tets and edge key -> tets, each key's tets in the order the sorted
entries keep them (the first build's order, then each round's rewritten tets after the others, in the order of
``face_entries`` / ``edge_entries``), so that a face's two tets and an edge's ring start where they do there and
the flips are the same. A round takes its gone tets' faces and edges out and puts the new ones in (one kernel),
and makes the candidates of every slot it touched again (live or not, gain and walk reset): those are the rows the
next round marks, the others keep theirs. The candidates are compact rows (``SlotCandidates``: a slot's row given
the first time it is a candidate, kept for its life), put in key order where the remesher needs them so (ties of
gain go to the smaller key).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kept_buffers import KeptBuffers
from .kernels import remesh3d_hash as kh
from .remesh3d_adjacency import CandidateArrays, TetAdjacency, edge_keys, sorted_unique

FACE_WIDTH = 2  # tets a face slot holds (a row of 8 int32; a manifold mesh; more: built again with room for more)
EDGE_WIDTH = 10  # tets an edge slot holds (a row of 16 int32; more: the tables are built again with room for more)


def _room(keys: int) -> int:
    """Slots for ``keys`` keys: the power of two at or above twice as many (three quarters full: built again)."""
    return 1 << max(int(2 * keys - 1).bit_length(), 6)


def _zeros(n: int, dtype, *tail) -> wp.array:
    return wp.zeros((n, *tail) if tail else n, dtype=dtype, device="cpu")


def _tables(face_capacity: int, edge_capacity: int, widths: tuple, max_ring: int) -> kh.Tables:
    """Empty tables and candidate rows (kernels.remesh3d_hash.Tables) of the capacities given."""
    t = kh.Tables()
    nf, ne = face_capacity, edge_capacity
    t.face_mask, t.edge_mask = nf - 1, ne - 1
    t.face_rows, t.edge_rows = _slots(nf, widths[0]), _slots(ne, widths[1])
    t.pair_live, t.pair_keys, t.pairs, t.pair_gains = _zeros(nf, wp.uint8), _zeros(nf, wp.int64), _zeros(nf, wp.int32, 2), _zeros(nf, float)
    t.ring_live, t.ring_keys, t.ring_ends, t.ring_degree = _zeros(ne, wp.uint8), _zeros(ne, wp.int64), _zeros(ne, wp.int32, 2), _zeros(ne, wp.int32)
    t.ring_tets, t.ring_gains, t.ring_walked = _zeros(ne, wp.int32, max_ring), _zeros(ne, float), _zeros(ne, wp.int32)
    t.used, t.rows_used, t.status = _zeros(2, wp.int32), _zeros(2, wp.int32), _zeros(1, wp.int32)
    t.spill, t.spilled = _zeros(0, wp.int64, 3), _zeros(1, wp.int32)  # room given by update
    return t


def _slots(n: int, width: int) -> wp.array:
    """n empty slots of ``width`` tets."""
    rows = np.zeros((n, kh.FIRST + width), np.int32)
    rows[:, kh.KEY_HI] = -1
    return wp.array(rows, dtype=wp.int32, device="cpu")


def table_keys(rows: np.ndarray) -> np.ndarray:
    """Each slot's key (-1 or less: empty) from its two halves."""
    return (rows[:, kh.KEY_HI].astype(np.int64) << 32) | (rows[:, kh.KEY_LO].astype(np.int64) & 0xFFFFFFFF)


def _entries_of(rows: wp.array, spilled: np.ndarray | None = None):
    """(keys, tets) of a table: every key's tets in order, by key; ``spilled`` (slot, tet) rows: tets that found
    their slot's row full, after the row's (in their order)."""
    r = rows.numpy()
    counts = r[:, kh.COUNT]
    held = np.flatnonzero(counts > 0)
    n = counts[held]
    tets = r[held, kh.FIRST :]
    slot = np.repeat(held, n)
    tet = tets[np.arange(tets.shape[1]) < n[:, None]].astype(np.int64)
    place = np.arange(len(slot)) - np.repeat(np.cumsum(n) - n, n)
    if spilled is not None and len(spilled):
        slot = np.concatenate([slot, spilled[:, 0]])
        tet = np.concatenate([tet, spilled[:, 1]])
        place = np.concatenate([place, r.shape[1] + np.arange(len(spilled))])
    keys = table_keys(r)[slot]
    order = np.lexsort((place, keys))
    return keys[order], tet[order]


class SlotCandidates:
    """A candidate list of compact rows (kernels.remesh3d_hash.Tables: a slot's row, live or not), with its keys,
    payload ``columns`` and ``marks`` (numpy views of Warp CPU arrays, which the kernels reset): the interface of
    remesh3d_candidates.Candidates that the remesher and remesh3d_round use (a row that is not live has gain 0)."""

    def __init__(self, keys: wp.array, live: wp.array, rows_used: wp.array, which: int, columns: list, marks: list):
        self.keys, self.live, self._rows_used, self._which = keys.numpy(), live.numpy(), rows_used.numpy(), which
        self.columns = [c.numpy() for c in columns]
        self.marks = [m if isinstance(m, np.ndarray) else m.numpy() for m in marks]
        self._live_rows = None  # None: not known (rows made again since)

    def changed(self) -> None:
        """Some rows were made again (live or not, gain 0)."""
        self._live_rows = None

    def __len__(self) -> int:
        return len(self.live_rows())

    def live_rows(self) -> np.ndarray:
        if self._live_rows is None:
            self._live_rows = np.flatnonzero(self.live[: self._rows_used[self._which]])
        return self._live_rows

    def count(self, rows) -> int:
        return len(rows)

    def take(self, column: int, at: np.ndarray) -> np.ndarray:
        return np.take(self.columns[column], at, axis=0)

    def take_mark(self, column: int, at: np.ndarray) -> np.ndarray:
        return np.take(self.marks[column], at, axis=0)

    column_at, mark_at = take, take_mark

    def put_marks(self, at: np.ndarray, values: list) -> None:
        """The marks of the rows ``at`` (every live row, or rows made again since the last marking)."""
        for c, v in zip(self.marks, values):
            c[at] = v

    def marked(self, column: int = 0) -> np.ndarray:
        """The live rows whose gain (mark 0) is positive, in key order."""
        rows = np.flatnonzero(self.marks[0][: self._rows_used[self._which]] > 0.0)
        return rows[np.argsort(self.keys[rows])] if len(rows) > 1 else rows

    def arrays(self):
        """(keys, columns, marks) of the live rows in key order."""
        rows = self.live_rows()
        rows = rows[np.argsort(self.keys[rows])]
        return self.keys[rows], [c[rows] for c in self.columns], [m[rows] for m in self.marks]


class HashedAdjacency(CandidateArrays):
    """TetAdjacency's interface (rebuild, update, pair_list, ring_list, has_face, has_edge) on hash tables
    (module docstring)."""

    # a round that rewrote more than this fraction of the tets makes every candidate again (the next round marks
    # them all); the flips are the same either way (a test sets it to 0)
    rebuild_fraction = np.inf

    def __init__(self, protected: np.ndarray, base: int, max_ring: int, kept: KeptBuffers):
        self.base = base
        self.max_ring = max_ring
        self.kept = kept
        self.protected_faces = sorted_unique(self.face_keys_of(protected))
        pe = protected[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        self.protected_edges = sorted_unique(edge_keys(pe[:, 0], pe[:, 1], base))
        self.edits = 0  # rounds that edited the tables (rather than building them again)
        self.round = 0  # the stamp of the last edit
        self.widths = (FACE_WIDTH, EDGE_WIDTH)

    @staticmethod
    def supports(base: int) -> bool:
        """Whether the packed face keys of vertex ids below ``base`` fit an int64 (the kernels' keys)."""
        return base ** 3 < 1 << 62

    # the sorted entries' keys and build order (from ``base``): each key's tets in the same order
    face_keys_of = TetAdjacency.face_keys_of
    face_entries = TetAdjacency.face_entries
    sorted_entries = TetAdjacency.sorted_entries

    # -- building ----------------------------------------------------------------------------------------------
    def rebuild(self, tets: np.ndarray) -> None:
        """The tables from scratch, each key's tets in the order of a sort of the entries (TetAdjacency.rebuild)."""
        self._build(*self.sorted_entries(tets), len(tets))

    def entries(self):
        """(faces, edges): each table's entries (keys, tets), sorted by key, each key's tets in order."""
        return _entries_of(self.tables.face_rows), _entries_of(self.tables.edge_rows)

    def load(self, faces, edges, k: int) -> None:
        """The tables of the entries ``faces`` and ``edges`` (keys, tets: sorted by key, each key's tets in their
        order), every candidate made anew."""
        self._build(faces, edges, k)

    def _build(self, faces, edges, k: int) -> None:
        """The tables of the entries ``faces`` and ``edges`` (keys, tets), each key's tets in the order given;
        every candidate made again."""
        self.count = k
        unique = [(int(np.count_nonzero(keys[1:] != keys[:-1])) + 1 if len(keys) else 0) + len(guarded)
                  for (keys, _), guarded in ((faces, self.protected_faces), (edges, self.protected_edges))]
        while True:
            t = _tables(_room(unique[0]), _room(unique[1]), self.widths, self.max_ring)
            wp.launch(kh.build_tables, dim=1, device="cpu",
                      inputs=[t, _cpu(faces[0]), _cpu(faces[1]), len(faces[0]), _cpu(edges[0]), _cpu(edges[1]), len(edges[0]),
                              _cpu(self.protected_faces), len(self.protected_faces), _cpu(self.protected_edges), len(self.protected_edges),
                              self.base, self.max_ring])
            if not int(t.status.numpy()[0]) & kh.OVERFLOW:
                break
            self.widths = (self.widths[0] * 2, self.widths[1] * 2)
        self.tables = t
        r = self.max_ring
        z = lambda n, dtype, *tail: np.zeros((n, *tail), dtype)  # noqa: E731  the marks the remesher keeps
        ne = t.edge_mask + 1
        self.pair_list = SlotCandidates(t.pair_keys, t.pair_live, t.rows_used, 0, [t.pairs], [t.pair_gains])
        self.ring_list = SlotCandidates(t.ring_keys, t.ring_live, t.rows_used, 1, [t.ring_ends, t.ring_degree, t.ring_tets],
                                        [t.ring_gains, z(ne, np.int32), t.ring_walked, z(ne, np.int32, r), z(ne, np.int32)])
        self._status = t.status.numpy()

    # -- a round's edits ---------------------------------------------------------------------------------------
    def update(self, tets: np.ndarray, changed: np.ndarray, gone: np.ndarray, gone_tets: np.ndarray, k_old: int):
        """As TetAdjacency.update: the tets ``changed`` are new, ``gone`` the ids whose tets ``gone_tets`` went.
        Returns the rows of the candidates made again that are live (pair rows, ring rows: the next round marks
        them; the others made again are not live, their gain 0), or None where the tables were built again (every
        candidate new)."""
        k = len(tets)
        self.count = k
        kept, t = self.kept, self.tables
        self.round += 1
        touched = len(gone) + len(changed)
        faces_dirty, faces_view = kept.buffer("hash_face_dirty", 4 * touched + 1, wp.int64)
        edges_dirty, edges_view = kept.buffer("hash_edge_dirty", 6 * touched + 1, wp.int64)
        counts, counts_view = kept.buffer("hash_counts", 2, wp.int32)
        if t.spill.shape[0] < 10 * len(changed):  # room for every tet put in (put_in's spill)
            t.spill = _zeros(int(12.5 * len(changed)) + 16, wp.int64, 3)
        kept.run(kh.edit_tables, 1, [t, kept.put("hash_old_rows", gone_tets, wp.int64, (4,)), kept.put("hash_old_ids", gone, wp.int64), len(gone),
                                     kept.put("hash_new_rows", np.take(tets, changed, axis=0), wp.int64, (4,)), kept.put("hash_new_ids", changed, wp.int64),
                                     len(changed), self.base, self.round, self.max_ring, faces_dirty, edges_dirty, counts])
        status = int(self._status[0])
        if status & kh.MISSING:
            raise RuntimeError("3D remesher: an entry to delete is not in the adjacency")
        if status & kh.OVERFLOW:  # a key's tets outgrew its row: built again with wider rows, every key's tets in order
            spill = t.spill.numpy()[: int(t.spilled.numpy()[0])]
            self.widths = (self.widths[0] * 2, self.widths[1] * 2)
            self._build(_entries_of(t.face_rows, spill[spill[:, 0] == 0, 1:]), _entries_of(t.edge_rows, spill[spill[:, 0] == 1, 1:]), k)
            return None
        if status & kh.CROWDED or len(changed) > self.rebuild_fraction * k:  # built again, each key's tets kept in order
            self._build(*self.entries(), k)
            return None
        self.edits += 1
        self.pair_list.changed()
        self.ring_list.changed()
        return faces_view[: counts_view[0]].copy(), edges_view[: counts_view[1]].copy()

    # -- lookups -----------------------------------------------------------------------------------------------
    def _has(self, rows: wp.array, mask: int, query: np.ndarray, name: str) -> np.ndarray:
        if len(query) == 0:
            return np.zeros(0, bool)
        found, view = self.kept.buffer(name + "_found", len(query), wp.uint8)
        self.kept.run(kh.has_keys, len(query), [self.kept.put(name, query, wp.int64), rows, mask, found])
        return view[: len(query)] != 0

    def lookup_arrays(self):
        """None: lookups by has_edge and has_face (TetAdjacency.lookup_arrays)."""
        return None

    def has_face(self, keys: np.ndarray) -> np.ndarray:
        return self._has(self.tables.face_rows, self.tables.face_mask, np.asarray(keys, np.int64), "hash_face_query")

    def has_edge(self, keys: np.ndarray) -> np.ndarray:
        return self._has(self.tables.edge_rows, self.tables.edge_mask, np.asarray(keys, np.int64), "hash_edge_query")


def _cpu(a: np.ndarray) -> wp.array:
    return wp.array(np.ascontiguousarray(a, np.int64), dtype=wp.int64, device="cpu", copy=False)
