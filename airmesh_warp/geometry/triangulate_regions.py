"""Step 4 of the 2D air triangulation (triangulate.py): the regions of the finished constrained mesh.

Triangles connected across unconstrained and thin edges form a region; the nesting depth of each region
(breadth-first over closed-owner walls from the region outside everything) tells air (odd) from solid or
outside (even), and finds objects outside the container or inside one another.
"""

from __future__ import annotations

import numpy as np

from .triangulate_input import OwnerNames, TriangulationError


# From this many triangles on, the regions are labelled with numpy (_components) rather than a flood fill.
_LABEL_WITH_NUMPY = 512


def _components(TW: np.ndarray, C: np.ndarray, seg_closed: np.ndarray) -> np.ndarray:
    """_Mesh.components with numpy: the same labels (a region's label is the rank of its lowest triangle, as
    the flood fill numbers them). Each region's triangles are hooked to the lowest one by min-label hooking of
    roots and pointer jumping (each round halves the edges' spans, so a few tens of rounds)."""
    ntri = len(TW) // 3
    cross = TW >= 0
    wall = C >= 0
    wall[wall] = seg_closed[C[wall]]
    he = np.flatnonzero(cross & ~wall)
    u, v = he // 3, TW[he] // 3
    keep = u < v
    u, v = u[keep], v[keep]
    root = np.arange(ntri)
    while u.size:
        ru, rv = root[u], root[v]
        apart = ru != rv
        u, v, ru, rv = u[apart], v[apart], ru[apart], rv[apart]
        if not u.size:
            break
        np.minimum.at(root, np.maximum(ru, rv), np.minimum(ru, rv))  # roots point lower only: no cycle
        while True:
            up = root[root]
            if np.array_equal(up, root):
                break
            root = up
    _, label = np.unique(root, return_inverse=True)
    return label.astype(np.int64)


def _grouped(keys: np.ndarray, base: int, groups: int) -> list[list[int]]:
    """The distinct ``key % base`` of each group ``key // base`` (0..groups-1), ascending, as lists."""
    keys = np.unique(keys)
    starts = np.searchsorted(keys // base, np.arange(groups + 1)).tolist()
    values = (keys % base).tolist()
    return [values[a:b] for a, b in zip(starts[:-1], starts[1:])]


def classify(mesh, segs, owner, vowner, closed: set[int], container: int, names: OwnerNames) -> np.ndarray:
    """Returns a boolean air mask over the triangles of ``mesh`` (triangulate._Mesh), raising on misplaced objects."""
    closed_owner = np.zeros(max(closed | {int(owner.max())}) + 1, bool)
    closed_owner[[o for o in sorted(closed) if o >= 0]] = True
    seg_closed = closed_owner[owner]
    seg_is_closed = seg_closed.tolist()
    V, TW, C = mesh.arrays()
    if len(V) // 3 >= _LABEL_WITH_NUMPY:
        comp = _components(TW, C, seg_closed)
    else:
        comp = np.asarray(mesh.components(seg_is_closed), dtype=np.int64)
    ncomp = int(comp.max()) + 1
    # Region adjacency across closed-owner segments.
    is_wall = C >= 0
    is_wall[is_wall] = seg_closed[C[is_wall]]
    walls = np.flatnonzero(is_wall)
    ca = comp[walls // 3]
    cb = comp[TW[walls] // 3]
    wall_owner = owner[C[walls]]
    num_owners = int(owner.max()) + 1
    adjacency = _grouped(ca * ncomp + cb, ncomp, ncomp)  # sorted lists of distinct neighbours / owners
    bounding = _grouped(ca * num_owners + wall_owner, num_owners, ncomp)
    # Nesting depth: breadth-first from the region touching the enclosing triangle. Loops do not
    # cross or touch (checked during insertion), so the BFS distance is the number of loops around.
    outside = int(comp[int(np.flatnonzero(V >= mesh.n)[0]) // 3])
    depth = [-1] * ncomp
    depth[outside] = 0
    frontier = [outside]
    while frontier:
        nxt = []
        for x in frontier:
            for y in adjacency[x]:
                if depth[y] < 0:
                    depth[y] = depth[x] + 1
                    nxt.append(y)
        frontier = nxt
    for x in range(ncomp):
        owners = bounding[x]
        if depth[x] == 0:
            others = [o for o in owners if o != container]
            if others:
                raise TriangulationError(f"object {names(others[0])} is not inside the container {names(container)}")
        elif depth[x] % 2 == 0 and len(owners) > 1:
            raise TriangulationError(f"{names.pair(owners[0], owners[1])} overlap (one lies inside the other)")
    depth_arr = np.asarray(depth, dtype=np.int64)
    tri_depth = depth_arr[comp]
    air = tri_depth % 2 == 1
    _check_thin_and_loose(mesh, segs, owner, vowner, seg_is_closed, tri_depth, bounding, comp, container, names)
    return air


def _check_thin_and_loose(mesh, segs, owner, vowner, seg_is_closed, tri_depth, bounding, comp, container, names):
    """Strands, open colliders and loose vertices must lie in the air."""
    vedge = np.asarray(mesh.vedge[: mesh.n], dtype=np.int64)
    vdepth = tri_depth[vedge // 3]
    thin_vertex = np.zeros(mesh.n, dtype=bool)
    thin = np.flatnonzero(~np.asarray(seg_is_closed, dtype=bool))
    thin_vertex[segs[thin].reshape(-1)] = True
    check = thin_vertex | (vowner < 0)
    bad = np.flatnonzero(check & (vdepth % 2 == 0))
    if bad.size:
        v = int(bad[0])
        what = f"object {names(vowner[v])}" if vowner[v] >= 0 else f"vertex {v}"
        if vdepth[v] == 0:
            raise TriangulationError(f"{what} is not inside the container {names(container)}")
        host = sorted(bounding[int(comp[vedge[v] // 3])])
        host_name = names(host[0]) if host else "a solid"
        raise TriangulationError(f"{what} lies inside object {host_name}")
