"""Constrained Bowyer-Watson insertion of a surface's vertices into a tet mesh (step 2 of conforming_air.py).

The mesh is kept in flat lists, as delaunay3d.py keeps its own: each tet's vertices, its four neighbours (across
face i, opposite vertex i: ``tets._FACES``), a bit per face for the protected (surface) faces, and each vertex's
set of tets. No face is sorted or looked up by its vertices: a new tet's faces are the cavity's boundary face, with
the neighbour and protection of the tet it replaces, and three faces through the new point, which no protected
face contains (the surfaces already recovered are other surfaces' triangles), linked to each other by their edges.

The points go in in the caller's order, which decides the tets: conforming_air.py inserts each surface's vertices in
:func:`brio_order` (a surface's own order, ring by ring, made cavities that grow like the square root of its size).
For a given order the result is that of the face-keyed mesh this replaced (tests/test_insertion.py keeps it), tet
for tet in the same order: the predicates are called on the same vertices, and the cavity is the same Python set built by the same
additions, so that its iteration order, which orders the new tets, is the same too. The vertices' sets are kept
for that reason: a point on a face or an edge starts its cavity from the tets around it in their set's order.
"""

from __future__ import annotations

from operator import itemgetter

import numpy as np

from ..errors import InputError
from .delaunay3d import _morton_order
from .predicates import indexed_predicates_3d
from .tets import _FACE_LIST, _FACES, _packed_keys, face_keys

_FACE_OF = [itemgetter(*f) for f in _FACE_LIST]  # a tet's outward face i

# numpy's default_rng seed of the insertion order: a constant, so that a scene builds the same tets on every run
# and machine
BRIO_SEED = 2003
BRIO_FIRST_ROUND = 64  # the first round's size at most (the rounds before it would be a few points each)


def brio_order(points: np.ndarray, ids: np.ndarray, seed: int = BRIO_SEED) -> np.ndarray:
    """``ids`` in a biased randomized insertion order (Amenta, Choi and Rote 2003; CGAL's and TetGen's): a random
    permutation cut into rounds of doubling size (the last half, the quarter before it, ...), each round in Morton
    order of its points, so that the walk from the last new tet is short. The random rounds keep each cavity
    small: a surface's own order (a sleeve ring by ring) grows each cavity with the surface's size (BENCHMARKS.md,
    "Real garments' sizes")."""
    ids = np.asarray(ids, dtype=np.int64)
    drawn = ids[np.random.default_rng(seed).permutation(len(ids))]
    rounds, end = [], len(drawn)
    while end > BRIO_FIRST_ROUND:
        rounds.append(drawn[end // 2 : end])
        end //= 2
    rounds.append(drawn[:end])
    return np.concatenate([r[_morton_order(points[r])] for r in reversed(rounds) if len(r)] or [ids])


class InsertionMesh:
    """A tet mesh into which points are inserted without crossing protected faces (constrained
    Bowyer-Watson): a new point's cavity grows from the tets that contain it through unprotected faces into
    tets whose circumsphere holds it, then shrinks until every new tet is positive. A new edge therefore never
    crosses a surface already recovered: adding surfaces one at a time keeps edges from spanning two gaps,
    the configuration that flips cannot repair.

    ``tets`` (t, 4) positive, ``protected`` (m, 3) the triangles (vertex triples) that must stay faces."""

    def __init__(self, points: np.ndarray, tets: np.ndarray, protected: np.ndarray, tie_break: bool = False):
        if len(points) > 1 << 21:  # the faces' keys and the edges' (u << 21 | w) pack ids in 21 bits
            raise InputError("vertex ids must lie in [0, 2**21) for face keys")
        self.orient, self.insphere = indexed_predicates_3d(points, tie_break)  # exact, on vertex ids
        t = np.asarray(tets, dtype=np.int64).reshape(-1, 4)
        f = t[:, _FACES]
        keys = _packed_keys(f[..., 0], f[..., 1], f[..., 2]).ravel()
        order = np.argsort(keys, kind="stable")
        same = keys[order[1:]] == keys[order[:-1]]
        if (same[1:] & same[:-1]).any():
            raise RuntimeError("a face of three tets in the insertion's mesh (bug)")
        across = np.full(len(keys), -1, np.int64)
        across[order[:-1][same]] = order[1:][same] // 4
        across[order[1:][same]] = order[:-1][same] // 4
        bits = np.isin(keys, face_keys(protected)).reshape(-1, 4) @ np.array([1, 2, 4, 8])
        self.T = [tuple(tv) for tv in t.tolist()]
        self.N = across.reshape(-1, 4).tolist()  # N[k][i]: the tet across face i of tet k, -1 on the boundary
        self.guard = bits.tolist()  # bit i of guard[k]: face i of tet k is protected
        self.alive = [True] * len(self.T)
        self.vert = [set() for _ in range(len(points))]  # vertex -> tets, each filled in increasing id as the flip mesh's
        vert = self.vert
        for k, tv in enumerate(self.T):
            for v in tv:
                vert[v].add(k)

    def _locate(self, q: int, start: int) -> list[int]:
        """The tets whose closure holds point q (walk by exact orientations)."""
        T, N, orient = self.T, self.N, self.orient
        k = start
        signs = None
        for _ in range(4 * len(T) + 16):
            tv, nk = T[k], N[k]
            signs = []
            for n, (i, j, m) in enumerate(_FACE_LIST):
                s = orient(tv[i], tv[m], tv[j], q)  # beyond outward face (tv[i], tv[j], tv[m]) when negative
                signs.append(s)
                if s < 0 and nk[n] >= 0:
                    k = nk[n]
                    signs = None
                    break
            if signs is not None:
                break
        if signs is None:  # the walk's step limit: k's signs not taken yet
            tv = T[k]
            signs = [orient(tv[i], tv[m], tv[j], q) for i, j, m in _FACE_LIST]
        if min(signs) < 0:
            raise RuntimeError("a surface vertex lies outside the air mesh's box (bug)")
        if min(signs) > 0:
            return [k]
        # q on a face or an edge of k: every tet around it holds it too (they share a vertex of k)
        near = set().union(*(self.vert[v] for v in T[k]))
        return [j for j in near if all(orient(a, c, b, q) >= 0 for a, b, c in (face(T[j]) for face in _FACE_OF))]

    def insert(self, q: int, start: int) -> int:
        """Inserts vertex q (the walk starts at tet ``start``); returns the id of the last new tet."""
        T, N, guard, insphere, orient = self.T, self.N, self.guard, self.insphere, self.orient
        seed = self._locate(q, start)
        cavity, stack = set(seed), list(seed)
        outside = set()  # tets whose circumsphere was tested and does not hold q: a neighbour of several cavity tets is tested once
        while stack:
            k = stack.pop()
            g = guard[k]
            for i, nb in enumerate(N[k]):
                if nb < 0 or nb in cavity or nb in outside or g and g >> i & 1:
                    continue
                a, b, c, d = T[nb]
                if insphere(a, b, c, d, q) > 0:
                    cavity.add(nb)
                    stack.append(nb)
                else:
                    outside.add(nb)
        sees = {}  # boundary face 4 k + i -> orient(face, q), kept over the shrink's rounds
        while True:  # shrink to a star around q: every boundary face must see q on its inner side
            boundary, surface = [], []  # faces 4 k + i of the cavity's boundary, and of its inside on a protected face
            for k in cavity:
                g = guard[k]
                for i, nb in enumerate(N[k]):
                    if nb not in cavity:
                        boundary.append(4 * k + i)
                    elif g and g >> i & 1:
                        surface.append(4 * k + i)
            bad = self._across_surface(cavity, seed, surface) if surface else []
            faces = [_FACE_OF[f & 3](T[f >> 2]) for f in boundary]  # outward
            inner = set().union(*[T[k] for k in cavity]).difference(*faces)
            for f, (a, b, c) in zip(boundary, faces):
                if f >> 2 not in seed:
                    s = sees.get(f)
                    if s is None:
                        s = sees[f] = orient(a, c, b, q)
                    if s <= 0:
                        bad.append(f >> 2)
            if inner:
                bad += [k for k in cavity if k not in seed and not inner.isdisjoint(T[k])]
            if not bad:
                break
            cavity -= set(bad)
        return self._fill(q, cavity, boundary, faces)

    def _across_surface(self, cavity: set, seed: list, surface: list) -> list:
        """Of two cavity tets on either side of a protected face (4 k + i), the one met second in the cavity's
        order goes, unless it is a seed tet (q lies in it): then the other one."""
        N = self.N
        at = {k: n for n, k in enumerate(cavity)}
        bad = []
        for f in surface:
            k, nb = f >> 2, N[f >> 2][f & 3]
            if at[nb] < at[k]:
                bad.append(k if k not in seed else nb)
        return bad

    def _fill(self, q: int, cavity: set, boundary: list, faces: list) -> int:
        """Replaces the tets ``cavity`` by q joined to each boundary face 4 k + i (vertices ``faces``, outward), in
        the boundary's order: new tet n on face (a, b, c) is (a, c, b, q), its faces 0, 1, 2 through q and the
        face's edges b-c, a-b, c-a, and the new tet across one of them is that of the boundary face that holds
        the edge the other way round."""
        T, N, guard, alive, vert = self.T, self.N, self.guard, self.alive, self.vert
        for k in cavity:
            alive[k] = False
            for v in T[k]:
                vert[v].discard(k)
        first = len(T)
        edge = {}  # a boundary face's directed edge u << 21 | w -> its new tet
        for n, (a, b, c) in enumerate(faces, first):
            edge[b << 21 | c] = edge[a << 21 | b] = edge[c << 21 | a] = n
        try:
            around = [[edge[c << 21 | b], edge[b << 21 | a], edge[a << 21 | c], N[f >> 2][f & 3]] for f, (a, b, c) in zip(boundary, faces)]
        except KeyError:
            raise RuntimeError("an insertion's cavity boundary is not a closed surface (bug)") from None
        for n, (f, nb) in enumerate(zip(boundary, [x[3] for x in around]), first):
            if nb >= 0:
                back = N[nb]
                back[back.index(f >> 2)] = n
        T += [(a, c, b, q) for a, b, c in faces]
        N += around
        guard += [8 if guard[f >> 2] >> (f & 3) & 1 else 0 for f in boundary]
        alive += [True] * len(faces)
        for n, (a, b, c) in enumerate(faces, first):
            vert[a].add(n)
            vert[c].add(n)
            vert[b].add(n)
        vert[q].update(range(first, len(T)))
        return len(T) - 1

    def tets(self) -> np.ndarray:
        return np.asarray([tv for tv, al in zip(self.T, self.alive) if al], dtype=np.int64).reshape(-1, 4)
