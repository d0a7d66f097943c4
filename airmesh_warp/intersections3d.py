"""Independent 3D intersection checks (no use of the air mesh).

* :func:`find_triangle_intersections` / :func:`count_triangle_intersections`: all pairs of
  triangles that share no vertex (same or different owner) and intersect, each pair once as
  ``(i, j)`` with ``i < j``, rows sorted. Broad phase: a ``wp.Bvh`` over the triangles' boxes
  (float32, padded outwards by a relative 1e-6 plus the float32 rounding), queried per triangle
  with ``wp.bvh_query_aabb``; narrow phase: ``wp.intersect_tri_tri`` (Moeller 1997) on float64
  coordinates rescaled per pair to a unit box. Semantics of that test (Warp 1.19,
  ``native/intersect_tri.h``): touching counts as intersecting, coplanar overlapping triangles
  intersect, and plane distances below 1e-6 of the (rescaled) pair size are treated as zero, so
  gaps smaller than about 1e-6 of the pair's extent count as contact. Clear cases (gap or
  penetration well above that) are decided correctly.
* :func:`layer_order_ok`: on vertical probes through a stack of sheets, layer k stays above layer
  k-1 in y (the up axis is +Y).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import InputError
from .kernels import intersect3d as _k

__all__ = [
    "find_triangle_intersections",
    "count_triangle_intersections",
    "layer_order_violations",
    "layer_order_ok",
]


def _prepare(points, triangles, owner):
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float64))
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise InputError("points contain non-finite coordinates")
    t = np.asarray(triangles)
    if t.size == 0:
        t = np.zeros((0, 3), dtype=np.int32)
    if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer):
        raise InputError(f"triangles must be an integer array of shape (f, 3), got {t.shape}")
    if len(t) and (t.min() < 0 or t.max() >= len(p)):
        raise InputError("triangles reference vertex ids outside the points array")
    t = np.ascontiguousarray(t, dtype=np.int32)
    if owner is None:
        o = np.zeros(len(t), dtype=np.int32)
    else:
        o = np.ascontiguousarray(np.asarray(owner).reshape(-1), dtype=np.int32)
        if o.shape != (len(t),):
            raise InputError(f"owner must have one entry per triangle ({len(t)}), got {o.shape}")
    return p, t, o


def _boxes(p: np.ndarray, t: np.ndarray):
    v = p[t]  # (f, 3, 3)
    lo = v.min(axis=1)
    hi = v.max(axis=1)
    pad = 1e-6 * (hi - lo).max(axis=1, keepdims=True) + 1e-30
    lo32 = np.nextafter((lo - pad).astype(np.float32), np.float32(-np.inf))
    hi32 = np.nextafter((hi + pad).astype(np.float32), np.float32(np.inf))
    return lo32, hi32


def find_triangle_intersections(points, triangles, owner=None, device=None, include_same_owner: bool = True):
    """(k, 2) int64 array of intersecting triangle pairs ``(i, j)``, ``i < j``, that share no vertex.

    ``owner`` (f,) labels each triangle with its object; with ``include_same_owner=False`` only
    pairs of different owners are reported (default: all pairs, self-intersections included).
    ``device``: a Warp device (default: Warp's default device).
    """
    p, t, o = _prepare(points, triangles, owner)
    f = len(t)
    if f < 2:
        return np.zeros((0, 2), dtype=np.int64)
    device = wp.get_device(device)
    lo32, hi32 = _boxes(p, t)
    lowers = wp.array(lo32, dtype=wp.vec3, device=device)
    uppers = wp.array(hi32, dtype=wp.vec3, device=device)
    bvh = wp.Bvh(lowers, uppers)
    pts = wp.array(p, dtype=wp.vec3d, device=device)
    tris = wp.array(t, dtype=wp.int32, device=device)
    own = wp.array(o, dtype=wp.int32, device=device)
    same = 1 if include_same_owner else 0
    counts = wp.zeros(f, dtype=wp.int32, device=device)
    wp.launch(_k.count_tri_pairs, dim=f, inputs=[bvh.id, lowers, uppers, pts, tris, own, same, counts], device=device)
    c = counts.numpy().astype(np.int64)
    total = int(c.sum())
    if total == 0:
        return np.zeros((0, 2), dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(c)[:-1]]).astype(np.int32)
    out = wp.zeros((total, 2), dtype=wp.int32, device=device)
    wp.launch(
        _k.write_tri_pairs,
        dim=f,
        inputs=[bvh.id, lowers, uppers, pts, tris, own, same, wp.array(offsets, dtype=wp.int32, device=device), out],
        device=device,
    )
    pairs = out.numpy().astype(np.int64)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order]


def count_triangle_intersections(points, triangles, owner=None, device=None, include_same_owner: bool = True) -> int:
    """Number of pairs reported by :func:`find_triangle_intersections`."""
    return int(len(find_triangle_intersections(points, triangles, owner, device, include_same_owner)))


def layer_order_violations(points, layer_vertex_ids, probe_ids=None) -> np.ndarray:
    """(m, 2) array of ``(k, i)``: probe (local vertex) i where layer k is not strictly above layer k-1 in y.

    A probe is the same local grid vertex ``i`` in every layer (``layer_vertex_ids[k][i]``);
    ``probe_ids`` (local ids) selects some, default all.
    """
    p = np.asarray(points, dtype=np.float64)
    layers = [np.asarray(ids, dtype=np.int64).reshape(-1) for ids in layer_vertex_ids]
    if len(layers) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    nv = len(layers[0])
    if any(len(ids) != nv for ids in layers):
        raise InputError("all layers must have the same number of vertices")
    probes = np.arange(nv) if probe_ids is None else np.asarray(probe_ids, dtype=np.int64).reshape(-1)
    y = np.stack([p[ids[probes], 1] for ids in layers])  # (L, m)
    bad_k, bad_i = np.nonzero(~(y[1:] > y[:-1]))
    return np.stack([bad_k + 1, probes[bad_i]], axis=1).astype(np.int64)


def layer_order_ok(points, layer_vertex_ids, probe_ids=None) -> bool:
    """True iff on every probe layer k lies strictly above layer k-1 in y (+Y up)."""
    return len(layer_order_violations(points, layer_vertex_ids, probe_ids)) == 0
