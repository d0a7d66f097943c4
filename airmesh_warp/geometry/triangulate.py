"""Host-side 2D air triangulation: a constrained Delaunay triangulation (CDT) with exact predicates.

The air mesh is the CDT of all scene vertices with every object, strand, collider and container
segment as a constraint, restricted to the region inside the container and outside every solid.

Algorithm (all decisions use exact predicates, so degenerate inputs such as grids are handled):

1. Validate the input (``triangulate_input.py``: finite coordinates, no coincident vertices, no zero-length or duplicate
   segments, no vertex shared by two owners, closed owners form closed loops).
2. Incremental Delaunay triangulation inside a large enclosing triangle, inserting points in
   Hilbert-curve order and locating each by a visibility walk from the last triangle; Lawson flips
   restore the empty-circle property.
3. Insert each segment: walk along it collecting the crossed triangles (a crossed constrained edge or
   a vertex on the segment is an input error), then retriangulate the two pseudo-polygons of the
   cavity with their constrained Delaunay triangulation (Anglada 1997; Shewchuk & Brown 2015).
4. Label the triangles connected across unconstrained and thin edges (``triangulate_regions.py``); the
   nesting depth of each region (BFS over closed-owner edges from the outside) tells air (odd) from solid
   or outside (even), and finds objects outside the container or inside one another.

The mesh lives in flat Python lists of half-edges: half-edge ``e`` belongs to triangle ``e // 3``,
runs from ``V[e]`` to ``V[next(e)]``, and ``TW[e]`` is its twin (-1 on the enclosing triangle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..array_memo import ArrayMemo
from .predicates import indexed_predicates_2d, orient2d_many
from .triangulate_input import (
    TriangulationError,
    check_vertices_and_segments,
    format_point,
    infer_container,
    OwnerNames,
    validated_arrays,
)
from .triangulate_regions import classify

__all__ = ["TriangulationError", "AirTriangulation", "triangulate_air", "hilbert_order"]


@dataclass
class AirTriangulation:
    """The air mesh.

    Attributes:
        points: (n, 2) float64, the input vertices (unchanged; no Steiner points).
        triangles: (k, 3) int32 vertex indices, every triangle counter-clockwise (positive area).
        neighbors: (k, 3) int32; ``neighbors[t, i]`` is the air triangle across the edge
            ``(triangles[t, i], triangles[t, (i + 1) % 3])``, or -1 where that edge bounds the air
            (a solid's or the container's segment).
        edge_segment: (k, 3) int32; index into the input ``segments`` of the constrained segment on
            that edge, or -1 for an unconstrained edge. Thin (strand) segments have air on both sides.
    """

    points: np.ndarray
    triangles: np.ndarray
    neighbors: np.ndarray
    edge_segment: np.ndarray

    def areas(self) -> np.ndarray:
        """Signed areas of the triangles (all positive)."""
        p = self.points[self.triangles]
        e1 = p[:, 1] - p[:, 0]
        e2 = p[:, 2] - p[:, 0]
        return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def hilbert_order(pts: np.ndarray, bits: int = 16) -> np.ndarray:
    """Indices of ``pts`` sorted along a Hilbert curve (ties by index, so deterministic).

    Consecutive points are then close together, which keeps the point-location walks short.
    """
    lo = pts.min(axis=0)
    extent = float(np.max(pts.max(axis=0) - lo))
    side = (1 << bits) - 1
    scale = side / extent if extent > 0 else 0.0
    q = np.clip(((pts - lo) * scale).astype(np.int64), 0, side)
    if len(pts) <= _SMALL:
        return _hilbert_order_small(q.tolist(), bits)
    x, y = q[:, 0].copy(), q[:, 1].copy()
    d = np.zeros(len(pts), dtype=np.int64)
    s = 1 << (bits - 1)
    while s > 0:
        rx = (x & s) > 0
        ry = (y & s) > 0
        d += s * s * ((3 * rx.astype(np.int64)) ^ ry.astype(np.int64))
        # Rotate the quadrant so that the curve inside it has the canonical orientation.
        flip = ~ry & rx
        x[flip] = side - x[flip]
        y[flip] = side - y[flip]
        swap = ~ry
        x[swap], y[swap] = y[swap], x[swap].copy()
        s >>= 1
    return np.lexsort((np.arange(len(pts)), d))


# Up to this many points, hilbert_order runs on Python ints: a box's or a polygon's few corners (one
# triangulation per rigid body of a scene) would cost 16 rounds of small numpy calls.
_SMALL = 32


def _hilbert_order_small(q: list, bits: int) -> np.ndarray:
    """hilbert_order's loop on Python ints for the quantized points ``q`` (the same keys, the same order)."""
    side = (1 << bits) - 1
    keys = []
    for x, y in q:
        d = 0
        s = 1 << (bits - 1)
        while s > 0:
            rx = 1 if x & s else 0
            ry = 1 if y & s else 0
            d += s * s * ((3 * rx) ^ ry)
            if not ry:
                if rx:
                    x, y = side - x, side - y
                x, y = y, x
            s >>= 1
        keys.append(d)
    return np.array(sorted(range(len(q)), key=keys.__getitem__), dtype=np.int64)


# ----------------------------------------------------------------------------------------------
# The mesh
# ----------------------------------------------------------------------------------------------


def _same_direction(ux: float, uy: float, vx: float, vy: float) -> bool:
    """For collinear non-zero vectors u, v: whether they point the same way.

    Compares signs only (float subtraction preserves the sign exactly), so no rounding or underflow
    can make it wrong.
    """
    return (ux > 0) - (ux < 0) == (vx > 0) - (vx < 0) and (uy > 0) - (uy < 0) == (vy > 0) - (vy < 0)


def _nxt(e: int) -> int:
    return e - 2 if e % 3 == 2 else e + 1


def _prv(e: int) -> int:
    return e + 2 if e % 3 == 0 else e - 1


class _Mesh:
    """Half-edge triangulation in flat lists, with exact predicates on vertex indices."""

    def __init__(self, pts: np.ndarray):
        n = len(pts)
        self.n = n
        lo = pts.min(axis=0)
        extent = float(np.max(pts.max(axis=0) - lo))
        # Enclosing triangle on a power-of-two grid, so its coordinates are exact and far enough
        # out that every input point is strictly inside: the box [x0, x0 + 2M]^2 holds the points.
        m = float(2.0 ** np.ceil(np.log2(max(extent, 2.0**-900))))
        x0 = float(np.floor(lo[0] / m) * m)
        y0 = float(np.floor(lo[1] / m) * m)
        sup = [(x0 - 4 * m, y0 - 4 * m), (x0 + 12 * m, y0 - 4 * m), (x0 - 4 * m, y0 + 12 * m)]
        self.X = pts[:, 0].tolist() + [p[0] for p in sup]
        self.Y = pts[:, 1].tolist() + [p[1] for p in sup]
        self.V = [n, n + 1, n + 2]
        self.TW = [-1, -1, -1]
        self.C: list[int] = []  # constrained segment index per half-edge, -1 if none
        self.vedge: list[int] = []  # one outgoing half-edge per vertex
        self._predicates = None
        self._arrays = None

    def make_predicates(self):
        """Filtered exact ``orient(a, b, c)`` and ``incircle(a, b, c, d)`` on vertex indices (made once)."""
        if self._predicates is None:
            self._predicates = indexed_predicates_2d(self.X, self.Y)
        return self._predicates

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """V, TW and C as int64 arrays, converted once: for the classification and the extraction, which
        read the finished mesh (no edit may follow the first call)."""
        if self._arrays is None:
            self._arrays = tuple(np.asarray(a, dtype=np.int64) for a in (self.V, self.TW, self.C))
        return self._arrays

    # -- point insertion ----------------------------------------------------------------------

    def insert_points(self, order) -> None:
        """Incremental Delaunay insertion of the input points in the given order."""
        V, TW = self.V, self.TW
        orient, incircle = self.make_predicates()

        def flip(e: int) -> tuple[int, int]:
            """Flips the edge of half-edge e; returns the two new outer half-edges opposite V[prev(e)].

            Before: triangles (a, b, p) on e = a->b and (b, a, q) on its twin.
            After:  (q, p, a) in e's triangle slots and (p, q, b) in the twin's slots.
            """
            tw = TW[e]
            r = e % 3  # the next and previous half-edges of a triangle's slots 3t, 3t + 1, 3t + 2
            en = e + 1 if r < 2 else e - 2
            ep = e - 1 if r else e + 2
            r = tw % 3
            tn = tw + 1 if r < 2 else tw - 2
            tp = tw - 1 if r else tw + 2
            a, b, p, q = V[e], V[en], V[ep], V[tp]
            V[e], V[en], V[ep] = q, p, a
            V[tw], V[tn], V[tp] = p, q, b
            x_en, x_ep, x_tn, x_tp = TW[en], TW[ep], TW[tn], TW[tp]
            TW[en] = x_ep
            TW[ep] = x_tn
            TW[tn] = x_tp
            TW[tp] = x_en
            if x_ep >= 0:
                TW[x_ep] = en
            if x_tn >= 0:
                TW[x_tn] = ep
            if x_tp >= 0:
                TW[x_tp] = tn
            if x_en >= 0:
                TW[x_en] = tp
            return ep, tn

        def legalize(stack: list[int], p: int) -> None:
            """Lawson flips; each stacked half-edge has the new point p as its triangle's apex."""
            while stack:
                e = stack.pop()
                tw = TW[e]
                if tw < 0:
                    continue
                b = V[e + 1 if e % 3 < 2 else e - 2]
                q = V[tw - 1 if tw % 3 else tw + 2]
                if incircle(V[e], b, p, q) > 0:
                    stack.extend(flip(e))

        t = 0
        for p in order:
            # Visibility walk; it terminates on Delaunay triangulations (Edelsbrunner 1990). The edge it
            # came in by has p strictly on this side (o = 1) and is not tested again.
            came = -1
            while True:
                e0 = 3 * t
                a, b, c = V[e0], V[e0 + 1], V[e0 + 2]
                o0 = 1 if came == e0 else orient(a, b, p)
                if o0 < 0:
                    came = TW[e0]
                    t = came // 3
                    continue
                o1 = 1 if came == e0 + 1 else orient(b, c, p)
                if o1 < 0:
                    came = TW[e0 + 1]
                    t = came // 3
                    continue
                o2 = 1 if came == e0 + 2 else orient(c, a, p)
                if o2 < 0:
                    came = TW[e0 + 2]
                    t = came // 3
                    continue
                break
            # Split t into (a, b, p), (b, c, p), (c, a, p); the old edges keep their first slots.
            t1 = len(V) // 3
            f0, g0 = 3 * t1, 3 * t1 + 3
            V[e0 + 2] = p
            V.extend((b, c, p, c, a, p))
            tw1, tw2 = TW[e0 + 1], TW[e0 + 2]
            TW[e0 + 1] = f0 + 2
            TW[e0 + 2] = g0 + 1
            TW.extend((tw1, g0 + 2, e0 + 1, tw2, e0 + 2, f0 + 1))
            if tw1 >= 0:
                TW[tw1] = f0
            if tw2 >= 0:
                TW[tw2] = g0
            stack = [e0, f0, g0]
            # A point on an edge leaves a zero-area triangle on that edge: flip it away at once.
            on_edge = e0 if o0 == 0 else f0 if o1 == 0 else g0 if o2 == 0 else -1
            if on_edge >= 0:
                stack.remove(on_edge)
                stack.extend(flip(on_edge))
            legalize(stack, p)
            t = e0 // 3

        self.C = [-1] * len(V)
        vedge = np.zeros(len(self.X), dtype=np.int64)
        vedge[np.asarray(V)] = np.arange(len(V))
        self.vedge = vedge.tolist()

    # -- segment insertion --------------------------------------------------------------------

    def insert_segments(self, segs: np.ndarray, owner: np.ndarray, vowner: np.ndarray, names: OwnerNames) -> None:
        """Inserts every segment as a constrained edge (raising TriangulationError on conflicts)."""
        orient, incircle = self.make_predicates()
        for s in range(len(segs)):
            self._insert_segment(s, int(segs[s, 0]), int(segs[s, 1]), owner, vowner, names, orient, incircle)

    def _conflict_vertex(self, s: int, v: int, owner, vowner, names: OwnerNames, a: int, b: int):
        pt = (self.X[v], self.Y[v])
        if v >= self.n:  # cannot happen: the enclosing triangle is outside every segment
            raise RuntimeError("internal error: a segment passes through the enclosing triangle")
        if vowner[v] >= 0 and vowner[v] != owner[s]:
            return TriangulationError(f"{names.pair(owner[s], vowner[v])} overlap or touch at {format_point(pt)}")
        if vowner[v] < 0:
            return TriangulationError(
                f"the segment {a}-{b} of object {names(owner[s])} passes exactly through vertex {v} at {format_point(pt)}"
            )
        return TriangulationError(
            f"object {names(owner[s])} intersects itself: its segment {a}-{b} passes through its vertex {v} at {format_point(pt)}"
        )

    def _conflict_segment(self, s: int, s2: int, owner, names: OwnerNames, a: int, b: int):
        near = format_point(((self.X[a] + self.X[b]) / 2, (self.Y[a] + self.Y[b]) / 2))
        if owner[s] != owner[s2]:
            return TriangulationError(f"{names.pair(owner[s], owner[s2])} overlap or touch near {near}")
        return TriangulationError(f"object {names(owner[s])} intersects itself near {near}")

    def _insert_segment(self, s, a, b, owner, vowner, names, orient, incircle) -> None:
        V, TW, C, vedge = self.V, self.TW, self.C, self.vedge
        # Rotate counter-clockwise around a to find the edge a-b or the triangle (a, u, w) whose
        # wedge contains the direction of b: u strictly right of a->b, w strictly left.
        e = start = vedge[a]
        X, Y = self.X, self.Y
        ou = None
        while True:
            u = V[_nxt(e)]
            if u == b:
                C[e] = s
                C[TW[e]] = s
                return
            if ou is None:
                ou = orient(a, b, u)
            w = V[_prv(e)]
            ow = orient(a, b, w)
            for v, o in ((u, ou), (w, ow)):
                if o == 0 and v != b and _same_direction(X[v] - X[a], Y[v] - Y[a], X[b] - X[a], Y[b] - Y[a]):
                    # A neighbour collinear with a->b on b's side lies inside the segment, because
                    # b itself cannot lie inside the edge a-v of a triangulation.
                    raise self._conflict_vertex(s, v, owner, vowner, names, a, b)
            if ou < 0 and ow > 0:
                break
            e = TW[_prv(e)]
            ou = ow
            if e == start or e < 0:
                raise RuntimeError("internal error: no triangle around a vertex contains the segment")
        # Walk along a->b collecting the crossed triangles and the two boundary chains.
        h = _nxt(e)  # u -> w, crossed
        tris = [e // 3]
        crossed = []
        left, right = [w], [u]
        while True:
            if C[h] >= 0:
                raise self._conflict_segment(s, C[h], owner, names, a, b)
            crossed.append(h)
            g = TW[h]  # w -> u in the next triangle (w, u, v)
            tris.append(g // 3)
            v = V[_prv(g)]
            if v == b:
                break
            o = orient(a, b, v)
            if o == 0:
                raise self._conflict_vertex(s, v, owner, vowner, names, a, b)
            if o > 0:
                left.append(v)
                h = _nxt(g)  # u -> v
            else:
                right.append(v)
                h = _prv(g)  # v -> w
        # The cavity's boundary: every half-edge of the crossed triangles that was not crossed.
        inside = set(crossed)
        inside.update(TW[h] for h in crossed)
        boundary = {}
        for t in tris:
            for k in range(3 * t, 3 * t + 3):
                if k not in inside:
                    boundary[(V[k], V[_nxt(k)])] = (TW[k], C[k])
        new_tris: list[tuple[int, int, int]] = []
        self._triangulate_pseudo_polygon(a, b, left, new_tris, incircle)
        self._triangulate_pseudo_polygon(b, a, right[::-1], new_tris, incircle)
        if len(new_tris) != len(tris):
            raise RuntimeError("internal error: cavity retriangulation changed the triangle count")
        # Write the new triangles into the freed slots and stitch their twins.
        slot_of = {}
        for t, tri in zip(tris, new_tris):
            for k in range(3):
                V[3 * t + k] = tri[k]
                slot_of[(tri[k], tri[(k + 1) % 3])] = 3 * t + k
        for (x, y), k in slot_of.items():
            vedge[x] = k
            twin = slot_of.get((y, x))
            if twin is not None:
                TW[k] = twin
                C[k] = s if (x, y) in ((a, b), (b, a)) else -1
            else:
                outer, cons = boundary[(x, y)]
                TW[k] = outer
                C[k] = cons
                if outer >= 0:
                    TW[outer] = k

    @staticmethod
    def _triangulate_pseudo_polygon(a: int, b: int, chain: list[int], out: list, incircle) -> None:
        """CDT of the polygon a, b, chain[-1], ..., chain[0] (chain left of a->b, ordered from a).

        Picks the chain vertex c whose circle with a, b holds no other chain vertex, emits (a, b, c)
        and recurses (with an explicit stack) on the two sub-chains.
        """
        stack = [(a, b, chain)]
        while stack:
            a, b, chain = stack.pop()
            if not chain:
                continue
            ci = 0
            c = chain[0]
            for i in range(1, len(chain)):
                if incircle(a, b, c, chain[i]) > 0:
                    ci, c = i, chain[i]
            out.append((a, b, c))
            stack.append((a, c, chain[:ci]))
            stack.append((c, b, chain[ci + 1 :]))

    # -- region classification ----------------------------------------------------------------

    def components(self, seg_is_closed: list[bool]) -> list[int]:
        """Labels triangles connected across unconstrained and thin edges; returns label per triangle."""
        V, TW, C = self.V, self.TW, self.C
        ntri = len(V) // 3
        comp = [-1] * ntri
        label = 0
        for t0 in range(ntri):
            if comp[t0] >= 0:
                continue
            comp[t0] = label
            stack = [t0]
            while stack:
                t = stack.pop()
                for k in (3 * t, 3 * t + 1, 3 * t + 2):
                    tw = TW[k]
                    if tw < 0:
                        continue
                    c = C[k]
                    if c >= 0 and seg_is_closed[c]:
                        continue
                    u = tw // 3
                    if comp[u] < 0:
                        comp[u] = label
                        stack.append(u)
            label += 1
        return comp


def triangulate_air(
    points,
    segments,
    segment_owner,
    owner_names,
    closed_owners,
    container_owner: int | None = None,
) -> AirTriangulation:
    """Builds the 2D air mesh: the CDT of the scene restricted to the air region.

    Args:
        points: (n, 2) vertices of all objects, colliders and the container (float32 or float64;
            converted to float64 exactly). They are the mesh vertices; no Steiner points are added.
        segments: (m, 2) vertex-index pairs, the constrained edges.
        segment_owner: (m,) owner id of each segment.
        owner_names: ``owner_names[o]`` names owner ``o`` in error messages.
        closed_owners: ids of owners whose segments form closed loops bounding a solid (solid objects,
            closed colliders) plus the container's id; other owners are thin (air on both sides).
        container_owner: the container's id; by default the closed owner with the largest bounding box.

    Returns:
        The :class:`AirTriangulation`.

    Raises:
        TriangulationError: coincident vertices, zero-length or duplicate segments, objects that
            overlap or touch, self-intersecting or open loops, a segment through a vertex, or an object
            outside the container.
    """
    names = OwnerNames(owner_names)
    pts, segs, owner = validated_arrays(points, segments, segment_owner, owner_names)
    closed = {int(o) for o in closed_owners}
    container = infer_container(pts, segs, owner, closed) if container_owner is None else int(container_owner)
    if container < 0 or container not in closed or not np.any(owner == container):
        raise TriangulationError("the scene has no closed container boundary")
    vowner = check_vertices_and_segments(pts, segs, owner, names, closed)

    mesh = _Mesh(pts)
    mesh.insert_points(hilbert_order(pts).tolist())
    mesh.insert_segments(segs, owner, vowner, names)
    air = classify(mesh, segs, owner, vowner, closed, container, names)
    return _extract(mesh, pts, air)


def _extract(mesh: _Mesh, pts: np.ndarray, air: np.ndarray) -> AirTriangulation:
    """Packs the air triangles into arrays and re-checks their orientation exactly."""
    V, TW, C = (a.reshape(-1, 3) for a in mesh.arrays())
    keep = np.flatnonzero(air)
    new_index = np.full(len(V) + 1, -1, dtype=np.int64)  # slot -1 maps a missing twin to -1
    new_index[keep] = np.arange(len(keep))
    tri = V[keep]
    nbr_tri = np.where(TW[keep] >= 0, TW[keep] // 3, -1)
    neighbors = new_index[nbr_tri]
    result = AirTriangulation(
        points=pts,
        triangles=tri.astype(np.int32),
        neighbors=neighbors.astype(np.int32),
        edge_segment=C[keep].astype(np.int32),
    )
    # With exact predicates and valid constraints this cannot fail; it guards against bugs.
    o = orient2d_many(pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]])
    if np.any(o <= 0):
        raise RuntimeError(f"internal error: {int(np.sum(o <= 0))} air triangles are not counter-clockwise")
    return result


# air_triangles' memo: the triangulations of up to 200k triangles of the last 16 geometries
_MEMO = ArrayMemo(16)
_MEMO_MAX_TRIANGLES = 200_000


def air_triangles(points, segments, segment_owner, owner_names, closed_owners, container_owner: int | None = None) -> np.ndarray:
    """``triangulate_air(...).triangles``, remembered for the last few inputs (the same points, segments,
    owners and container give the same triangles; the names only word the errors, which are not remembered).
    Returns a copy."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    segs = np.ascontiguousarray(segments, dtype=np.int64)
    own = np.ascontiguousarray(segment_owner, dtype=np.int64)
    closed = tuple(sorted(int(o) for o in closed_owners))
    triangles = _MEMO.get((pts, segs, own), (closed, container_owner),
                          lambda: triangulate_air(pts, segs, own, owner_names, closed_owners, container_owner).triangles,
                          keep=lambda t: len(t) <= _MEMO_MAX_TRIANGLES)
    return triangles.copy()
