"""Warp kernels of the 3D air-mesh remesher: 2-3 flips and edge removals of air tetrahedra.

Tets are positively oriented: ``air_tet_c(t[0], t[1], t[2], t[3]) > 0``. The quality is the paper's
``tet_quality`` (eq. 4, scale invariant, 1 for the regular tet, < 0 inverted), the measure the metrics report.

2-3 flip of the face shared by tets t0 and t1: with (a, b, c) the face oriented so that the apex d of t0 lies
on its positive side (``oriented_face``) and e the apex of t1, the three new tets are (a, b, e, d),
(b, c, e, d), (c, a, e, d); all three are positive exactly when the segment d-e crosses the face's interior.
Edge removal (``mark_edge_removals``; the 3-2 flip is its ring of 3): the tets around an edge replaced by
those over a fan triangulation of its ring. ``airmesh_warp.remesh3d`` builds the same tets on the host,
re-checks them exactly and applies them.
"""

import warp as wp

from .geometry import air_tet_c, tet_quality
from .remesh import flip_decision


@wp.func
def slot_of(t: wp.vec4i, v: int):
    """Index i with t[i] == v, or -1."""
    for i in range(4):
        if t[i] == v:
            return i
    return -1


@wp.func
def apex_slot(t: wp.vec4i, other: wp.vec4i):
    """The slot of ``t`` whose vertex is not in ``other`` (-1 if none or more than one). Every slot compared with
    every vertex (a constant loop, unrolled): no early exits to mispredict."""
    count = int(0)
    found = int(-1)
    for i in range(4):
        v = t[i]
        if v != other[0] and v != other[1] and v != other[2] and v != other[3]:
            count += 1
            found = i
    if count != 1:
        return -1
    return found


@wp.func
def oriented_face(t: wp.vec4i, i: int):
    """The face of t opposite slot i, ordered so that (face, t[i]) is an even permutation of t: the apex
    t[i] lies on the face's positive side when t is positive."""
    if i == 3:
        return wp.vec3i(t[0], t[1], t[2])
    if i == 2:
        return wp.vec3i(t[0], t[3], t[1])
    if i == 1:
        return wp.vec3i(t[0], t[2], t[3])
    return wp.vec3i(t[1], t[3], t[2])


@wp.func
def is_even(t: wp.vec4i, p0: int, p1: int, p2: int, p3: int):
    """Whether (p0, p1, p2, p3), a reordering of t's vertices, is an even permutation of t."""
    slots = wp.vec4i(slot_of(t, p0), slot_of(t, p1), slot_of(t, p2), slot_of(t, p3))
    inversions = int(0)
    for a in range(4):
        for b in range(a + 1, 4):
            if slots[a] > slots[b]:
                inversions += 1
    return inversions % 2 == 0


@wp.func
def quality_of(x: wp.array(dtype=wp.vec3), a: int, b: int, c: int, d: int):
    return tet_quality(x[a], x[b], x[c], x[d])


@wp.func
def new_quality(x: wp.array(dtype=wp.vec3), a: int, b: int, c: int, d: int):
    """quality_of a tet a flip would make, or its volume (<= 0) where it is not positive, which flip_decision takes
    alike (no flip): the edge lengths and the root are then spared."""
    p1 = x[a]
    p2 = x[b]
    p3 = x[c]
    p4 = x[d]
    volume = air_tet_c(p1, p2, p3, p4)
    if volume <= 0.0:
        return volume
    return tet_quality(p1, p2, p3, p4)


@wp.kernel
def tet_qualities(x: wp.array(dtype=wp.vec3), tets: wp.array(dtype=wp.vec4i), quality: wp.array(dtype=float)):
    """quality[t] = tet_quality of tet t (once per round: every candidate reads its old tets' here)."""
    t = wp.tid()
    v = tets[t]
    quality[t] = quality_of(x, v[0], v[1], v[2], v[3])


@wp.kernel
def put_changed_tets(x: wp.array(dtype=wp.vec3), ahead: wp.array(dtype=wp.vec3), looking: int, ids: wp.array(dtype=wp.int32),
                     rows: wp.array(dtype=wp.vec4i), tets: wp.array(dtype=wp.vec4i), quality: wp.array(dtype=float),
                     quality_ahead: wp.array(dtype=float)):
    """The tets a round rewrote put in place on the device (tets[ids[i]] = rows[i]) with their tet_qualities now
    and (``looking``) ahead: the others' stay as the round before."""
    i = wp.tid()
    t = ids[i]
    v = rows[i]
    tets[t] = v
    quality[t] = quality_of(x, v[0], v[1], v[2], v[3])
    if looking != 0:
        quality_ahead[t] = quality_of(ahead, v[0], v[1], v[2], v[3])


@wp.func
def worth_trying(before: float, before_ahead: float, flip_quality: float):
    """Whether flip_decision can give a gain for old tets of minimum quality ``before`` (``before_ahead``
    ahead): all positive now, and below flip_quality or about to invert."""
    return before > 0.0 and (before < flip_quality or before_ahead <= 0.0)


@wp.struct
class FlipRound:
    """What every flip candidate of a round reads besides the positions now and at the lookahead (``looking``
    = 1; 0: no lookahead, ``ahead`` is ``x``): the tets, their tet_qualities now and ahead, the flip rule's
    settings (flip_decision)."""

    looking: int
    quality: wp.array(dtype=float)
    quality_ahead: wp.array(dtype=float)
    tets: wp.array(dtype=wp.vec4i)
    flip_quality: float
    flip_hysteresis: float
    ear_margin: float


@wp.func
def face_flip_gain(x: wp.array(dtype=wp.vec3), ahead: wp.array(dtype=wp.vec3), r: FlipRound, f: wp.vec3i, e: int, d: int,
                   before: float, before_ahead: float):
    """flip_decision of the 2-3 flip of face f (apexes d, e): the minimum quality of its three tets (now and
    ahead) against the old minimum. Stops at the first tet after which the gain is 0: flip_decision never rises
    as the minimum falls, so the result is that of all three."""
    after = float(1.0e30)
    after_ahead = float(1.0e30)
    for j in range(3):
        a = f[j]
        b = f[(j + 1) % 3]
        after = wp.min(after, new_quality(x, a, b, e, d))
        if r.looking != 0:
            after_ahead = wp.min(after_ahead, new_quality(ahead, a, b, e, d))
        else:
            after_ahead = after
        if flip_decision(before, after, before_ahead, after_ahead, r.flip_quality, r.flip_hysteresis) <= 0.0:
            return 0.0
    return flip_decision(before, after, before_ahead, after_ahead, r.flip_quality, r.flip_hysteresis)


@wp.kernel
def mark_face_flips(x: wp.array(dtype=wp.vec3), ahead: wp.array(dtype=wp.vec3), r: FlipRound, face_tets: wp.array(dtype=wp.vec2i),
                    gains: wp.array(dtype=float)):
    """gains[i] > 0 where the 2-3 flip of the face shared by face_tets[i] is worth it (flip_decision)."""
    i = wp.tid()
    gains[i] = 0.0
    pair = face_tets[i]
    before = wp.min(r.quality[pair[0]], r.quality[pair[1]])
    before_ahead = wp.min(r.quality_ahead[pair[0]], r.quality_ahead[pair[1]])
    if not worth_trying(before, before_ahead, r.flip_quality):
        return
    t0 = r.tets[pair[0]]
    t1 = r.tets[pair[1]]
    i0 = apex_slot(t0, t1)
    i1 = apex_slot(t1, t0)
    if i0 < 0 or i1 < 0:
        return
    gains[i] = face_flip_gain(x, ahead, r, oriented_face(t0, i0), t1[i1], t0[i0], before, before_ahead)


@wp.func
def other_two(t: wp.vec4i, u: int, w: int):
    """The two vertices of t other than u and w, in t's order."""
    r = wp.vec2i(-1, -1)
    k = int(0)
    for i in range(4):
        if t[i] != u and t[i] != w:
            if k == 0:
                r = wp.vec2i(t[i], r[1])
            else:
                r = wp.vec2i(r[0], t[i])
            k += 1
    return r


@wp.kernel
def eval_tet_quality(p: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
    """Test helper: tet_quality of the tets p[4k:4k+4]."""
    k = wp.tid()
    out[k] = tet_quality(p[4 * k], p[4 * k + 1], p[4 * k + 2], p[4 * k + 3])



# the most tets around an edge that an edge removal takes (a ring of this many vertices)
MAX_RING = 6
RING_CAPACITY = wp.constant(MAX_RING)
vec6i = wp.types.vector(length=MAX_RING, dtype=wp.int32)


# How far below the cut-off a fan's first tet must be for the fan from two vertices on to be ruled out by the
# same tet, its last (a rotation of its vertices: in float32 their qualities differ by less than 3e-5);
# FlipRound.ear_margin (a test sets it past any quality to turn the rule off)
EAR_MARGIN = 1.0e-3


@wp.func
def fan_gain(x: wp.array(dtype=wp.vec3), ahead: wp.array(dtype=wp.vec3), r: FlipRound, ring: vec6i, n: int, c: int, top: int,
             bottom: int, before: float, before_ahead: float, best: float):
    """flip_decision of an edge removal onto the fan from ring vertex c: the minimum quality (now and ahead) of
    the tets (a, b, m, top), (b, a, m, bottom) over the fan triangles (r_c, r_c+j, r_c+j+1), j = 1..n-2,
    against the old minimum. Stops (0) as soon as the gain cannot exceed ``best``: flip_decision never rises
    as the minimum falls, so a fan cut short could not have won. Also whether its first triangle (an ear of the
    ring) ruled it out by more than EAR_MARGIN (no lookahead): then so do the same tets, as the last triangle
    of the fan from c + 2."""
    after = float(1.0e30)
    after_ahead = float(1.0e30)
    a = ring[c]
    for j in range(1, RING_CAPACITY - 1):
        if j < n - 1:
            b = ring[(c + j) % n]
            m = ring[(c + j + 1) % n]
            q = new_quality(x, a, b, m, top)
            # the first tet alone may already rule the fan out: the minima only fall from here (now and ahead)
            upper = wp.min(after, q)
            upper_ahead = upper
            if r.looking != 0:
                upper_ahead = after_ahead
            if flip_decision(before, upper, before_ahead, upper_ahead, r.flip_quality, r.flip_hysteresis) <= best:
                cut = wp.max(before * (1.0 + r.flip_hysteresis), before + best) - r.ear_margin
                return 0.0, j == 1 and r.looking == 0 and q < cut
            after = wp.min(after, wp.min(q, new_quality(x, b, a, m, bottom)))
            if r.looking != 0:
                after_ahead = wp.min(after_ahead, wp.min(new_quality(ahead, a, b, m, top), new_quality(ahead, b, a, m, bottom)))
            else:
                after_ahead = after
            if flip_decision(before, after, before_ahead, after_ahead, r.flip_quality, r.flip_hysteresis) <= best:
                cut = wp.max(before * (1.0 + r.flip_hysteresis), before + best) - r.ear_margin
                return 0.0, j == 1 and r.looking == 0 and after < cut
    return flip_decision(before, after, before_ahead, after_ahead, r.flip_quality, r.flip_hysteresis), False


# A boundary edge removal changes the air region's boundary by the tet (u, w, r0, rn) between its old and
# new boundary faces: only where that tet is this flat against the tets removed (|C| at most this fraction
# of theirs), so that the air region keeps its shape (a side wall of the layers stays where it is).
BOUNDARY_FLATNESS = wp.constant(0.01)


# The walk's loops run to RING_CAPACITY with a guard rather than to the ring's size: Warp unrolls loops of a
# constant count, their vector indices then constant (BENCHMARKS.md, session 9).


@wp.func
def extend_chain(pa: vec6i, pb: vec6i, n: int, start: vec6i, used: int, first: int, last: int):
    """The chain start[0..first-1] extended to ring[last] (last < RING_CAPACITY) through the pairs (pa[j],
    pb[j]), j < n, not in ``used`` (bit j: pair j taken), each step through the one pair left that holds the
    previous vertex; and the pairs used then. r0 = -1 where a step finds none or more than one (a vertex in
    three pairs)."""
    ring = start
    for step in range(1, RING_CAPACITY):
        if step >= first and step <= last:
            prev = ring[step - 1]
            found = int(-1)
            for j in range(RING_CAPACITY):
                if j < n and (used & (1 << j)) == 0 and (pa[j] == prev or pb[j] == prev):
                    if found >= 0:
                        ring[0] = -1
                        return ring, used
                    found = j
            if found < 0:
                ring[0] = -1
                return ring, used
            used = used | (1 << found)
            if pa[found] == prev:
                ring[step] = pb[found]
            else:
                ring[step] = pa[found]
    return ring, used


@wp.func
def distinct(ring: vec6i, m: int):
    """Whether ring[0..m-1] are m distinct vertices."""
    for j in range(RING_CAPACITY):
        for k in range(RING_CAPACITY):
            if j < k and k < m and ring[j] == ring[k]:
                return False
    return True


@wp.func
def closed_ring(pa: vec6i, pb: vec6i, n: int):
    """The ring r0..r(n-1) of the pairs (pa[j], pb[j]), j < n (r0, r1 the first pair, then around), or a
    ring with r0 = -1 where the pairs are no closed ring of n distinct vertices."""
    bad = vec6i()
    bad[0] = -1
    if n < 3:
        return bad
    start = vec6i()
    start[0] = pa[0]
    start[1] = pb[0]
    ring, used = extend_chain(pa, pb, n, start, 1, 2, n - 1)
    if ring[0] < 0:
        return bad
    last = int(-1)
    for j in range(1, RING_CAPACITY):
        if j < n and (used & (1 << j)) == 0:
            last = j
    if last < 0:
        return bad
    if not ((pa[last] == ring[n - 1] and pb[last] == ring[0]) or (pb[last] == ring[n - 1] and pa[last] == ring[0])):
        return bad
    if not distinct(ring, n):
        return bad
    return ring


@wp.func
def open_ring(pa: vec6i, pb: vec6i, n: int):
    """The open chain r0..rn of the pairs (r0: the first vertex, in pair order, that is in one pair only),
    or r0 = -1 where the pairs are no chain of n + 1 distinct vertices."""
    bad = vec6i()
    bad[0] = -1
    if n < 2 or n + 1 > RING_CAPACITY:
        return bad
    r0 = int(-1)
    for j in range(RING_CAPACITY):
        for side in range(2):
            v = pa[j]
            if side == 1:
                v = pb[j]
            seen = int(0)
            for k in range(RING_CAPACITY):
                if k < n and (pa[k] == v or pb[k] == v):
                    seen += 1
            if j < n and seen == 1 and r0 < 0:
                r0 = v
    if r0 < 0:
        return bad
    start = vec6i()
    start[0] = r0
    ring, used = extend_chain(pa, pb, n, start, 0, 1, n)
    if ring[0] < 0 or not distinct(ring, n + 1):
        return bad
    return ring


# What a candidate's walk (mark_edge_removals: its ring, top and kind) found, kept with the candidate between
# markings: the walk reads the candidate's tets only, which stay as they are while the candidate lives (a round
# replaces every candidate whose edge a rewritten tet had or has), so a candidate is walked once, not at every
# marking. RING_UNWALKED: not walked yet (a new candidate).
RING_UNWALKED = wp.constant(0)
RING_CLOSED = wp.constant(1)
RING_OPEN = wp.constant(2)
RING_NONE = wp.constant(3)  # the tets form no ring: never a removal


@wp.func
def walk_ring(r: FlipRound, u: int, w: int, edge_tets: wp.array2d(dtype=wp.int32), i: int, n: int):
    """The ring (or open chain) around edge (u, w) of the n tets edge_tets[i, :n], its top, and its kind
    (RING_CLOSED, RING_OPEN or RING_NONE), as mark_edge_removals describes them."""
    pa = vec6i()
    pb = vec6i()
    for j in range(RING_CAPACITY):
        if j < n:
            others = other_two(r.tets[edge_tets[i, j]], u, w)
            pa[j] = others[0]
            pb[j] = others[1]
    kind = int(RING_CLOSED)
    ring = closed_ring(pa, pb, n)
    if ring[0] < 0:
        kind = int(RING_OPEN)
        ring = open_ring(pa, pb, n)
        if ring[0] < 0:
            return ring, int(0), RING_NONE
    # the tet holding the ring's first side (r0, r1) orients the ring
    first = int(0)
    for j in range(RING_CAPACITY):
        if j < n and ((pa[j] == ring[0] and pb[j] == ring[1]) or (pb[j] == ring[0] and pa[j] == ring[1])):
            first = j
    top = u
    if not is_even(r.tets[edge_tets[i, first]], ring[0], ring[1], w, u):
        top = w
    return ring, top, kind


@wp.kernel
def mark_edge_removals(x: wp.array(dtype=wp.vec3), ahead: wp.array(dtype=wp.vec3), r: FlipRound, edges: wp.array(dtype=wp.vec2i),
                       edge_tets: wp.array2d(dtype=wp.int32), degree: wp.array(dtype=wp.int32), gains: wp.array(dtype=float),
                       choice: wp.array(dtype=wp.int32), walked: wp.array(dtype=wp.int32), rings: wp.array(dtype=vec6i),
                       tops: wp.array(dtype=wp.int32)):
    """Edge removal of edge (u, w) in n = degree[i] tets (edge_tets[i, :n]), gains[i] > 0 where worth it.

    Inside the air (a closed ring r0..r(n-1) of the tets' other vertices, 3 <= n <= MAX_RING): the n tets
    are replaced by the 2(n-2) tets over a fan triangulation of the ring, from the ring vertex choice[i]
    (the best of the n fans; n = 3 is the 3-2 flip, n = 4 the 4-4 flip). On the air's boundary (an open
    chain r0..rn, walked[i] = RING_OPEN, 2 <= n < MAX_RING): the 2(n-1) tets over a fan of the polygon r0..rn,
    closed by the chord rn-r0 (n = 2: the boundary 2-2 flip), only where the boundary stays where it is
    (BOUNDARY_FLATNESS). The tets over a ring triangle (a, b, m) are (a, b, m, top), (b, a, m, bottom), top
    being the end of the edge on the triangles' positive side.

    Why more than 3-2: between sheets of one grid, the prisms' quad sides stay planar under an in-plane
    slide, so a 2-3 flip of two tets sharing a quad diagonal makes a flat tet; what such a slide needs is
    the diagonal's removal, and those diagonals lie in 4 to 6 tets (measured on sheared layers). The side
    walls of sliding layers invert in their own plane unless their triangles flip: the open rings.

    walked[i], rings[i], tops[i]: the candidate's walk (RING_UNWALKED: none yet; the kernel walks a candidate
    worth trying that has none and keeps what it found there), from which the host builds the new tets
    (remesh3d_round.build)."""
    i = wp.tid()
    gains[i] = 0.0
    choice[i] = 0
    n = degree[i]
    u = edges[i][0]
    w = edges[i][1]
    before = float(1.0e30)
    before_ahead = float(1.0e30)
    for j in range(RING_CAPACITY):
        if j < n:
            before = wp.min(before, r.quality[edge_tets[i, j]])
            before_ahead = wp.min(before_ahead, r.quality_ahead[edge_tets[i, j]])
    if not worth_trying(before, before_ahead, r.flip_quality):
        return
    kind = walked[i]
    if kind == RING_UNWALKED:
        ring, top, kind = walk_ring(r, u, w, edge_tets, i, n)
        walked[i] = kind
        if kind != RING_NONE:
            rings[i] = ring
            tops[i] = top
    if kind == RING_NONE:
        return
    ring = rings[i]
    top = tops[i]
    bottom = u + w - top
    m = n
    if kind == RING_OPEN:
        m = n + 1
        volume = float(0.0)
        for j in range(n):
            t = r.tets[edge_tets[i, j]]
            volume += wp.abs(wp.dot(wp.cross(x[t[1]] - x[t[0]], x[t[2]] - x[t[0]]), x[t[3]] - x[t[0]]))
        bulge = wp.dot(wp.cross(x[w] - x[u], x[ring[0]] - x[u]), x[ring[n]] - x[u])
        if wp.abs(bulge) > BOUNDARY_FLATNESS * volume:
            return
    best = float(0.0)
    fans = m
    if m == 3:
        fans = 1  # one triangle: every fan is the same
    ruled_out = int(0)  # bit c: the fan from c is ruled out already (an ear of the fan from c - 2)
    for c in range(fans):
        if (ruled_out & (1 << c)) == 0:
            g, ear = fan_gain(x, ahead, r, ring, m, c, top, bottom, before, before_ahead, best)
            if ear:
                ruled_out = ruled_out | (1 << (c + 2))
            if g > best:
                best = g
                choice[i] = c
    gains[i] = best
