"""Warp kernels of the 2D air-mesh remesher: triangle quality and edge-flip candidates.

Edge layout (kept by ``airmesh_warp.remesh.Remesher``): edge ``e`` has vertices ``(a, b) =
edge_vertices[e]`` and triangles ``(t0, t1) = edge_triangles[e]`` where ``t0`` holds the half-edge
a->b, so t0 = (a, b, c) up to rotation, and ``t1`` holds b->a, t1 = (b, a, d); ``t1 = -1`` on the
boundary. Flipping a-b into c-d rewrites t0 = (c, a, d) and t1 = (d, b, c), both CCW when the quad
a, d, b, c is strictly convex.
"""

import warp as wp

from .geometry import triangle_quality


@wp.func
def half_edge_slot(tri: wp.vec3i, a: int, b: int):
    """Local index i with tri[i] == a and tri[(i+1)%3] == b, or -1."""
    if tri[0] == a and tri[1] == b:
        return 0
    if tri[1] == a and tri[2] == b:
        return 1
    if tri[2] == a and tri[0] == b:
        return 2
    return -1


@wp.kernel
def compute_triangle_quality(
    positions: wp.array(dtype=wp.vec3),
    triangles: wp.array(dtype=wp.vec3i),
    quality: wp.array(dtype=float),
):
    t = wp.tid()
    tri = triangles[t]
    quality[t] = triangle_quality(positions[tri[0]], positions[tri[1]], positions[tri[2]])


@wp.kernel
def predict_ahead(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), tau: float, ahead: wp.array(dtype=wp.vec3)):
    """Where each particle will be in tau seconds at its current velocity (the remesher's lookahead)."""
    i = wp.tid()
    ahead[i] = x[i] + v[i] * tau


@wp.func
def flip_decision(before: float, after: float, before_ahead: float, after_ahead: float, flip_quality: float, flip_hysteresis: float):
    """The gain of a flip (> 0: flip) from the minimum quality of the old and the new elements, now and ahead, in
    2D and 3D: the new elements must be positive now and ahead; old ones about to invert flip whatever the gain
    now; otherwise the old minimum must be below flip_quality and the new one above it by more than the
    fraction flip_hysteresis."""
    if after <= 0.0 or after_ahead <= 0.0:
        return 0.0
    if before_ahead <= 0.0:
        return after_ahead - before_ahead
    if before >= flip_quality:
        return 0.0
    if after > before * (1.0 + flip_hysteresis):
        return after - before
    return 0.0


@wp.func
def flip_gain(pa: wp.vec3, pb: wp.vec3, pc: wp.vec3, pd: wp.vec3, xa: wp.vec3, xb: wp.vec3, xc: wp.vec3, xd: wp.vec3,
              flip_quality: float, flip_hysteresis: float):
    """The gain of flipping a-b into c-d (t0 = (a, b, c), t1 = (b, a, d)), or 0 when it is not flipped: the min
    quality of the pair must be below flip_quality, the quad strictly convex (all four triangles (a,b,c),
    (b,a,d), (c,a,d), (d,b,c) of positive area) and the min quality after the flip must exceed the min before
    by more than the fraction flip_hysteresis of it; the gain is after - before. With lookahead positions x
    (= the positions for none): the new pair must also be positive ahead, and a pair that would invert by then
    (min quality <= 0 ahead) is flipped whenever the new pair will not, even into slivers (the gain is then
    taken ahead): that is what lets a contact slide past a vertex."""
    before = wp.min(triangle_quality(pa, pb, pc), triangle_quality(pb, pa, pd))
    if before <= 0.0:
        return 0.0
    after = wp.min(triangle_quality(pc, pa, pd), triangle_quality(pd, pb, pc))
    before_ahead = wp.min(triangle_quality(xa, xb, xc), triangle_quality(xb, xa, xd))
    after_ahead = wp.min(triangle_quality(xc, xa, xd), triangle_quality(xd, xb, xc))
    return flip_decision(before, after, before_ahead, after_ahead, flip_quality, flip_hysteresis)


@wp.kernel
def mark_flip_candidates(
    positions: wp.array(dtype=wp.vec3),
    ahead: wp.array(dtype=wp.vec3),
    triangles: wp.array(dtype=wp.vec3i),
    edge_vertices: wp.array(dtype=wp.vec2i),
    edge_triangles: wp.array(dtype=wp.vec2i),
    edge_ids: wp.array(dtype=wp.int32),
    flip_quality: float,
    flip_hysteresis: float,
    flags: wp.array(dtype=wp.int32),
    gains: wp.array(dtype=float),
):
    """For edge ``edge_ids[i]``: flags[i] = 1 when flipping it gains (flip_gain), gains[i] the gain (0 when not
    flagged)."""
    i = wp.tid()
    e = edge_ids[i]
    flags[i] = 0
    gains[i] = 0.0
    ev = edge_vertices[e]
    et = edge_triangles[e]
    if et[0] < 0 or et[1] < 0:
        return
    a = ev[0]
    b = ev[1]
    tri0 = triangles[et[0]]
    tri1 = triangles[et[1]]
    s0 = half_edge_slot(tri0, a, b)
    s1 = half_edge_slot(tri1, b, a)
    if s0 < 0 or s1 < 0:
        return
    c = tri0[(s0 + 2) % 3]
    d = tri1[(s1 + 2) % 3]
    if c == d:
        return
    gain = flip_gain(positions[a], positions[b], positions[c], positions[d], ahead[a], ahead[b], ahead[c], ahead[d],
                     flip_quality, flip_hysteresis)
    if gain > 0.0:
        flags[i] = 1
        gains[i] = gain
