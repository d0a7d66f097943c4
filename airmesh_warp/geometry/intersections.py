"""Independent, exact 2D segment/segment intersection check.

This module knows nothing about air meshes. It answers one question per frame: which pairs of
segments (object boundaries, strands, colliders) intersect? It is the robustness referee.

Exactness
---------
A pair of closed segments ``(a, b)`` and ``(c, d)`` intersects iff, with ``o(p, q, r)`` the sign
of the orientation determinant ``(qx - px)(ry - py) - (qy - py)(rx - px)``::

    o(c,d,a) * o(c,d,b) <= 0  and  o(a,b,c) * o(a,b,d) <= 0
    and, when all four signs are zero (collinear or degenerate), the bounding boxes overlap.

Only the signs need to be exact: they come from ``predicates.orient2d_cm`` (a float filter with a
proven error bound, exact integers where it cannot decide). Input coordinates (float32 or float64)
are converted to float64, which is exact.

Broad phase
-----------
A uniform grid of cell size ``h`` (the 90th percentile of a sample of segment lengths). A segment longer than ``h`` is
split into ``ceil(len / h)`` pieces along its length; every piece's bounding box, padded by more
than the rounding error of the interpolated points, is entered in every grid cell it overlaps. Two
intersecting segments share a point, that point lies in a piece of each, so they share a cell:
the broad phase never misses a pair. Candidate pairs are then deduplicated, filtered by owner rules
and by an exact bounding-box overlap test before the narrow phase.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from .predicates import coordinates_safe, orient2d_cm

__all__ = ["find_segment_intersections", "count_segment_intersections"]

_TINY = 1e-300  # absolute padding of the broad phase's interpolated boxes

# Broad-phase limits: cap on the number of grid entries relative to the number of segments, and
# cap on cells per axis so that cell ids fit comfortably in int64.
_MAX_PIECES_FACTOR = 8
_MAX_CELLS_PER_AXIS = 1 << 24


def _as_inputs(points, segments, segment_owner):
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"points must have shape (n, 2) or (n, 3), got {pts.shape}")
    if not (np.issubdtype(pts.dtype, np.floating) or np.issubdtype(pts.dtype, np.integer)):
        raise ValueError(f"points must be a float array, got dtype {pts.dtype}")
    xy = np.ascontiguousarray(pts[:, :2], dtype=np.float64)  # float32 -> float64 is exact
    if not np.all(np.isfinite(xy)):
        bad = int(np.argwhere(~np.isfinite(xy))[0, 0])
        raise ValueError(f"points contain a non-finite coordinate (first at particle {bad})")
    seg = np.asarray(segments)
    if seg.size == 0:
        seg = seg.reshape(0, 2)
    if seg.ndim != 2 or seg.shape[1] != 2:
        raise ValueError(f"segments must have shape (m, 2), got {seg.shape}")
    if seg.size and not np.issubdtype(seg.dtype, np.integer):
        raise ValueError(f"segments must be an integer array, got dtype {seg.dtype}")
    seg = seg.astype(np.int64, copy=False)
    if seg.size and (seg.min() < 0 or seg.max() >= len(xy)):
        raise ValueError(f"segment vertex index out of range [0, {len(xy)})")
    own = np.asarray(segment_owner).reshape(-1)
    if own.shape[0] != seg.shape[0]:
        raise ValueError(
            f"segment_owner has {own.shape[0]} entries but there are {seg.shape[0]} segments"
        )
    if own.size and not np.issubdtype(own.dtype, np.integer):
        raise ValueError(f"segment_owner must be an integer array, got dtype {own.dtype}")
    return xy, seg, own.astype(np.int64, copy=False)


# --------------------------------------------------------------------------------------------
# Broad phase
# --------------------------------------------------------------------------------------------


def _pairs_within_groups(sorted_vals: np.ndarray, keys_sorted: np.ndarray):
    """All (a, b) pairs of entries of ``sorted_vals`` with equal key, a before b (keys sorted)."""
    n = len(keys_sorted)
    if n < 2:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    boundary = np.flatnonzero(keys_sorted[1:] != keys_sorted[:-1]) + 1
    starts = np.concatenate(([0], boundary))
    ends = np.concatenate((boundary, [n]))
    group_end = np.repeat(ends, ends - starts)  # per entry: end of its group
    pos = np.arange(n, dtype=np.int64)
    partners = group_end - pos - 1  # entries after this one in the same group
    total = int(partners.sum())
    if total == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    first = np.repeat(pos, partners)
    offs = np.cumsum(partners) - partners
    second = np.arange(total, dtype=np.int64) - np.repeat(offs, partners) + first + 1
    return sorted_vals[first], sorted_vals[second]


def _candidate_pairs(xy: np.ndarray, seg: np.ndarray, group: np.ndarray | None = None):
    """Conservative candidate pairs ``(i, j)``, ``i != j``, possibly repeated, in any order; with ``group``
    (per segment), only pairs of one group (each group gets grid cells of its own)."""
    m = len(seg)
    maxabs = float(np.max(np.abs(xy), initial=0.0))
    if maxabs > 0.0:
        # Normalise to |x| < 1 so that differences stay finite and cell sizes normal. Scaling by
        # a power of two is monotone (exact unless it underflows), so bounding-box overlaps are
        # preserved: the broad phase stays conservative.
        xy = np.ldexp(xy, -int(np.frexp(maxabs)[1]))
    a = xy[seg[:, 0]]
    b = xy[seg[:, 1]]
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    ext = hi - lo
    length = np.maximum(ext[:, 0], ext[:, 1])  # per-axis extent is what the cells see
    dom_lo = lo.min(axis=0)
    span = float(np.max(hi.max(axis=0) - dom_lo))
    sample = length[:: max(1, m // 4096)]  # the cell size is a heuristic: a sample suffices
    positive = sample[sample > 0]
    h = float(np.percentile(positive, 90)) if positive.size else 0.0
    if not np.isfinite(h) or h <= 0.0:
        h = span if np.isfinite(span) and span > 0 else 1.0
    h = max(h, span / _MAX_CELLS_PER_AXIS, 2.0**-900)
    # Keep the number of pieces bounded (a few very long segments are fine; many are too).
    for _ in range(2200):
        with np.errstate(over="ignore", invalid="ignore"):
            npieces = np.ceil(length / h)
        if np.all(np.isfinite(npieces)) and npieces.sum() <= _MAX_PIECES_FACTOR * m + 1_000_000:
            break
        h *= 2.0
    npieces = np.maximum(npieces, 1).astype(np.int64)

    # Segments no longer than a cell enter with their exact bounding box; longer ones are cut in
    # pieces k/n..(k+1)/n whose interpolated ends carry a few ulps of error: pad generously.
    long_idx = np.flatnonzero(npieces > 1)
    box_lo, box_hi, box_seg = lo, hi, np.arange(m, dtype=np.int64)
    if long_idx.size:
        np_l = npieces[long_idx]
        piece_seg = np.repeat(long_idx, np_l)
        piece_k = np.arange(len(piece_seg), dtype=np.int64) - np.repeat(np.cumsum(np_l) - np_l, np_l)
        n_of = npieces[piece_seg].astype(np.float64)
        pa = a[piece_seg]
        d = b[piece_seg] - pa
        p0 = pa + d * (piece_k / n_of)[:, None]
        p1 = pa + d * ((piece_k + 1) / n_of)[:, None]
        pad = (1e-12 * (np.abs(a) + np.abs(b))[piece_seg] + _TINY)
        short = np.flatnonzero(npieces == 1)
        box_lo = np.concatenate((lo[short], np.minimum(p0, p1) - pad))
        box_hi = np.concatenate((hi[short], np.maximum(p0, p1) + pad))
        box_seg = np.concatenate((short, piece_seg))

    # Monotone cell-index map: floor((x - x0) / h) is monotone in x in floating point, so two
    # overlapping boxes always share a cell.
    inv_h = 1.0 / h
    lim = float(_MAX_CELLS_PER_AXIS + 1)
    clo = np.clip(np.floor((box_lo - dom_lo) * inv_h), -1.0, lim).astype(np.int64)
    chi = np.clip(np.floor((box_hi - dom_lo) * inv_h), -1.0, lim).astype(np.int64)
    ncx = chi[:, 0] - clo[:, 0] + 1
    ncy = chi[:, 1] - clo[:, 1] + 1
    base_x = int(clo[:, 0].min())
    base_y = int(clo[:, 1].min())
    clo[:, 0] -= base_x
    clo[:, 1] -= base_y
    stride = int(chi[:, 1].max()) - base_y + 1
    small = (ncx <= 2) & (ncy <= 2)
    # Boxes spanning at most 2 x 2 cells (nearly all): four slots each, masked.
    sb = np.flatnonzero(small)
    dx = np.array([0, 1, 0, 1], np.int64)
    dy = np.array([0, 0, 1, 1], np.int64)
    valid = (dx[None, :] < ncx[sb, None]) & (dy[None, :] < ncy[sb, None])
    cell_s = (clo[sb, 0, None] + dx) * stride + (clo[sb, 1, None] + dy)
    cells = [cell_s[valid]]
    segs = [np.broadcast_to(box_seg[sb, None], valid.shape)[valid]]
    # The rest: enumerate their cell ranges.
    bb = np.flatnonzero(~small)
    if bb.size:
        ncell = ncx[bb] * ncy[bb]
        ent = np.repeat(bb, ncell)
        local = np.arange(len(ent), dtype=np.int64) - np.repeat(np.cumsum(ncell) - ncell, ncell)
        ny_e = ncy[ent]
        cx = clo[ent, 0] + local // ny_e
        cy = clo[ent, 1] + local % ny_e
        cells.append(cx * stride + cy)
        segs.append(box_seg[ent])
    cell = np.concatenate(cells)
    ent_seg = np.concatenate(segs)
    if group is not None and cell.size:
        cell = cell + group[ent_seg] * (int(cell.max()) + 1)
    n_ent = len(cell)
    if n_ent and int(cell.max()) < (1 << 62) // max(n_ent, m):
        packed = cell * m + ent_seg  # sorting packed keys is faster than argsort
        packed.sort()
        cell = packed // m
        ent_seg = packed - cell * m
    else:
        order = np.argsort(cell)
        cell, ent_seg = cell[order], ent_seg[order]
    i, j = _pairs_within_groups(ent_seg, cell)
    keep = i != j
    return i[keep], j[keep]


def _segments_intersect(a, b, c, d, safe: bool) -> np.ndarray:
    """Exact closed-segment intersection test, row-wise on (k, 2) float64 arrays; ``safe``: the points
    passed ``predicates.coordinates_safe``."""
    if len(a) == 0:
        return np.zeros(0, bool)
    A, B, C, D = a.T, b.T, c.T, d.T  # coordinate-major
    s1 = orient2d_cm(C, D, A, safe).astype(np.int16)
    s2 = orient2d_cm(C, D, B, safe).astype(np.int16)
    s3 = orient2d_cm(A, B, C, safe).astype(np.int16)
    s4 = orient2d_cm(A, B, D, safe).astype(np.int16)
    straddle = (s1 * s2 <= 0) & (s3 * s4 <= 0)
    collinear = (s1 == 0) & (s2 == 0) & (s3 == 0) & (s4 == 0)
    box = np.all(
        (np.minimum(a, b) <= np.maximum(c, d)) & (np.minimum(c, d) <= np.maximum(a, b)), axis=1
    )
    return straddle & (~collinear | box)


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------


def find_segment_intersections(
    points, segments, segment_owner, thin_owners: Iterable[int] = (), segment_group=None
) -> np.ndarray:
    """Pairs of intersecting segments, as a (k, 2) int64 array of segment indices with i < j.

    A pair counts when the two closed segments share at least one point (crossing, touching at an
    endpoint, T-junction, collinear overlap) and either their owners differ, or they belong to the
    same thin owner (a strand) and share no vertex index. Segments of the same non-thin owner are
    never tested against each other. Rows are sorted. Raises ``ValueError`` on non-finite
    coordinates or malformed input. Only x and y of ``points`` are used. ``segment_group`` (one
    integer per segment, e.g. the replicas of a batch, which overlap in space): only pairs within a group.
    """
    xy, seg, own = _as_inputs(points, segments, segment_owner)
    m = len(seg)
    if m < 2:
        return np.empty((0, 2), np.int64)
    group = None if segment_group is None else np.asarray(segment_group, np.int64).reshape(-1)
    if group is not None and group.shape[0] != m:
        raise ValueError(f"segment_group has {group.shape[0]} entries but there are {m} segments")
    i, j = _candidate_pairs(xy, seg, group)
    # Owner rules before deduplication (most repeated candidates are same-owner neighbours).
    thin = np.fromiter((int(t) for t in thin_owners), dtype=np.int64)
    oi = own[i]
    same = oi == own[j]
    if same.any():
        is_thin = np.isin(oi, thin) if thin.size else np.zeros(len(i), bool)
        si, sj = seg[i], seg[j]
        share = (
            (si[:, 0] == sj[:, 0])
            | (si[:, 0] == sj[:, 1])
            | (si[:, 1] == sj[:, 0])
            | (si[:, 1] == sj[:, 1])
        )
        keep = ~same | (is_thin & ~share)
        i, j = i[keep], j[keep]
    keys = np.minimum(i, j) * m + np.maximum(i, j)
    keys.sort()
    if len(keys) > 1:
        keys = keys[np.concatenate(([True], keys[1:] != keys[:-1]))]
    i = keys // m
    j = keys - i * m
    a, b = xy[seg[i, 0]], xy[seg[i, 1]]
    c, d = xy[seg[j, 0]], xy[seg[j, 1]]
    # Exact bounding-box rejection (float comparisons are exact).
    box = np.all(
        (np.minimum(a, b) <= np.maximum(c, d)) & (np.minimum(c, d) <= np.maximum(a, b)), axis=1
    )
    i, j, a, b, c, d = i[box], j[box], a[box], b[box], c[box], d[box]
    hit = _segments_intersect(a, b, c, d, coordinates_safe(xy))
    return np.stack((i[hit], j[hit]), axis=1).astype(np.int64).reshape(-1, 2)


def count_segment_intersections(points, segments, segment_owner, thin_owners=()) -> int:
    """Number of pairs :func:`find_segment_intersections` reports."""
    return int(len(find_segment_intersections(points, segments, segment_owner, thin_owners)))

