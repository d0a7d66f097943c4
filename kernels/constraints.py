"""Constraint projections of the 2D solver, one kernel per kind of element.

Every kernel serves the three solver modes with one code path:

- ``gs`` (``accumulate = GS``): launched once per color; a color is ``order[first:stop]``, or with
  ``first = -(c + 1)`` ``order[ranges[2c]:ranges[2c+1]]`` with ``ranges`` on the device, so that a launch sized for
  a color's capacity stays valid in a captured graph when remeshing changes the color's count (threads past it
  return). An order entry < 0 is an empty slot (the device flips of 2D air, launch_ranges.py) and is skipped. Corrections are written straight into ``x`` (no two constraints of
  a color share a particle). On the CPU one launch walks the whole colored order (``ranges = [0, k]``).
- ``jacobi``: launched over all constraints with ``accumulate = ATOMIC``; corrections are summed into
  ``delta`` / ``count`` and applied afterwards by ``apply_jacobi_deltas`` (``STORED``: per constraint and slot,
  gathered per particle in a fixed order).
- ``serial``: launched with ``dim = 1`` and ``accumulate = SERIAL``: one thread walks every constraint in
  turn, the accuracy reference.
"""

import warp as wp

from .geometry import (
    air_triangle_c,
    air_triangle_grad1,
    air_triangle_grad2,
    air_triangle_grad3,
    cross_2d,
)


# accumulate: how a kernel applies its corrections (see move_particle); SERIAL also walks the range in one thread
GS = wp.constant(0)
ATOMIC = wp.constant(1)
STORED = wp.constant(2)
SERIAL = wp.constant(3)


@wp.func
def color_range(ranges: wp.array(dtype=wp.int32), first: int, stop: int):
    """The constraints [start, end) of a launch: (first, stop) from the host, or with first = -(c + 1) color
    c's range on the device, (ranges[2c], ranges[2c + 1]) (a set recolored while stepping; one dependent load more)."""
    if first < 0:
        c = -first - 1
        return ranges[2 * c], ranges[2 * c + 1]
    return first, stop


@wp.func
def launch_span(tid: int, ranges: wp.array(dtype=wp.int32), first: int, stop: int, accumulate: int):
    """(start, n): thread tid projects constraints order[start + tid + k], k < n. SERIAL: thread 0 walks the
    whole range in order; otherwise one each, none past the range (a launch sized for a color's capacity)."""
    start, end = color_range(ranges, first, stop)
    if accumulate == SERIAL:
        return start, end - start
    if tid >= end - start:
        return start, 0
    return start, 1


@wp.func
def triangle_at(tris: wp.array(dtype=wp.vec3i), e: int, x: wp.array(dtype=wp.vec3)):
    """Triangle e's particles and positions."""
    t = tris[e]
    return t[0], t[1], t[2], x[t[0]], x[t[1]], x[t[2]]


@wp.func
def move_particle(
    i: int, e: int, slot: int, d: wp.vec3, accumulate: int, x: wp.array(dtype=wp.vec3), delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
):
    """Particle i (at ``slot`` of constraint e) moves by d: at once (gs, serial), summed atomically per particle
    (jacobi, accumulate = 1), or stored per (constraint, slot) at e * 4 + slot for a per-particle gather in a
    fixed order (deterministic jacobi, accumulate = 2: integrate.gather_corrections)."""
    if accumulate == ATOMIC:
        wp.atomic_add(delta, i, d)
        wp.atomic_add(count, i, 1)
    elif accumulate == STORED:
        delta[e * 4 + slot] = d
        count[e * 4 + slot] = 1
    else:
        x[i] = x[i] + d


@wp.func
def record_push(i: int, d: wp.vec3, accumulate: int, push: wp.array(dtype=wp.float32)):
    """Sums how far the air constraints moved particle i this substep (the normal "impulse" that bounds
    Coulomb friction, coulomb_part); an empty ``push`` records nothing (no collider friction). Within a
    Gauss-Seidel color no other thread touches i, so only Jacobi needs (and pays for) the atomic."""
    if push.shape[0] > 0:
        if accumulate == ATOMIC:
            wp.atomic_add(push, i, wp.length(d))
        elif accumulate == STORED:
            return  # deterministic jacobi: integrate.gather_corrections sums the stored corrections' lengths
        else:
            push[i] = push[i] + wp.length(d)


@wp.func
def push_air_corner(
    i: int, e: int, slot: int, w: float, grad: wp.vec3, s: float, accumulate: int, x: wp.array(dtype=wp.vec3),
    delta: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), push: wp.array(dtype=wp.float32),
):
    """An air element's corner ``slot`` (particle i, inverse mass w) moves along its gradient by the step s,
    and the move is recorded as its push (record_push); a corner that cannot move (w = 0) stays."""
    if w > 0.0:
        d = grad * (s * w)
        move_particle(i, e, slot, d, accumulate, x, delta, count)
        record_push(i, d, accumulate, push)


@wp.func
def limit_mass_ratio(w: float, w_heaviest: float, ratio: float):
    """Inverse mass w as seen by an air constraint whose heaviest moving vertex has w_heaviest: at most
    ratio times w_heaviest (ratio <= 0: unlimited). A light body under a heavy one then yields only like a
    ratio-times lighter one, which Gauss-Seidel can support in a few iterations (1:1000 it cannot)."""
    if ratio > 0.0 and w > 0.0:
        return wp.min(w, w_heaviest * ratio)
    return w


@wp.func
def heaviest(w1: float, w2: float, w3: float, w4: float):
    """The smallest positive inverse mass of up to four (pass 0 for unused slots); 1e30 if none moves."""
    h = float(1.0e30)
    if w1 > 0.0:
        h = wp.min(h, w1)
    if w2 > 0.0:
        h = wp.min(h, w2)
    if w3 > 0.0:
        h = wp.min(h, w3)
    if w4 > 0.0:
        h = wp.min(h, w4)
    return h


@wp.func
def limit_mass_ratios(w1: float, w2: float, w3: float, w4: float, mass_ratio: float):
    """The four inverse masses of an air element as its constraint sees them: limit_mass_ratio against its
    heaviest moving vertex when mass_ratio > 0, else as they are (pass 0 for an unused slot)."""
    if mass_ratio > 0.0:
        h = heaviest(w1, w2, w3, w4)
        return (
            limit_mass_ratio(w1, h, mass_ratio), limit_mass_ratio(w2, h, mass_ratio), limit_mass_ratio(w3, h, mass_ratio),
            limit_mass_ratio(w4, h, mass_ratio),
        )
    return w1, w2, w3, w4


@wp.func
def air_triangle_step(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3, w1: float, w2: float, w3: float, c_min: float):
    """Step length s along the mass-weighted gradient that lifts C back to exactly c_min.

    Moving p_i by s * w_i * grad_i changes C = (p2-p1)x(p3-p1) by s*S + s^2*Q with S = sum w_i |grad_i|^2:
    C is quadratic along that line, so we solve the quadratic (stable form) instead of the linearisation,
    and one projection restores an inverted triangle to c_min exactly. Returns 0 when C >= c_min.
    """
    c = air_triangle_c(p1, p2, p3)
    r = c_min - c
    if r <= 0.0:
        return 0.0
    d1 = air_triangle_grad1(p1, p2, p3) * w1
    d2 = air_triangle_grad2(p1, p2, p3) * w2
    d3 = air_triangle_grad3(p1, p2, p3) * w3
    s_lin = wp.dot(d1, air_triangle_grad1(p1, p2, p3)) + wp.dot(d2, air_triangle_grad2(p1, p2, p3)) + wp.dot(
        d3, air_triangle_grad3(p1, p2, p3)
    )
    if s_lin <= 0.0:
        return 0.0
    q = cross_2d(d2 - d1, d3 - d1)
    disc = s_lin * s_lin + 4.0 * q * r
    if disc < 0.0:
        return r / s_lin
    return 2.0 * r / (s_lin + wp.sqrt(disc))


@wp.func
def project_air_triangle(
    e: int, accumulate: int, tris: wp.array(dtype=wp.vec3i), c_min: wp.array(dtype=wp.float32), mass_ratio: float,
    inv_mass: wp.array(dtype=wp.float32), x: wp.array(dtype=wp.vec3), delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32), push: wp.array(dtype=wp.float32),
):
    """Air triangle e's unilateral constraint (solve_air_triangles), projected once."""
    i, j, l, p1, p2, p3 = triangle_at(tris, e, x)
    if air_triangle_c(p1, p2, p3) >= c_min[e]:
        return  # most air triangles are satisfied: skip their masses' loads
    w1 = inv_mass[i]
    w2 = inv_mass[j]
    w3 = inv_mass[l]
    w1, w2, w3, _unused = limit_mass_ratios(w1, w2, w3, 0.0, mass_ratio)
    s = air_triangle_step(p1, p2, p3, w1, w2, w3, c_min[e])
    if s > 0.0:
        push_air_corner(i, e, 0, w1, air_triangle_grad1(p1, p2, p3), s, accumulate, x, delta, count, push)
        push_air_corner(j, e, 1, w2, air_triangle_grad2(p1, p2, p3), s, accumulate, x, delta, count, push)
        push_air_corner(l, e, 2, w3, air_triangle_grad3(p1, p2, p3), s, accumulate, x, delta, count, push)


@wp.kernel
def solve_air_triangles(
    order: wp.array(dtype=wp.int32),
    ranges: wp.array(dtype=wp.int32),
    first: int,
    stop: int,
    accumulate: int,
    tris: wp.array(dtype=wp.vec3i),
    c_min: wp.array(dtype=wp.float32),
    mass_ratio: float,
    inv_mass: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
    push: wp.array(dtype=wp.float32),
):
    """Unilateral air constraint (paper sec. 4): C = (p2-p1)x(p3-p1) >= c_min (a fraction of C at rest);
    mass_ratio > 0 limits how much lighter one vertex may look than another (limit_mass_ratio)."""
    tid = wp.tid()
    start, n = launch_span(tid, ranges, first, stop, accumulate)
    for k in range(n):
        e = order[start + tid + k]
        if e >= 0:  # else an empty slot
            project_air_triangle(e, accumulate, tris, c_min, mass_ratio, inv_mass, x, delta, count, push)


@wp.func
def project_xpbd(
    e: int, accumulate: int, elements: wp.array(dtype=wp.vec2i), rest: wp.array(dtype=wp.float32),
    compliance: wp.array(dtype=wp.float32), inv_dt_sq: float, inv_mass: wp.array(dtype=wp.float32),
    lambdas: wp.array(dtype=wp.float32), x: wp.array(dtype=wp.vec3), delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
):
    """XPBD edge distance e: C = |p1-p2| - rest, compliance alpha [m/N], alpha~ = alpha/dt^2."""
    i = elements[e][0]
    j = elements[e][1]
    w1 = inv_mass[i]
    w2 = inv_mass[j]
    d = x[i] - x[j]
    length = wp.length(d)
    alpha = compliance[e] * inv_dt_sq
    denom = w1 + w2 + alpha
    if length > 1.0e-12 and denom > 0.0:
        nrm = d / length
        dlambda = (rest[e] - length - alpha * lambdas[e]) / denom
        lambdas[e] = lambdas[e] + dlambda
        if w1 > 0.0:
            move_particle(i, e, 0, nrm * (w1 * dlambda), accumulate, x, delta, count)
        if w2 > 0.0:
            move_particle(j, e, 1, nrm * (-w2 * dlambda), accumulate, x, delta, count)


@wp.func
def project_xpbd(
    e: int, accumulate: int, elements: wp.array(dtype=wp.vec3i), rest: wp.array(dtype=wp.float32),
    compliance: wp.array(dtype=wp.float32), inv_dt_sq: float, inv_mass: wp.array(dtype=wp.float32),
    lambdas: wp.array(dtype=wp.float32), x: wp.array(dtype=wp.vec3), delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
):
    """XPBD signed triangle area e of 2D soft bodies: C = A - A_rest, A = (p2-p1)x(p3-p1)/2."""
    i, j, l, p1, p2, p3 = triangle_at(elements, e, x)
    w1 = inv_mass[i]
    w2 = inv_mass[j]
    w3 = inv_mass[l]
    g1 = air_triangle_grad1(p1, p2, p3) * 0.5
    g2 = air_triangle_grad2(p1, p2, p3) * 0.5
    g3 = air_triangle_grad3(p1, p2, p3) * 0.5
    alpha = compliance[e] * inv_dt_sq
    denom = w1 * wp.dot(g1, g1) + w2 * wp.dot(g2, g2) + w3 * wp.dot(g3, g3) + alpha
    if denom > 0.0:
        c = 0.5 * air_triangle_c(p1, p2, p3) - rest[e]
        dlambda = (-c - alpha * lambdas[e]) / denom
        lambdas[e] = lambdas[e] + dlambda
        if w1 > 0.0:
            move_particle(i, e, 0, g1 * (w1 * dlambda), accumulate, x, delta, count)
        if w2 > 0.0:
            move_particle(j, e, 1, g2 * (w2 * dlambda), accumulate, x, delta, count)
        if w3 > 0.0:
            move_particle(l, e, 2, g3 * (w3 * dlambda), accumulate, x, delta, count)


@wp.kernel
def solve_distances(
    order: wp.array(dtype=wp.int32),
    ranges: wp.array(dtype=wp.int32),
    first: int,
    stop: int,
    accumulate: int,
    elements: wp.array(dtype=wp.vec2i),
    rest: wp.array(dtype=wp.float32),
    compliance: wp.array(dtype=wp.float32),
    inv_dt_sq: float,
    inv_mass: wp.array(dtype=wp.float32),
    lambdas: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
):
    """XPBD distances (project_xpbd of wp.vec2i pairs). A concrete kernel per kind rather than one generic one
    (elements of Any): with the generic one, replaying Warp 1.19's CPU graph of stack_compress_2d crashed."""
    tid = wp.tid()
    start, n = launch_span(tid, ranges, first, stop, accumulate)
    for k in range(n):
        e = order[start + tid + k]
        if e >= 0:  # else an empty slot
            project_xpbd(e, accumulate, elements, rest, compliance, inv_dt_sq, inv_mass, lambdas, x, delta, count)


@wp.kernel
def solve_triangle_areas(
    order: wp.array(dtype=wp.int32),
    ranges: wp.array(dtype=wp.int32),
    first: int,
    stop: int,
    accumulate: int,
    elements: wp.array(dtype=wp.vec3i),
    rest: wp.array(dtype=wp.float32),
    compliance: wp.array(dtype=wp.float32),
    inv_dt_sq: float,
    inv_mass: wp.array(dtype=wp.float32),
    lambdas: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
):
    """XPBD signed areas of 2D object triangles (project_xpbd of wp.vec3i triangles)."""
    tid = wp.tid()
    start, n = launch_span(tid, ranges, first, stop, accumulate)
    for k in range(n):
        e = order[start + tid + k]
        if e >= 0:  # else an empty slot
            project_xpbd(e, accumulate, elements, rest, compliance, inv_dt_sq, inv_mass, lambdas, x, delta, count)


@wp.func
def contact_target(momentum: wp.vec3, mass: float, v_kinematic: wp.vec3, n_kinematic: float):
    """The velocity pressed air pulls its free vertices toward: that of its kinematic vertices where it has
    some, else their mass-weighted mean, so that the pull carries no momentum."""
    if n_kinematic > 0.0:
        return v_kinematic / n_kinematic
    return momentum / mass


@wp.func
def coulomb_part(rel: wp.vec3, normal: wp.vec3, mu_inv_dt: float, push_i: float):
    """Friction on a free vertex of a pressed air element whose vertices should move at a target velocity,
    ``rel`` = target - v. Coulomb part (mu_inv_dt = friction coefficient / dt > 0, elements with a kinematic
    vertex): the velocity relative to the target, tangential to ``normal`` (the element's gradient of C at
    the vertex), is removed up to mu * push / dt, push being how far the air pushed the vertex this substep
    (the friction bound of XPBD, Mueller et al. 2020). It also takes back the sideways push a slightly tilted
    body gets from the floor's air (docs/LIMITS.md, creep), which the viscous part only damps. The viscous
    part, (rel - coulomb) * strength, pulls what is left toward the target. Each part is averaged over the
    elements that contribute to it (apply_jacobi_deltas): averaged together, the many body-body elements of
    a vertex would dilute the floor's Coulomb part, and a cluster of touching bodies would slide as one."""
    c = wp.vec3(0.0)
    n_len = wp.length(normal)
    if n_len > 0.0:
        n = normal / n_len
        tangential = rel - n * wp.dot(rel, n)
        t_len = wp.length(tangential)
        if t_len > 0.0:
            c = tangential * wp.min(1.0, mu_inv_dt * push_i / t_len)
    return c


@wp.func
def air_triangle_grad(slot: int, p1: wp.vec3, p2: wp.vec3, p3: wp.vec3):
    if slot == 0:
        return air_triangle_grad1(p1, p2, p3)
    if slot == 1:
        return air_triangle_grad2(p1, p2, p3)
    return air_triangle_grad3(p1, p2, p3)

