"""The air tetrahedron's constraint of the 3D solver (paper sec. 4, eq. 2): its gradients and the step that
restores it. Projected by ``constraints.solve_air_tets`` (the calling convention of all constraint kernels);
cloth stretch and bending are distance constraints and use ``constraints.solve_distances``.
"""

import warp as wp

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


@wp.func
def air_tet_grad(slot: int, p1: wp.vec3, p2: wp.vec3, p3: wp.vec3, p4: wp.vec3):
    if slot == 0:
        return air_tet_grad1(p1, p2, p3, p4)
    if slot == 1:
        return air_tet_grad2(p1, p2, p3, p4)
    if slot == 2:
        return air_tet_grad3(p1, p2, p3, p4)
    return air_tet_grad4(p1, p2, p3, p4)
