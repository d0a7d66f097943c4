"""A conforming air mesh between arbitrary surfaces (cloth with their own triangulations, a body), within a
margin of the cloth.

1. Delaunay tetrahedralization (:func:`.tetrahedralize.delaunay_tets`, exact predicates) of the first
   surface's vertices (colliders first, then the cloth in their order) plus the 8 corners of a box around
   everything (so that no surface triangle lies on the hull, where the Delaunay of an enclosing
   tetrahedron may lose flat tets); its triangles recovered as faces by flips
   (:func:`.tetrahedralize.conform_partially`: 2-3 flips and edge removal, exact).
2. Each further surface: its vertices inserted without crossing the surfaces already there
   (:class:`.insertion.InsertionMesh`), in a biased randomized order (:func:`.insertion.brio_order`, a fixed seed:
   the same tets on every run; where it leaves the surface's triangles, in the surface's own order), then its triangles recovered by flips (a face the greedy flips leave gets a
   lookahead with undo, :class:`_RecoveryMesh`). Recovering all surfaces of one
   Delaunay mesh at once fails where an edge spans two gaps (body to outer sleeve through the inner one);
   one surface at a time, no edge does. No Steiner vertex is ever added: the air's vertices are exactly the
   particles. Where triangles are left, steps 1-2 run again with every exact tie of the predicates broken
   by one symbolic perturbation of the points (``tie_break``): the exact signs' ties (an exactly round
   cylinder whose quads are split all one way, against the Delaunay mesh's diagonals on whole planar
   strips) leave flips only degenerate tets there. A triangle still left is an InputError naming its
   surface and triangle.
3. Caps (tets whose four vertices are one surface's and lie within two edges of each other: flat tets on
   a surface that its own bending, or the body's deformation, would invert) are flipped into tets that join
   them to a neighbouring surface where flips allow (:func:`_flip_caps_away`); slivers of the air (below
   SLIVER_QUALITY) are flipped where a flip raises the quality (:func:`_flip_slivers`, slivers.py), exact signs.
4. The cut, tet by tet: the box corners' tets go; so do tets of kinematic vertices only (a collider's, a cloth's
   ``pinned``: they constrain nothing, and a deforming body would invert them itself), the caps left, tets that reach farther than
   ``margin`` from the cloth (measured at the corners, edge midpoints and centroid), and slivers left flat
   (below FLAT_QUALITY, or not positive on the float32 points: such as the tie-break's flat tets).

Cut-away air next to a surface leaves some surface triangles without an air tet on one side or both; they
were faces of the conforming mesh, so no kept tet crosses them, and they are returned as ``cut_faces``
for the model's conformity check (model3d.air_tets), which would otherwise take them for crossed ones.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ..errors import InputError
from ..kernels import distance3d as _kd
from .insertion import InsertionMesh as _InsertionMesh  # its old name here: bench_garments times _InsertionMesh.insert
from .insertion import brio_order
from .measures import tet_qualities
from .slivers import SliverMesh
from .tetrahedralize import (_FACE_LIST, _FlipMesh, _skey, check_conforming, conform_partially, delaunay_tets, nonpositive_tets)

_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


@dataclass
class Surface:
    """One surface of the scene: ``what`` names it in messages ("cloth 'shirt'"), ``triangles`` (f, 3) are
    global vertex ids ``start .. start + count - 1``, ``free``: a simulated cloth (else kinematic); ``pinned``:
    a cloth's vertices that do not move (global ids), kinematic as a collider's are."""

    what: str
    start: int
    count: int
    triangles: np.ndarray
    free: bool
    pinned: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


@dataclass
class ConformingAir:
    tets: np.ndarray  # (k, 4) int64, positive
    cut_faces: np.ndarray  # (m, 3) surface triangles that are faces of the complete mesh but of no kept tet
    complete_tets: int  # tets of the complete mesh, before the cut
    tie_broken: bool = False  # built with the predicates' ties broken (the exact signs' build left triangles)


class _RecoveryMesh(_FlipMesh):
    """The flips of :class:`_FlipMesh` with a journal, so that a trial sequence can be undone: a face the
    greedy recovery (``recover_face``) cannot restore is tried again after each single flip near it, every
    failed trial rolled back (a 2-3 flip or an edge removal that first makes room)."""

    journal: list | None = None

    def replace(self, old, new_sets, sides=None) -> bool:
        before, first = [self.T[k] for k in old], len(self.T)
        ok = super().replace(old, new_sets, sides)
        if ok and self.journal is not None:
            self.journal.append((before, self.T[first:]))
        return ok

    def _rollback(self, mark: int) -> None:
        # tets by their vertices, not their ids: a later flip may have removed a tet that its undo re-added
        # under a new id
        while len(self.journal) > mark:
            before, added = self.journal.pop()
            for tv in added:
                (k,) = set.intersection(*(self.vert[v] for v in tv))
                self.remove(k)
            for tv in before:
                self.add(tv)

    def recover_with_lookahead(self, a: int, b: int, c: int, budget: int = 16) -> bool:
        near = set().union(*(self.vert[v] for v in (a, b, c)))
        faces = {_skey((self.T[k][i], self.T[k][j], self.T[k][l])) for k in near for i, j, l in _FACE_LIST}
        edges = {_skey((self.T[k][i], self.T[k][j])) for k in near for i, j in _EDGES.tolist()}
        trials = [("face", f) for f in sorted(faces - self.protected)] + [("edge", e) for e in sorted(edges)]
        self.journal = []
        try:
            for kind, key in trials:
                if kind == "face" and key not in self.face:
                    continue
                if kind == "edge" and not self.has_edge(*key):
                    continue
                if (self.flip23(key) if kind == "face" else self.flip_edge(*key)) and self.recover_face(a, b, c, budget):
                    return True
                self._rollback(0)
            return False
        finally:
            self.journal = None


# Air tets of a lower quality (paper eq. 4) are slivers that flips replace where they can: where surfaces'
# vertices are (nearly) coplanar, such as a ring of the arm and one of a sleeve in the same plane, the
# Delaunay mesh joins them by near-flat tets that the first motion inverts. Those left below FLAT_QUALITY
# (flat but for rounding: a height of 1e-4 edges) are cut. 0.05, not 0.01: in gaps ten times thinner than the
# edges, the tets that wrap around a sleeve's open end from the body to the next sleeve are slivers of that
# order, the first tets to invert (docs/LIMITS.md, "3D garments").
SLIVER_QUALITY = 0.05
FLAT_QUALITY = 1e-4

# The lookahead tries some hundred flips per face: beyond this many missing faces the surfaces are too
# close everywhere, and the error comes at once instead of after minutes.
LOOKAHEAD_LIMIT = 64


def _recover_rest(points: np.ndarray, tets: np.ndarray, required: np.ndarray, missing: np.ndarray, tie_break: bool):
    """(tets, still missing) after the lookahead recovery of ``missing`` (ids into ``required``)."""
    if len(missing) > LOOKAHEAD_LIMIT:
        return tets, missing
    mesh = _RecoveryMesh(points, tets, {_skey(f) for f in required.tolist()}, tie_break)
    for k in missing.tolist():
        mesh.recover_with_lookahead(*required[k].tolist())
    out = mesh.tets()
    return out, check_conforming(out, required)


def _surfaces_by_insertion(points: np.ndarray, surfaces: list, ids: np.ndarray, tie_break: bool) -> tuple[np.ndarray, np.ndarray]:
    """Surfaces recovered one at a time: the first from a Delaunay mesh of ``points[ids]`` (its vertices and
    the box's), each next one's vertices inserted (constrained) and its triangles recovered by flips. Returns
    (tets, ids of the required triangles that are still missing). ``tie_break``: every sign with exact ties
    broken by one symbolic perturbation of the points (predicates.indexed_predicates_3d), so tets may be flat."""
    required = np.concatenate([s.triangles for s in surfaces]).astype(np.int64)
    first_tets = ids[delaunay_tets(points[ids], tie_break=tie_break).astype(np.int64)]
    tets, still = conform_partially(points, first_tets, surfaces[0].triangles, tie_break=tie_break)
    if len(still):
        tets, still = _recover_rest(points, tets, surfaces[0].triangles, still, tie_break)
    done = len(surfaces[0].triangles)
    for s in surfaces[1:]:
        if len(still):
            break
        before, done = tets, done + len(s.triangles)
        own = np.arange(s.start, s.start + s.count)
        # the biased randomized order first; where its triangles are left (an exactly flat grid's quads: the order
        # decides their exact ties, which the surface's own order decides one way along the grid, as its triangles
        # are split), the surface's own order, before the whole build goes again with the ties broken
        for order in (brio_order(points, own), own):
            mesh = _InsertionMesh(points, before, required[:done - len(s.triangles)], tie_break)
            last = 0
            for q in order.tolist():
                last = mesh.insert(q, last)
            tets, still = conform_partially(points, mesh.tets(), required[:done], tie_break=tie_break)
            if len(still):
                tets, still = _recover_rest(points, tets, required[:done], still, tie_break)
            if len(still) == 0:
                break
    if len(still) == 0:
        still = check_conforming(tets, required)
    return tets.astype(np.int64), still


def _box_corners(points: np.ndarray, pad: float) -> np.ndarray:
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _distances(points: np.ndarray, surfaces: list[Surface], queries: np.ndarray, cap: float) -> np.ndarray:
    """Distance from each query point to the nearest cloth triangle (at most ``cap``), on Warp's default
    device (the scene is built before any device is chosen; the GPU machines' Warp has no CPU compiler)."""
    tris = np.concatenate([s.triangles for s in surfaces if s.free])
    used, local = np.unique(tris, return_inverse=True)
    device = wp.get_device()
    mesh = wp.Mesh(points=wp.array(points[used].astype(np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(local.astype(np.int32).ravel(), dtype=wp.int32, device=device))
    q = wp.array(queries.astype(np.float32), dtype=wp.vec3, device=device)
    out = wp.empty(len(queries), dtype=float, device=device)
    wp.launch(_kd.distance_to_mesh, dim=len(queries), inputs=[mesh.id, q, float(cap)], outputs=[out], device=device)
    return out.numpy().astype(np.float64)


def _two_rings(surfaces: list[Surface], n: int) -> list[set]:
    ring = [set() for _ in range(n)]
    for s in surfaces:
        for a, b in s.triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).tolist():
            ring[a].add(b)
            ring[b].add(a)
    return [r.union(*(ring[v] for v in r)) for r in ring]


def _caps(tets: np.ndarray, surfaces: list[Surface], owner: np.ndarray, rings=None) -> np.ndarray:
    """True for tets whose four vertices belong to one surface and are pairwise within two of its edges."""
    one = (owner[tets] == owner[tets[:, :1]]).all(axis=1) & (owner[tets[:, 0]] >= 0)
    out = np.zeros(len(tets), bool)
    if not one.any():
        return out
    ring2 = rings if rings is not None else _two_rings(surfaces, len(owner))
    for k in np.nonzero(one)[0].tolist():
        t = tets[k].tolist()
        out[k] = all(t[j] in ring2[t[i]] for i, j in _EDGES.tolist())
    return out


def _flip_caps_away(points, tets, required, surfaces, owner) -> np.ndarray:
    """Replaces caps (see _caps) by 2-3 flips with the tet across one of their free faces where that tet
    reaches another surface: the three new tets join the cap's surface triangles to the other surface.

    A cap is cut away (its own surface's bending or the body's deformation would invert it), and the hole it
    leaves is no air: when the body bends at the elbow, its surface under a hole moves out past the hole's
    other faces, and a sleeve vertex reaches it without inverting any tet (measured: 8 intersecting pairs
    with the arm at frame 41 of garment_on_body_3d before this step)."""
    mesh = _FlipMesh(points, tets, {_skey(f) for f in required.tolist()})
    rings = _two_rings(surfaces, len(owner))
    edges = {_skey(e) for e in required[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).tolist()}
    for _ in range(3):
        alive = [k for k, a in enumerate(mesh.alive) if a]
        t = np.asarray([mesh.T[k] for k in alive], dtype=np.int64)
        caps = [alive[i] for i in np.nonzero(_caps(t, surfaces, owner, rings))[0].tolist()]
        flipped = 0
        for k in caps:
            if not mesh.alive[k]:
                continue
            tv = mesh.T[k]
            across = [x for f in mesh._faces_of(k) for j in mesh.face.get(_skey(f), ()) if j != k for x in mesh.T[j]]
            if not any(owner[x] >= 0 and owner[x] != owner[tv[0]] for x in across):
                continue  # no other surface next to it (inside a body, say): nothing to join the cap to
            # a flat cap on two triangles (a, b, c), (b, c, d) goes by removing its edge a-d (the new tets join
            # b-c to the vertices around a-d); a cap on one triangle by a 2-3 flip with the tet across a face
            done = any(mesh.flip_edge(tv[i], tv[j]) for i, j in _EDGES.tolist() if _skey((tv[i], tv[j])) not in edges)
            if not done:
                for a, b, c in _FACE_LIST:
                    if mesh.flip23((tv[a], tv[b], tv[c])):
                        done = True
                        break
            flipped += done
        if not flipped:
            break
    return mesh.tets()


def _flip_slivers(points, tets, required, free, owner, n: int) -> np.ndarray:
    """Flips away the air's slivers (below SLIVER_QUALITY) where a flip of one raises the minimum quality of
    the tets it replaces and keeps every new tet air (a cloth vertex, no box corner, two surfaces' vertices:
    no cap); exact signs (slivers.py)."""
    air = (tets < n).all(axis=1) & free[tets].any(axis=1) & (owner[tets] != owner[tets[:, :1]]).any(axis=1)
    if not (air & (tet_qualities(points, tets) < SLIVER_QUALITY)).any():
        return tets
    free_of, owner_of = free.tolist(), owner.tolist()

    def allowed(tv) -> bool:
        return max(tv) < n and any(free_of[v] for v in tv) and len({owner_of[v] for v in tv}) > 1

    mesh = SliverMesh(points, tets, {_skey(f) for f in required.tolist()}, allowed)
    for _ in range(4):
        alive = np.nonzero(mesh.alive)[0]
        t = np.asarray([mesh.T[k] for k in alive.tolist()], dtype=np.int64)
        alive = alive[(t < n).all(axis=1) & free[t].any(axis=1) & (owner[t] != owner[t[:, :1]]).any(axis=1)].tolist()  # allowed(), vectorized
        q = tet_qualities(points, np.asarray([mesh.T[k] for k in alive], dtype=np.int64))
        slivers = [alive[i] for i in np.argsort(q, kind="stable") if q[i] < SLIVER_QUALITY]
        flipped = sum(mesh.alive[k] and mesh.improve(k) for k in slivers)
        if not flipped:
            break
    return mesh.tets()


def conforming_air(points, surfaces: list[Surface], margin: float) -> ConformingAir:
    """Air tets (global ids into ``points`` (n, 3)) between ``surfaces`` within ``margin`` [m] of the cloth
    (see the module's docstring); InputError naming the surface and triangle where it cannot conform."""
    # the flips and insertions make millions of small tuples and sets, none in a reference cycle: the cyclic
    # collector's passes over them took a third to a half of the build (BENCHMARKS.md, garments)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return _conforming_air(points, surfaces, margin)
    finally:
        if was_enabled:
            gc.enable()


def _conforming_air(points, surfaces: list[Surface], margin: float) -> ConformingAir:
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if not any(s.free for s in surfaces):
        raise InputError("the air mesh needs at least one cloth")
    if not (np.isfinite(margin) and margin > 0.0):
        raise InputError(f"air margin must be a positive length, got {margin!r}")
    extent = float(np.ptp(p, axis=0).max())
    allp = np.vstack([p, _box_corners(p, max(margin, 0.1 * extent))])
    order = sorted(range(len(surfaces)), key=lambda k: surfaces[k].free)  # colliders first, then cloth in order
    first = surfaces[order[0]]
    ids = np.concatenate([np.arange(first.start, first.start + first.count), n + np.arange(8)])
    required = np.concatenate([s.triangles for s in surfaces]).astype(np.int64)
    tri_owner = np.concatenate([np.full(len(s.triangles), k) for k, s in enumerate(surfaces)])
    for tie_break in (False, True):
        # exact signs first (ties go by insertion order); where their ties leave triangles unrecovered (exactly
        # co-circular quads split against the Delaunay mesh's diagonals: docs/LIMITS.md) once more with the
        # ties broken symbolically, where flips see no degenerate configuration
        tets, _ = _surfaces_by_insertion(allp, [surfaces[k] for k in order], ids, tie_break)
        inserted = np.zeros(n + 8, bool)
        inserted[tets.ravel()] = True
        still = check_conforming(tets, required)
        still = still[inserted[required[still]].all(axis=1)]  # a surface that failed stops the insertion of the next
        if len(still) == 0:
            break
    if len(still):
        k = int(still[0])
        s = surfaces[int(tri_owner[k])]
        local = k - int(np.nonzero(tri_owner == tri_owner[k])[0][0])
        others = sorted({surfaces[int(o)].what for o in tri_owner[still]})
        raise InputError(
            f"the air mesh cannot conform to {s.what}: its triangle {local} {(required[k] - s.start).tolist()} is not a face "
            f"of the air mesh after flips ({len(still)} triangles of {', '.join(others)}): the surfaces are "
            "too close for their element sizes there (docs/LIMITS.md): move them apart or refine the meshes"
        )
    owner = np.full(n + 8, -1, np.int64)
    free = np.zeros(n + 8, bool)
    for k, s in enumerate(surfaces):
        owner[s.start : s.start + s.count] = k
        free[s.start : s.start + s.count] = s.free
    tets = _flip_caps_away(allp, tets, required, surfaces, owner)
    tets = _flip_slivers(allp, tets, required, free, owner, n)
    total = len(tets)
    tets = tets[(tets < n).all(axis=1)]
    # an air tet with no vertex that moves (a collider's and a cloth's pinned ones only) constrains nothing, and a
    # moving collider inverts it (a ball swinging into a curtain pinned by its top row: docs/LIMITS.md)
    moving = free.copy()
    for s in surfaces:
        moving[np.asarray(s.pinned, dtype=np.int64)] = False
    tets = tets[moving[tets].any(axis=1)]
    tets = tets[~_caps(tets, surfaces, owner)]
    if len(tets) == 0:
        raise InputError("no air tetrahedron joins two surfaces or two parts of one with a vertex that moves (a cloth's, not pinned): the air mesh is empty")
    corners = p[tets]
    queries = np.concatenate([corners, 0.5 * (corners[:, _EDGES[:, 0]] + corners[:, _EDGES[:, 1]]), corners.mean(axis=1, keepdims=True)], axis=1)
    reach = _distances(p, surfaces, queries.reshape(-1, 3), 2.0 * margin).reshape(len(tets), -1).max(axis=1)
    tets = tets[reach <= margin]
    # a sliver that no flip replaced, flat or nearly (on the points, or on their float32 values, the
    # simulator's): it covers next to no volume, where keeping it would invert it at the first motion
    flat = np.union1d(nonpositive_tets(p.astype(np.float32), tets), np.nonzero(tet_qualities(p, tets) < FLAT_QUALITY)[0])
    tets = np.delete(tets, flat, axis=0)
    if len(tets) == 0:
        raise InputError(f"no air tetrahedron lies within the margin {margin:g} m of the cloth: a larger margin")
    cut = required[check_conforming(tets, required)]
    return ConformingAir(tets, cut, total, tie_break)
