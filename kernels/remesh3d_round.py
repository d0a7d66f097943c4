"""Warp kernels of a 3D remesher round's host part (``airmesh_warp.remesh3d_round``): the greedy selection of
flips and their new tets' rest values, one thread for the selection, one a flip for the shares.

The shares are float64 and compiled without floating-point contraction (no FMA), in numpy's order of operations
(``remesh3d_flips.six_volumes``: numpy's einsum sums a 3-vector's products as (x0 + x2) + x1 here; row sums in
order up to 7 terms, numpy's pairwise block for 8), so that they are the numpy path's values bit for bit.
"""

import warp as wp

from airmesh_warp.geometry import predicates
from .remesh3d_adjacency import edge_key, face_key  # the packed keys of the mesh they are looked up in

wp.set_module_options({"fuse_fp": False})

OLD_WIDTH = wp.constant(6)
NEW_WIDTH = wp.constant(8)


@wp.kernel
def select_greedy(m: int, order: wp.array(dtype=wp.int64), alive: wp.array(dtype=wp.uint8), old: wp.array2d(dtype=wp.int64),
                  used: wp.array(dtype=wp.uint8), chosen: wp.array(dtype=wp.uint8)):
    """One thread: the m flips in ``order`` (gain descending), each taken where it is alive and none of its old tets
    (-1: padding) is taken yet."""
    for i in range(m):
        f = int(order[i])
        if alive[f] != wp.uint8(0):
            free = True
            for j in range(OLD_WIDTH):
                t = old[f, j]
                if t >= wp.int64(0):
                    if used[int(t)] != wp.uint8(0):
                        free = False
            if free:
                chosen[f] = wp.uint8(1)
                for j in range(OLD_WIDTH):
                    t = old[f, j]
                    if t >= wp.int64(0):
                        used[int(t)] = wp.uint8(1)


vec8d = wp.types.vector(length=8, dtype=wp.float64)
vec6l = wp.types.vector(length=6, dtype=wp.int64)


@wp.func
def six_volume64(a: wp.vec3d, pb: wp.vec3d, pc: wp.vec3d, pd: wp.vec3d):
    """remesh3d_flips.six_volumes of one tet, in its order of operations."""
    b = pb - a
    c = pc - a
    d = pd - a
    x0 = (b[1] * c[2] - b[2] * c[1]) * d[0]
    x1 = (b[2] * c[0] - b[0] * c[2]) * d[1]
    x2 = (b[0] * c[1] - b[1] * c[0]) * d[2]
    return (x0 + x2) + x1


@wp.func
def in_order_sum(v: vec8d, n: int):
    """numpy's sum of the first n of v for an array of its own width n (in order; pairwise for 8)."""
    if n == 8:
        return ((v[0] + v[1]) + (v[2] + v[3])) + ((v[4] + v[5]) + (v[6] + v[7]))
    total = v[0]
    for j in range(1, 7):
        if j < n:
            total = total + v[j]
    return total


@wp.kernel
def flip_shares(p: wp.array(dtype=wp.vec3d), rest: wp.array2d(dtype=wp.float64), fraction: wp.array2d(dtype=wp.float64),
                old_count: wp.array(dtype=wp.int64), new_rows: wp.array3d(dtype=wp.int64),
                new_count: wp.array(dtype=wp.int64), first: wp.array(dtype=wp.int64), new_tets: wp.array2d(dtype=wp.int64),
                share: wp.array(dtype=wp.float64), frac: wp.array(dtype=wp.float64)):
    """Flip f's new tets at rows first[f] .. of ``new_tets``, with its total rest shared among them in proportion
    to their volumes now (all alike where none has a positive one), each capped at half its volume over the
    flip's fraction, the mean of its old tets' (rest[f, j], fraction[f, j]: its old tet j's)."""
    f = wp.tid()
    n_old = int(old_count[f])
    n_new = int(new_count[f])
    total = wp.float64(0.0)
    fsum = wp.float64(0.0)
    for j in range(OLD_WIDTH):
        if j < n_old:
            if j == 0:
                total = rest[f, 0]
                fsum = fraction[f, 0]
            else:
                total = total + rest[f, j]
                fsum = fsum + fraction[f, j]
    mean = fsum / wp.float64(n_old)
    c = vec8d()
    for j in range(NEW_WIDTH):
        if j < n_new:
            v = six_volume64(p[int(new_rows[f, j, 0])], p[int(new_rows[f, j, 1])], p[int(new_rows[f, j, 2])], p[int(new_rows[f, j, 3])])
            c[j] = wp.max(v, wp.float64(0.0))
    csum = in_order_sum(c, n_new)
    row = int(first[f])
    for j in range(NEW_WIDTH):
        if j < n_new:
            w = wp.float64(1.0) / wp.float64(n_new)
            if csum > wp.float64(0.0):
                w = c[j] / csum
            s = total * w
            if mean > wp.float64(0.0):
                s = wp.min(s, wp.float64(0.5) * c[j] / mean)
            for i in range(4):
                new_tets[row + j, i] = new_rows[f, j, i]
            share[row + j] = s
            frac[row + j] = mean


BOUNDARY_FLATNESS = wp.constant(wp.float64(0.01))  # kernels.remesh3d.BOUNDARY_FLATNESS, in float64


@wp.func
def first_not_in(t: wp.vec4i, other: wp.vec4i):
    """The first slot of t whose vertex ``other`` lacks (0 where it has them all: numpy's argmin of none)."""
    for i in range(4):
        if t[i] != other[0] and t[i] != other[1] and t[i] != other[2] and t[i] != other[3]:
            return i
    return 0


@wp.func
def in_sorted(keys: wp.array(dtype=wp.int64), n: int, q: wp.int64):
    """Whether q is among the sorted keys[:n] (a binary search)."""
    lo = int(0)
    hi = n
    while lo < hi:
        mid = (lo + hi) // 2
        if keys[mid] < q:
            lo = mid + 1
        else:
            hi = mid
    return lo < n and keys[lo] == q


O3D_ERRBOUND = wp.constant(wp.float64(predicates.O3D_ERRBOUND))
SAFE_MIN = wp.constant(wp.float64(2.0**-100))
SAFE_MAX = wp.constant(wp.float64(2.0**100))
FLIP_NOT_POSITIVE = wp.constant(0)
FLIP_POSITIVE = wp.constant(1)
FLIP_UNDECIDED = wp.constant(2)  # the filter decides no sign for one of its tets: the host's exact path does


@wp.func
def in_safe_range(v: wp.float64):
    a = wp.abs(v)
    return a == wp.float64(0.0) or (a >= SAFE_MIN and a <= SAFE_MAX)


@wp.func
def orient3d_filtered(pa: wp.vec3d, pb: wp.vec3d, pc: wp.vec3d, pd: wp.vec3d, safe: int):
    """geometry.predicates.orient3d's float filter, in its order of operations: the sign of det[b - a, c - a,
    d - a] (1, -1, 0), or 2 where the filter cannot decide it (or, not ``safe``, a difference is out of range)."""
    bx = pb[0] - pa[0]
    by = pb[1] - pa[1]
    bz = pb[2] - pa[2]
    cx = pc[0] - pa[0]
    cy = pc[1] - pa[1]
    cz = pc[2] - pa[2]
    dx = pd[0] - pa[0]
    dy = pd[1] - pa[1]
    dz = pd[2] - pa[2]
    p1 = cx * dy
    p2 = dx * cy
    p3 = dx * by
    p4 = bx * dy
    p5 = bx * cy
    p6 = cx * by
    det = (bz * (p1 - p2) + cz * (p3 - p4)) + dz * (p5 - p6)
    permanent = ((wp.abs(p1) + wp.abs(p2)) * wp.abs(bz) + (wp.abs(p3) + wp.abs(p4)) * wp.abs(cz)) + (wp.abs(p5) + wp.abs(p6)) * wp.abs(dz)
    eb = O3D_ERRBOUND * permanent
    decided = wp.abs(det) > eb or eb == wp.float64(0.0)
    if safe == 0:
        decided = decided and in_safe_range(bx) and in_safe_range(by) and in_safe_range(bz) and in_safe_range(cx)
        decided = decided and in_safe_range(cy) and in_safe_range(cz) and in_safe_range(dx) and in_safe_range(dy) and in_safe_range(dz)
    if not decided:
        return 2
    if det > wp.float64(0.0):
        return 1
    if det < wp.float64(0.0):
        return -1
    return 0


@wp.func
def filtered_sign(p: wp.array(dtype=wp.vec3d), new_rows: wp.array3d(dtype=wp.int64), f: int, count: int, safe: int):
    """FLIP_POSITIVE where every new tet of flip f (its first ``count``) is positive at p by the filter,
    FLIP_NOT_POSITIVE where one is not, FLIP_UNDECIDED where the filter cannot tell for one and decides no other."""
    out = FLIP_POSITIVE
    for j in range(NEW_WIDTH):
        if j < count and out != FLIP_NOT_POSITIVE:
            s = orient3d_filtered(p[int(new_rows[f, j, 0])], p[int(new_rows[f, j, 1])], p[int(new_rows[f, j, 2])],
                                  p[int(new_rows[f, j, 3])], safe)
            if s == 2:
                out = FLIP_UNDECIDED
            elif s <= 0:
                out = FLIP_NOT_POSITIVE
    return out


@wp.kernel
def positive_flips(p: wp.array(dtype=wp.vec3d), new_rows: wp.array3d(dtype=wp.int64), new_count: wp.array(dtype=wp.int64),
                   safe: int, result: wp.array(dtype=wp.uint8)):
    """Whether every new tet of flip f is positive at p by the filter (FLIP_POSITIVE), one is not
    (FLIP_NOT_POSITIVE), or the filter cannot tell for one and decides no other (FLIP_UNDECIDED)."""
    f = wp.tid()
    result[f] = wp.uint8(filtered_sign(p, new_rows, f, int(new_count[f]), safe))


# geometry.predicates.float32_coordinates_safe's sufficient test: every |x| <= SAFE_MAX / 2, every non-zero |x| >= 2**-77
FLOAT32_SAFE_LARGEST = wp.constant(wp.float64(2.0**99))
FLOAT32_SAFE_SMALLEST = wp.constant(wp.float64(2.0**-77))


@wp.kernel
def points_float64(x: wp.array(dtype=wp.vec3), p: wp.array(dtype=wp.vec3d), unsafe: wp.array(dtype=wp.int32)):
    """p = x in float64 (exact), and unsafe[0] = 1 where a coordinate fails float32_coordinates_safe's sufficient
    test (NaN and inf fail it too; the host then runs the general test): a pass's positions for the round's kernels
    in one launch instead of numpy's cast, copy and eight passes of that test."""
    i = wp.tid()
    v = x[i]
    q = wp.vec3d(wp.float64(v[0]), wp.float64(v[1]), wp.float64(v[2]))
    p[i] = q
    for j in range(3):
        a = wp.abs(q[j])
        if not (a <= FLOAT32_SAFE_LARGEST and (a == wp.float64(0.0) or a >= FLOAT32_SAFE_SMALLEST)):
            unsafe[0] = 1


@wp.kernel
def build_flips(p: wp.array(dtype=wp.vec3d), tets: wp.array(dtype=wp.vec4i), m23: int, pairs: wp.array2d(dtype=wp.int64),
                edges: wp.array2d(dtype=wp.int64), degree: wp.array(dtype=wp.int64), ring_tets: wp.array2d(dtype=wp.int64),
                walked: wp.array(dtype=wp.int32), choice: wp.array(dtype=wp.int32), rings: wp.array2d(dtype=wp.int32),
                tops: wp.array(dtype=wp.int32), base: wp.int64, open_kind: int, pack_faces: int, safe: int, search: int,
                edge_keys: wp.array(dtype=wp.int64), edge_count: int, face_keys: wp.array(dtype=wp.int64), face_count: int,
                kind: wp.array(dtype=wp.int64), old: wp.array2d(dtype=wp.int64), old_count: wp.array(dtype=wp.int64),
                new_rows: wp.array3d(dtype=wp.int64), new_count: wp.array(dtype=wp.int64), key: wp.array(dtype=wp.int64),
                lookups: wp.array2d(dtype=wp.int64), flat: wp.array(dtype=wp.uint8), ok: wp.array(dtype=wp.uint8),
                filtered: wp.array(dtype=wp.uint8)):
    """Row f of a round's batch (remesh3d_round.build, its numpy path): below m23 the 2-3 flip of the tets pairs[f]
    (remesh3d_flips.new23), else the edge removal g = f - m23 onto the fan from ring vertex choice[g]. Its kind
    (index in remesh3d_round.KINDS), old tets (-1 past old_count), new tets, key, the edges to look up (a 2-3 flip's
    new edge; a removal's diagonals f0-f2 .. f0-f(s-2), and an open ring's chord r0-rn in column 3; -1 where none)
    and whether an open ring is flat enough (BOUNDARY_FLATNESS, float64 in numpy's order; 1 otherwise). A 3-2
    flip's key is its new face's (packed where ``pack_faces``, else left to the host). ``tets``: the mesh now. With
    ``search``, also ok[f]: flat enough and none of its new edges (nor a 3-2 flip's face) among the sorted
    ``edge_keys`` (``face_keys``), the mesh's (else the host looks them up). filtered[f]: positive_flips' result
    for its new tets at p (``safe``: as there)."""
    f = wp.tid()
    for j in range(OLD_WIDTH):
        old[f, j] = wp.int64(-1)
    for d in range(4):
        lookups[f, d] = wp.int64(-1)
    flat[f] = wp.uint8(1)
    face_there = False
    if f < m23:
        t0 = tets[int(pairs[f, 0])]
        t1 = tets[int(pairs[f, 1])]
        i0 = first_not_in(t0, t1)
        i1 = first_not_in(t1, t0)
        # the face opposite slot i0, oriented as remesh3d_adjacency.ORIENTED_FACE
        a = t0[1]
        b = t0[3]
        c = t0[2]
        if i0 == 1:
            a = t0[0]
            b = t0[2]
            c = t0[3]
        elif i0 == 2:
            a = t0[0]
            b = t0[3]
            c = t0[1]
        elif i0 == 3:
            a = t0[0]
            b = t0[1]
            c = t0[2]
        d0 = wp.int64(t0[i0])
        e0 = wp.int64(t1[i1])
        face = wp.vec3l(wp.int64(a), wp.int64(b), wp.int64(c))
        for j in range(3):
            new_rows[f, j, 0] = face[j]
            new_rows[f, j, 1] = face[(j + 1) % 3]
            new_rows[f, j, 2] = e0
            new_rows[f, j, 3] = d0
        kind[f] = wp.int64(0)
        old[f, 0] = pairs[f, 0]
        old[f, 1] = pairs[f, 1]
        old_count[f] = wp.int64(2)
        new_count[f] = wp.int64(3)
        key[f] = edge_key(d0, e0, base)
        lookups[f, 0] = key[f]
    else:
        g = f - m23
        n = int(degree[g])
        is_open = walked[g] == open_kind
        size = n
        kind[f] = wp.int64(n - 2)
        if is_open:
            size = n + 1
            kind[f] = wp.int64(n + 3)
        for j in range(OLD_WIDTH):
            old[f, j] = ring_tets[g, j]
        old_count[f] = wp.int64(n)
        cc = int(choice[g])
        fan = vec6l()
        for j in range(6):
            fan[j] = wp.int64(rings[g, (cc + j) % size])
        top = wp.int64(tops[g])
        bottom = edges[g, 0] + edges[g, 1] - top
        for j in range(1, 5):
            if j < size - 1:
                row = 2 * (j - 1)
                new_rows[f, row, 0] = fan[0]
                new_rows[f, row, 1] = fan[j]
                new_rows[f, row, 2] = fan[j + 1]
                new_rows[f, row, 3] = top
                new_rows[f, row + 1, 0] = fan[j]
                new_rows[f, row + 1, 1] = fan[0]
                new_rows[f, row + 1, 2] = fan[j + 1]
                new_rows[f, row + 1, 3] = bottom
        new_count[f] = wp.int64(2 * (size - 2))
        for d in range(3):
            if d < size - 3:
                lookups[f, d] = edge_key(fan[0], fan[d + 2], base)
        key[f] = lookups[f, 0]
        if is_open:
            r0 = wp.int64(rings[g, 0])
            rn = wp.int64(rings[g, n])
            lookups[f, 3] = edge_key(r0, rn, base)
            key[f] = lookups[f, 3]
            old_c = wp.float64(0.0)
            for j in range(6):
                if j < n:
                    t = tets[int(ring_tets[g, j])]
                    v = wp.abs(six_volume64(p[t[0]], p[t[1]], p[t[2]], p[t[3]]))
                    if j == 0:
                        old_c = v
                    else:
                        old_c = old_c + v
            bulge = six_volume64(p[int(edges[g, 0])], p[int(edges[g, 1])], p[int(r0)], p[int(rn)])
            if not (wp.abs(bulge) <= BOUNDARY_FLATNESS * old_c):
                flat[f] = wp.uint8(0)
        elif n == 3 and pack_faces != 0:
            key[f] = face_key(wp.int64(rings[g, 0]), wp.int64(rings[g, 1]), wp.int64(rings[g, 2]), base)
            if search != 0:
                face_there = in_sorted(face_keys, face_count, key[f])
    filtered[f] = wp.uint8(filtered_sign(p, new_rows, f, int(new_count[f]), safe))
    if search != 0:
        good = flat[f] != wp.uint8(0) and not face_there
        for d in range(4):
            if good and lookups[f, d] >= wp.int64(0):
                if in_sorted(edge_keys, edge_count, lookups[f, d]):
                    good = False
        ok[f] = wp.uint8(0)
        if good:
            ok[f] = wp.uint8(1)
