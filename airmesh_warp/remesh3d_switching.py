"""The 3D remesher's adjacency as sorted entries (``remesh3d_adjacency.TetAdjacency``) during large rounds and as
hash tables (``remesh3d_hash.HashedAdjacency``) during runs of small ones, moved from one to the other where the
rounds change size.

Why both: a large round (a fifth to two thirds of the tets rewritten) costs the sorted entries two numpy sorts that
stream through memory, and the hash tables tens of thousands of edits at random places (slower here, and much
slower once the tables outgrow the cache); a small round costs the sorted entries some 150 numpy calls, and the
hash tables one kernel launch. Both keep each key's tets in the same order, so the flips are the same whichever
holds the adjacency; a move hands one's entries to the other (sorted by key, each key's tets in order) and the
next round marks every candidate anew.
"""

from __future__ import annotations

import numpy as np

from .kept_buffers import KeptBuffers
from .remesh3d_adjacency import TetAdjacency
from .remesh3d_hash import HashedAdjacency


class SwitchingAdjacency:
    """TetAdjacency's interface, held by a TetAdjacency or a HashedAdjacency (module docstring)."""

    # small rounds in a row (within a pass or across passes) after which the hash tables take over, at least, and
    # per tet: a move costs about what a few small rounds of the sorted entries do at 3k tets (the tables built,
    # every candidate marked anew) and grows with the mesh, a small round's saving does not (BENCHMARKS.md)
    small_rounds_to_move = 3
    small_rounds_per_tet = 1e-3

    def __init__(self, protected: np.ndarray, base: int, max_ring: int, kept: KeptBuffers):
        self.sorted = TetAdjacency(protected, base, max_ring, kept)
        self.hashed = HashedAdjacency(protected, base, max_ring, kept)
        self.active = self.sorted
        self.base, self.kept, self.max_ring = base, kept, max_ring
        self.small_rounds = 0
        self.moves = 0  # moves from one to the other

    def rebuild(self, tets: np.ndarray) -> None:
        self.sorted.rebuild(tets)
        self.active = self.sorted
        self.small_rounds = 0

    def update(self, tets: np.ndarray, changed: np.ndarray, gone: np.ndarray, gone_tets: np.ndarray, k_old: int):
        """TetAdjacency.update, by the one that holds the adjacency, or by the other after a move (then None:
        every candidate is new)."""
        large = len(changed) > self.sorted.rebuild_fraction * len(tets)
        self.small_rounds = 0 if large else self.small_rounds + 1
        if large and self.active is self.hashed:
            self.sorted.load(*self.hashed.entries(), k_old, candidates=False)  # the large round lists them
        elif self.active is self.sorted and self.small_rounds >= max(self.small_rounds_to_move, self.small_rounds_per_tet * len(tets)):
            self.hashed.load(self.sorted.faces.arrays(), self.sorted.edges.arrays(), k_old)
        else:
            return self.active.update(tets, changed, gone, gone_tets, k_old)
        self.active = self.sorted if large else self.hashed
        self.moves += 1
        self.active.update(tets, changed, gone, gone_tets, k_old)
        return None

    @property
    def edits(self) -> int:
        return self.sorted.edits + self.hashed.edits

    pair_list = property(lambda self: self.active.pair_list)
    ring_list = property(lambda self: self.active.ring_list)
    pairs = property(lambda self: self.active.pairs)
    pair_keys = property(lambda self: self.active.pair_keys)
    ring_edges = property(lambda self: self.active.ring_edges)
    ring_degree = property(lambda self: self.active.ring_degree)
    ring_tets = property(lambda self: self.active.ring_tets)
    ring_keys = property(lambda self: self.active.ring_keys)

    def face_keys_of(self, faces: np.ndarray) -> np.ndarray:
        return self.sorted.face_keys_of(faces)

    def lookup_arrays(self):
        return self.active.lookup_arrays()

    def has_face(self, keys: np.ndarray) -> np.ndarray:
        return self.active.has_face(keys)

    def has_edge(self, keys: np.ndarray) -> np.ndarray:
        return self.active.has_edge(keys)
