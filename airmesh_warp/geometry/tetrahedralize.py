"""Air tetrahedral meshes in 3D: layered (prism) construction, Delaunay, conforming recovery, region.

Conventions
-----------
* ``tets`` are ``(t, 4)`` int32 vertex ids into ``points`` ``(n, 3)`` float64.
* A tet ``(p1, p2, p3, p4)`` is *positive* when ``det[p2-p1, p3-p1, p4-p1] > 0`` (the air
  constraint ``air_tet_c`` of ``kernels/geometry.py``), decided exactly by
  :func:`airmesh_warp.geometry.predicates3d.orient3d`.
* The outward faces of a positive tet ``(a, b, c, d)`` are ``(b, c, d), (a, d, c), (a, b, d), (a, c, b)``
  (face ``i`` is opposite vertex ``i``), see :func:`tet_faces`.
* A mesh *conforms* to a set of object (cloth/collider) triangles when each of them is a face of
  some tet (as an unordered vertex triple), see :func:`check_conforming`.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..errors import InputError
from .predicates3d import insphere, orient3d, orient3d_np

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

# Outward faces of a positive tet: face i is opposite vertex i.
_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.int64)
_FACE_LIST = _FACES.tolist()  # for the host-side loops of _FlipMesh


# ----------------------------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------------------------


def _as_points(points) -> np.ndarray:
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float64))
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise InputError("points contain non-finite coordinates")
    return p


def _as_ids(a, cols: int, name: str) -> np.ndarray:
    a = np.asarray(a)
    if a.size == 0:
        return np.zeros((0, cols), dtype=np.int64)
    if a.ndim != 2 or a.shape[1] != cols or not np.issubdtype(a.dtype, np.integer):
        raise InputError(f"{name} must be an integer array of shape (m, {cols}), got {a.shape} {a.dtype}")
    return a.astype(np.int64)


def _packed_keys(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """face_keys of the triples (a[i], b[i], c[i]): sorted by min / max, not a row sort (10x faster)."""
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    if lo.size and (lo.min() < 0 or hi.max() >= 1 << 21):
        raise InputError("vertex ids must lie in [0, 2**21) for face keys")
    return (lo << 42) | ((a + b + c - lo - hi) << 21) | hi


def face_keys(faces: np.ndarray) -> np.ndarray:
    """One int64 key per unordered vertex triple (sorted ids packed in 21 bits each)."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return _packed_keys(f[:, 0], f[:, 1], f[:, 2])


def tet_faces(tets) -> np.ndarray:
    """The (4t, 3) outward faces of positive tets; row 4*k + i is the face of tet k opposite vertex i."""
    t = np.asarray(tets, dtype=np.int64).reshape(-1, 4)
    return t[:, _FACES].reshape(-1, 3)


def _parity3(f: np.ndarray) -> np.ndarray:
    """Parity (0 even, 1 odd) of the permutation that sorts each row of a (m, 3) array."""
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    return ((a > b).astype(np.int64) + (a > c) + (b > c)) & 1


# Tets per orient3d_np call: its dozens of temporaries stay small enough for malloc to reuse (a single call
# on 10^6 tets spent most of its time faulting in fresh pages).
ORIENT_CHUNK = 1 << 16


def _tet_orientations(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Exact orientation signs (int8) of tets ``t`` (m, 4) over points ``p``, in chunks."""
    out = np.empty(len(t), np.int8)
    for s in range(0, len(t), ORIENT_CHUNK):
        c = t[s : s + ORIENT_CHUNK]
        out[s : s + len(c)] = orient3d_np(p[c[:, 0]], p[c[:, 1]], p[c[:, 2]], p[c[:, 3]])
    return out


def nonpositive_tets(points, tets) -> np.ndarray:
    """Ids of tets whose exact orientation is not positive."""
    p = _as_points(points)
    t = _as_ids(tets, 4, "tets")
    if len(t) == 0:
        return np.zeros(0, dtype=np.int64)
    s = _tet_orientations(p, t)
    return np.nonzero(s <= 0)[0]


def orient_tets(points, tets) -> np.ndarray:
    """Returns the tets with any negatively oriented one flipped (columns 2, 3 swapped).

    Raises InputError if a tet has zero volume (exact orient3d == 0) or repeated vertices.
    """
    p = _as_points(points)
    t = _as_ids(tets, 4, "tets").copy()
    if len(t) == 0:
        return t.astype(np.int32)
    if t.min() < 0 or t.max() >= len(p):
        raise InputError("tets reference vertex ids outside the points array")
    s = _tet_orientations(p, t)
    zero = np.nonzero(s == 0)[0]
    if len(zero):
        raise InputError(
            f"{len(zero)} of {len(t)} air tetrahedra have zero volume: first ones {t[zero[:5]].tolist()}"
        )
    neg = s < 0
    t[neg, 2], t[neg, 3] = t[neg, 3].copy(), t[neg, 2].copy()
    return t.astype(np.int32)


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
    if len(np.unique(allids)) != len(allids):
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
# 2. Delaunay (Bowyer-Watson, exact predicates)
# ----------------------------------------------------------------------------------------------


def _morton_order(p: np.ndarray) -> np.ndarray:
    lo = p.min(axis=0)
    ext = float((p.max(axis=0) - lo).max()) or 1.0
    q = np.clip(((p - lo) / ext * 1023.0).astype(np.int64), 0, 1023)

    def spread(x):
        x = (x | (x << 16)) & 0x030000FF
        x = (x | (x << 8)) & 0x0300F00F
        x = (x | (x << 4)) & 0x030C30C3
        x = (x | (x << 2)) & 0x09249249
        return x

    code = spread(q[:, 0]) | (spread(q[:, 1]) << 1) | (spread(q[:, 2]) << 2)
    return np.lexsort((np.arange(len(p)), code))


def delaunay_tets(points, stats: dict | None = None) -> np.ndarray:
    """Delaunay tetrahedralization of ``points`` (n, 3) float64 by incremental Bowyer-Watson.

    * Exact predicates: point location walks with exact orient3d; the cavity is the connected set
      of tets whose circumsphere *strictly* contains the new point (exact insphere > 0). Exact ties
      (co-spherical points, e.g. regular grids) leave a tet out of the cavity, which keeps the
      cavity star-shaped: each new tet (point + cavity boundary face) then has strictly positive
      volume, so no zero-volume sliver is ever created. The output is re-checked with exact
      orient3d (a failure there raises RuntimeError: a bug, never returned).
    * Deterministic: points are inserted in Morton order (ties by index), with no randomness.
    * A finite enclosing tetrahedron (4096 times the point set's size) is used and removed at the
      end, so very flat hull tets whose circumsphere reaches it may be missing: the union of the
      output tets can be slightly smaller than the convex hull near hull faces.
    * Duplicate points or all-coplanar input raise InputError.

    ``stats`` (optional dict) receives counters: inserted points, walk steps, cavity tets.
    """
    p = _as_points(points)
    n = len(p)
    if n < 4:
        raise InputError(f"delaunay_tets needs at least 4 points, got {n}")
    uniq, inv, counts = np.unique(p, axis=0, return_inverse=True, return_counts=True)
    if len(uniq) != n:
        dup = np.nonzero(counts[inv.reshape(-1)] > 1)[0][:4]
        raise InputError(f"{n - len(uniq)} duplicate points in the Delaunay input: first ids {dup.tolist()}")
    lo, hi = p.min(axis=0), p.max(axis=0)
    center = 0.5 * (lo + hi)
    size = float(np.linalg.norm(hi - lo)) or 1.0
    k = 4096.0 * size
    sup = center + k * np.array([[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]])
    P = [tuple(r) for r in p.tolist()] + [tuple(r) for r in sup.tolist()]
    s0 = orient3d(P[n], P[n + 1], P[n + 2], P[n + 3])
    first = [n, n + 1, n + 2, n + 3] if s0 > 0 else [n, n + 1, n + 3, n + 2]
    T = [first]  # tet vertices
    N = [[-1, -1, -1, -1]]  # neighbour opposite vertex i
    alive = [True]
    free: list[int] = []
    mark = [0]  # cavity stamp
    seen = [0]  # "checked, outside cavity" stamp
    last = 0
    walk_steps = 0
    cavity_total = 0
    for stamp, vid in enumerate(_morton_order(p).tolist(), start=1):
        q = P[vid]
        # --- locate: visibility walk with exact orient3d
        t = last
        rot = 0
        while True:
            tv = T[t]
            moved = False
            for j in range(4):
                i = (j + rot) & 3
                a, b, c, d = tv
                if i == 0:
                    s = orient3d(q, P[b], P[c], P[d])
                elif i == 1:
                    s = orient3d(P[a], q, P[c], P[d])
                elif i == 2:
                    s = orient3d(P[a], P[b], q, P[d])
                else:
                    s = orient3d(P[a], P[b], P[c], q)
                if s < 0:
                    t = N[t][i]
                    moved = True
                    break
            rot = (rot + 1) & 3
            walk_steps += 1
            if not moved:
                break
            if walk_steps > 1000 * (n + 10):
                raise RuntimeError("delaunay_tets: point location did not terminate")
        # --- cavity: tets whose circumsphere strictly contains q
        cavity = [t]
        mark[t] = stamp
        stack = [t]
        boundary = []  # (cavity tet, face index, outside neighbour)
        while stack:
            c = stack.pop()
            nc = N[c]
            for i in range(4):
                nb = nc[i]
                if nb < 0:
                    boundary.append((c, i, -1))
                    continue
                if mark[nb] == stamp:
                    continue
                if seen[nb] != stamp:
                    a, b, cc, d = T[nb]
                    if insphere(P[a], P[b], P[cc], P[d], q) > 0:
                        mark[nb] = stamp
                        cavity.append(nb)
                        stack.append(nb)
                        continue
                    seen[nb] = stamp
                boundary.append((c, i, nb))
        cavity_total += len(cavity)
        # --- retriangulate: q joined to every cavity boundary face
        newinfo = [(T[c], i, nb, c) for (c, i, nb) in boundary]
        for c in cavity:
            alive[c] = False
        edge_map = {}
        for tv, i, nb, c in newinfo:
            verts = list(tv)
            verts[i] = vid
            if free:
                nt = free.pop()
                T[nt] = verts
                N[nt] = [-1, -1, -1, -1]
                alive[nt] = True
            else:
                nt = len(T)
                T.append(verts)
                N.append([-1, -1, -1, -1])
                alive.append(True)
                mark.append(0)
                seen.append(0)
            N[nt][i] = nb
            if nb >= 0:
                nn = N[nb]
                nn[nn.index(c)] = nt
            for j in range(4):
                if j == i:
                    continue
                # face opposite j contains q and the two vertices other than i, j
                u, w = [verts[m] for m in range(4) if m != i and m != j]
                key = (u, w) if u < w else (w, u)
                other = edge_map.pop(key, None)
                if other is None:
                    edge_map[key] = (nt, j)
                else:
                    ot, oj = other
                    N[nt][j] = ot
                    N[ot][oj] = nt
            last = nt
        # cavity slots are reused only from the next insertion on: outside neighbours still point
        # at them until every boundary face has been relinked
        free.extend(cavity)
        if edge_map:
            raise RuntimeError("delaunay_tets: cavity boundary is not a closed surface")
    out = [tv for tv, al in zip(T, alive) if al and max(tv) < n]
    if stats is not None:
        stats.update(points=n, walk_steps=walk_steps, cavity_tets=cavity_total, exact_rechecked=len(out))
    if not out:
        raise InputError("delaunay_tets: all points are coplanar (no tetrahedron has volume)")
    tets = np.asarray(out, dtype=np.int64)
    bad = nonpositive_tets(p, tets)
    if len(bad):
        raise RuntimeError(f"delaunay_tets produced {len(bad)} non-positive tets (bug): {tets[bad[:5]].tolist()}")
    return tets.astype(np.int32)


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
    # every tet face's key (no (4t, 3) face array), then a sorted search: np.unique / np.isin were 20x slower
    fk = np.concatenate([_packed_keys(t[:, i], t[:, j], t[:, k]) for i, j, k in _FACES])
    fk.sort()
    tk = face_keys(tri)
    pos = np.minimum(np.searchsorted(fk, tk), len(fk) - 1)
    return np.nonzero(fk[pos] != tk)[0]


def _skey(f):
    return tuple(sorted(f))


class _FlipMesh:
    """Mutable tet mesh with face and vertex incidence, for local flips."""

    def __init__(self, points: np.ndarray, tets: np.ndarray, protected: set):
        self.P = [tuple(r) for r in points.tolist()]
        self.T: list = []
        self.alive: list = []
        self.face = defaultdict(set)  # sorted face -> tets
        self.vert = defaultdict(set)  # vertex -> tets
        self.protected = protected  # sorted faces that must not be destroyed
        for tv in tets.tolist():
            self.add(tuple(tv))

    def add(self, tv) -> int:
        k = len(self.T)
        self.T.append(tv)
        self.alive.append(True)
        for f in _FACE_LIST:
            self.face[_skey([tv[f[0]], tv[f[1]], tv[f[2]]])].add(k)
        for v in tv:
            self.vert[v].add(k)
        return k

    def remove(self, k: int):
        tv = self.T[k]
        self.alive[k] = False
        for f in _FACE_LIST:
            key = _skey([tv[f[0]], tv[f[1]], tv[f[2]]])
            s = self.face[key]
            s.discard(k)
            if not s:
                del self.face[key]
        for v in tv:
            self.vert[v].discard(k)

    def has_face(self, f) -> bool:
        return _skey(f) in self.face

    def edge_tets(self, u, v) -> set:
        return self.vert[u] & self.vert[v]

    def has_edge(self, u, v) -> bool:
        return bool(self.edge_tets(u, v))

    def orient(self, a, b, c, d) -> int:
        P = self.P
        return orient3d(P[a], P[b], P[c], P[d])

    def replace(self, old: list, new_sets: list) -> bool:
        """Replaces tets ``old`` by tets with vertex sets ``new_sets`` if that is a valid flip.

        Valid: same boundary (as oriented faces), no protected face destroyed, no new interior face
        already present elsewhere, and every new tet, oriented by a boundary face it contains, has
        strictly positive exact volume (a positively oriented complex with the same boundary tiles
        the same region).
        """
        bnd = {}
        count = defaultdict(int)
        for k in old:
            tv = self.T[k]
            for f in _FACE_LIST:
                tri = (tv[f[0]], tv[f[1]], tv[f[2]])
                key = _skey(tri)
                count[key] += 1
                bnd[key] = tri
        old_interior = {k for k, c in count.items() if c == 2}
        bnd = {k: v for k, v in bnd.items() if count[k] == 1}
        new_count = defaultdict(int)
        for s in new_sets:
            s = list(s)
            for f in _FACE_LIST:
                new_count[_skey([s[f[0]], s[f[1]], s[f[2]]])] += 1
        new_bnd = {k for k, c in new_count.items() if c == 1}
        new_interior = {k for k, c in new_count.items() if c == 2}
        if new_bnd != set(bnd) or any(c > 2 for c in new_count.values()):
            return False
        if old_interior & self.protected - new_interior:
            return False
        for key in new_interior - old_interior:
            if key in self.face:
                return False
        oriented = []
        for s in new_sets:
            s = list(s)
            done = False
            for f in _FACE_LIST:
                key = _skey([s[f[0]], s[f[1]], s[f[2]]])
                if key in bnd:
                    a, b, c = bnd[key]
                    (w,) = [x for x in s if x not in key]
                    tv = (a, c, b, w)  # outward face (a, b, c) of a positive tet (a, c, b, w)
                    if self.orient(*tv) <= 0:
                        return False
                    oriented.append(tv)
                    done = True
                    break
            if not done:
                return False
        for k in old:
            self.remove(k)
        for tv in oriented:
            self.add(tv)
        return True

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

    def flip_edge(self, u, v, want=None) -> bool:
        """Edge removal: the n tets around edge uv become 2(n-2) tets, a fan triangulation of its ring
        joined to u and to v (n = 3: the 3-2 flip, n = 4: the 4-4 flip). Every fan apex is tried, one
        whose fan holds edge ``want`` first; the first valid one is applied."""
        ts = list(self.edge_tets(u, v))
        if len(ts) < 3 or len(ts) > 8:
            return False
        ring = self._ring(ts, u, v)
        if ring is None:
            return False
        n = len(ring)
        options = list(range(n)) if n > 3 else [0]
        if want is not None:
            w = set(want)
            options.sort(key=lambda a: not (ring[a] in w and any(ring[(a + j) % n] in w for j in range(2, n - 1))))
        for a in options:
            fan = [(ring[a], ring[(a + j) % n], ring[(a + j + 1) % n]) for j in range(1, n - 1)]
            if self.replace(ts, [t + (x,) for t in fan for x in (u, v)]):
                return True
        return False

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


def conform_partially(points, tets, required_triangles, budget: int = 64, passes: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The flips of :func:`conform` without its error: (positive tets, ids of the required triangles that
    are still not faces), for callers that name what failed in their own terms."""
    p = _as_points(points)
    t = _as_ids(tets, 4, "tets")
    tri = _as_ids(required_triangles, 3, "required_triangles")
    missing = check_conforming(t, tri)
    if len(missing) == 0:
        return t.astype(np.int32), missing
    protected = {_skey(f) for f in tri.tolist()}
    mesh = _FlipMesh(p, t, protected)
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
    if len(nonpositive_tets(p, out)):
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


# ----------------------------------------------------------------------------------------------
# 3. region
# ----------------------------------------------------------------------------------------------


def air_region_tets(tets, n_particles: int, min_particle_vertices: int = 1, keep=None) -> np.ndarray:
    """Keeps only the tets where a collision can happen.

    Rule: vertex ids ``< n_particles`` are simulated particles (cloth, collider), ids ``>=
    n_particles`` are auxiliary region vertices (bounding-box or margin-shell corners, which do not
    move). A tet is kept iff it has at least ``min_particle_vertices`` particle vertices (default 1:
    drops tets spanned by corners only, which constrain nothing; 2 would also drop tets that only
    keep a single particle inside the box). ``keep`` (optional bool mask over tets) is and-ed in.
    Returns the kept tets, in their input order, as int32.
    """
    t = _as_ids(tets, 4, "tets")
    if not 0 <= min_particle_vertices <= 4:
        raise InputError(f"min_particle_vertices must be in 0..4, got {min_particle_vertices}")
    npart = (t < int(n_particles)).sum(axis=1)
    mask = npart >= min_particle_vertices
    if keep is not None:
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (len(t),):
            raise InputError("keep must be a bool mask with one entry per tet")
        mask &= keep
    return t[mask].astype(np.int32)


# ----------------------------------------------------------------------------------------------
# 4. validation
# ----------------------------------------------------------------------------------------------


def boundary_faces(tets) -> np.ndarray:
    """Outward faces (m, 3) that belong to exactly one tet (tets assumed positive)."""
    f = tet_faces(tets)
    if len(f) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    k = face_keys(f)
    _, inv, cnt = np.unique(k, return_inverse=True, return_counts=True)
    return f[cnt[inv.reshape(-1)] == 1]


def mesh_report(points, tets) -> dict:
    """Validation of a tet mesh: a dict with

    * ``nonpositive``: ids of tets with exact orient3d <= 0,
    * ``overshared``: face keys shared by more than two tets,
    * ``same_orientation``: face keys of interior faces whose two tets induce the same orientation
      (they must induce opposite ones: the tets lie on both sides),
    * ``boundary_faces``: (m, 3) outward boundary faces,
    * ``ok``: all of the first three empty.
    """
    t = _as_ids(tets, 4, "tets")
    nonpos = nonpositive_tets(points, t)
    f = tet_faces(t)
    k = face_keys(f)
    par = _parity3(f)
    uk, inv, cnt = np.unique(k, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    over = uk[cnt > 2]
    par_sum = np.bincount(inv, weights=par, minlength=len(uk))
    same = uk[(cnt == 2) & (par_sum != 1)]
    bnd = f[cnt[inv] == 1]
    return {
        "nonpositive": nonpos,
        "overshared": over,
        "same_orientation": same,
        "boundary_faces": bnd,
        "ok": len(nonpos) == 0 and len(over) == 0 and len(same) == 0,
    }
