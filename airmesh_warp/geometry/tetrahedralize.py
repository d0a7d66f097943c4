"""Air tetrahedral meshes in 3D: the layered (prism) construction and conforming recovery by flips.

The conventions (positive tets, outward faces, conforming) are those of ``tets.py``; the Delaunay
tetrahedralization is ``delaunay3d.py``, the air region and the mesh report ``tet_regions.py``. Every
public name of the four stays importable from here."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..errors import InputError
from .delaunay3d import delaunay_tets
from .predicates import indexed_predicates_3d
from .tet_regions import air_region_tets, boundary_faces, mesh_report
from .tets import (
    _FACE_LIST,
    _FACES,
    _as_ids,
    _as_points,
    _packed_keys,
    _tet_orientations,
    face_keys,
    nonpositive_tets,
    orient_tets,
    tet_faces,
)

__all__ = [
    "orient_tets",
    "layered_tets",
    "shell_tets",
    "delaunay_tets",
    "conform",
    "conform_partially",
    "check_conforming",
    "air_region_tets",
    "tet_faces",
    "face_keys",
    "boundary_faces",
    "mesh_report",
    "nonpositive_tets",
]


# ----------------------------------------------------------------------------------------------
# 1. layered construction
# ----------------------------------------------------------------------------------------------

# Relabellings of a prism (bottom 0,1,2; top 3,4,5 with i+3 above i) that bring label m to 0.
_PRISM_PERM = np.array(
    [
        [0, 1, 2, 3, 4, 5],
        [1, 2, 0, 4, 5, 3],
        [2, 0, 1, 5, 3, 4],
        [3, 4, 5, 0, 1, 2],
        [4, 5, 3, 1, 2, 0],
        [5, 3, 4, 2, 0, 1],
    ],
    dtype=np.int64,
)
# With the smallest global id at label 0, quads (0,1,4,3) and (0,2,5,3) take diagonals 0-4 and 0-5;
# quad (1,2,5,4) takes 1-5 or 2-4, from its smallest id.
_SPLIT_15 = np.array([[0, 1, 2, 5], [0, 1, 5, 4], [0, 4, 5, 3]], dtype=np.int64)
_SPLIT_24 = np.array([[0, 1, 2, 4], [0, 4, 2, 5], [0, 4, 5, 3]], dtype=np.int64)


def _prism_split(bottom: np.ndarray, top: np.ndarray) -> np.ndarray:
    """Splits prisms (bottom (f,3), top (f,3) global ids) into (f, 3, 4) tets, by the min-id rule.

    Every quad side face is cut by the diagonal through its smallest global id, a rule that depends
    only on the quad's four ids, so prisms sharing a quad cut it the same way (conforming), and that
    never yields the one unsplittable (cyclic) diagonal pattern.
    """
    six = np.concatenate([bottom, top], axis=1)
    m = np.argmin(six, axis=1)
    v = np.take_along_axis(six, _PRISM_PERM[m], axis=1)
    use15 = np.minimum(v[:, 1], v[:, 5]) < np.minimum(v[:, 2], v[:, 4])
    split = np.where(use15[:, None, None], _SPLIT_15[None], _SPLIT_24[None])
    return np.take_along_axis(v[:, None, :].repeat(3, axis=1), split, axis=2)


def layered_tets(layer_vertex_ids, triangles, points=None) -> np.ndarray:
    """Air tets filling the gaps of a stack of sheets with the same triangulation.

    ``layer_vertex_ids[k][i]`` is the global id of local vertex ``i`` in sheet ``k``; ``triangles``
    (f, 3) are local ids. Each gap k -> k+1 gets one prism per triangle, split into 3 tets (see
    :func:`_prism_split`): the result conforms to every sheet triangle by construction. Tets are
    ordered gap by gap, triangle by triangle, 3 per prism.

    With ``points`` the tets are oriented positive; each prism's three tets must have the same
    orientation sign in the prism's labelling (a twisted or flat prism raises InputError). Prisms
    are not compared with each other (triangle windings need not be consistent), so a stack whose
    layers already cross is not detected here: see ``intersections3d``. Without ``points`` the
    vertex order within a tet is arbitrary.
    """
    layers = [np.asarray(ids, dtype=np.int64).reshape(-1) for ids in layer_vertex_ids]
    if len(layers) < 2:
        raise InputError(f"layered_tets needs at least 2 layers, got {len(layers)}")
    nv = len(layers[0])
    if any(len(ids) != nv for ids in layers):
        raise InputError("all layers must have the same number of vertices")
    tri = _as_ids(triangles, 3, "triangles")
    if len(tri) == 0:
        return np.zeros((0, 4), dtype=np.int32)
    if tri.min() < 0 or tri.max() >= nv:
        raise InputError("triangles reference local vertex ids outside the layers")
    allids = np.concatenate(layers)
    ordered = np.sort(allids)
    if np.any(ordered[1:] == ordered[:-1]):
        raise InputError("layer vertex ids must be distinct (no vertex shared between or within layers)")
    if np.any(tri[:, 0] == tri[:, 1]) or np.any(tri[:, 1] == tri[:, 2]) or np.any(tri[:, 0] == tri[:, 2]):
        raise InputError("triangles have repeated vertices")
    gaps = [_prism_split(layers[k][tri], layers[k + 1][tri]) for k in range(len(layers) - 1)]
    tets = np.concatenate(gaps, axis=0)  # (prisms, 3, 4)
    if points is None:
        return tets.reshape(-1, 4).astype(np.int32)
    p = _as_points(points)
    if allids.max() >= len(p):
        raise InputError("layer vertex ids outside the points array")
    flat = tets.reshape(-1, 4)
    s = _tet_orientations(p, flat).reshape(-1, 3)
    bad = np.nonzero(~((s == s[:, :1]).all(axis=1)) | (s[:, 0] == 0))[0]
    if len(bad):
        f = len(tri)
        first = [(int(b // f), int(b % f)) for b in bad[:5]]
        raise InputError(
            f"{len(bad)} of {len(s)} prisms are flat or twisted (gap, triangle): first ones {first}"
        )
    neg = np.repeat(s[:, 0] < 0, 3)
    flat = flat.copy()
    flat[neg, 2], flat[neg, 3] = flat[neg, 3].copy(), flat[neg, 2].copy()
    return flat.astype(np.int32)


def shell_tets(inner_ids, outer_ids, triangles, points=None) -> np.ndarray:
    """Air tets between a collider surface (``inner_ids``) and its offset (``outer_ids``).

    The same operation as :func:`layered_tets` with two layers.
    """
    return layered_tets([inner_ids, outer_ids], triangles, points)


# ----------------------------------------------------------------------------------------------
# conforming: check and recovery by flips
# ----------------------------------------------------------------------------------------------


def check_conforming(tets, triangles) -> np.ndarray:
    """Ids of ``triangles`` (f, 3) that are not a face of any tet (as unordered vertex triples)."""
    tri = _as_ids(triangles, 3, "triangles")
    t = _as_ids(tets, 4, "tets")
    if len(tri) == 0:
        return np.zeros(0, dtype=np.int64)
    if len(t) == 0:
        return np.arange(len(tri))
    # every tet face's key (no (4t, 3) face array), then a sorted search (np.unique / np.isin were far slower: BENCHMARKS.md, Build time)
    fk = np.concatenate([_packed_keys(t[:, i], t[:, j], t[:, k]) for i, j, k in _FACES])
    fk.sort()
    tk = face_keys(tri)
    pos = np.minimum(np.searchsorted(fk, tk), len(fk) - 1)
    return np.nonzero(fk[pos] != tk)[0]


def _skey(f):
    return tuple(sorted(f))


def _tet_face_keys(tv) -> tuple:
    """The sorted keys of tet ``tv``'s four faces, in _FACE_LIST order (face i is opposite vertex i): one sort
    instead of one per face."""
    w, x, y, z = sorted(tv)
    omit = {w: (x, y, z), x: (w, y, z), y: (w, x, z), z: (w, x, y)}
    a, b, c, d = tv
    return omit[a], omit[b], omit[c], omit[d]


class _FlipMesh:
    """Mutable tet mesh with face and vertex incidence, for local flips."""

    def __init__(self, points: np.ndarray, tets: np.ndarray, protected: set, tie_break: bool = False):
        self.P = [tuple(r) for r in points.tolist()]
        self.orient, self.insphere = indexed_predicates_3d(self.P, tie_break)  # exact, on vertex ids
        self.T: list = []
        self.FK: list = []  # each tet's face keys (_tet_face_keys), kept so that no face is sorted twice
        self.alive: list = []
        self.face = defaultdict(set)  # sorted face -> tets
        self.vert = [set() for _ in range(len(self.P))]  # vertex -> tets
        self.protected = protected  # sorted faces that must not be destroyed
        for tv in tets.tolist():
            self.add(tuple(tv))

    def add(self, tv) -> int:
        k = len(self.T)
        self.T.append(tv)
        keys = _tet_face_keys(tv)
        self.FK.append(keys)
        self.alive.append(True)
        face = self.face
        for key in keys:
            face[key].add(k)
        vert = self.vert
        for v in tv:
            vert[v].add(k)
        return k

    def remove(self, k: int):
        self.alive[k] = False
        face = self.face
        for key in self.FK[k]:
            s = face[key]
            s.discard(k)
            if not s:
                del face[key]
        vert = self.vert
        for v in self.T[k]:
            vert[v].discard(k)

    def has_face(self, f) -> bool:
        return _skey(f) in self.face

    def _faces_of(self, k: int):
        """Tet k's four outward faces (face i opposite vertex i)."""
        tv = self.T[k]
        return [(tv[a], tv[b], tv[c]) for a, b, c in _FACE_LIST]

    def edge_tets(self, u, v) -> set:
        return self.vert[u] & self.vert[v]

    def has_edge(self, u, v) -> bool:
        return bool(self.edge_tets(u, v))


    def _sides(self, old: list) -> tuple[dict, set]:
        """(the boundary of tets ``old``: sorted face -> outward face, their interior faces)."""
        T = self.T
        count, bnd = {}, {}
        for k in old:
            tv = T[k]
            for f, key in zip(_FACE_LIST, self.FK[k]):
                count[key] = count.get(key, 0) + 1
                bnd[key] = (tv[f[0]], tv[f[1]], tv[f[2]])
        return {k: v for k, v in bnd.items() if count[k] == 1}, {k for k, c in count.items() if c == 2}

    def replace(self, old: list, new_sets: list, sides=None) -> bool:
        """Replaces tets ``old`` by tets with vertex sets ``new_sets`` if that is a valid flip
        (:meth:`replacement`). ``sides``: ``_sides(old)`` when the caller tries several ``new_sets`` of one ``old``."""
        oriented = self.replacement(old, new_sets, sides)
        if oriented is None:
            return False
        self.exchange(old, oriented)
        return True

    def exchange(self, old: list, oriented: list) -> None:
        """Removes tets ``old``, then adds the tets ``oriented`` (in that order: the new ids follow it)."""
        for k in old:
            self.remove(k)
        for tv in oriented:
            self.add(tv)

    def replacement(self, old: list, new_sets: list, sides=None) -> list | None:
        """The new tets (oriented) that replace tets ``old`` if tets with vertex sets ``new_sets`` are a valid flip
        of them, else None; the mesh is not changed.

        Valid: same boundary (as oriented faces), no protected face destroyed, no new interior face
        already present elsewhere, and every new tet, oriented by a boundary face it contains, has
        strictly positive exact volume (a positively oriented complex with the same boundary tiles
        the same region)."""
        bnd, old_interior = sides or self._sides(old)
        # the orientations first: most rejected flips (an edge's non-convex fans) fail there
        oriented, new_keys = [], []
        for s in new_sets:
            keys = _tet_face_keys(s)
            new_keys.append(keys)
            for key in keys:  # the first face (in _FACE_LIST order) on the boundary orients the tet
                if key in bnd:
                    a, b, c = bnd[key]
                    (w,) = [x for x in s if x not in key]
                    tv = (a, c, b, w)  # outward face (a, b, c) of a positive tet (a, c, b, w)
                    if self.orient(*tv) <= 0:
                        return None
                    oriented.append(tv)
                    break
            else:
                return None
        new_count = {}
        for keys in new_keys:
            for key in keys:
                new_count[key] = new_count.get(key, 0) + 1
        new_bnd = {k for k, c in new_count.items() if c == 1}
        new_interior = {k for k, c in new_count.items() if c == 2}
        if new_bnd != bnd.keys() or any(c > 2 for c in new_count.values()):
            return None
        # old_interior & (protected - new_interior), without copying the whole protected set per flip
        if any(key in self.protected and key not in new_interior for key in old_interior):
            return None
        for key in new_interior - old_interior:
            if key in self.face:
                return None
        return oriented

    def flip23(self, face) -> bool:
        ts = list(self.face.get(_skey(face), ()))
        if len(ts) != 2 or _skey(face) in self.protected:
            return False
        x, y, z = face
        u = [v for v in self.T[ts[0]] if v not in face][0]
        w = [v for v in self.T[ts[1]] if v not in face][0]
        return self.replace(ts, [(u, w, x, y), (u, w, y, z), (u, w, z, x)])

    def _ring(self, ts, u, v):
        """The vertices around edge uv in cyclic order (consecutive ones share a tet), or None when the
        edge is on the mesh boundary (its link is not a closed cycle)."""
        adj = defaultdict(list)
        for k in ts:
            a, b = [x for x in self.T[k] if x != u and x != v]
            adj[a].append(b)
            adj[b].append(a)
        if len(adj) != len(ts) or any(len(n) != 2 for n in adj.values()):
            return None
        start = min(adj)
        ring, prev = [start], None
        while len(ring) < len(ts):
            nxt = [x for x in adj[ring[-1]] if x != prev]
            prev = ring[-1]
            ring.append(min(nxt) if len(ring) == 1 else nxt[0])
        return ring if ring[-1] in adj[start] else None

    def edge_removals(self, u, v, want=None) -> tuple[list, list]:
        """(the tets around edge uv, the tet sets of each of its removals): the n tets become 2(n-2) tets,
        a fan triangulation of its ring joined to u and to v (n = 3: the 3-2 flip, n = 4: the 4-4 flip), one
        per fan apex, those whose fan holds edge ``want`` first; none for a boundary edge or n > 8."""
        ts = list(self.edge_tets(u, v))
        if len(ts) < 3 or len(ts) > 8:
            return ts, []
        ring = self._ring(ts, u, v)
        if ring is None:
            return ts, []
        n = len(ring)
        options = list(range(n)) if n > 3 else [0]
        if want is not None:
            w = set(want)
            options.sort(key=lambda a: not (ring[a] in w and any(ring[(a + j) % n] in w for j in range(2, n - 1))))
        fans = ([(ring[a], ring[(a + j) % n], ring[(a + j + 1) % n]) for j in range(1, n - 1)] for a in options)
        return ts, [[t + (x,) for t in fan for x in (u, v)] for fan in fans]

    def flip_edge(self, u, v, want=None) -> bool:
        """Edge removal (:meth:`edge_removals`): the first valid one is applied."""
        ts, removals = self.edge_removals(u, v, want)
        sides = self._sides(ts) if removals else None
        return any(self.replace(ts, sets, sides) for sets in removals)

    def recover_edge(self, p, q, budget: int) -> bool:
        for _ in range(budget):
            if self.has_edge(p, q):
                return True
            progressed = False
            for k in list(self.vert[p]):
                if not self.alive[k]:
                    continue
                tv = self.T[k]
                x, y, z = [v for v in tv if v != p]
                if q in (x, y, z):
                    continue
                # does the ray p->q leave the tet through face (x, y, z) (closed)?
                s1 = self.orient(p, q, x, y)
                s2 = self.orient(p, q, y, z)
                s3 = self.orient(p, q, z, x)
                sg = [s for s in (s1, s2, s3) if s != 0]
                if not sg or not (all(s > 0 for s in sg) or all(s < 0 for s in sg)):
                    continue
                if self.orient(x, y, z, p) * self.orient(x, y, z, q) > 0:
                    continue  # q before the face: the segment ends inside this tet's cone (blocked)
                zeros = [e for e, s in zip(((x, y), (y, z), (z, x)), (s1, s2, s3)) if s == 0]
                if len(zeros) == 0:
                    ok = self.flip23((x, y, z))
                    if not ok:
                        # non-convex pair: remove an edge of the crossed face by a 3-2 flip instead
                        for e in ((x, y), (y, z), (z, x)):
                            if len(self.edge_tets(*e)) == 3 and self.flip_edge(*e):
                                ok = True
                                break
                elif len(zeros) == 1:
                    ok = self.flip_edge(*zeros[0], want=(p, q))
                else:
                    ok = False  # passes through a vertex: cannot be recovered
                if ok:
                    progressed = True
                    break
            if not progressed:
                return False
        return self.has_edge(p, q)

    def recover_face(self, a, b, c, budget: int) -> bool:
        for _ in range(budget):
            if self.has_face((a, b, c)):
                return True
            for e0, e1 in ((a, b), (b, c), (c, a)):
                if not self.has_edge(e0, e1):
                    if not (self.recover_edge(e0, e1, budget) or self.recover_edge(e1, e0, budget)):
                        return False
            if self.has_face((a, b, c)):
                return True
            # edges crossing the triangle's interior, among tets around its corners
            cand = set()
            for v in (a, b, c):
                for k in self.vert[v]:
                    tv = self.T[k]
                    for i in range(4):
                        for j in range(i + 1, 4):
                            e = _skey((tv[i], tv[j]))
                            if a not in e and b not in e and c not in e:
                                cand.add(e)
            progressed = False
            for u, v in sorted(cand):
                su, sv = self.orient(a, b, c, u), self.orient(a, b, c, v)
                if su * sv >= 0:
                    continue
                o = (self.orient(u, v, a, b), self.orient(u, v, b, c), self.orient(u, v, c, a))
                if not (all(s > 0 for s in o) or all(s < 0 for s in o)):
                    continue
                if self.flip_edge(u, v):
                    progressed = True
                    break
                # try to shrink the edge's ring by a 2-3 flip of a face around it
                for k in list(self.edge_tets(u, v)):
                    others = [x for x in self.T[k] if x != u and x != v]
                    for w in others:
                        if self.flip23((u, w, [x for x in others if x != w][0])):
                            progressed = True
                            break
                    if progressed:
                        break
                if progressed:
                    break
            if not progressed:
                return False
        return self.has_face((a, b, c))

    def tets(self) -> np.ndarray:
        return np.asarray([tv for tv, al in zip(self.T, self.alive) if al], dtype=np.int64).reshape(-1, 4)


def conform_partially(points, tets, required_triangles, budget: int = 64, passes: int = 4,
                      tie_break: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The flips of :func:`conform` without its error: (positive tets, ids of the required triangles that
    are still not faces), for callers that name what failed in their own terms. ``tie_break``: the flips
    take the signs of ``indexed_predicates_3d(tie_break=True)``; tets positive by them may be flat on the
    real points (the caller checks)."""
    p = _as_points(points)
    t = _as_ids(tets, 4, "tets")
    tri = _as_ids(required_triangles, 3, "required_triangles")
    missing = check_conforming(t, tri)
    if len(missing) == 0:
        return t.astype(np.int32), missing
    protected = {_skey(f) for f in tri.tolist()}
    mesh = _FlipMesh(p, t, protected, tie_break)
    todo = missing.tolist()
    for _ in range(passes):
        left = []
        for k in todo:
            a, b, c = tri[k].tolist()
            if not mesh.recover_face(a, b, c, budget):
                left.append(k)
        if not left or len(left) == len(todo):
            break
        todo = left  # a later recovery can unblock an earlier one: retry while progressing
    out = mesh.tets()
    if any(mesh.orient(*tv) <= 0 for tv in out.tolist()) if tie_break else len(nonpositive_tets(p, out)):
        raise RuntimeError("conform produced non-positive tets (bug)")
    return out.astype(np.int32), check_conforming(out, tri)


def conform(points, tets, required_triangles, budget: int = 64, passes: int = 4) -> np.ndarray:
    """Makes ``tets`` conform to ``required_triangles`` (f, 3) by local flips, or raises InputError.

    Missing triangles are recovered one by one: first their missing edges, walking from one
    endpoint and applying 2-3 flips to the face the segment crosses (or edge removal when it
    crosses an edge, as on co-circular grid quads), then the face itself by edge removal (or 2-3 flips
    that reduce the ring) of edges that pierce the triangle. A flip is applied only if valid in
    exact arithmetic and if it destroys no required triangle already present. The result is
    re-checked; a mesh that still misses a required triangle is never returned: InputError
    ``"N of M object triangles could not be recovered as air-mesh faces: first ones [...]"``.
    """
    tri = _as_ids(required_triangles, 3, "required_triangles")
    out, still = conform_partially(points, tets, tri, budget, passes)
    if len(still):
        raise InputError(
            f"{len(still)} of {len(tri)} object triangles could not be recovered as air-mesh faces: "
            f"first ones {tri[still[:5]].tolist()}"
        )
    return out
