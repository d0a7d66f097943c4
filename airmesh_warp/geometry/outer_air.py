"""The air outside the outermost garment: a shell of air-only particles within the margin, so that a garment
folding onto itself there (an elbow's crease of the outer sleeve) closes air tets instead of passing through
itself unseen.

Each cloth vertex offers two candidates, ``offset`` [m] along its normal either way; a candidate is kept where
it lies at least SHELL_CLEARANCE * offset from its own garment and at least offset from every other surface
(cloth or body: its own garment is the nearest), inside no closed body, and no kept candidate lies within
SHELL_SPACING * offset of it. Between garments, and between a garment and the body, the candidates do not
clear the nearer surface, so the shell is where the air was open: outside the outermost garment (and inside
the innermost one where no body fills it).

The conforming air (conforming_air.py) inserts the shell's points after the garments (a Surface without
triangles, ``air_only``) and keeps the tets that have a cloth vertex among their corners: the shell's own tets
(shell points alone, or with the body's) constrain no garment and go.

How the shell moves: each point is carried by the garment vertex it was offset from
(kernels/integrate.carry_air_points): every substep it first moves as that vertex is predicted to (gravity,
inertia: none of its own), then the air constraints move it relative to the garment, as far as a pressed tet
asks, where a fold or the body pushes it; after the velocity update its velocity is its carrier's again
(carry_air_velocities), so that the contact friction does not hand a push on to the garment. Nothing pulls it
back: the air only keeps a minimum volume. Each has its carrier's mass (SHELL_MASS_FRACTION). Off by default
(build_garments' ``outer_air``): the shell is fragile, see docs/LIMITS.md ("The air outside the outermost
garment") for the rules tried and where each blew up.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..kernels import distance3d as _kd

SHELL_CLEARANCE = 0.9
SHELL_SPACING = 0.5
SHELL_MASS_FRACTION = 1.0


def vertex_normals(points: np.ndarray, triangles: np.ndarray, n: int) -> np.ndarray:
    """Unit area-weighted normals (n, 3) of the vertices of ``triangles`` (global ids), by their winding; zero where
    a vertex has no triangle or its normals cancel."""
    f = points[triangles]
    cross = np.cross(f[:, 1] - f[:, 0], f[:, 2] - f[:, 0])
    normals = np.zeros((n, 3))
    for k in range(3):
        np.add.at(normals, triangles[:, k], cross)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.where(length > 1e-12, normals / np.maximum(length, 1e-300), 0.0)


def _mesh(points: np.ndarray, triangles: np.ndarray, device) -> wp.Mesh:
    used, local = np.unique(triangles, return_inverse=True)
    return wp.Mesh(points=wp.array(points[used].astype(np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(local.astype(np.int32).ravel(), dtype=wp.int32, device=device), support_winding_number=True)


def _distances(points: np.ndarray, triangles: np.ndarray, queries: wp.array, cap: float) -> np.ndarray:
    device = queries.device
    mesh = _mesh(points, triangles, device)
    out = wp.empty(queries.shape[0], dtype=float, device=device)
    wp.launch(_kd.distance_to_mesh, dim=queries.shape[0], inputs=[mesh.id, queries, float(cap)], outputs=[out], device=device)
    return out.numpy()


def _clear(points: np.ndarray, surfaces: list, queries: np.ndarray, owner: np.ndarray, offset: float) -> np.ndarray:
    """True where a query (offset from a vertex of ``surfaces[owner]``) lies at least SHELL_CLEARANCE * offset
    from its own surface, at least offset from every other one, and inside no closed body; on Warp's default
    device (as conforming_air._distances)."""
    device = wp.get_device()
    q = wp.array(queries.astype(np.float32), dtype=wp.vec3, device=device)
    ok = np.ones(len(queries), bool)
    inside = wp.empty(len(queries), dtype=wp.int32, device=device)
    for k, s in enumerate(surfaces):
        if not len(s.triangles):
            continue
        d = _distances(points, s.triangles, q, 2.0 * offset)
        ok &= np.where(owner == k, d >= SHELL_CLEARANCE * offset, d >= offset)
        if not s.free:
            body = _mesh(points, s.triangles, device)
            wp.launch(_kd.inside_closed_mesh, dim=len(queries), inputs=[body.id, q, 1.0e6], outputs=[inside], device=device)
            ok &= inside.numpy() == 0
    return ok


def _spaced(candidates: np.ndarray, spacing: float) -> np.ndarray:
    """Ids of the candidates kept in order, each farther than ``spacing`` from every one kept before it."""
    cells: dict = {}
    kept = []
    keys = np.floor(candidates / spacing).astype(np.int64)
    near = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)])
    for k, key in enumerate(keys.tolist()):
        p = candidates[k]
        if any(np.linalg.norm(candidates[j] - p) <= spacing for d in near.tolist()
               for j in cells.get((key[0] + d[0], key[1] + d[1], key[2] + d[2]), ())):
            continue
        cells.setdefault(tuple(key), []).append(k)
        kept.append(k)
    return np.asarray(kept, dtype=np.int64)


def shell_points(points: np.ndarray, surfaces: list, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """(shell points (k, 3), the cloth vertex (global id) each was offset from: its carrier) for the surfaces of the
    conforming air."""
    p = np.asarray(points, dtype=np.float64)
    cloth = [k for k, s in enumerate(surfaces) if s.free and len(s.triangles)]
    candidates, source, owner = [], [], []
    for k in reversed(cloth):
        s = surfaces[k]
        ids = np.arange(s.start, s.start + s.count)
        normal = vertex_normals(p, s.triangles, len(p))[ids]
        has = np.linalg.norm(normal, axis=1) > 0.0
        for side in (1.0, -1.0):
            candidates.append(p[ids[has]] + side * offset * normal[has])
            source.append(ids[has])
            owner.append(np.full(int(has.sum()), k))
    if not candidates:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    candidates, source, owner = np.concatenate(candidates), np.concatenate(source), np.concatenate(owner)
    clear = _clear(p, surfaces, candidates, owner, offset)
    candidates, source = candidates[clear], source[clear]
    kept = _spaced(candidates, SHELL_SPACING * offset)
    return candidates[kept], source[kept]
