"""The checks of triangulate_air's input, before any triangle is made: array shapes, finite coordinates,
coincident vertices, zero-length or duplicate segments, vertices shared by two owners, open loops; each
failure is a TriangulationError naming the objects and the place."""

from __future__ import annotations

import numpy as np

from ..errors import InputError


class TriangulationError(InputError):
    """The scene geometry cannot be triangulated (overlap, touching, degenerate or open loops)."""


def format_point(p) -> str:
    return f"({p[0]:.6g}, {p[1]:.6g})"


class OwnerNames:
    """Owner-id to quoted-name formatting for error messages."""

    def __init__(self, owner_names):
        self.names = list(owner_names)

    def __call__(self, owner: int) -> str:
        if 0 <= owner < len(self.names):
            return f"'{self.names[owner]}'"
        return f"#{owner}"

    def pair(self, o1: int, o2: int) -> str:
        a, b = sorted((int(o1), int(o2)))
        return f"objects {self(a)} and {self(b)}"


def validated_arrays(points, segments, segment_owner, owner_names):
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
        raise TriangulationError(f"points must have shape (n >= 3, 2), got {pts.shape}")
    pts = pts.astype(np.float64)  # exact for float32 and ints of reasonable size
    if not np.all(np.isfinite(pts)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(pts), axis=1))[0])
        raise TriangulationError(f"vertex {bad} has a non-finite coordinate")
    segs = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    owner = np.asarray(segment_owner, dtype=np.int64).reshape(-1)
    if owner.shape[0] != segs.shape[0]:
        raise TriangulationError(f"segment_owner has {owner.shape[0]} entries for {segs.shape[0]} segments")
    if segs.size and (segs.min() < 0 or segs.max() >= len(pts)):
        raise TriangulationError(f"a segment refers to a vertex outside 0..{len(pts) - 1}")
    if owner.size and (owner.min() < 0 or owner.max() >= len(owner_names)):
        raise TriangulationError("a segment owner has no entry in owner_names")
    return pts, segs, owner


def check_vertices_and_segments(pts, segs, owner, names: OwnerNames, closed: set[int]) -> np.ndarray:
    """Checks the combinatorial input; returns the owner of each vertex (-1 if in no segment)."""
    n = len(pts)
    # Zero-length segments.
    same = np.flatnonzero(segs[:, 0] == segs[:, 1])
    if same.size:
        s = int(same[0])
        raise TriangulationError(f"object {names(owner[s])} has a zero-length segment at vertex {segs[s, 0]}")

    # Vertex owners: a vertex used by segments of two owners means the objects touch.
    vowner = np.full(n, -1, dtype=np.int64)
    ends = segs.reshape(-1)
    end_owner = np.repeat(owner, 2)
    order = np.lexsort((end_owner, ends))
    e_sorted, o_sorted = ends[order], end_owner[order]
    clash = np.flatnonzero((e_sorted[1:] == e_sorted[:-1]) & (o_sorted[1:] != o_sorted[:-1]))
    if clash.size:
        i = clash[0]
        v = int(e_sorted[i])
        raise TriangulationError(
            f"{names.pair(o_sorted[i], o_sorted[i + 1])} overlap or touch at {format_point(pts[v])} (shared vertex {v})"
        )
    vowner[ends] = end_owner

    # Coincident vertices (exact comparison after sorting).
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    sp = pts[order]
    dup = np.flatnonzero(np.all(sp[1:] == sp[:-1], axis=1))
    if dup.size:
        i, j = int(order[dup[0]]), int(order[dup[0] + 1])
        i, j = min(i, j), max(i, j)
        oi, oj = vowner[i], vowner[j]
        where = f"at {format_point(pts[i])} (vertices {i} and {j})"
        if oi >= 0 and oj >= 0 and oi != oj:
            raise TriangulationError(f"{names.pair(oi, oj)} overlap or touch {where}")
        who = f"object {names(oi if oi >= 0 else oj)}" if max(oi, oj) >= 0 else "the scene"
        raise TriangulationError(f"{who} has coincident vertices {where}")

    # Duplicate segments (same owner; different owners were caught as a shared vertex).
    key = np.sort(segs, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    ks = key[order]
    dup = np.flatnonzero(np.all(ks[1:] == ks[:-1], axis=1))
    if dup.size:
        s = int(order[dup[0]])
        raise TriangulationError(
            f"object {names(owner[s])} has a duplicate segment between vertices {key[s, 0]} and {key[s, 1]}"
        )

    # Closed owners must form closed loops: every vertex of theirs has exactly two segments.
    is_closed = np.isin(owner, np.fromiter(closed, dtype=np.int64, count=len(closed)))
    deg = np.bincount(segs[is_closed].reshape(-1), minlength=n)
    bad = np.flatnonzero((deg != 0) & (deg != 2))
    if bad.size:
        v = int(bad[0])
        what = "is not a closed loop" if deg[v] == 1 else "touches itself"
        raise TriangulationError(f"the boundary of object {names(vowner[v])} {what} at vertex {v} {format_point(pts[v])}")
    return vowner


def infer_container(pts, segs, owner, closed: set[int]) -> int:
    """The closed owner with the largest bounding box (the container must enclose everything).

    The box is measured by width + height, which cannot overflow and is largest for an enclosing box.
    """
    best, best_area = -1, -1.0
    for o in sorted(closed):
        vs = segs[owner == o].reshape(-1)
        if vs.size == 0:
            continue
        p = pts[vs]
        ext = p.max(axis=0) - p.min(axis=0)
        area = float(ext[0]) + float(ext[1])
        if area > best_area:
            best, best_area = o, area
    return best
