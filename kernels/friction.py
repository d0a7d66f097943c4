"""Contact friction through the air, one kernel for air triangles (2D) and tets (3D).

Where an air element of particle i is pressed (C < contact_factor * c_min), i's velocity is pulled by
``strength`` toward the element's mass-weighted mean velocity (that of its kinematic vertices where it has
some), less the Coulomb part (constraints.coulomb_part): against kinematic geometry with collider_friction,
between free objects with object_friction. Without it nothing resists sliding: a box resting on flat air
triangles creeps sideways for ever, layers slide on each other (a sheared prism keeps its volume), and a
sheet draped on a sphere slides off.

The Coulomb part's bound is the vertex's net push of the element's kind: against kinematic geometry the air's
moves of it summed as vectors over its elements with a kinematic vertex (constraints.record_push), between
free objects over the others. Not the sum of their lengths: a vertex pressed into the other
body by one element and lifted by another (a 2D box's corner, where a pressed triangle reaches a far corner
of the plank) then counts its load once, and a cloth between a ball and a second cloth counts the ball's load
against the ball and only the second cloth's against it. A vertex's Coulomb parts are averaged per kind and
the two means added (coulomb_sum).

Momentum between free objects: each vertex of a pressed element is pulled toward the element's mean
velocity, its Coulomb part capped by its own load. Take one vertex a side, a and b (masses m_a, m_b, M their
sum, relative tangential velocity u): the pulls toward the mean are m_b u / M and m_a u / M; the air moved
each corner by s w grad and the gradients sum to zero, so the normal impulses balance, m_a load_a =
m_b load_b = J, and both caps bind at the same fraction mu J M / (m_a m_b u dt): the two changes of momentum
are equal and opposite, sticking or sliding, and each is at most mu times its side's normal impulse. What
the kernel does not balance exactly is bookkeeping: each part is averaged over the vertex's elements (the
Coulomb parts per kind, the two means added), the tangent is each vertex's own gradient's, and contact_mass_ratio
changes the masses the air sees. Every pull goes toward the element's mean and at most reaches it, so the
imbalance only takes away relative motion, never reverses or adds to it (a vertex in both kinds: coulomb_sum
holds the two parts' sum short of carrying it past the collider's velocity); pairing the impulses exactly would
need a buffer per incidence and a second gather.

A pressed element is a contact of its owners only where the gap between their parts (owners_gap: a lone vertex
to the other's face, or edge to edge) is within CONTACT_GAP_RATIO of its smallest height (smallest_height): air
pressed flat across one object's own fold, beside a far vertex of another (a floor's corner), is that object's
self-contact, not a contact with the other, whose velocity it would otherwise pull the fold toward (docs/LIMITS.md,
"A cloth folding onto itself").

One thread per element decides once whether it is a pressed contact and its target (air_contact_targets);
then one thread per particle gathers its elements' pulls (``air_start``/``air_incidence``: incidence.py's rows,
codes e * 4 + slot, ids ascending), so there are no atomics: the sums are the same on every run and device,
and on the CPU the same as a scatter in element order. Applied by integrate.apply_jacobi_deltas on v.
"""

from typing import Any

import warp as wp

from .constraints import air_triangle_grad, contact_target, coulomb_part, tangential_part
from .constraints3d import air_tet_grad
from .geometry import air_tet_c, air_triangle_c
from .particle_state import Particles, Rows


@wp.func
def element_c(t: wp.vec3i, x: wp.array(dtype=wp.vec3)):
    return air_triangle_c(x[t[0]], x[t[1]], x[t[2]])


@wp.func
def element_c(t: wp.vec4i, x: wp.array(dtype=wp.vec3)):
    return air_tet_c(x[t[0]], x[t[1]], x[t[2]], x[t[3]])


@wp.func
def element_grad(t: wp.vec3i, slot: int, x: wp.array(dtype=wp.vec3)):
    return air_triangle_grad(slot, x[t[0]], x[t[1]], x[t[2]])


@wp.func
def element_grad(t: wp.vec4i, slot: int, x: wp.array(dtype=wp.vec3)):
    return air_tet_grad(slot, x[t[0]], x[t[1]], x[t[2]], x[t[3]])


CONTACT_GAP_RATIO = wp.constant(4.0)


@wp.func
def smallest_height(t: wp.vec3i, x: wp.array(dtype=wp.vec3)):
    """A pressed air triangle's smallest height: twice its area over its longest edge."""
    a, b, c = x[t[0]], x[t[1]], x[t[2]]
    longest = wp.max(wp.length(b - a), wp.max(wp.length(c - b), wp.length(a - c)))
    return wp.abs(air_triangle_c(a, b, c)) / wp.max(longest, 1.0e-30)


@wp.func
def smallest_height(t: wp.vec4i, x: wp.array(dtype=wp.vec3)):
    """A pressed air tet's smallest height: the least distance of a vertex to its opposite face's plane or of an
    edge to its opposite edge's line (six times the volume over twice a face's area or over the edges' cross)."""
    a, b, c, d = x[t[0]], x[t[1]], x[t[2]], x[t[3]]
    v6 = wp.abs(air_tet_c(a, b, c, d))
    big = wp.max(wp.length(wp.cross(c - b, d - b)), wp.max(wp.length(wp.cross(c - a, d - a)),
                 wp.max(wp.length(wp.cross(b - a, d - a)), wp.length(wp.cross(b - a, c - a)))))
    big = wp.max(big, wp.max(wp.length(wp.cross(b - a, d - c)), wp.max(wp.length(wp.cross(c - a, d - b)), wp.length(wp.cross(d - a, c - b)))))
    return v6 / wp.max(big, 1.0e-30)


@wp.func
def owners_gap(t: wp.vec3i, owner: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.vec3)):
    """A pressed air triangle of two owners: the distance of the lone owner's vertex to the other's edge line.
    One or three owners: 0."""
    gap = float(0.0)
    for k in range(3):
        i, j = t[(k + 1) % 3], t[(k + 2) % 3]
        if owner[i] == owner[j] and owner[t[k]] != owner[i]:
            edge = x[j] - x[i]
            gap = wp.abs(air_triangle_c(x[t[k]], x[i], x[j])) / wp.max(wp.length(edge), 1.0e-30)
    return gap


@wp.func
def gap_across(v6: float, u: wp.vec3, w: wp.vec3):
    """Six times a tet's volume over |u x w|: a vertex's distance to the plane of the face whose edges are u and
    w, or the distance between the lines of the edges u and w."""
    return v6 / wp.max(wp.length(wp.cross(u, w)), 1.0e-30)


@wp.func
def owners_gap(t: wp.vec4i, owner: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.vec3)):
    """A pressed air tet of two owners: the distance between their parts, a lone vertex to the other's face
    plane (1 + 3) or the two edges' lines (2 + 2). One, three or four owners: 0."""
    v6 = wp.abs(air_tet_c(x[t[0]], x[t[1]], x[t[2]], x[t[3]]))
    gap = float(0.0)
    for k in range(4):  # 1 + 3: vertex k alone, the others (in increasing slots) one owner's face
        i, j, m = t[wp.where(k == 0, 1, 0)], t[wp.where(k <= 1, 2, 1)], t[wp.where(k <= 2, 3, 2)]
        if owner[i] == owner[j] and owner[j] == owner[m] and owner[t[k]] != owner[i]:
            gap = gap_across(v6, x[j] - x[i], x[m] - x[i])
    for k in range(1, 4):  # 2 + 2: edge (0, k) against the other two slots' edge
        i, j = t[wp.where(k == 1, 2, 1)], t[wp.where(k == 3, 2, 3)]
        if owner[t[0]] == owner[t[k]] and owner[i] == owner[j] and owner[t[0]] != owner[i]:
            gap = gap_across(v6, x[t[k]] - x[t[0]], x[j] - x[i])
    return gap


@wp.kernel
def owners_gaps(elements: wp.array(dtype=Any), owner: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.vec3), gaps: wp.array(dtype=float)):
    """owners_gap of every element (model.air_min_fractions, at rest)."""
    e = wp.tid()
    gaps[e] = owners_gap(elements[e], owner, x)


@wp.struct
class Friction:
    """The contact friction's inputs and per-element results: ``rows`` the air's incidence rows (incidence.py),
    ``owner`` each particle's object or collider, per air element its ``target`` velocity and ``contact`` kind
    (mark_contact); ``factor`` the pressed threshold (C < factor * c_min), ``strength`` the viscous pull,
    ``mu_inv_dt`` the Coulomb coefficient against kinematic geometry over dt (contact kind 2),
    ``mu_objects_inv_dt`` that between free objects (kind 1). ``on``: friction at all (kernels/block.py)."""

    on: int
    owner: wp.array(dtype=wp.int32)
    rows: Rows
    target: wp.array(dtype=wp.vec3)
    contact: wp.array(dtype=wp.int32)
    factor: float
    strength: float
    mu_inv_dt: float
    mu_objects_inv_dt: float


@wp.kernel
def air_contact_targets(elements: wp.array(dtype=Any), c_min: wp.array(dtype=wp.float32), f: Friction, p: Particles):
    """Per air element, once: is it a pressed contact (contact[e] = 0: no; 1: yes, of free objects only, so
    object_friction's Coulomb part applies; 2: yes, with a kinematic vertex, so collider_friction's), and the
    velocity its free vertices are pulled toward. The gather
    then reads one flag per incidence instead of deciding each element again for each of its vertices."""
    mark_contact(wp.tid(), elements, c_min, f, p)


@wp.func
def mark_contact(e: int, elements: wp.array(dtype=Any), c_min: wp.array(dtype=wp.float32), f: Friction, p: Particles):
    """Element e of air_contact_targets."""
    t = elements[e]
    f.contact[e] = 0
    one_owner = int(1)
    for k in range(1, wp.static(len(t))):
        if f.owner[t[k]] != f.owner[t[0]]:
            one_owner = 0
    if one_owner == 1:
        return  # air along one object's own boundary or surface is no contact
    if element_c(t, p.x) >= f.factor * c_min[e]:
        return
    if owners_gap(t, f.owner, p.x) > CONTACT_GAP_RATIO * smallest_height(t, p.x):
        return  # pressed across one object's own fold, not between its owners (a far vertex of another's rides along)
    momentum = wp.vec3(0.0)
    mass = float(0.0)
    v_kin = wp.vec3(0.0)
    n_kin = float(0.0)
    for k in range(wp.static(len(t))):
        w = p.inv_mass[t[k]]
        if w == 0.0:
            v_kin += p.v[t[k]]
            n_kin += 1.0
        else:
            momentum += p.v[t[k]] / w
            mass += 1.0 / w
    f.target[e] = contact_target(momentum, mass, v_kin, n_kin)
    f.contact[e] = wp.where(n_kin > 0.0, 2, 1)


@wp.kernel
def damp_air_contacts(elements: wp.array(dtype=Any), f: Friction, p: Particles):
    """Per particle: its pulls toward its pressed air elements' targets, into p.delta / p.count (viscous) and
    p.dv_coulomb / p.count_coulomb (Coulomb), applied by integrate.apply_jacobi_deltas on v."""
    damp_particle(wp.tid(), elements, f, p)


@wp.func
def damp_particle(i: int, elements: wp.array(dtype=Any), f: Friction, p: Particles):
    """Particle i of damp_air_contacts: its pulls toward its pressed air elements' targets."""
    acc = wp.vec3(0.0)
    n = int(0)
    acc_kin = wp.vec3(0.0)  # the Coulomb parts against kinematic geometry (contact kind 2) and between objects (1)
    stick_kin = wp.vec3(0.0)  # kind 2's tangential velocities relative to their targets: what sticking would remove
    n_kin = int(0)
    acc_obj = wp.vec3(0.0)
    n_obj = int(0)
    if p.inv_mass[i] > 0.0:
        for j in range(f.rows.start[i], f.rows.start[i + 1]):
            code = f.rows.codes[j]
            if code < 0:
                continue  # a free slot of a row (rows with room for device flips, incidence.py)
            e = code // 4
            kind = f.contact[e]
            if kind == 0:
                continue
            rel = f.target[e] - p.v[i]
            c = wp.vec3(0.0)
            mu_inv_dt = wp.where(kind == 2, f.mu_inv_dt, f.mu_objects_inv_dt)  # against kinematic geometry, or between objects
            if mu_inv_dt > 0.0:
                normal = element_grad(elements[e], code - 4 * e, p.x)
                if wp.length(normal) > 0.0:
                    if kind == 2:  # the load: the air's net push of the vertex by elements of its kind (module docstring)
                        c = coulomb_part(rel, normal, mu_inv_dt, wp.length(p.push[i]))
                        acc_kin += c
                        stick_kin += tangential_part(rel, normal)
                        n_kin += 1
                    else:
                        c = coulomb_part(rel, normal, mu_inv_dt, wp.length(p.net_push[i]))
                        acc_obj += c
                        n_obj += 1
            acc += (rel - c) * f.strength
            n += 1
    p.delta[i] = acc
    p.count[i] = n
    p.dv_coulomb[i] = coulomb_sum(acc_kin, stick_kin, n_kin, acc_obj, n_obj)
    p.count_coulomb[i] = wp.where(n_kin + n_obj > 0, 1, 0)


@wp.func
def coulomb_sum(acc_kin: wp.vec3, stick_kin: wp.vec3, n_kin: int, acc_obj: wp.vec3, n_obj: int):
    """A vertex's Coulomb change of velocity: the mean part against kinematic geometry plus the mean part between
    objects. Averaged together, the elements of the cloth or body on top diluted the collider's friction of a
    vertex in both kinds (the under cloth on an inclined plane felt 0.75 mu: docs/LIMITS.md). Both means are of
    the velocity before the change; where they point the same way the sum could carry the vertex past the
    collider's velocity, so its part along the mean tangential velocity relative to the collider (``stick_kin``
    over n_kin) is held to that velocity's length."""
    c = wp.vec3(0.0)
    if n_kin > 0:
        c = acc_kin / float(n_kin)
    if n_obj > 0:
        c = c + acc_obj / float(n_obj)
        reach = wp.length(stick_kin) / float(wp.max(n_kin, 1))
        if reach > 0.0:
            towards = stick_kin / (reach * float(n_kin))
            along = wp.dot(c, towards)
            if along > reach:
                c = c - towards * (along - reach)
    return c
