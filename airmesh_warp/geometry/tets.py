"""Tetrahedral meshes: the conventions shared by tetrahedralize.py, delaunay3d.py and tet_regions.py, face keys,
and the exact orientation of tets.

Conventions
-----------
* ``tets`` are ``(t, 4)`` int32 vertex ids into ``points`` ``(n, 3)`` float64.
* A tet ``(p1, p2, p3, p4)`` is *positive* when ``det[p2-p1, p3-p1, p4-p1] > 0`` (the air
  constraint ``air_tet_c`` of ``kernels/geometry.py``), decided exactly by
  :func:`airmesh_warp.geometry.predicates.orient3d`.
* The outward faces of a positive tet ``(a, b, c, d)`` are ``(b, c, d), (a, d, c), (a, b, d), (a, c, b)``
  (face ``i`` is opposite vertex ``i``), see :func:`tet_faces`.
* A mesh *conforms* to a set of object (cloth/collider) triangles when each of them is a face of
  some tet (as an unordered vertex triple), see :func:`check_conforming`.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .predicates import orient3d_np

# Outward faces of a positive tet: face i is opposite vertex i.
_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.int64)
_FACE_LIST = _FACES.tolist()  # for the host-side loops of tetrahedralize._FlipMesh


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
    """face_keys of the triples (a[i], b[i], c[i]): sorted by min / max, not a row sort (faster: BENCHMARKS.md, Build time)."""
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
