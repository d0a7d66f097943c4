"""Edge flips of the 2D air mesh on the device (airmesh_warp/device_flips.py drives them).

A round is three launches over the candidate edges: ``claims`` zeroed, ``mark_flips`` (the remesher's rule:
kernels.remesh.flip_gain in float32, then the host's float64 re-check, ``flip_gain64``) claims the four
vertices of each flippable quad with its priority (gain, then edge id), and ``apply_flips`` flips the quads
that won all four. Flips of one round therefore share no vertex, and nothing a flip reads or writes (its two
triangles, their edges, its vertices' incidence rows, the colors of the triangles around its vertices)
belongs to another flip of the round: each flip can recolor its two triangles and rewrite their rows alone.

Layouts (remesh.py's edge structure, as 2D arrays so that a flip writes single entries): edge e joins
``edge_vertices[e] = (a, b)``; ``edge_triangles[e] = (t0, t1)``, t0 holding the half-edge a->b; ``tri_edges[t, i]``
is the edge of half-edge tri[i] -> tri[i+1]. Rows: incidence.py's (codes t * 4 + slot, ascending, free slots
-1 at the end). Colors: launch_ranges.py's slotted layout.
"""

import warp as wp

from .remesh import flip_gain, half_edge_slot

# priority keys: the gain in units of 2^-30 above the edge id's 31 bits (gains lie in (0, 2])
GAIN_UNITS = wp.constant(wp.float64(1073741824.0))
KEY_SHIFT = wp.constant(wp.int64(2147483648))
MAX_COLORS = 64  # a flip's forbidden colors are one 64-bit mask


@wp.struct
class FlipMesh:
    """What a round reads and its flips rewrite: edges, triangles, incidence rows, and the triangles' colors in
    their slotted launch layout (launch_ranges.py: slots, pos, ranges, limits), ``num_colors`` of them usable."""

    edge_vertices: wp.array2d(dtype=wp.int32)
    edge_triangles: wp.array2d(dtype=wp.int32)
    tri_edges: wp.array2d(dtype=wp.int32)
    tris: wp.array(dtype=wp.vec3i)
    row_start: wp.array(dtype=wp.int32)
    row_codes: wp.array(dtype=wp.int32)
    colors: wp.array(dtype=wp.int32)
    slots: wp.array(dtype=wp.int32)
    pos: wp.array(dtype=wp.int32)
    ranges: wp.array(dtype=wp.int32)
    limits: wp.array(dtype=wp.int32)
    num_colors: int
    groups: int  # slot blocks per color: 1, or a batch's replicas (block color * groups + replica)


@wp.struct
class FlipAir:
    """The air constraints' per-triangle values a flip rewrites, and the round's counters (counts[0]: a color
    block overflowed; counts[1 + r]: replica r's flips, replica_of[t] being triangle t's replica)."""

    rest: wp.array(dtype=wp.float32)
    fraction: wp.array(dtype=wp.float64)
    c_min: wp.array(dtype=wp.float32)
    replica_of: wp.array(dtype=wp.int32)
    counts: wp.array(dtype=wp.int32)


@wp.func
def cross64(a: wp.vec2d, b: wp.vec2d, c: wp.vec2d):
    """(b - a) x (c - a): twice the signed area of a, b, c in float64."""
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


@wp.func
def triangle_quality64(a: wp.vec2d, b: wp.vec2d, c: wp.vec2d):
    """geometry.triangle_quality in float64 (remesh._quality64)."""
    l2 = wp.length_sq(b - a) + wp.length_sq(c - b) + wp.length_sq(a - c)
    if l2 <= wp.float64(0.0):
        return wp.float64(0.0)
    return wp.float64(3.4641016151377544) * cross64(a, b, c) / l2


@wp.func
def xy64(p: wp.vec3):
    return wp.vec2d(wp.float64(p[0]), wp.float64(p[1]))


@wp.func
def flip_gain64(pa: wp.vec2d, pb: wp.vec2d, pc: wp.vec2d, pd: wp.vec2d, xa: wp.vec2d, xb: wp.vec2d, xc: wp.vec2d,
                xd: wp.vec2d, flip_hysteresis: float):
    """The host's float64 legality of flipping a-b into c-d (remesh.Remesher._check64; x: the lookahead
    positions): its gain when legal, else -1."""
    before = wp.min(triangle_quality64(pa, pb, pc), triangle_quality64(pb, pa, pd))
    after = wp.min(triangle_quality64(pc, pa, pd), triangle_quality64(pd, pb, pc))
    before_ahead = wp.min(triangle_quality64(xa, xb, xc), triangle_quality64(xb, xa, xd))
    after_ahead = wp.min(triangle_quality64(xc, xa, xd), triangle_quality64(xd, xb, xc))
    zero = wp.float64(0.0)
    convex = cross64(pa, pb, pc) > zero and cross64(pb, pa, pd) > zero and cross64(pc, pa, pd) > zero and cross64(pd, pb, pc) > zero
    inverting = before_ahead <= zero
    better = inverting or after > before * (wp.float64(1.0) + wp.float64(flip_hysteresis))
    if not (convex and after > zero and after_ahead > zero and better):
        return wp.float64(-1.0)
    if inverting:
        return after_ahead - before_ahead
    return after - before


@wp.func
def row_has_room(m: FlipMesh, i: int):
    end = m.row_start[i + 1]
    return end > m.row_start[i] and m.row_codes[end - 1] < 0


@wp.func
def joined(m: FlipMesh, c: int, d: int):
    """Whether some triangle of c's row holds d (then the edge c-d exists: only in a folded mesh)."""
    for j in range(m.row_start[c], m.row_start[c + 1]):
        code = m.row_codes[j]
        if code < 0:
            break
        t = m.tris[code // 4]
        if t[0] == d or t[1] == d or t[2] == d:
            return True
    return False


@wp.func
def quad(e: int, m: FlipMesh):
    """(a, b, c, d, s0, s1) of interior edge e (s0, s1: a's slot in t0, b's in t1); s0 = -1 when e is not flippable."""
    a = m.edge_vertices[e, 0]
    b = m.edge_vertices[e, 1]
    t0 = m.edge_triangles[e, 0]
    t1 = m.edge_triangles[e, 1]
    if t0 < 0 or t1 < 0:
        return a, b, -1, -1, -1, -1
    tri0 = m.tris[t0]
    tri1 = m.tris[t1]
    s0 = half_edge_slot(tri0, a, b)
    s1 = half_edge_slot(tri1, b, a)
    if s0 < 0 or s1 < 0:
        return a, b, -1, -1, -1, -1
    return a, b, tri0[(s0 + 2) % 3], tri1[(s1 + 2) % 3], s0, s1


@wp.func
def legal_gain(e: int, m: FlipMesh, x: wp.array(dtype=wp.vec3), ahead: wp.array(dtype=wp.vec3), flip_quality: float,
               flip_hysteresis: float):
    """(gain, c, d) of flipping interior edge e into c-d by the host remesher's rule (the float32 mark, the float64
    re-check, no edge c-d yet); gain <= 0 where it is not flipped. Whether the rows have room is not asked."""
    a, b, c, d, s0, s1 = quad(e, m)
    none = wp.float64(-1.0)
    if s0 < 0 or c == d:
        return none, c, d
    if flip_gain(x[a], x[b], x[c], x[d], ahead[a], ahead[b], ahead[c], ahead[d], flip_quality, flip_hysteresis) <= 0.0:
        return none, c, d
    gain = flip_gain64(xy64(x[a]), xy64(x[b]), xy64(x[c]), xy64(x[d]), xy64(ahead[a]), xy64(ahead[b]), xy64(ahead[c]),
                       xy64(ahead[d]), flip_hysteresis)
    if gain <= wp.float64(0.0) or joined(m, c, d):
        return none, c, d
    return gain, c, d


@wp.kernel
def mark_flips(candidates: wp.array(dtype=wp.int32), m: FlipMesh, x: wp.array(dtype=wp.vec3), ahead: wp.array(dtype=wp.vec3),
               flip_quality: float, flip_hysteresis: float, keys: wp.array(dtype=wp.int64), claims: wp.array(dtype=wp.int64)):
    """keys[i] = the priority of flipping candidates[i] (0: not flipped this round), claimed at its 4 vertices."""
    mark_flip(wp.tid(), candidates, m, x, ahead, flip_quality, flip_hysteresis, keys, claims)


@wp.func
def mark_flip(i: int, candidates: wp.array(dtype=wp.int32), m: FlipMesh, x: wp.array(dtype=wp.vec3), ahead: wp.array(dtype=wp.vec3),
              flip_quality: float, flip_hysteresis: float, keys: wp.array(dtype=wp.int64), claims: wp.array(dtype=wp.int64)):
    """Candidate i of mark_flips."""
    e = candidates[i]
    keys[i] = wp.int64(0)
    gain, c, d = legal_gain(e, m, x, ahead, flip_quality, flip_hysteresis)
    if gain <= wp.float64(0.0):
        return
    # c and d each gain a triangle: their rows need room (rebuilt with room once a frame)
    if not row_has_room(m, c) or not row_has_room(m, d):
        return
    a = m.edge_vertices[e, 0]
    b = m.edge_vertices[e, 1]
    units = wp.min(gain * GAIN_UNITS, wp.float64(2147483647.0))
    key = wp.int64(units) * KEY_SHIFT + (KEY_SHIFT - wp.int64(e))
    keys[i] = key
    wp.atomic_max(claims, a, key)
    wp.atomic_max(claims, b, key)
    wp.atomic_max(claims, c, key)
    wp.atomic_max(claims, d, key)


@wp.func
def forbidden_colors(vertices: wp.vec3i, t0: int, t1: int, m: FlipMesh):
    """The colors of the three vertices' triangles other than t0 and t1, as a bit mask."""
    mask = wp.uint64(0)
    for k in range(3):
        v = vertices[k]
        for j in range(m.row_start[v], m.row_start[v + 1]):
            code = m.row_codes[j]
            if code < 0:
                break
            t = code // 4
            if t != t0 and t != t1:
                mask = mask | (wp.uint64(1) << wp.uint64(m.colors[t]))
    return mask


@wp.func
def first_free(mask: wp.uint64, num_colors: int):
    for c in range(num_colors):
        if (mask & (wp.uint64(1) << wp.uint64(c))) == wp.uint64(0):
            return c
    return -1


@wp.func
def row_insert(codes: wp.array(dtype=wp.int32), lo: int, w: int, new: int):
    """Inserts code ``new`` into the ascending row codes[lo:w] (one free slot at w); returns the row's new end."""
    j = w
    while j > lo and codes[j - 1] > new:
        codes[j] = codes[j - 1]
        j -= 1
    codes[j] = new
    return w + 1


@wp.func
def rewrite_row(codes: wp.array(dtype=wp.int32), lo: int, hi: int, t0: int, t1: int, new0: int, new1: int):
    """Row codes[lo:hi] without t0's and t1's entries, with new0 and (when >= 0) new1 inserted, ascending."""
    w = lo
    for j in range(lo, hi):
        code = codes[j]
        if code < 0:
            break
        t = code // 4
        if t != t0 and t != t1:
            codes[w] = code
            w += 1
    for j in range(w, hi):
        codes[j] = -1
    w = row_insert(codes, lo, w, new0)
    if new1 >= 0:
        w = row_insert(codes, lo, w, new1)


@wp.func
def place(t: int, color: int, m: FlipMesh, air: FlipAir):
    """Moves triangle t to the end of its new color's block (its replica's, with groups; its old slot left empty)."""
    m.slots[m.pos[t]] = -1
    block = color
    if m.groups > 1:
        block = color * m.groups + air.replica_of[t]
    s = wp.atomic_add(m.ranges, 2 * block + 1, 1)
    if s >= m.limits[block]:
        air.counts[0] = 1  # the block is full: the frame is run again after a new layout (device_flips.py)
        return
    m.slots[s] = t
    m.pos[t] = s
    m.colors[t] = color


@wp.func
def minimum_area(t: wp.vec3i, x: wp.array(dtype=wp.vec3), rest: float, fraction: wp.float64):
    """model.apply_air_flips' rest value of a new triangle: never a minimum above half its area now."""
    r = wp.float64(rest)
    if fraction > wp.float64(0.0):
        now = cross64(xy64(x[t[0]]), xy64(x[t[1]]), xy64(x[t[2]]))
        r = wp.min(r, wp.float64(0.5) * now / fraction)
    return wp.float32(r)


@wp.kernel
def apply_flips(candidates: wp.array(dtype=wp.int32), keys: wp.array(dtype=wp.int64), claims: wp.array(dtype=wp.int64),
                x: wp.array(dtype=wp.vec3), m: FlipMesh, air: FlipAir):
    """Flips the candidates that won their four vertices: t0 = (a, b, c), t1 = (b, a, d) become (c, a, d) and
    (d, b, c), as remesh.Remesher._apply; then their colors, rows, rest values and minimum areas."""
    apply_flip(wp.tid(), candidates, keys, claims, x, m, air)


@wp.func
def apply_flip(i: int, candidates: wp.array(dtype=wp.int32), keys: wp.array(dtype=wp.int64), claims: wp.array(dtype=wp.int64),
               x: wp.array(dtype=wp.vec3), m: FlipMesh, air: FlipAir):
    """Candidate i of apply_flips."""
    key = keys[i]
    if key == wp.int64(0):
        return
    e = candidates[i]
    a, b, c, d, s0, s1 = quad(e, m)
    if claims[a] != key or claims[b] != key or claims[c] != key or claims[d] != key:
        return
    t0 = m.edge_triangles[e, 0]
    t1 = m.edge_triangles[e, 1]
    # the smallest colors no triangle around the new ones has (they share c and d, so differ too)
    color0 = first_free(forbidden_colors(wp.vec3i(c, a, d), t0, t1, m), m.num_colors)
    m1 = forbidden_colors(wp.vec3i(d, b, c), t0, t1, m)
    if color0 >= 0:
        m1 = m1 | (wp.uint64(1) << wp.uint64(color0))
    color1 = first_free(m1, m.num_colors)
    if color0 < 0 or color1 < 0:
        return  # every color taken around them: left for the frame's end, where the host may add colors
    e_bc = m.tri_edges[t0, (s0 + 1) % 3]
    e_ca = m.tri_edges[t0, (s0 + 2) % 3]
    e_ad = m.tri_edges[t1, (s1 + 1) % 3]
    e_db = m.tri_edges[t1, (s1 + 2) % 3]
    m.tris[t0] = wp.vec3i(c, a, d)
    m.tris[t1] = wp.vec3i(d, b, c)
    m.tri_edges[t0, 0] = e_ca
    m.tri_edges[t0, 1] = e_ad
    m.tri_edges[t0, 2] = e
    m.tri_edges[t1, 0] = e_db
    m.tri_edges[t1, 1] = e_bc
    m.tri_edges[t1, 2] = e
    # edge a-d moves from t1 to t0, edge b-c from t0 to t1
    if m.edge_triangles[e_ad, 1] == t1:
        m.edge_triangles[e_ad, 1] = t0
    else:
        m.edge_triangles[e_ad, 0] = t0
    if m.edge_triangles[e_bc, 1] == t0:
        m.edge_triangles[e_bc, 1] = t1
    else:
        m.edge_triangles[e_bc, 0] = t1
    m.edge_vertices[e, 0] = d
    m.edge_vertices[e, 1] = c
    rewrite_row(m.row_codes, m.row_start[a], m.row_start[a + 1], t0, t1, t0 * 4 + 1, -1)
    rewrite_row(m.row_codes, m.row_start[b], m.row_start[b + 1], t0, t1, t1 * 4 + 1, -1)
    rewrite_row(m.row_codes, m.row_start[c], m.row_start[c + 1], t0, t1, t0 * 4, t1 * 4 + 2)
    rewrite_row(m.row_codes, m.row_start[d], m.row_start[d + 1], t0, t1, t0 * 4 + 2, t1 * 4)
    place(t0, color0, m, air)
    place(t1, color1, m, air)
    r = 0.5 * (air.rest[t0] + air.rest[t1])
    f = wp.float64(0.5) * (air.fraction[t0] + air.fraction[t1])
    air.fraction[t0] = f
    air.fraction[t1] = f
    r0 = minimum_area(m.tris[t0], x, r, f)
    r1 = minimum_area(m.tris[t1], x, r, f)
    air.rest[t0] = r0
    air.rest[t1] = r1
    air.c_min[t0] = wp.float32(f * wp.float64(r0))
    air.c_min[t1] = wp.float32(f * wp.float64(r1))
    wp.atomic_add(air.counts, 1 + air.replica_of[t0], 1)
