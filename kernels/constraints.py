"""Constraint projections of the solver, one kernel per kind of element: air triangles (2D), air tets (3D,
constraints3d.py's math), distances and 2D object triangles' areas. A kernel takes its launch (``Launch``),
its elements, their parameters (``Unilateral`` or ``Xpbd``) and the particles it moves (``Particles``: reads
``x``, ``inv_mass``, writes ``x`` or the Jacobi sums ``delta`` / ``count``); each
constraint is projected by the ``project`` of its kind (project_launch).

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

from typing import Any

import warp as wp

from .constraints3d import air_tet_grad1, air_tet_grad2, air_tet_grad3, air_tet_grad4, air_tet_step, det3
from .geometry import (
    air_triangle_c,
    air_triangle_grad1,
    air_triangle_grad2,
    air_triangle_grad3,
    cross_2d,
)
from .particle_state import FREE_PUSH, KINEMATIC_PUSH, Particles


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


@wp.struct
class Layout:
    """A colored set's launch layout (launch_ranges.py): color c is ``order[ranges[2c]:ranges[2c + 1]]``,
    an entry < 0 an empty slot."""

    order: wp.array(dtype=wp.int32)
    ranges: wp.array(dtype=wp.int32)
    colors: int
    groups: int  # > 1: (start, end) pairs per color and replica, pair color * groups + replica (kernels/block.py)


@wp.struct
class Launch:
    """One launch of a constraint kernel over ``layout``'s order: the part (first, stop) of color_range, and how
    its corrections apply (``accumulate``: GS, ATOMIC, STORED or SERIAL)."""

    layout: Layout
    first: int
    stop: int
    accumulate: int


@wp.struct
class Xpbd:
    """An XPBD set's rest values, compliances alpha and multipliers (per constraint, or per incidence in vgs),
    with inv_dt_sq = 1 / dt^2 (alpha~ = alpha / dt^2)."""

    rest: wp.array(dtype=wp.float32)
    compliance: wp.array(dtype=wp.float32)
    lambdas: wp.array(dtype=wp.float32)
    inv_dt_sq: float


@wp.struct
class Unilateral:
    """The air's constraint C >= c_min per element; ``mass_ratio`` as in limit_mass_ratio (0: unlimited);
    ``push`` where it records its moves of each particle against kinematic geometry (record_push; empty: nowhere)."""

    c_min: wp.array(dtype=wp.float32)
    mass_ratio: float
    push: wp.array(dtype=wp.vec3)


@wp.func
def launch_span(tid: int, launch: Launch):
    """(start, n): thread tid projects constraints order[start + tid + k], k < n. SERIAL: thread 0 walks the
    whole range in order; otherwise one each, none past the range (a launch sized for a color's capacity)."""
    start, end = color_range(launch.layout.ranges, launch.first, launch.stop)
    if launch.accumulate == SERIAL:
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
def record_push(i: int, e: int, slot: int, d: wp.vec3, accumulate: int, mark: int, count: wp.array(dtype=wp.int32), sums: wp.array(dtype=wp.vec3)):
    """Sums the air's move d of particle i into ``sums`` as a vector: the load that bounds Coulomb friction this
    substep (friction.damp_particle; the friction bound of XPBD, Mueller et al. 2020), one array per kind of
    element (push_air_corner). Summed as lengths, a vertex pressed into the other part by one element and lifted
    by another counted more than its load (docs/LIMITS.md, the inclined plane). Empty ``sums``: nothing. Within a
    Gauss-Seidel color no other thread touches i, so only Jacobi needs (and pays for) the atomic; deterministic
    jacobi marks the stored correction (``mark``: KINEMATIC_PUSH or FREE_PUSH) for gather_corrections to add."""
    if sums.shape[0] > 0:
        if accumulate == ATOMIC:
            wp.atomic_add(sums, i, d)
        elif accumulate == STORED:
            count[e * 4 + slot] = mark
        else:
            sums[i] = sums[i] + d


@wp.func
def push_air_corner(
    i: int, e: int, slot: int, w: float, grad: wp.vec3, s: float, accumulate: int, free: int, x: wp.array(dtype=wp.vec3),
    delta: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), push: wp.array(dtype=wp.vec3), net: wp.array(dtype=wp.vec3),
):
    """An air element's corner ``slot`` (particle i, inverse mass w) moves along its gradient by the step s,
    and the move is recorded (record_push, where the air records pushes at all) as its push against kinematic
    geometry in ``push`` (the element has a kinematic vertex: not ``free``) or between free objects in ``net``;
    a corner that cannot move (w = 0) stays."""
    if w > 0.0:
        d = grad * (s * w)
        move_particle(i, e, slot, d, accumulate, x, delta, count)
        if push.shape[0] > 0:
            if free == 0:
                record_push(i, e, slot, d, accumulate, KINEMATIC_PUSH, count, push)
            else:
                record_push(i, e, slot, d, accumulate, FREE_PUSH, count, net)


@wp.func
def all_free(t: wp.vec3i, inv_mass: wp.array(dtype=wp.float32)):
    """1 where no vertex of air triangle t is kinematic (push_air_corner), else 0."""
    return int(inv_mass[t[0]] > 0.0 and inv_mass[t[1]] > 0.0 and inv_mass[t[2]] > 0.0)


@wp.func
def all_free(t: wp.vec4i, inv_mass: wp.array(dtype=wp.float32)):
    """1 where no vertex of air tet t is kinematic (push_air_corner), else 0."""
    return int(inv_mass[t[0]] > 0.0 and inv_mass[t[1]] > 0.0 and inv_mass[t[2]] > 0.0 and inv_mass[t[3]] > 0.0)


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
def project(e: int, accumulate: int, tris: wp.array(dtype=wp.vec3i), air: Unilateral, p: Particles):
    """Air triangle e's unilateral constraint (solve_air_triangles), projected once."""
    i, j, l, p1, p2, p3 = triangle_at(tris, e, p.x)
    if air_triangle_c(p1, p2, p3) >= air.c_min[e]:
        return  # most air triangles are satisfied: skip their masses' loads
    w1 = p.inv_mass[i]
    w2 = p.inv_mass[j]
    w3 = p.inv_mass[l]
    free = int(w1 > 0.0 and w2 > 0.0 and w3 > 0.0)  # all_free, from the masses loaded already
    w1, w2, w3, _unused = limit_mass_ratios(w1, w2, w3, 0.0, air.mass_ratio)
    s = air_triangle_step(p1, p2, p3, w1, w2, w3, air.c_min[e])
    if s > 0.0:
        push_air_corner(i, e, 0, w1, air_triangle_grad1(p1, p2, p3), s, accumulate, free, p.x, p.delta, p.count, air.push, p.net_push)
        push_air_corner(j, e, 1, w2, air_triangle_grad2(p1, p2, p3), s, accumulate, free, p.x, p.delta, p.count, air.push, p.net_push)
        push_air_corner(l, e, 2, w3, air_triangle_grad3(p1, p2, p3), s, accumulate, free, p.x, p.delta, p.count, air.push, p.net_push)


@wp.func
def project(e: int, accumulate: int, tets: wp.array(dtype=wp.vec4i), air: Unilateral, p: Particles):
    """Air tet e's unilateral constraint (solve_air_tets), projected once."""
    t = tets[e]
    i1 = t[0]
    i2 = t[1]
    i3 = t[2]
    i4 = t[3]
    p1 = p.x[i1]
    p2 = p.x[i2]
    p3 = p.x[i3]
    p4 = p.x[i4]
    if det3(p2 - p1, p3 - p1, p4 - p1) >= air.c_min[e]:
        return  # most air tets are satisfied: skip their masses' loads
    w1 = p.inv_mass[i1]
    w2 = p.inv_mass[i2]
    w3 = p.inv_mass[i3]
    w4 = p.inv_mass[i4]
    free = int(w1 > 0.0 and w2 > 0.0 and w3 > 0.0 and w4 > 0.0)  # all_free, from the masses loaded already
    w1, w2, w3, w4 = limit_mass_ratios(w1, w2, w3, w4, air.mass_ratio)
    s = air_tet_step(p1, p2, p3, p4, w1, w2, w3, w4, air.c_min[e])
    if s > 0.0:
        push_air_corner(i1, e, 0, w1, air_tet_grad1(p1, p2, p3, p4), s, accumulate, free, p.x, p.delta, p.count, air.push, p.net_push)
        push_air_corner(i2, e, 1, w2, air_tet_grad2(p1, p2, p3, p4), s, accumulate, free, p.x, p.delta, p.count, air.push, p.net_push)
        push_air_corner(i3, e, 2, w3, air_tet_grad3(p1, p2, p3, p4), s, accumulate, free, p.x, p.delta, p.count, air.push, p.net_push)
        push_air_corner(i4, e, 3, w4, air_tet_grad4(p1, p2, p3, p4), s, accumulate, free, p.x, p.delta, p.count, air.push, p.net_push)


@wp.func
def project(e: int, accumulate: int, pairs: wp.array(dtype=wp.vec2i), xpbd: Xpbd, p: Particles):
    """XPBD edge distance e: C = |p1-p2| - rest, compliance alpha [m/N], alpha~ = alpha/dt^2."""
    i = pairs[e][0]
    j = pairs[e][1]
    w1 = p.inv_mass[i]
    w2 = p.inv_mass[j]
    d = p.x[i] - p.x[j]
    length = wp.length(d)
    alpha = xpbd.compliance[e] * xpbd.inv_dt_sq
    denom = w1 + w2 + alpha
    if length > 1.0e-12 and denom > 0.0:
        nrm = d / length
        dlambda = (xpbd.rest[e] - length - alpha * xpbd.lambdas[e]) / denom
        xpbd.lambdas[e] = xpbd.lambdas[e] + dlambda
        if w1 > 0.0:
            move_particle(i, e, 0, nrm * (w1 * dlambda), accumulate, p.x, p.delta, p.count)
        if w2 > 0.0:
            move_particle(j, e, 1, nrm * (-w2 * dlambda), accumulate, p.x, p.delta, p.count)


@wp.func
def project(e: int, accumulate: int, tris: wp.array(dtype=wp.vec3i), xpbd: Xpbd, p: Particles):
    """XPBD signed triangle area e of 2D soft bodies: C = A - A_rest, A = (p2-p1)x(p3-p1)/2."""
    i, j, l, p1, p2, p3 = triangle_at(tris, e, p.x)
    w1 = p.inv_mass[i]
    w2 = p.inv_mass[j]
    w3 = p.inv_mass[l]
    g1 = air_triangle_grad1(p1, p2, p3) * 0.5
    g2 = air_triangle_grad2(p1, p2, p3) * 0.5
    g3 = air_triangle_grad3(p1, p2, p3) * 0.5
    alpha = xpbd.compliance[e] * xpbd.inv_dt_sq
    denom = w1 * wp.dot(g1, g1) + w2 * wp.dot(g2, g2) + w3 * wp.dot(g3, g3) + alpha
    if denom > 0.0:
        c = 0.5 * air_triangle_c(p1, p2, p3) - xpbd.rest[e]
        dlambda = (-c - alpha * xpbd.lambdas[e]) / denom
        xpbd.lambdas[e] = xpbd.lambdas[e] + dlambda
        if w1 > 0.0:
            move_particle(i, e, 0, g1 * (w1 * dlambda), accumulate, p.x, p.delta, p.count)
        if w2 > 0.0:
            move_particle(j, e, 1, g2 * (w2 * dlambda), accumulate, p.x, p.delta, p.count)
        if w3 > 0.0:
            move_particle(l, e, 2, g3 * (w3 * dlambda), accumulate, p.x, p.delta, p.count)


@wp.func
def project_launch(tid: int, launch: Launch, elements: wp.array(dtype=Any), params: Any, p: Particles):
    """Thread tid's constraints of a launch (launch_span), each projected once by the ``project`` of its element
    kind and parameters; an order entry < 0 is an empty slot. An empty ``order``: the elements and their
    parameters are in launch order (a gs set never recolored, copied in color order), one dependent load fewer."""
    start, n = launch_span(tid, launch)
    direct = launch.layout.order.shape[0] == 0  # elements and parameters stored in launch order (Solver._colored_copy)
    for k in range(n):
        e = start + tid + k
        if not direct:
            e = launch.layout.order[e]
        if e >= 0:
            project(e, launch.accumulate, elements, params, p)


# One concrete kernel per kind rather than one generic kernel (elements of Any): with the generic one,
# replaying Warp 1.19's CPU graph of stack_compress_2d crashed.


@wp.kernel
def solve_air_triangles(launch: Launch, tris: wp.array(dtype=wp.vec3i), air: Unilateral, p: Particles):
    """Unilateral air constraint (paper sec. 4): C = (p2-p1)x(p3-p1) >= c_min (a fraction of C at rest);
    mass_ratio > 0 limits how much lighter one vertex may look than another (limit_mass_ratio)."""
    project_launch(wp.tid(), launch, tris, air, p)


@wp.kernel
def solve_air_tets(launch: Launch, tets: wp.array(dtype=wp.vec4i), air: Unilateral, p: Particles):
    """Unilateral air constraint in 3D (paper eq. 2): C = det[p2-p1, p3-p1, p4-p1] >= c_min (mass_ratio as
    in solve_air_triangles)."""
    project_launch(wp.tid(), launch, tets, air, p)


@wp.kernel
def solve_distances(launch: Launch, pairs: wp.array(dtype=wp.vec2i), xpbd: Xpbd, p: Particles):
    """XPBD distances: 2D soft-body edges, cloth stretch and bending."""
    project_launch(wp.tid(), launch, pairs, xpbd, p)


@wp.kernel
def solve_triangle_areas(launch: Launch, tris: wp.array(dtype=wp.vec3i), xpbd: Xpbd, p: Particles):
    """XPBD signed areas of 2D object triangles."""
    project_launch(wp.tid(), launch, tris, xpbd, p)


@wp.func
def contact_target(momentum: wp.vec3, mass: float, v_kinematic: wp.vec3, n_kinematic: float):
    """The velocity pressed air pulls its free vertices toward: that of its kinematic vertices where it has
    some, else their mass-weighted mean, so that the pull carries no momentum."""
    if n_kinematic > 0.0:
        return v_kinematic / n_kinematic
    return momentum / mass


@wp.func
def coulomb_part(rel: wp.vec3, normal: wp.vec3, mu_inv_dt: float, load: float):
    """Friction on a free vertex of a pressed air element whose vertices should move at a target velocity,
    ``rel`` = target - v. Coulomb part (mu_inv_dt = friction coefficient / dt > 0: collider_friction's in elements
    with a kinematic vertex, object_friction's in those of free objects only): the velocity relative to the
    target, tangential to ``normal`` (the element's gradient of C at the vertex), is removed up to
    mu * load / dt, the load being how far the air pushed the vertex this substep, as a vector sum over the
    elements of that kind (record_push: the friction bound of XPBD, Mueller et al. 2020). It also
    takes back the sideways push a slightly tilted body gets from the floor's air (docs/LIMITS.md, creep), which
    the viscous part only damps. The viscous part, (rel - coulomb) * strength, pulls what is left toward the
    target. friction.damp_particle averages the Coulomb parts of each kind apart and adds the two."""
    c = tangential_part(rel, normal)
    t_len = wp.length(c)
    if t_len > 0.0:
        c = c * wp.min(1.0, mu_inv_dt * load / t_len)
    return c


@wp.func
def tangential_part(rel: wp.vec3, normal: wp.vec3):
    """rel less its part along ``normal`` (0 where normal is 0): what coulomb_part removes where the vertex sticks."""
    n_len = wp.length(normal)
    if n_len > 0.0:
        n = normal / n_len
        return rel - n * wp.dot(rel, n)
    return wp.vec3(0.0)


@wp.func
def air_triangle_grad(slot: int, p1: wp.vec3, p2: wp.vec3, p3: wp.vec3):
    if slot == 0:
        return air_triangle_grad1(p1, p2, p3)
    if slot == 1:
        return air_triangle_grad2(p1, p2, p3)
    return air_triangle_grad3(p1, p2, p3)

