"""Independent 3D intersection checks (no use of the air mesh).

* :func:`find_triangle_intersections` / :func:`count_triangle_intersections`: all pairs of
  triangles that share no vertex (same or different owner) and intersect, each pair once as
  ``(i, j)`` with ``i < j``, rows sorted. EXACT for the given coordinates (float32 or float64,
  converted exactly to float64): closed triangles, so touching (a shared point) counts as
  intersecting and any gap, however small, does not.

  Broad phase (device): a ``wp.Bvh`` over float32 boxes that contain the triangles (rounded
  outwards), queried per triangle with ``wp.bvh_query_aabb`` (closed box test). Fused into that
  query, a float64 separating-axis filter with a certified error bound drops the pairs that are
  certainly apart (``kernels/intersect3d.certainly_apart``), so on a clean frame almost nothing
  reaches the host; :class:`TriangleIntersectionChecker` keeps the buffers and BVH on the device
  between frames and takes the solver's device positions. ``prefilter=False`` is the reference
  path: every box-overlapping pair goes to the host. Narrow phase (host, vectorized numpy,
  float64), on the pairs left: signs from ``predicates.orient3d_cm`` (floating-point filter with
  a proven error bound, exact integer fallback on undecided rows):

  1. B's vertices against A's plane, then A's against B's: all strictly on one side -> apart;
  2. otherwise the Guigue-Devillers interval test on the planes' common line, from two more
     orientation signs (see ``_interval_test`` for the derivation of the sign conditions);
  3. coplanar pairs: exact 2D test (``predicates.orient2d_cm``) after dropping a coordinate
     axis along which the normal's component is exactly non-zero (edge-edge crossings, collinear
     overlaps, containment);
  4. pairs with a degenerate (zero-area) triangle: scalar exact test in Python integers
     (``predicates.orient3d_int`` / ``orient2d_int``).
* :func:`layer_order_ok`: on vertical probes through a stack of sheets, layer k stays above layer
  k-1 in y (the up axis is +Y).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InputError
from ..kept_buffers import RecordedLaunches
from ..kernels import intersect3d as _k
from ..readback import Readback
from .predicates import coordinates_safe, exact_integer_coordinates, orient2d_cm, orient2d_int, orient3d_cm, orient3d_int

__all__ = [
    "TriangleIntersectionChecker",
    "find_triangle_intersections",
    "count_triangle_intersections",
    "layer_order_violations",
    "layer_order_ok",
]


def _prepare(points, triangles, owner, check_ids: bool = True):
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
    if len(t) and (t.min() < 0 or (check_ids and t.max() >= len(p))):
        raise InputError("triangles reference vertex ids outside the points array")
    t = np.ascontiguousarray(t, dtype=np.int32)
    if owner is None:
        o = np.zeros(len(t), dtype=np.int32)
    else:
        o = np.ascontiguousarray(np.asarray(owner).reshape(-1), dtype=np.int32)
        if o.shape != (len(t),):
            raise InputError(f"owner must have one entry per triangle ({len(t)}), got {o.shape}")
    return p, t, o


# ----------------------------------------------------------------------------------------------
# broad phase (device)
# ----------------------------------------------------------------------------------------------

def _boxes(p: np.ndarray, t: np.ndarray):
    """float32 boxes that contain the float64 triangles: rounded to nearest, then one ulp outwards."""
    v = p[t]  # (f, 3, 3)
    with np.errstate(over="ignore"):
        lo32 = np.nextafter(v.min(axis=1).astype(np.float32), np.float32(-np.inf))
        hi32 = np.nextafter(v.max(axis=1).astype(np.float32), np.float32(np.inf))
    return lo32, hi32


# ----------------------------------------------------------------------------------------------
# exact narrow phase (host, vectorized float64 with exact fallback)
# ----------------------------------------------------------------------------------------------

_ROT = np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1]], dtype=np.int64)
# projection dropping axis k: the two remaining coordinates (cyclic order)
_PROJ = np.array([[1, 2], [2, 0], [0, 1]], dtype=np.int64)
_NEXT = np.array([1, 2, 0], dtype=np.int64)

# Layout of the narrow phase: coordinate-major, so that every array operation runs over contiguous
# rows. A batch of triangles is X[c, v, r] (coordinate c, vertex v, pair r); points are P[c, ...].


def _sides(T: np.ndarray, Q: np.ndarray, safe: bool) -> np.ndarray:
    """(3, n) int8: ``orient3d(T0, T1, T2, Q_j)`` for triangle batches T, Q (3, 3, n)."""
    return orient3d_cm(T[:, 0, None], T[:, 1, None], T[:, 2, None], Q, safe)


def _project(X: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(2, 3, n): the batch X (3, 3, n) without coordinate ``axis[r]`` in row r (cyclic order kept)."""
    return np.take_along_axis(X, _PROJ[axis].T[:, None, :], axis=0)


def _coplanar_axis(A: np.ndarray, B: np.ndarray, safe: bool):
    """For pairs with B in A's plane: a projection axis and the (exact) orientations of A and B there.

    The axis is the largest component of A's floating-point normal, kept when A's exact orientation
    along it is non-zero; else the first axis with a non-zero exact orientation. A zero orientation
    that remains marks a degenerate triangle (B's normal is parallel to A's when neither is).
    """
    with np.errstate(all="ignore"):
        u = A[:, 1] - A[:, 0]
        v = A[:, 2] - A[:, 0]
        nrm = np.stack([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])
        axis = np.nan_to_num(np.abs(nrm)).argmax(axis=0)
    A2 = _project(A, axis)
    sa = orient2d_cm(A2[:, 0], A2[:, 1], A2[:, 2], safe)
    redo = np.flatnonzero(sa == 0)
    if len(redo):
        X = A[:, :, redo][_PROJ]  # (3 axes, 2, 3, u)
        o = orient2d_cm(X[:, :, 0].swapaxes(0, 1), X[:, :, 1].swapaxes(0, 1), X[:, :, 2].swapaxes(0, 1))
        nz = o != 0  # (3 axes, u)
        axis[redo] = nz.argmax(axis=0)
        sa[redo] = o[axis[redo], np.arange(len(redo))]
    B2 = _project(B, axis)
    sb = orient2d_cm(B2[:, 0], B2[:, 1], B2[:, 2], safe)
    return axis, sa, sb


def _apex(s: np.ndarray):
    """Per pair of side signs s (3, n) (not all equal and non-zero, not all zero): apex vertex, sign.

    After multiplying the signs by ``sgn`` the apex is ``>= 0`` and the other two are ``<= 0``; the
    apex is zero only when the other two are both strictly negative.
    """
    pos = s > 0
    neg = s < 0
    cp = pos.sum(axis=0)
    cn = neg.sum(axis=0)
    apex = np.where(cp == 1, pos.argmax(axis=0), np.where(cn == 1, neg.argmax(axis=0), (s == 0).argmax(axis=0)))
    sgn = np.where(cp == 1, 1, np.where(cn == 1, -1, np.where(cp == 2, -1, 1)))
    return apex, sgn


def _interval_test(A, B, sa, sb, safe: bool) -> np.ndarray:
    """Non-coplanar, non-degenerate pairs whose triangles both reach the other's plane.

    ``sa[k, r] = orient3d(B0, B1, B2, A_k)`` and ``sb[k, r] = orient3d(A0, A1, A2, B_k)``. Each
    triangle is rotated so that its apex comes first (``_apex``); the sign normalization of ``sa``
    is done by swapping B1, B2 (which negates ``sa`` and only permutes ``sb``) and that of ``sb``
    by swapping A1, A2. With nA, nB the normals, d = nA x nB the direction of the planes' common
    line L and t(X) = d.X, the apex conditions give: A ∩ L = [P2, P1] with t(P2) <= t(P1) (P1 on
    edge A0A1, P2 on A0A2) and B ∩ L = [Q1, Q2] with t(Q1) <= t(Q2) (Q1 on B0B1, Q2 on B0B2), and
    ``orient3d(A0, A1, B0, B1) = (Q1 - P1).((B1 - B0) x (A1 - A0))`` where
    ``d.((B1 - B0) x (A1 - A0)) = (nA.(B1 - B0)) (nB.(A1 - A0)) > 0`` (both factors < 0), so its
    sign is that of t(Q1) - t(P1); likewise ``orient3d(A0, A2, B0, B2)`` has the sign of
    t(Q2) - t(P2). The closed intervals overlap iff ``orient3d(A0, A1, B0, B1) <= 0`` and
    ``orient3d(A0, A2, B0, B2) >= 0`` (the Guigue-Devillers test).
    """
    n = A.shape[2]
    if n == 0:
        return np.zeros(0, dtype=bool)
    apa, sga = _apex(sa)
    apb, sgb = _apex(sb)
    oa = _ROT[apa]
    ob = _ROT[apb]
    swap = sgb < 0
    oa[swap, 1], oa[swap, 2] = oa[swap, 2], oa[swap, 1].copy()
    swap = sga < 0
    ob[swap, 1], ob[swap, 2] = ob[swap, 2], ob[swap, 1].copy()
    A_ = np.take_along_axis(A, oa.T[None], axis=1)
    B_ = np.take_along_axis(B, ob.T[None], axis=1)
    # rows: (A0, A1, B0, B1) and (A0, A2, B0, B2)
    o = orient3d_cm(A_[:, 0, None], A_[:, 1:3], B_[:, 0, None], B_[:, 1:3], safe)  # (2, n)
    return (o[0] <= 0) & (o[1] >= 0)


def _coplanar_test(A, B, axis, sa, sb, safe: bool = False) -> np.ndarray:
    """Coplanar non-degenerate pairs: exact 2D test after dropping ``axis`` (normal component != 0).

    ``sa``, ``sb``: orientations of A and B in that projection (non-zero). The projection is an
    affine bijection of the common plane, so it keeps (non-)intersection. Two closed triangles with
    non-empty interiors are disjoint iff an edge line of one has the whole other triangle strictly on
    its outer side (separating axis theorem for the Minkowski difference A - B, whose edge normals
    are the edge normals of A and of -B; each such edge's support value is negative iff that holds).
    """
    n = A.shape[2]
    if n == 0:
        return np.zeros(0, dtype=bool)
    A2 = _project(A, axis)  # (2, 3, n)
    B2 = _project(B, axis)
    hit = np.zeros(n, dtype=bool)
    # o[i, j, r] = orient2d(A_i, A_i+1, B_j): B_j strictly outside edge i iff o * sa < 0
    o = orient2d_cm(A2[:, :, None], A2[:, _NEXT, None], B2[:, None], safe)
    live = np.flatnonzero(~((o * sa) < 0).all(axis=1).any(axis=0))
    A2, B2 = A2[:, :, live], B2[:, :, live]
    o = orient2d_cm(B2[:, :, None], B2[:, _NEXT, None], A2[:, None], safe)
    hit[live] = ~((o * sb[live]) < 0).all(axis=1).any(axis=0)
    return hit


# --- scalar exact path (pairs with a degenerate triangle), Python integers -------------------


def _seg_seg_2d(p, q, r, s) -> bool:
    """Closed segments (possibly points) in 2D."""
    d1, d2, d3, d4 = orient2d_int(p, q, r), orient2d_int(p, q, s), orient2d_int(r, s, p), orient2d_int(r, s, q)
    if d1 == 0 and d2 == 0 and d3 == 0 and d4 == 0:  # collinear (or points): box overlap
        return all(min(p[k], q[k]) <= max(r[k], s[k]) and min(r[k], s[k]) <= max(p[k], q[k]) for k in (0, 1))
    return d1 * d2 <= 0 and d3 * d4 <= 0


def _proj(p, k):
    i, j = _PROJ[k]
    return (p[i], p[j])


def _seg_seg_3d(p, q, r, s) -> bool:
    """Closed segments (possibly points) in 3D: coplanar and meeting in all three axis projections
    (one of them is injective on the points' affine hull, and none loses a true intersection)."""
    if orient3d_int(p, q, r, s) != 0:
        return False
    return all(_seg_seg_2d(_proj(p, k), _proj(q, k), _proj(r, k), _proj(s, k)) for k in range(3))


def _seg_tri(p, q, tri) -> bool:
    """Closed segment (possibly a point) against a closed, possibly degenerate, triangle."""
    a, b, c = tri
    u = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    v = (c[0] - a[0], c[1] - a[1], c[2] - a[2])
    nrm = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    edges = ((a, b), (b, c), (c, a))
    if nrm == (0, 0, 0):  # degenerate: the triangle is the union of its edges
        return any(_seg_seg_3d(p, q, e0, e1) for e0, e1 in edges)
    sp, sq = orient3d_int(a, b, c, p), orient3d_int(a, b, c, q)  # the sides of nrm . (x - a)
    if sp * sq > 0:
        return False
    if sp == 0 and sq == 0:  # in the plane: 2D along an axis with a non-zero normal component
        k = next(k for k in range(3) if nrm[k] != 0)
        P, Q = _proj(p, k), _proj(q, k)
        t2 = [_proj(x, k) for x in (a, b, c)]
        o = [orient2d_int(t2[e], t2[(e + 1) % 3], P) for e in range(3)]
        if not (max(o) > 0 and min(o) < 0):
            return True
        return any(_seg_seg_2d(P, Q, t2[e], t2[(e + 1) % 3]) for e in range(3))
    # the segment's line crosses the plane once, inside the segment: is that point in the triangle?
    w = (orient3d_int(p, q, a, b), orient3d_int(p, q, b, c), orient3d_int(p, q, c, a))
    return not (max(w) > 0 and min(w) < 0)


def _exact_pair(A: np.ndarray, B: np.ndarray) -> bool:
    """Exact closed triangle-triangle test for any (also degenerate) pair, in integers.

    The intersection of two closed triangles is convex; if non-empty it has a point on an edge of
    one triangle (its extreme points along any direction lie on the triangles' boundaries; a
    degenerate triangle is its own boundary), so the pair meets iff an edge of one meets the other.
    """
    ints = exact_integer_coordinates(np.concatenate([A.ravel(), B.ravel()]).tolist())
    pts = [tuple(ints[3 * i : 3 * i + 3]) for i in range(6)]
    a, b = pts[:3], pts[3:]
    for T, U in ((a, b), (b, a)):
        for e in range(3):
            if _seg_tri(T[e], T[(e + 1) % 3], U):
                return True
    return False


# Pairs per block of the narrow phase: the temporaries of a block stay in the CPU caches.
_BLOCK = 4096


def _decide_pairs(p: np.ndarray, t: np.ndarray, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
    """(m,) bool: exactly, do the closed triangles ``t[ia]`` and ``t[ib]`` (float64 points) meet?"""
    m = len(ia)
    hit = np.zeros(m, dtype=bool)
    if m == 0:
        return hit
    pT = np.ascontiguousarray(p.T)
    safe = coordinates_safe(p)
    for s in range(0, m, _BLOCK):
        hit[s : s + _BLOCK] = _decide_block(pT, t, ia[s : s + _BLOCK], ib[s : s + _BLOCK], safe)
    return hit


def _decide_block(pT: np.ndarray, t: np.ndarray, ia: np.ndarray, ib: np.ndarray, safe: bool) -> np.ndarray:
    m = len(ia)
    hit = np.zeros(m, dtype=bool)
    A = pT[:, t[ia].T]  # (3 coords, 3 vertices, m)
    B = pT[:, t[ib].T]
    sb = _sides(A, B, safe)  # B's vertices against A's plane
    live = ~((sb > 0).all(axis=0) | (sb < 0).all(axis=0))
    zb = (sb == 0).all(axis=0)  # coplanar, or A degenerate
    rest = np.flatnonzero(live & ~zb)
    Ar, Br = A[:, :, rest], B[:, :, rest]
    sa = _sides(Br, Ar, safe)  # A's vertices against B's plane
    live_a = ~((sa > 0).all(axis=0) | (sa < 0).all(axis=0))
    za = (sa == 0).all(axis=0)  # here: B degenerate (A is not, and A in B's plane would give zb)
    g = np.flatnonzero(live_a & ~za)
    hit[rest[g]] = _interval_test(Ar[:, :, g], Br[:, :, g], sa[:, g], sb[:, rest[g]], safe)
    scalar = [rest[live_a & za]]
    cop = np.flatnonzero(live & zb)
    if len(cop):
        Ac, Bc = A[:, :, cop], B[:, :, cop]
        axis, sa_, sb_ = _coplanar_axis(Ac, Bc, safe)
        ok = np.flatnonzero((sa_ != 0) & (sb_ != 0))  # both non-degenerate: truly coplanar
        hit[cop[ok]] = _coplanar_test(Ac[:, :, ok], Bc[:, :, ok], axis[ok], sa_[ok], sb_[ok], safe)
        scalar.append(cop[(sa_ == 0) | (sb_ == 0)])
    for r in np.concatenate(scalar):
        hit[r] = _exact_pair(A[:, :, r].T, B[:, :, r].T)
    return hit


class TriangleIntersectionChecker:
    """:func:`find_triangle_intersections` for fixed triangles and owners, called with new positions.

    Keeps the triangles, owners, boxes, BVH and pair buffer on ``device`` between calls (the BVH is
    refitted, not rebuilt, unless ``refit=False``). The device kernel drops the candidate pairs
    that a float64 separating-axis filter with a certified error bound proves apart
    (``kernels/intersect3d.certainly_apart``); only the others reach the host's exact narrow phase.
    So the result is the same as the reference path's (``prefilter=False``: every box-overlapping pair
    goes to the host) on every input.
    Positions: an (n, 3) array (float32 or float64, host), or a device ``wp.array`` of ``wp.vec3``
    (the solver's state: then the broad phase and filter need no host copy, and a frame issues one memset,
    two replayed launches, the refit and one read of the counts; the pairs and positions come back only
    where the filter left pairs undecided).
    ``count``: a (2,) int32 device array for [pairs, non-finite flag], e.g. a view of a larger array that
    the caller zeroes and reads with other counts (``start(zeroed=True)``, ``finish(counts)``).
    """

    def __init__(self, triangles, owner=None, device=None, include_same_owner: bool = True, refit: bool = True,
                 prefilter: bool = True, count: wp.array | None = None):
        self.triangles = triangles  # as given (callers may compare it to decide on a rebuild)
        self.prefilter = 1 if prefilter else 0
        _, self.t, self.o = _prepare(np.zeros((0, 3)), triangles, owner, check_ids=False)
        self.device = wp.get_device(device)
        self.same = 1 if include_same_owner else 0
        self.refit = refit
        f, d = len(self.t), self.device
        self.max_id = int(self.t.max(initial=-1))
        self.tris = wp.array(self.t, dtype=wp.int32, device=d)
        self.own = wp.array(self.o, dtype=wp.int32, device=d)
        self.lowers = wp.empty(f, dtype=wp.vec3, device=d)
        self.uppers = wp.empty(f, dtype=wp.vec3, device=d)
        self.count = wp.zeros(2, dtype=wp.int32, device=d) if count is None else count  # [pairs, non-finite flag]
        self.x64 = None
        self.bvh = None
        self.pairs = wp.empty((1024, 2), dtype=wp.int32, device=d)
        self._read = None  # Readback of count for find (made at its first use: on CUDA a stream and an event)
        self._launches = RecordedLaunches(d)  # the same launches every frame: replayed
        self._started = None  # the host points thunk of the query start() issued
        self.last_undecided = 0  # pairs the filter left to the host in the last call (without it: all candidates)

    def _upload(self, points):
        """Fills the device float64 positions and float32 boxes; returns a thunk giving the host float64 points."""
        d = self.device
        if isinstance(points, wp.array) and points.dtype == wp.vec3:
            x = points if points.device == d else points.to(d)
            if self.max_id >= len(x):
                raise InputError("triangles reference vertex ids outside the points array")
            if self.x64 is None or len(self.x64) != len(x):
                self.x64 = wp.empty(len(x), dtype=wp.vec3d, device=d)
            # flags non-finite coordinates in count[1], read with the pair count: one wait instead of two
            self._launches.launch(_k.boxes_and_float64, max(len(x), len(self.t)), [x, self.tris, self.lowers, self.uppers, self.x64, self.count])
            return lambda: x.numpy().astype(np.float64)
        if isinstance(points, wp.array):  # another dtype (vec3d, (n, 3) floats): via the host
            points = points.numpy()
        p, _, _ = _prepare(points, self.t, self.o)
        lo32, hi32 = _boxes(p, self.t)
        self.lowers.assign(lo32)
        self.uppers.assign(hi32)
        if self.x64 is None or len(self.x64) != len(p):
            self.x64 = wp.empty(len(p), dtype=wp.vec3d, device=d)
        self.x64.assign(p)
        return lambda: p

    def find(self, points) -> np.ndarray:
        """(k, 2) int64 intersecting pairs ``(i, j)``, ``i < j``, rows sorted (as the function)."""
        self.start(points)
        self._reader().start()
        return self.finish()

    def _reader(self) -> Readback:
        if self._read is None:
            self._read = Readback([self.count], self.device)
        return self._read

    def start(self, points, zeroed: bool = False) -> None:
        """Issues the device part of ``find`` (boxes, BVH refit, the filtered query); returns at once.
        ``zeroed``: the caller zeroed ``count`` (with other counts it reads with it, see ``finish``)."""
        if not zeroed:
            self._reader().before_write()
            self.count.zero_()
        self._started = self._upload(points)
        if len(self.t) < 2:
            return
        if self.bvh is None or not self.refit:
            self.bvh = wp.Bvh(self.lowers, self.uppers)
        else:
            self.bvh.refit()
        self._collect()

    def _collect(self) -> None:
        inputs = [self.bvh.id, self.lowers, self.uppers, self.tris, self.own, self.x64, self.same, self.prefilter, self.pairs.shape[0]]
        self._launches.launch(_k.collect_undecided_pairs, len(self.t), inputs, [self.count, self.pairs])

    def finish(self, counts: np.ndarray | None = None) -> np.ndarray:
        """The pairs of the query ``start`` issued (as ``find``). ``counts``: ``count``'s values read by the
        caller after ``start``; None: read here (find's read, started after start)."""
        if self._started is None:
            raise RuntimeError("TriangleIntersectionChecker.finish without start")
        host_points, self._started = self._started, None
        counts = self._reader().result()[0] if counts is None else counts
        if int(counts[1]):
            raise InputError("points contain non-finite coordinates")
        if len(self.t) < 2:
            return np.zeros((0, 2), dtype=np.int64)
        total = int(counts[0])
        if total < 0:
            raise InputError("too many undecided triangle pairs (int32 counter overflow)")
        if total > self.pairs.shape[0]:  # the buffer was too small: again with room for all (exact the second time)
            self.pairs = wp.empty((total + total // 4 + 1024, 2), dtype=wp.int32, device=self.device)
            self.count.zero_()
            self._collect()
            total = int(self.count.numpy()[0])
        self.last_undecided = total
        if total == 0:
            return np.zeros((0, 2), dtype=np.int64)
        cand = self.pairs[:total].numpy().astype(np.int64)
        pairs = cand[_decide_pairs(host_points(), self.t, cand[:, 0], cand[:, 1])]
        return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]

    def count_intersections(self, points) -> int:
        return int(len(self.find(points)))


def find_triangle_intersections(
    points, triangles, owner=None, device=None, include_same_owner: bool = True, prefilter: bool = True
):
    """(k, 2) int64 array of intersecting triangle pairs ``(i, j)``, ``i < j``, that share no vertex.

    Exact for the given coordinates (float32 or float64, converted exactly to float64): closed
    triangles, so touching counts as intersecting. ``owner`` (f,) labels each triangle with its
    object; with ``include_same_owner=False`` only pairs of different owners are reported (default:
    all pairs, self-intersections included). ``device``: a Warp device for the broad phase (default:
    Warp's default device). ``prefilter`` (default): the device drops certainly-apart pairs
    (:class:`TriangleIntersectionChecker`); ``False``: the reference path, every box-overlapping
    pair decided on the host. Both give the same result.
    """
    return TriangleIntersectionChecker(triangles, owner, device, include_same_owner, prefilter=prefilter).find(points)


def count_triangle_intersections(
    points, triangles, owner=None, device=None, include_same_owner: bool = True, prefilter: bool = True
) -> int:
    """Number of pairs reported by :func:`find_triangle_intersections`."""
    return int(len(find_triangle_intersections(points, triangles, owner, device, include_same_owner, prefilter)))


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
