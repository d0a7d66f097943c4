"""Delaunay tetrahedralization of a point set (incremental Bowyer-Watson, exact predicates)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .predicates import indexed_predicates_3d
from .tets import _as_points, nonpositive_tets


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


# _OTHER_TWO[i][j]: the two slots of a tet other than i and j, in increasing order
_OTHER_TWO = [[tuple(m for m in range(4) if m not in (i, j)) if i != j else () for j in range(4)] for i in range(4)]


def delaunay_tets(points, stats: dict | None = None, tie_break: bool = False) -> np.ndarray:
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

    * ``tie_break``: exact ties are broken by a symbolic perturbation of the points instead
      (``indexed_predicates_3d``): the Delaunay mesh of the perturbed points, every tet positive by its
      signs, which may be flat on the real points (four coplanar ones); the caller checks those.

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
    orient3d, insphere = indexed_predicates_3d(P, tie_break)
    s0 = orient3d(n, n + 1, n + 2, n + 3)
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
        q = vid
        # --- locate: visibility walk with exact orient3d
        t = last
        rot = 0
        prev = -2  # the tet the walk came from: q is strictly on this side of the face shared with it
        while True:
            a, b, c, d = T[t]
            around = N[t]
            moved = False
            for j in range(4):
                i = (j + rot) & 3
                if around[i] == prev:
                    continue
                if i == 0:
                    s = orient3d(q, b, c, d)
                elif i == 1:
                    s = orient3d(a, q, c, d)
                elif i == 2:
                    s = orient3d(a, b, q, d)
                else:
                    s = orient3d(a, b, c, q)
                if s < 0:
                    prev, t = t, around[i]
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
                    if insphere(a, b, cc, d, q) > 0:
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
                m, k = _OTHER_TWO[i][j]
                u, w = verts[m], verts[k]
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
    bad = [k for k, tv in enumerate(out) if orient3d(*tv) <= 0] if tie_break else nonpositive_tets(p, tets)
    if len(bad):
        raise RuntimeError(f"delaunay_tets produced {len(bad)} non-positive tets (bug): {tets[bad[:5]].tolist()}")
    return tets.astype(np.int32)
