"""The Jacobi air sweep as a per-particle gather (``jacobi_gather``): one thread per particle walks its
incidence row of the air (incidence.py: codes e * 4 + slot, constraint ids ascending) and evaluates each
incident air element as ``constraints.project`` does (the C test against c_min, limit_mass_ratios, the step,
the corner's gradient), keeping only its own corner's correction. It sums those, their count and (with
Coulomb friction) the pushes as vectors, against kinematic geometry and between free objects, into the solver's Jacobi buffers with no atomics, in the row's
fixed order: the sums are the same on every run, and on the CPU bit for bit those of the stored
(``deterministic``) path, which adds the same corrections in the same order (integrate.gather_corrections).
Each violated element is evaluated once per corner instead of once (more arithmetic, no atomics); the
positions are only read, so ``integrate.apply_jacobi_deltas`` applies the sums afterwards as for the scatter.
"""

from typing import Any

import warp as wp

from .constraints import Unilateral, air_triangle_grad, air_triangle_step, all_free, limit_mass_ratios, triangle_at
from .constraints3d import air_tet_grad, air_tet_step, det3
from .geometry import air_triangle_c
from .particle_state import Particles, Rows


@wp.func
def at_slot(slot: int, w1: float, w2: float, w3: float, w4: float):
    """The value of corner ``slot`` among four."""
    if slot == 0:
        return w1
    if slot == 1:
        return w2
    if slot == 2:
        return w3
    return w4


@wp.func
def air_corner(e: int, slot: int, tris: wp.array(dtype=wp.vec3i), air: Unilateral, p: Particles):
    """(correction, 1) of the particle at ``slot`` of air triangle e where project moves it, else (0, 0)."""
    i, j, l, p1, p2, p3 = triangle_at(tris, e, p.x)
    if air_triangle_c(p1, p2, p3) >= air.c_min[e]:
        return wp.vec3(0.0), 0
    w1, w2, w3, _unused = limit_mass_ratios(p.inv_mass[i], p.inv_mass[j], p.inv_mass[l], 0.0, air.mass_ratio)
    s = air_triangle_step(p1, p2, p3, w1, w2, w3, air.c_min[e])
    w = at_slot(slot, w1, w2, w3, 0.0)
    if s > 0.0 and w > 0.0:
        return air_triangle_grad(slot, p1, p2, p3) * (s * w), 1
    return wp.vec3(0.0), 0


@wp.func
def air_corner(e: int, slot: int, tets: wp.array(dtype=wp.vec4i), air: Unilateral, p: Particles):
    """(correction, 1) of the particle at ``slot`` of air tet e where project moves it, else (0, 0)."""
    t = tets[e]
    p1 = p.x[t[0]]
    p2 = p.x[t[1]]
    p3 = p.x[t[2]]
    p4 = p.x[t[3]]
    if det3(p2 - p1, p3 - p1, p4 - p1) >= air.c_min[e]:
        return wp.vec3(0.0), 0
    w1, w2, w3, w4 = limit_mass_ratios(p.inv_mass[t[0]], p.inv_mass[t[1]], p.inv_mass[t[2]], p.inv_mass[t[3]], air.mass_ratio)
    s = air_tet_step(p1, p2, p3, p4, w1, w2, w3, w4, air.c_min[e])
    w = at_slot(slot, w1, w2, w3, w4)
    if s > 0.0 and w > 0.0:
        return air_tet_grad(slot, p1, p2, p3, p4) * (s * w), 1
    return wp.vec3(0.0), 0


@wp.func
def gather_air_particle(i: int, rows: Rows, elements: wp.array(dtype=Any), air: Unilateral, p: Particles):
    """Particle i's corrections from its air elements (triangles or tets), added to p.delta / p.count (and
    air.push and p.net_push: constraints.record_push), in its row's order."""
    # a particle that cannot move (w = 0) gets no correction from any element: its row is not walked
    if p.inv_mass[i] > 0.0:
        d = wp.vec3(0.0)
        n = int(0)
        pushed = start_push(i, air)
        net = wp.vec3(0.0)
        for k in range(rows.start[i], rows.start[i + 1]):
            code = rows.codes[k]
            if code >= 0:  # a free slot of a row with room is -1 (incidence.py)
                c, moved = air_corner(code // 4, code % 4, elements, air, p)
                if moved != 0:
                    d = d + c
                    n = n + 1
                    if air.push.shape[0] > 0:  # Coulomb friction on
                        if all_free(elements[code // 4], p.inv_mass) == 0:
                            pushed = pushed + c
                        else:
                            net = net + c
        add_sums(i, d, n, pushed, air, p)
        if n > 0 and air.push.shape[0] > 0 and p.net_push.shape[0] > 0:
            p.net_push[i] = p.net_push[i] + net  # constraints.record_push


@wp.func
def start_push(i: int, air: Unilateral):
    """Particle i's push so far this substep, which its corrections against kinematic geometry are added to one by
    one (the order of the stored path's sums); 0 where Coulomb friction is off (air.push empty)."""
    if air.push.shape[0] > 0:
        return air.push[i]
    return wp.vec3(0.0)


@wp.func
def add_sums(i: int, d: wp.vec3, n: int, pushed: wp.vec3, air: Unilateral, p: Particles):
    """Adds particle i's gathered sums to its Jacobi buffers (empty before an air sweep: every apply clears
    them) and writes its push where Coulomb friction reads it; nothing where nothing moved the particle."""
    if n > 0:
        p.delta[i] = p.delta[i] + d
        p.count[i] = p.count[i] + n
        if air.push.shape[0] > 0:
            air.push[i] = pushed


@wp.kernel
def gather_air_triangles(rows: Rows, tris: wp.array(dtype=wp.vec3i), air: Unilateral, p: Particles):
    """The 2D air's Jacobi sweep, one thread per particle (gather_air_particle)."""
    gather_air_particle(wp.tid(), rows, tris, air, p)


@wp.kernel
def gather_air_tets(rows: Rows, tets: wp.array(dtype=wp.vec4i), air: Unilateral, p: Particles):
    """The 3D air's Jacobi sweep, one thread per particle (gather_air_particle)."""
    gather_air_particle(wp.tid(), rows, tets, air, p)
