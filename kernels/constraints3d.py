"""Constraint projections of the 3D solver: the air tetrahedra (paper sec. 4, eq. 2).

Same calling convention as ``kernels/constraints.py`` (``gs`` per color or one CPU launch over the
colored order, ``jacobi`` with ``accumulate = 1``, ``serial`` with ``dim = 1``). Cloth stretch and
bending are distance constraints and use ``constraints.solve_distances``.
"""

import warp as wp

from .constraints import contact_target, heaviest, limit_mass_ratio, move_particle, pull_velocity, record_push
from .geometry import air_tet_c

# Newton steps of the cubic solve along the correction direction (float32 converges in a few).
CUBIC_NEWTON_STEPS = wp.constant(6)


@wp.func
def air_tet_grad2(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3, p4: wp.vec3):
    """dC/dp2 of air_tet_c: (p3-p1) x (p4-p1)."""
    return wp.cross(p3 - p1, p4 - p1)


@wp.func
def air_tet_grad3(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3, p4: wp.vec3):
    """dC/dp3 of air_tet_c: (p4-p1) x (p2-p1)."""
    return wp.cross(p4 - p1, p2 - p1)


@wp.func
def air_tet_grad4(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3, p4: wp.vec3):
    """dC/dp4 of air_tet_c: (p2-p1) x (p3-p1)."""
    return wp.cross(p2 - p1, p3 - p1)


@wp.func
def air_tet_grad1(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3, p4: wp.vec3):
    """dC/dp1 of air_tet_c: minus the sum of the other three (C is translation invariant)."""
    return -(air_tet_grad2(p1, p2, p3, p4) + air_tet_grad3(p1, p2, p3, p4) + air_tet_grad4(p1, p2, p3, p4))


@wp.func
def det3(a: wp.vec3, b: wp.vec3, c: wp.vec3):
    return wp.dot(wp.cross(a, b), c)


@wp.func
def air_tet_step(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3, p4: wp.vec3, w1: float, w2: float, w3: float, w4: float, c_min: float):
    """Step length s along the mass-weighted gradient (p_i += s w_i grad_i) that lifts C to c_min.

    Along that line C is a cubic in s, C(s) = c0 + c1 s + c2 s^2 + c3 s^3, with c1 = sum w_i |grad_i|^2 > 0.
    We bracket the root of C(s) = c_min starting from the linearised step r / c1 (doubling it while C is
    still short), then refine by Newton steps kept inside the bracket (bisection where Newton leaves it),
    so that one projection restores even an inverted tet. Where no bracket is found (the cubic turns
    back below c_min) the linearised step is returned and later iterations continue. Returns 0 when
    C >= c_min.
    """
    e1 = p2 - p1
    e2 = p3 - p1
    e3 = p4 - p1
    c0 = det3(e1, e2, e3)
    r = c_min - c0
    if r <= 0.0:
        return 0.0
    g1 = air_tet_grad1(p1, p2, p3, p4)
    g2 = air_tet_grad2(p1, p2, p3, p4)
    g3 = air_tet_grad3(p1, p2, p3, p4)
    g4 = air_tet_grad4(p1, p2, p3, p4)
    c1 = w1 * wp.dot(g1, g1) + w2 * wp.dot(g2, g2) + w3 * wp.dot(g3, g3) + w4 * wp.dot(g4, g4)
    if c1 <= 0.0:
        return 0.0
    d1 = g1 * w1
    a1 = g2 * w2 - d1
    a2 = g3 * w3 - d1
    a3 = g4 * w4 - d1
    c2 = det3(a1, a2, e3) + det3(a1, e2, a3) + det3(e1, a2, a3)
    c3 = det3(a1, a2, a3)
    s_lin = r / c1
    lo = float(0.0)
    hi = s_lin
    found = int(0)
    for _ in range(8):
        if found == 0:
            f_hi = c0 - c_min + hi * (c1 + hi * (c2 + hi * c3))
            if f_hi >= 0.0:
                found = 1
            else:
                lo = hi
                hi = hi * 2.0
    if found == 0:
        return s_lin
    s = hi
    for _ in range(CUBIC_NEWTON_STEPS):
        f = c0 - c_min + s * (c1 + s * (c2 + s * c3))
        if f >= 0.0:
            hi = s
        else:
            lo = s
        df = c1 + s * (2.0 * c2 + 3.0 * s * c3)
        s_new = 0.5 * (lo + hi)
        if df > 0.0:
            s_newton = s - f / df
            if s_newton > lo and s_newton < hi:
                s_new = s_newton
        s = s_new
    # finish on the side where C >= c_min
    return hi


@wp.kernel
def solve_air_tets(
    order: wp.array(dtype=wp.int32),
    offset: int,
    serial_count: int,
    accumulate: int,
    tets: wp.array(dtype=wp.vec4i),
    c_min: wp.array(dtype=wp.float32),
    mass_ratio: float,
    inv_mass: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
    push: wp.array(dtype=wp.float32),
):
    """Unilateral air constraint in 3D (paper eq. 2): C = det[p2-p1, p3-p1, p4-p1] >= c_min (mass_ratio as
    in solve_air_triangles)."""
    tid = wp.tid()
    n = wp.max(serial_count, 1)
    for k in range(n):
        e = order[offset + tid + k]
        t = tets[e]
        i1 = t[0]
        i2 = t[1]
        i3 = t[2]
        i4 = t[3]
        p1 = x[i1]
        p2 = x[i2]
        p3 = x[i3]
        p4 = x[i4]
        if det3(p2 - p1, p3 - p1, p4 - p1) >= c_min[e]:
            continue  # most air tets are satisfied: skip their masses' loads
        w1 = inv_mass[i1]
        w2 = inv_mass[i2]
        w3 = inv_mass[i3]
        w4 = inv_mass[i4]
        if mass_ratio > 0.0:
            h = heaviest(w1, w2, w3, w4)
            w1 = limit_mass_ratio(w1, h, mass_ratio)
            w2 = limit_mass_ratio(w2, h, mass_ratio)
            w3 = limit_mass_ratio(w3, h, mass_ratio)
            w4 = limit_mass_ratio(w4, h, mass_ratio)
        s = air_tet_step(p1, p2, p3, p4, w1, w2, w3, w4, c_min[e])
        if s > 0.0:
            if w1 > 0.0:
                d1 = air_tet_grad1(p1, p2, p3, p4) * (s * w1)
                move_particle(i1, d1, accumulate, x, delta, count)
                record_push(i1, d1, push)
            if w2 > 0.0:
                d2 = air_tet_grad2(p1, p2, p3, p4) * (s * w2)
                move_particle(i2, d2, accumulate, x, delta, count)
                record_push(i2, d2, push)
            if w3 > 0.0:
                d3 = air_tet_grad3(p1, p2, p3, p4) * (s * w3)
                move_particle(i3, d3, accumulate, x, delta, count)
                record_push(i3, d3, push)
            if w4 > 0.0:
                d4 = air_tet_grad4(p1, p2, p3, p4) * (s * w4)
                move_particle(i4, d4, accumulate, x, delta, count)
                record_push(i4, d4, push)


@wp.kernel
def air_tet_c_and_gradients(
    p: wp.array(dtype=wp.vec3),
    c: wp.array(dtype=wp.float32),
    grads: wp.array(dtype=wp.vec3),
):
    """Test helper: C and its four gradients for the tets p[4k:4k+4]."""
    k = wp.tid()
    p1 = p[4 * k]
    p2 = p[4 * k + 1]
    p3 = p[4 * k + 2]
    p4 = p[4 * k + 3]
    c[k] = air_tet_c(p1, p2, p3, p4)
    grads[4 * k] = air_tet_grad1(p1, p2, p3, p4)
    grads[4 * k + 1] = air_tet_grad2(p1, p2, p3, p4)
    grads[4 * k + 2] = air_tet_grad3(p1, p2, p3, p4)
    grads[4 * k + 3] = air_tet_grad4(p1, p2, p3, p4)


@wp.kernel
def damp_air_contacts(
    tets: wp.array(dtype=wp.vec4i),
    c_min: wp.array(dtype=wp.float32),
    contact_factor: float,
    strength: float,
    mu_inv_dt: float,
    push: wp.array(dtype=wp.float32),
    inv_mass: wp.array(dtype=wp.float32),
    owner: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
    dv_coulomb: wp.array(dtype=wp.vec3),
    count_coulomb: wp.array(dtype=wp.int32),
):
    """Contact friction through the air: where a tet is pressed (C < contact_factor * c_min) its free
    vertices' velocities are pulled by ``strength`` (per substep, in [0, 1]) toward the tet's mass-weighted mean
    velocity (that of its kinematic vertices where it has some). Accumulated into dv / count (Jacobi), applied by
    integrate.apply_jacobi_deltas on v. Without it, layers slide on each other without resistance (a
    sheared prism keeps its volume), and a sheet draped on a sphere slides off."""
    e = wp.tid()
    t = tets[e]
    if owner[t[0]] == owner[t[1]] and owner[t[1]] == owner[t[2]] and owner[t[2]] == owner[t[3]]:
        return  # air within one object's own surface is no contact
    if air_tet_c(x[t[0]], x[t[1]], x[t[2]], x[t[3]]) >= contact_factor * c_min[e]:
        return
    momentum = wp.vec3(0.0)
    mass = float(0.0)
    v_kin = wp.vec3(0.0)
    n_kin = float(0.0)
    for k in range(4):
        w = inv_mass[t[k]]
        if w == 0.0:
            v_kin += v[t[k]]
            n_kin += 1.0
        else:
            momentum += v[t[k]] / w
            mass += 1.0 / w
    target = contact_target(momentum, mass, v_kin, n_kin)
    mu = wp.where(n_kin > 0.0, mu_inv_dt, 0.0)  # Coulomb friction against kinematic geometry only
    p1 = x[t[0]]
    p2 = x[t[1]]
    p3 = x[t[2]]
    p4 = x[t[3]]
    pull_velocity(t[0], target, air_tet_grad1(p1, p2, p3, p4), strength, mu, push, inv_mass, v, dv, count, dv_coulomb, count_coulomb)
    pull_velocity(t[1], target, air_tet_grad2(p1, p2, p3, p4), strength, mu, push, inv_mass, v, dv, count, dv_coulomb, count_coulomb)
    pull_velocity(t[2], target, air_tet_grad3(p1, p2, p3, p4), strength, mu, push, inv_mass, v, dv, count, dv_coulomb, count_coulomb)
    pull_velocity(t[3], target, air_tet_grad4(p1, p2, p3, p4), strength, mu, push, inv_mass, v, dv, count, dv_coulomb, count_coulomb)
