"""3D surface meshes for scenes: grids, sheets, boxes, spheres, capsules (local ids, outward winding for
closed surfaces), and the vertex matching and renumbering that layered scenes use."""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .limits import check_particle_count

def check_triangles(name, triangles, n) -> np.ndarray:
    tris = np.asarray(triangles)
    if tris.ndim != 2 or tris.shape[1] != 3 or len(tris) == 0 or not np.issubdtype(tris.dtype, np.integer):
        raise InputError(f"'{name}': triangles must be a non-empty integer array of shape (f, 3)")
    tris = tris.astype(np.int64)
    if tris.min() < 0 or tris.max() >= n:
        raise InputError(f"'{name}': a triangle references a vertex outside 0..{n - 1}")
    return tris


def triangle_areas(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def edges_and_bending_pairs(tris: np.ndarray):
    """Unique edges (e, 2) and, for each edge shared by exactly two triangles, the pair of vertices
    opposite it (sorted pairs); both in lexicographic order."""
    n = int(tris.max()) + 1
    corners = [(0, 1, 2), (1, 2, 0), (2, 0, 1)]
    half = np.concatenate([np.stack([tris[:, a], tris[:, b], tris[:, c]], axis=1) for a, b, c in corners])
    # pairs as one integer key i * n + j (i < j): 1D unique is much faster than unique rows
    key = np.min(half[:, :2], axis=1) * n + np.max(half[:, :2], axis=1)
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    interior = np.nonzero(counts[inv] == 2)[0]
    order = interior[np.argsort(inv[interior], kind="stable")]
    opp = half[order, 2].reshape(-1, 2)
    opp = np.unique(np.min(opp, axis=1) * n + np.max(opp, axis=1))
    return np.stack(np.divmod(uniq, n), axis=1), np.stack(np.divmod(opp, n), axis=1)


def grid_triangles(nu: int, nv: int, wrap_v: bool = False) -> np.ndarray:
    """Triangles of an nu x nv vertex grid (vertex (i, j) has id i*nv + j); ``wrap_v`` closes the grid
    around j (a tube).

    The diagonals radiate from the grid's centre ("union jack"), so that the triangulation is symmetric
    under a half turn about its centre, and also mirror symmetric about both centre lines when the cell
    counts are even (a tube alternates them like a checkerboard). One diagonal everywhere makes a sheet
    anisotropic, and a sheet draped on a sphere then creeps off to one side.
    """
    check_particle_count(float(nu) * float(nv), f"a {nu} x {nv} grid")
    cells_v = nv if wrap_v else nv - 1
    i, j = np.meshgrid(np.arange(nu - 1), np.arange(cells_v), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a = i * nv + j
    b = i * nv + (j + 1) % nv
    c = a + nv
    d = b + nv
    if wrap_v:
        even = (i + j) % 2 == 0
    else:
        ci, cj = 2 * i - (nu - 2), 2 * j - (nv - 2)  # twice the cell centre's offset from the grid centre
        # on a middle row or column (odd cell count) alternate by the distance from the centre, which a
        # half turn keeps
        even = np.where(ci * cj != 0, ci * cj < 0, ((np.abs(ci) + np.abs(cj)) // 2) % 2 == 0)
    first = np.where(even[:, None], np.stack([a, c, b], 1), np.stack([a, c, d], 1))
    second = np.where(even[:, None], np.stack([b, c, d], 1), np.stack([a, d, b], 1))
    return np.concatenate([first, second]).astype(np.int64)


def square_sheet(center, size: float, resolution: int):
    """A horizontal square grid at height center[1]: (r*r, 3) points, vertex (i, j) at x_i, z_j."""
    if resolution < 2:
        raise InputError(f"a square sheet needs a resolution of at least 2, got {resolution}")
    s = np.linspace(-0.5 * size, 0.5 * size, resolution)
    x, z = np.meshgrid(s, s, indexing="ij")
    pts = np.stack([x.ravel(), np.zeros(x.size), z.ravel()], 1) + np.asarray(center, dtype=np.float64)
    return pts, grid_triangles(resolution, resolution)


def _orient_outward(points: np.ndarray, tris: np.ndarray, center) -> np.ndarray:
    """Winds every triangle of a convex surface so that its normal points away from ``center``."""
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    n = np.cross(b - a, c - a)
    flip = np.einsum("ij,ij->i", n, (a + b + c) / 3.0 - np.asarray(center)) < 0.0
    tris = tris.copy()
    tris[flip, 1], tris[flip, 2] = tris[flip, 2].copy(), tris[flip, 1].copy()
    return tris


def _weld(points: np.ndarray, tris: np.ndarray, tol: float):
    """Merges coincident vertices (within ``tol``), keeping first occurrences in order."""
    key = np.round(points / tol).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return points[first[order]], rank[inv.reshape(-1)][tris]


def _unit_cube_surface(segments, spacing=None):
    """Six grid faces of [-1, 1]^3 with (nx, ny, nz) cells along the axes, welded; ``spacing`` maps the
    face coordinates in [-1, 1] (default: uniform)."""
    nx, ny, nz = (int(k) for k in segments)
    if min(nx, ny, nz) < 1:
        raise InputError(f"a box needs at least one cell per axis, got {segments}")
    check_particle_count(2.0 * ((nx + 1) * (ny + 1) + (nx + 1) * (nz + 1) + (ny + 1) * (nz + 1)), f"a surface of {nx} x {ny} x {nz} cells")
    f = spacing or (lambda u: u)
    pts, tris = [], []
    for axis, (nu, nv) in ((0, (ny, nz)), (1, (nx, nz)), (2, (nx, ny))):
        u_axis, v_axis = [k for k in range(3) if k != axis]
        u, v = np.meshgrid(f(np.linspace(-1, 1, nu + 1)), f(np.linspace(-1, 1, nv + 1)), indexing="ij")
        for side in (-1.0, 1.0):
            p = np.zeros((u.size, 3))
            p[:, axis] = side
            p[:, u_axis] = u.ravel()
            p[:, v_axis] = v.ravel()
            tris.append(grid_triangles(nu + 1, nv + 1) + sum(len(q) for q in pts))
            pts.append(p)
    points, tris = _weld(np.vstack(pts), np.vstack(tris), 1e-9)
    return points, _orient_outward(points, tris, np.zeros(3))


def box_surface(center, size, segments=(1, 1, 1)):
    """Closed box surface: (n, 3) points, (f, 3) outward triangles; face grids of ``segments`` cells."""
    size = np.asarray(size, dtype=np.float64)
    if np.any(size <= 0.0):
        raise InputError(f"a box needs a positive size, got {tuple(size)}")
    unit, tris = _unit_cube_surface(segments)
    return unit * (0.5 * size) + np.asarray(center, dtype=np.float64), tris


def sphere_surface(center, radius: float, segments: int = 8):
    """Equiangular cube sphere: every face a ``segments`` x ``segments`` grid of equal angles, whose top
    face (+y) is vertex-for-vertex the grid of a square sheet (same ids order as ``square_sheet``)."""
    if radius <= 0.0:
        raise InputError(f"a sphere needs a positive radius, got {radius}")
    unit, tris = _unit_cube_surface((segments, segments, segments), spacing=lambda u: np.tan(0.25 * np.pi * u))
    unit = unit / np.linalg.norm(unit, axis=1, keepdims=True)
    return unit * radius + np.asarray(center, dtype=np.float64), tris


def capsule_surface(center, radius: float, half_length: float, around: int = 16, along: int = 8, cap_rings: int = 4,
                    one_way: bool = False):
    """Capsule along x: rings of ``around`` vertices, ``along`` cells on the cylinder, ``cap_rings``
    rings per hemisphere (the last one a pole vertex). Vertex order: -x pole, rings from -x to +x, +x pole.
    The quads between rings alternate their diagonals (``grid_triangles``); ``one_way``: every quad split from
    its first corner instead, all the same way, as a DCC tool's quads arrive (read_mesh splits them so)."""
    if radius <= 0.0 or half_length < 0.0 or around < 3 or along < 1 or cap_rings < 1:
        raise InputError("a capsule needs radius > 0, half_length >= 0, around >= 3, along >= 1, cap_rings >= 1")
    check_particle_count(float(around) * (along + 2 * cap_rings), f"a capsule of {around} x {along + 2 * cap_rings} vertices")
    rings = []  # (x, ring radius)
    for m in range(cap_rings - 1, 0, -1):
        phi = 0.5 * np.pi * m / cap_rings
        rings.append((-half_length - radius * np.sin(phi), radius * np.cos(phi)))
    for k in range(along + 1):
        rings.append((-half_length + 2.0 * half_length * k / along, radius))
    for m in range(1, cap_rings):
        phi = 0.5 * np.pi * m / cap_rings
        rings.append((half_length + radius * np.sin(phi), radius * np.cos(phi)))
    alpha = 2.0 * np.pi * np.arange(around) / around
    pts = [np.array([[-half_length - radius, 0.0, 0.0]])]
    for x, r in rings:
        pts.append(np.stack([np.full(around, x), r * np.cos(alpha), r * np.sin(alpha)], 1))
    pts.append(np.array([[half_length + radius, 0.0, 0.0]]))
    points = np.vstack(pts)
    nr = len(rings)
    last = len(points) - 1
    j = np.arange(around)
    fan_lo = np.stack([np.zeros(around, np.int64), 1 + (j + 1) % around, 1 + j], 1)
    if one_way:
        a = (np.arange(nr - 1)[:, None] * around + j).ravel()
        b, c, d = a - a % around + (a + 1) % around, a - a % around + (a + 1) % around + around, a + around
        band = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]) + 1
    else:
        band = grid_triangles(nr, around, wrap_v=True) + 1
    top = 1 + (nr - 1) * around
    fan_hi = np.stack([np.full(around, last), top + j, top + (j + 1) % around], 1)
    tris = np.concatenate([fan_lo, band, fan_hi]).astype(np.int64)
    return points + np.asarray(center, dtype=np.float64), _orient_outward(points, tris, np.zeros(3))


def match_vertices(points: np.ndarray, targets: np.ndarray, tol: float) -> np.ndarray:
    """For each target (m, 3), the id of the point (n, 3) within ``tol`` of it; InputError if any is missing."""
    key = {tuple(k): i for i, k in enumerate(np.round(np.asarray(points) / tol).astype(np.int64).tolist())}
    out = []
    for k in np.round(np.asarray(targets) / tol).astype(np.int64).tolist():
        i = key.get(tuple(k))
        if i is None:
            raise InputError(f"no vertex at {np.asarray(k) * tol} (within {tol})")
        out.append(i)
    return np.asarray(out, dtype=np.int64)


def radial_order(points: np.ndarray, res: int) -> np.ndarray:
    """Ids of a res x res horizontal grid sorted by distance from its centre; ties (mirror images) by
    checkerboard parity, then by the angle modulo a half turn, so that the order, like the grid's
    triangulation, is symmetric under a half turn: the pushes of the air then cancel in sum.

    The layered tetrahedralization cuts every prism side by the diagonal through its smallest id. With
    ids in grid order those diagonals all lean one way, and the pressed air pushes the whole stack
    sideways (it slid off the sphere within two seconds); numbered from the centre out they lean
    radially, symmetrically, and the pushes cancel.
    """
    d = points[:, [0, 2]] - points[:, [0, 2]].mean(axis=0)
    r = np.round(np.hypot(d[:, 0], d[:, 1]) / (np.ptp(d) + 1e-300), 9)
    i, j = np.divmod(np.arange(len(points)), res)
    return np.lexsort((np.round(np.mod(np.arctan2(d[:, 1], d[:, 0]), np.pi), 9), (i + j) % 2, r))


def renumber(points: np.ndarray, tris: np.ndarray, order: np.ndarray):
    """Points listed in ``order``, triangles rewritten to match."""
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    return points[order], rank[tris]
