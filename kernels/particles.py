"""The particle-colored solver (``vgs``, experimental: not robust at equal sweeps, docs/LIMITS.md).

One thread per particle of a color (no two particles of a color share a constraint): it walks every
constraint it takes part in, in turn (incidence.py's rows, codes e * 4 + slot), and moves only itself, by its
share of the constraint's mass-weighted correction (the other particles take theirs in their own colors). So
one launch per particle color serves every kind of constraint, no thread writes another's particle, and there
are no atomics. An XPBD constraint (distance, soft-body area) keeps one multiplier lambda, as in gs, and each of its
particles the part of it that it has moved by (one per incidence row): a particle's visit first moves it by its
share w_i grad_i of the others' steps since its last visit, then steps lambda for the constraint as it is now
and moves by its own share. Every particle of a constraint so moves by w_i grad_i times the same lambda, and
the constraint takes no momentum from the body. (Each particle's own multiplier instead, each of them stepped
by its share of what it saw, let the later particles see less: a rigid box resting on a plank was held 26 % by
its own distances and its air carried 74 % of its weight, which halved its Coulomb friction: docs/LIMITS.md.)
The steps a particle has not yet taken when the iterations end are taken in one catch-up sweep (CATCH_UP)
before the air passes. One kernel for 2D (air triangles, soft-body areas) and 3D (air tets; no areas: empty
arrays).
"""

from typing import Any

import warp as wp

from .constraints import Launch, Unilateral, Xpbd, air_triangle_grad, air_triangle_step, all_free, heaviest, launch_span, limit_mass_ratio
from .constraints3d import air_tet_grad, air_tet_step, det3
from .geometry import air_triangle_c, air_triangle_grad1, air_triangle_grad2, air_triangle_grad3
from .particle_state import Particles, Rows

# solve_particles' part of a sweep: every constraint, the air alone (the air passes), or only the XPBD
# constraints' steps a particle has not taken yet (after the iterations)
EVERY = wp.constant(0)
AIR_ONLY = wp.constant(1)
CATCH_UP = wp.constant(2)


@wp.func
def corner(slot: int, k: int, p: wp.vec3, q: wp.vec3):
    """Position k of a constraint seen by the particle at ``slot``: its own (p) or the stored one (q)."""
    return wp.where(slot == k, p, q)


@wp.func
def limited(w: float, h: float, mass_ratio: float):
    return wp.where(mass_ratio > 0.0, limit_mass_ratio(w, h, mass_ratio), w)


@wp.func
def air_share(t: wp.vec3i, slot: int, p: wp.vec3, w: float, c_min: float, mass_ratio: float, inv_mass: wp.array(dtype=wp.float32), x: wp.array(dtype=wp.vec3)):
    """The displacement of the particle at ``slot`` (now at p) by its share of air triangle t (0 if satisfied)."""
    p1 = corner(slot, 0, p, x[t[0]])
    p2 = corner(slot, 1, p, x[t[1]])
    p3 = corner(slot, 2, p, x[t[2]])
    if air_triangle_c(p1, p2, p3) >= c_min:
        return wp.vec3(0.0)
    w1 = inv_mass[t[0]]
    w2 = inv_mass[t[1]]
    w3 = inv_mass[t[2]]
    h = heaviest(w1, w2, w3, 0.0)
    s = air_triangle_step(p1, p2, p3, limited(w1, h, mass_ratio), limited(w2, h, mass_ratio), limited(w3, h, mass_ratio), c_min)
    return air_triangle_grad(slot, p1, p2, p3) * (wp.max(s, 0.0) * limited(w, h, mass_ratio))


@wp.func
def air_share(t: wp.vec4i, slot: int, p: wp.vec3, w: float, c_min: float, mass_ratio: float, inv_mass: wp.array(dtype=wp.float32), x: wp.array(dtype=wp.vec3)):
    """The displacement of the particle at ``slot`` (now at p) by its share of air tet t (0 if satisfied)."""
    p1 = corner(slot, 0, p, x[t[0]])
    p2 = corner(slot, 1, p, x[t[1]])
    p3 = corner(slot, 2, p, x[t[2]])
    p4 = corner(slot, 3, p, x[t[3]])
    if det3(p2 - p1, p3 - p1, p4 - p1) >= c_min:
        return wp.vec3(0.0)
    w1 = inv_mass[t[0]]
    w2 = inv_mass[t[1]]
    w3 = inv_mass[t[2]]
    w4 = inv_mass[t[3]]
    h = heaviest(w1, w2, w3, w4)
    s = air_tet_step(p1, p2, p3, p4, limited(w1, h, mass_ratio), limited(w2, h, mass_ratio), limited(w3, h, mass_ratio), limited(w4, h, mass_ratio), c_min)
    return air_tet_grad(slot, p1, p2, p3, p4) * (wp.max(s, 0.0) * limited(w, h, mass_ratio))


@wp.kernel
def solve_particles(
    launch: Launch,
    part: int,
    d_rows: Rows,
    pairs: wp.array(dtype=wp.vec2i),
    distances: Xpbd,
    d_shared: wp.array(dtype=wp.float32),
    s_rows: Rows,
    soft: wp.array(dtype=wp.vec3i),
    areas: Xpbd,
    s_shared: wp.array(dtype=wp.float32),
    a_rows: Rows,
    air: wp.array(dtype=Any),
    unilateral: Unilateral,
    air_scale: float,
    particles: Particles,
):
    """Distances and soft-body areas (``part`` EVERY; CATCH_UP: only the shares a particle owes them), then the
    air elements (EVERY, AIR_ONLY), each particle's share; ``air_scale`` over-relaxes the air shares (each is a
    fraction of the correction). ``d_shared``, ``s_shared``: the distances' and areas' multipliers; the
    Xpbd structs' ``lambdas``, one per incidence row, the part of them each particle has moved by."""
    tid = wp.tid()
    start, n = launch_span(tid, launch)
    if n == 0:
        return  # past the color's count (a launch sized for its capacity)
    i = launch.layout.order[start + tid]
    inv_mass = particles.inv_mass
    w = inv_mass[i]
    p = particles.x[i]
    if part != AIR_ONLY:
        for j in range(d_rows.start[i], d_rows.start[i + 1]):
            e = d_rows.codes[j] // 4
            other = pairs[e][1 - (d_rows.codes[j] - 4 * e)]
            d = p - particles.x[other]
            length = wp.length(d)
            alpha = distances.compliance[e] * distances.inv_dt_sq
            denom = w + inv_mass[other] + alpha
            if length > 1.0e-12 and denom > 0.0:
                # its share of the partner's steps since its last visit moves it along d: the length after it, exactly
                lam = d_shared[e]
                caught_up = length + w * (lam - distances.lambdas[j])
                if part == EVERY:
                    lam = lam + (distances.rest[e] - caught_up - alpha * lam) / denom
                    d_shared[e] = lam
                p = p + d * (w * (lam - distances.lambdas[j]) / length)
                distances.lambdas[j] = lam
        for j in range(s_rows.start[i], s_rows.start[i + 1]):
            e = s_rows.codes[j] // 4
            slot = s_rows.codes[j] - 4 * e
            t = soft[e]
            p1 = corner(slot, 0, p, particles.x[t[0]])
            p2 = corner(slot, 1, p, particles.x[t[1]])
            p3 = corner(slot, 2, p, particles.x[t[2]])
            g = air_triangle_grad(slot, p1, p2, p3) * 0.5
            lam = s_shared[e]
            if part == EVERY:
                g1 = air_triangle_grad1(p1, p2, p3) * 0.5
                g2 = air_triangle_grad2(p1, p2, p3) * 0.5
                g3 = air_triangle_grad3(p1, p2, p3) * 0.5
                alpha = areas.compliance[e] * areas.inv_dt_sq
                denom = inv_mass[t[0]] * wp.dot(g1, g1) + inv_mass[t[1]] * wp.dot(g2, g2) + inv_mass[t[2]] * wp.dot(g3, g3) + alpha
                if denom > 0.0:
                    # the area is linear in one corner, and its gradient there independent of it: the area after the
                    # particle's share of the others' steps since its last visit (along g), exactly
                    caught_up = 0.5 * air_triangle_c(p1, p2, p3) + w * (lam - areas.lambdas[j]) * wp.dot(g, g)
                    lam = lam + (areas.rest[e] - caught_up - alpha * lam) / denom
                    s_shared[e] = lam
            p = p + g * (w * (lam - areas.lambdas[j]))
            areas.lambdas[j] = lam
    if part == CATCH_UP:
        particles.x[i] = p
        return
    pushed = wp.vec3(0.0)
    net = wp.vec3(0.0)
    for j in range(a_rows.start[i], a_rows.start[i + 1]):
        e = a_rows.codes[j] // 4
        slot = a_rows.codes[j] - 4 * e
        d = air_share(air[e], slot, p, w, unilateral.c_min[e], unilateral.mass_ratio, inv_mass, particles.x) * air_scale
        p = p + d
        if unilateral.push.shape[0] > 0:  # Coulomb friction on: constraints.record_push
            if all_free(air[e], inv_mass) == 0:
                pushed = pushed + d
            else:
                net = net + d
    particles.x[i] = p
    if unilateral.push.shape[0] > 0:
        unilateral.push[i] = unilateral.push[i] + pushed
        if particles.net_push.shape[0] > 0:
            particles.net_push[i] = particles.net_push[i] + net  # constraints.record_push
