"""The conforming air's sliver flips (step 3 of conforming_air.py): each sliver's flips are tried in turn, the first
that raises the minimum quality of the tets it replaces and makes only allowed tets is kept.

The result is the trial-and-rollback algorithm's, tet for tet (each trial made, judged, undone), but cheaper:

* a trial is judged before it changes the mesh (:meth:`_FlipMesh.replacement`, scalar qualities), and an edge
  removal whose fan folds (a new tet not positive) is no trial at all;
* a valid but rejected trial still makes and undoes its tets, set for set (``_made_and_undone``): the flips'
  results follow the iteration order of the mesh's small sets of tet ids (a face's two tets, an edge's tets),
  and that order depends on each set's history, so the same history gives the same tets;
* an edge's removals are kept while no kept flip changes its tets, and a sliver where no flip was kept is
  replayed (its valid trials made and undone again, the rest skipped) while nothing it read has changed.
(BENCHMARKS.md, "Real garments' sizes".)
"""

from __future__ import annotations

import math

import numpy as np

from .measures import tet_qualities
from .tetrahedralize import _FACE_LIST, _FlipMesh, _skey, _tet_face_keys

_EDGE_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
_QUALITY_SCALE = 12.0 / math.sqrt(2.0) / 6.0

# The scalar quality differs from tet_qualities' (numpy's order of sums) by rounding only: about 1e-13 at
# most (a six-volume's rounding, some 10 eps times the product of three edges, over l_rms^3, times 42). Closer
# minima than this are compared on tet_qualities itself, so that every decision is the vectorized one's.
QUALITY_TIE = 1e-9


def tet_quality(P: list, tv) -> float:
    """tet_qualities (measures.py) of one tet ``tv`` over points ``P`` (a list of 3-tuples), in scalar floats."""
    (ax, ay, az), (bx, by, bz), (cx, cy, cz), (dx, dy, dz) = P[tv[0]], P[tv[1]], P[tv[2]], P[tv[3]]
    ux, uy, uz = bx - ax, by - ay, bz - az
    vx, vy, vz = cx - ax, cy - ay, cz - az
    wx, wy, wz = dx - ax, dy - ay, dz - az
    squares = ux * ux + uy * uy + uz * uz + vx * vx + vy * vy + vz * vz + wx * wx + wy * wy + wz * wz
    for px, py, pz, qx, qy, qz in ((bx, by, bz, cx, cy, cz), (bx, by, bz, dx, dy, dz), (cx, cy, cz, dx, dy, dz)):
        squares += (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
    if squares <= 0.0:
        return 0.0
    six_volume = (uy * vz - uz * vy) * wx + (uz * vx - ux * vz) * wy + (ux * vy - uy * vx) * wz
    return _QUALITY_SCALE * six_volume / math.sqrt(squares / 6.0) ** 3


def _interior_faces(sets: list) -> set:
    """The face keys that two of the tets ``sets`` share."""
    count = {}
    for s in sets:
        for key in _tet_face_keys(s):
            count[key] = count.get(key, 0) + 1
    return {key for key, c in count.items() if c == 2}


class SliverMesh(_FlipMesh):
    """A flip mesh whose :meth:`improve` flips a sliver into better tets (see the module's docstring)."""

    def __init__(self, points: np.ndarray, tets: np.ndarray, protected: set, allowed):
        super().__init__(points, tets, protected)
        self.points = points
        self.allowed = allowed  # tet tuple -> bool: may a flip make this tet
        self.clock = 0  # kept flips so far
        self.changed: dict = {}  # sorted edge -> the clock of the last kept flip that made or removed a tet on it
        # sliver tuple -> (clock, the faces beyond its edges' tets that it looked up and whether they were there,
        # its valid trials), where improve kept no flip
        self.failed: dict = {}
        self.removals: dict = {}  # sorted edge -> (clock, _removals of it)

    def raises_quality(self, new: list, old: list) -> bool:
        """min quality of tets ``new`` > min quality of tets ``old`` (tuples), as tet_qualities decides it."""
        P = self.P
        q_old = min(tet_quality(P, t) for t in old)
        near = False
        for t in new:
            q = tet_quality(P, t)
            if q < q_old - QUALITY_TIE:
                return False
            near = near or q <= q_old + QUALITY_TIE
        if not near:
            return True
        return tet_qualities(self.points, np.asarray(new, np.int64)).min() > tet_qualities(self.points, np.asarray(old, np.int64)).min()

    def _trial(self, old: list, new_sets: list, sides, valid: list, what) -> bool:
        """Keeps the flip of tets ``old`` into ``new_sets`` if it is valid and improves; a valid one that does not
        is made and undone (``valid`` gets ``(what, its tets)``), so the mesh is as before, its sets' history included."""
        oriented = self.replacement(old, new_sets, sides)
        if oriented is None:
            return False
        before = [self.T[k] for k in old]
        if all(self.allowed(t) for t in oriented) and self.raises_quality(oriented, before):
            self.exchange(old, oriented)
            self.clock += 1
            for t in before + oriented:
                for i, j in _EDGE_PAIRS:
                    self.changed[_skey((t[i], t[j]))] = self.clock
            return True
        self._made_and_undone(old, oriented)
        valid.append((what, oriented))
        return False

    def _made_and_undone(self, old: list, oriented: list) -> None:
        """A rejected trial: tets ``old`` removed, tets ``oriented`` added (ids first, first + 1, ...) and
        removed, the old tets added back under new ids, each set of tet ids getting the adds and discards that
        ``exchange`` and ``remove`` would give it, in their order. The new tets' interior faces, which no tet had,
        get sets that go again (the face dict is never iterated: its own history is no result's), and so do the
        faces on the mesh's boundary (fresh sets, as the old tets' re-adding makes them)."""
        T, FK, alive, face, vert = self.T, self.FK, self.alive, self.face, self.vert
        for k in old:  # self.remove(k), inlined
            alive[k] = False
            for key in FK[k]:
                s = face[key]
                s.discard(k)
                if not s:
                    del face[key]
            for v in T[k]:
                vert[v].discard(k)
        first = len(T)
        ids = range(first, first + len(oriented))
        keys = [_tet_face_keys(tv) for tv in oriented]
        T += oriented
        FK += keys
        alive += [False] * len(oriented)
        for k, kk in zip(ids, keys):
            for key in kk:
                s = face.get(key)
                if s is not None:  # a face of the old tets' boundary, with its tet outside: the new tet's add, then discard
                    s.add(k)
                    s.discard(k)
        # per vertex: the new tets' adds, then their discards, in id order (other sets' operations commute)
        for k, tv in zip(ids, oriented):
            for v in tv:
                vert[v].add(k)
        for k, tv in zip(ids, oriented):
            for v in tv:
                vert[v].discard(k)
        k = len(T)
        for j in old:  # self.add(T[j]), inlined, with the face keys FK[j] it had
            tv, kk = T[j], FK[j]
            T.append(tv)
            FK.append(kk)
            alive.append(True)
            for key in kk:
                face[key].add(k)
            for v in tv:
                vert[v].add(k)
            k += 1

    def _flip23_trial(self, f, valid: list | None) -> bool:
        """flip23 of face ``f`` as a trial; ``valid`` None: the replay of a valid, rejected one."""
        key = _skey(f)
        ts = list(self.face.get(key, ()))
        if len(ts) != 2 or key in self.protected:
            return False
        x, y, z = f
        u = [v for v in self.T[ts[0]] if v not in f][0]
        w = [v for v in self.T[ts[1]] if v not in f][0]
        sets = [(u, w, x, y), (u, w, y, z), (u, w, z, x)]
        if valid is not None:
            return self._trial(ts, sets, None, valid, f)
        self._made_and_undone(ts, self.replacement(ts, sets))  # tets in the order of ts now
        return False

    def improve(self, k: int) -> bool:
        """Applies the first flip of tet k (a 2-3 flip of a face, then a removal of an edge: each of its
        fans) that raises the minimum quality of the tets it replaces and makes only allowed tets.

        Every trial reads only the tets on k's edges (its faces' two tets, its edges' rings) and looks up faces:
        where it found none before, and since then no flip kept made or removed a tet on its edges, and the
        faces that its edge removals looked up are there or not as they were, it finds none again after the
        same valid trials: those are made and undone again, the rest skipped."""
        tv = self.T[k]
        memo = self.failed.get(tv)
        face = self.face
        if (memo is not None and all(self.changed.get(_skey((tv[i], tv[j])), 0) <= memo[0] for i, j in _EDGE_PAIRS)
                and all((key in face) is was for key, was in memo[1])):
            for what, oriented in memo[2]:
                if len(what) == 3:
                    self._flip23_trial(what, None)
                else:
                    old = list(self.edge_tets(*what))
                    self._made_and_undone(old, oriented)
            return False
        valid, looked_up = [], []
        for a, b, c in _FACE_LIST:
            if self._flip23_trial((tv[a], tv[b], tv[c]), valid):
                return True
        for i, j in _EDGE_PAIRS:
            sides, candidates = self._removals(tv[i], tv[j])
            for sets, interior in candidates:
                # replacement() looks up its new interior faces: beyond tv's edges (a flip23's hold one of them)
                looked_up += [(key, key in face) for key in interior]
                if self._trial(list(self.edge_tets(tv[i], tv[j])), sets, sides, valid, (tv[i], tv[j])):
                    return True
        # what it read: the tets on its edges (all its trials' old tets), the faces it looked up
        self.failed[tv] = (self.clock, looked_up, valid)
        return False

    def _removals(self, u: int, v: int) -> tuple:
        """(``_sides`` of edge uv's tets, [(an edge removal whose fan does not fold, its new interior faces
        beyond the edge's tets)]): a pure function of the tets on the edge, so kept while no kept flip changes
        them (a rolled-back trial leaves the same tets, as tuples, under new ids), and for both directions of
        the edge (the ring and its fans are the same; each new tet pair lists u's tet first)."""
        edge = _skey((u, v))
        kept = self.removals.get(edge)
        if kept is None or self.changed.get(edge, 0) > kept[0]:
            ts, removals = self.edge_removals(*edge)
            sides, candidates = None, []
            if removals:
                sides = self._sides(ts)
                # protected faces around the edge: every removal destroys them (invalid)
                if self.protected.isdisjoint(sides[1]):
                    candidates = [(sets, _interior_faces(sets) - sides[1]) for sets in removals if not self._fan_folds(sets, sides[0])]
            kept = self.removals[edge] = (self.clock, sides, candidates)
        if u < v:
            return kept[1], kept[2]
        return kept[1], [([sets[i ^ 1] for i in range(len(sets))], interior) for sets, interior in kept[2]]

    def _fan_folds(self, sets: list, bnd: dict) -> bool:
        """True where an edge removal's new tet is not positive, oriented as replacement() orients it (by its
        face opposite its first vertex, on the edge's boundary): such a removal is invalid, and needs no trial."""
        orient = self.orient
        for s in sets:
            face = bnd.get(_skey(s[1:]))
            if face is not None and orient(face[0], face[2], face[1], s[0]) <= 0:
                return True
        return False
