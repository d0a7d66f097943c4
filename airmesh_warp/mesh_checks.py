"""Checks of the user's surfaces before anything is built: each a clean, oriented 2-manifold, and none
intersecting another (or itself) at the start. Each failure is an InputError naming the object, its
source (file, prim) and the triangle or vertex ids (local to the object, as in its file).

The intersection checks use the project's exact 3D check (:mod:`.geometry.intersections3d`), the same
one that verifies every frame, so a start state that passes here starts at 0 intersecting pairs.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .geometry.intersections3d import find_triangle_intersections


def _edge_table(tris: np.ndarray):
    """Directed half-edges (3f, 2), their undirected keys and the triangle of each."""
    half = tris[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    n = int(tris.max()) + 1
    key = np.minimum(half[:, 0], half[:, 1]) * n + np.maximum(half[:, 0], half[:, 1])
    return half, key, np.repeat(np.arange(len(tris)), 3), n


def _vertex_fans(tris: np.ndarray, n: int) -> np.ndarray:
    """Number of edge-connected fans of triangles around each vertex (1 on a manifold; 0 if unused)."""
    parent = {}

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    # union the two triangles around each (vertex, shared edge): (v, t) nodes
    half, key, tri_of, m = _edge_table(tris)
    order = np.argsort(key, kind="stable")
    k_sorted = key[order]
    same = np.nonzero(k_sorted[1:] == k_sorted[:-1])[0]
    for v, t in zip(tris.ravel().tolist(), np.repeat(np.arange(len(tris)), 3).tolist()):
        parent[(v, t)] = (v, t)
    for i in same.tolist():
        ta, tb = int(tri_of[order[i]]), int(tri_of[order[i + 1]])
        for v in half[order[i]].tolist():
            ra, rb = find((v, ta)), find((v, tb))
            if ra != rb:
                parent[ra] = rb
    fans = np.zeros(n, np.int64)
    for node in parent:
        if find(node) == node:
            fans[node[0]] += 1
    return fans


def check_surface(what: str, source: str, points: np.ndarray, tris: np.ndarray, closed: bool = False) -> None:
    """InputError unless ``tris`` over ``points`` is a clean oriented manifold surface: no repeated or
    unused vertex, no zero-area or repeated triangle, every edge in at most two triangles (exactly two
    when ``closed``) that traverse it in opposite directions, one fan of triangles around each vertex,
    no two vertices at one point, and no two triangles that share no vertex intersecting."""
    where = f"{what} ({source})"
    if len(tris) == 0:
        raise InputError(f"{where}: no triangles")
    rep = np.nonzero((tris[:, 0] == tris[:, 1]) | (tris[:, 1] == tris[:, 2]) | (tris[:, 0] == tris[:, 2]))[0]
    if len(rep):
        raise InputError(f"{where}: triangle {int(rep[0])} {tris[rep[0]].tolist()} repeats a vertex (degenerate)")
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest = np.max(np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1), np.linalg.norm(a - c, axis=1)]), axis=0)
    flat = np.nonzero(area2 <= 1e-10 * longest**2)[0]  # zero area, or a needle thinner than 1e-10 of its length
    if len(flat):
        raise InputError(f"{where}: triangle {int(flat[0])} {tris[flat[0]].tolist()} has zero area (degenerate; {len(flat)} such)")
    used = np.zeros(len(points), bool)
    used[tris.ravel()] = True
    if not used.all():
        raise InputError(f"{where}: vertex {int(np.argmin(used))} belongs to no triangle ({int(np.sum(~used))} such)")
    srt = np.sort(tris, axis=1)
    _, first, counts = np.unique(srt, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        k = int(np.sort(first[counts > 1])[0])
        raise InputError(f"{where}: triangle {k} {tris[k].tolist()} appears twice")
    half, key, tri_of, n = _edge_table(tris)
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    over = np.nonzero(counts[inv] > 2)[0]
    if len(over):
        e = half[over[0]]
        raise InputError(f"{where}: edge {int(min(e))}-{int(max(e))} belongs to {int(counts[inv[over[0]]])} triangles (non-manifold)")
    if closed and np.any(counts == 1):
        e = half[np.nonzero(counts[inv] == 1)[0][0]]
        raise InputError(f"{where}: the surface is not closed (edge {int(min(e))}-{int(max(e))} is on a border; {int(np.sum(counts == 1))} such)")
    directed = half[:, 0] * n + half[:, 1]
    _, dcounts = np.unique(directed, return_counts=True)
    if np.any(dcounts > 1):
        d = np.unique(directed, return_counts=True)[0][dcounts > 1][0]
        raise InputError(f"{where}: the triangles around edge {int(d // n)}-{int(d % n)} are not consistently oriented "
                         "(the surface is not orientable or some triangles are wound the other way)")
    fans = _vertex_fans(tris, len(points))
    bad = np.nonzero(fans > 1)[0]
    if len(bad):
        raise InputError(f"{where}: vertex {int(bad[0])} joins {int(fans[bad[0]])} separate fans of triangles (non-manifold)")
    _, inv_p, pcount = np.unique(points, axis=0, return_inverse=True, return_counts=True)
    inv_p = inv_p.reshape(-1)
    dup = np.nonzero(pcount[inv_p] > 1)[0]
    if len(dup):
        a = int(dup[0])
        b = int(np.nonzero(inv_p == inv_p[a])[0][1])  # a's own twin, not the next vertex that has one
        raise InputError(f"{where}: vertices {a} and {b} are at the same point ({int(np.sum(pcount > 1))} such points): "
                         "a seam not welded? (weld = true in its scene file table, or Blender's Merge by Distance)")
    pairs = find_triangle_intersections(points, tris)  # Warp's default device (the GPU machines' Warp has no CPU)
    if len(pairs):
        i, j = (int(v) for v in pairs[0])
        raise InputError(f"{where}: triangles {i} and {j} intersect (self-intersecting surface; {len(pairs)} such pairs)")


def check_apart(parts: list[tuple[str, str, int, np.ndarray]], points: np.ndarray) -> None:
    """InputError naming the first two objects (with their triangle ids) that intersect or touch at the
    start. ``parts``: (what, source, first global vertex id, local triangles) per object."""
    if len(parts) < 2:
        return
    tris = np.concatenate([start + t for _, _, start, t in parts])
    owner = np.concatenate([np.full(len(t), k) for k, (_, _, _, t) in enumerate(parts)])
    first = np.concatenate([[0], np.cumsum([len(t) for _, _, _, t in parts])])
    pairs = find_triangle_intersections(points, tris, owner, include_same_owner=False)
    if len(pairs):
        i, j = (int(v) for v in pairs[0])
        a, b = int(owner[i]), int(owner[j])
        raise InputError(
            f"{parts[a][0]} ({parts[a][1]}) triangle {i - first[a]} intersects {parts[b][0]} ({parts[b][1]}) triangle "
            f"{j - first[b]} at the start ({len(pairs)} intersecting pairs): move them apart"
        )
