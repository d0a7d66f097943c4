"""The particle-colored solver (``vgs``, experimental: not robust at equal sweeps, docs/LIMITS.md).

One thread per particle of a color (no two particles of a color share a constraint): it walks every
constraint it takes part in, in turn (incidence.py's rows, codes e * 4 + slot), and moves only itself, by its
share of the constraint's mass-weighted correction (the other particles take theirs in their own colors). So
one launch per particle color serves every kind of constraint, no thread writes another's particle, and there
are no atomics. XPBD multipliers are kept per (constraint, particle): each particle's displacement is then
w_i grad_i lambda_i, and at convergence both particles of a constraint agree on C + alpha lambda = 0.
One kernel for 2D (air triangles, soft-body areas) and 3D (air tets; no areas: empty arrays).
"""

from typing import Any

import warp as wp

from .constraints import GS, air_triangle_grad, air_triangle_step, heaviest, launch_span, limit_mass_ratio
from .constraints3d import air_tet_grad, air_tet_step, det3
from .geometry import air_triangle_c, air_triangle_grad1, air_triangle_grad2, air_triangle_grad3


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
    order: wp.array(dtype=wp.int32),
    ranges: wp.array(dtype=wp.int32),
    first: int,
    stop: int,
    air_only: int,
    d_start: wp.array(dtype=wp.int32),
    d_codes: wp.array(dtype=wp.int32),
    pairs: wp.array(dtype=wp.vec2i),
    d_rest: wp.array(dtype=wp.float32),
    d_compliance: wp.array(dtype=wp.float32),
    d_lambdas: wp.array(dtype=wp.float32),
    s_start: wp.array(dtype=wp.int32),
    s_codes: wp.array(dtype=wp.int32),
    soft: wp.array(dtype=wp.vec3i),
    s_rest: wp.array(dtype=wp.float32),
    s_compliance: wp.array(dtype=wp.float32),
    s_lambdas: wp.array(dtype=wp.float32),
    inv_dt_sq: float,
    a_start: wp.array(dtype=wp.int32),
    a_codes: wp.array(dtype=wp.int32),
    air: wp.array(dtype=Any),
    c_min: wp.array(dtype=wp.float32),
    mass_ratio: float,
    air_scale: float,
    inv_mass: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    push: wp.array(dtype=wp.float32),
):
    """Distances and soft-body areas (unless ``air_only``), then the air elements, each particle's share;
    ``air_scale`` over-relaxes the air shares (each is a fraction of the correction)."""
    tid = wp.tid()
    start, n = launch_span(tid, ranges, first, stop, GS)
    if n == 0:
        return  # past the color's count (a launch sized for its capacity)
    i = order[start + tid]
    w = inv_mass[i]
    p = x[i]
    if air_only == 0:
        for j in range(d_start[i], d_start[i + 1]):
            e = d_codes[j] // 4
            other = pairs[e][1 - (d_codes[j] - 4 * e)]
            d = p - x[other]
            length = wp.length(d)
            alpha = d_compliance[e] * inv_dt_sq
            denom = w + inv_mass[other] + alpha
            if length > 1.0e-12 and denom > 0.0:
                dlambda = (d_rest[e] - length - alpha * d_lambdas[j]) / denom
                d_lambdas[j] = d_lambdas[j] + dlambda
                p = p + d * (w * dlambda / length)
        for j in range(s_start[i], s_start[i + 1]):
            e = s_codes[j] // 4
            slot = s_codes[j] - 4 * e
            t = soft[e]
            p1 = corner(slot, 0, p, x[t[0]])
            p2 = corner(slot, 1, p, x[t[1]])
            p3 = corner(slot, 2, p, x[t[2]])
            g1 = air_triangle_grad1(p1, p2, p3) * 0.5
            g2 = air_triangle_grad2(p1, p2, p3) * 0.5
            g3 = air_triangle_grad3(p1, p2, p3) * 0.5
            alpha = s_compliance[e] * inv_dt_sq
            denom = inv_mass[t[0]] * wp.dot(g1, g1) + inv_mass[t[1]] * wp.dot(g2, g2) + inv_mass[t[2]] * wp.dot(g3, g3) + alpha
            if denom > 0.0:
                dlambda = (s_rest[e] - 0.5 * air_triangle_c(p1, p2, p3) - alpha * s_lambdas[j]) / denom
                s_lambdas[j] = s_lambdas[j] + dlambda
                p = p + air_triangle_grad(slot, p1, p2, p3) * (0.5 * w * dlambda)
    pushed = float(0.0)
    for j in range(a_start[i], a_start[i + 1]):
        e = a_codes[j] // 4
        d = air_share(air[e], a_codes[j] - 4 * e, p, w, c_min[e], mass_ratio, inv_mass, x) * air_scale
        p = p + d
        pushed += wp.length(d)
    x[i] = p
    if push.shape[0] > 0:
        push[i] = push[i] + pushed
