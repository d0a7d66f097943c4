"""Kernels of the PBD loop around the constraint solve: drive, predict, kinematics, velocities."""

import warp as wp

from .particle_state import FREE_PUSH, KINEMATIC_PUSH, Particles, Rows


@wp.struct
class Drivers:
    """The spin drivers: driver b spins particles [start[b], start[b] + count[b]) at omega[b] [rad/s], pulling
    their velocities by the fraction strength[b] a substep."""

    start: wp.array(dtype=wp.int32)  # empty without spin drivers
    count: wp.array(dtype=wp.int32)
    omega: wp.array(dtype=wp.float32)
    strength: wp.array(dtype=wp.float32)


@wp.struct
class Kinematics:
    """The scripted particles: entry k places particle[k] at its body's (body[k]) transform of local[k]; xforms[s, b]
    is body b's transform at substep s."""

    particle: wp.array(dtype=wp.int32)  # empty without scripted colliders
    local: wp.array(dtype=wp.vec3)
    body: wp.array(dtype=wp.int32)
    xforms: wp.array2d(dtype=wp.transform)


@wp.kernel
def drive_spin(drv: Drivers, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3)):
    """Scripted driver: pulls a body's velocities toward a rigid spin about its centroid [rad/s].

    The driver acts on velocities only, so the air constraints still decide where particles may go:
    a locked air mesh stops the body however hard it is driven.
    """
    drive_body(wp.tid(), drv, x, v)


@wp.func
def drive_body(b: int, drv: Drivers, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3)):
    """Body b of drive_spin."""
    start = drv.start[b]
    n = drv.count[b]
    c = wp.vec3(0.0)
    vc = wp.vec3(0.0)
    for k in range(n):
        c += x[start + k]
        vc += v[start + k]
    c = c / float(n)
    vc = vc / float(n)
    w = drv.omega[b]
    s = drv.strength[b]
    for k in range(n):
        r = x[start + k] - c
        target = vc + wp.vec3(-w * r[1], w * r[0], 0.0)
        v[start + k] = v[start + k] + s * (target - v[start + k])


@wp.kernel
def predict_positions(p: Particles, gravity: wp.vec3, damping: float, dt: float):
    """x_prev = x; v += g dt (damped); x += v dt. Kinematic particles (w = 0) keep v."""
    predict_particle(wp.tid(), p, gravity, damping, dt)


@wp.func
def predict_particle(i: int, p: Particles, gravity: wp.vec3, damping: float, dt: float):
    """Particle i of predict_positions."""
    p.x_prev[i] = p.x[i]
    if p.inv_mass[i] > 0.0:
        vi = (p.v[i] + gravity * dt) * wp.max(0.0, 1.0 - damping * dt)
        p.v[i] = vi
        p.x[i] = p.x[i] + vi * dt


@wp.kernel
def apply_kinematics(kin: Kinematics, substep: int, x: wp.array(dtype=wp.vec3)):
    """Places each scripted particle at its body's transform for this substep."""
    place_kinematic(wp.tid(), kin, substep, x)


@wp.func
def place_kinematic(k: int, kin: Kinematics, substep: int, x: wp.array(dtype=wp.vec3)):
    """Scripted particle k of apply_kinematics."""
    x[kin.particle[k]] = wp.transform_point(kin.xforms[substep, kin.body[k]], kin.local[k])


@wp.kernel
def update_velocities(p: Particles, inv_dt: float):
    """v = (x - x_prev) / dt: the PBD velocity update."""
    update_velocity(wp.tid(), p, inv_dt)


@wp.func
def update_velocity(i: int, p: Particles, inv_dt: float):
    p.v[i] = (p.x[i] - p.x_prev[i]) * inv_dt


@wp.kernel
def apply_jacobi_deltas(
    delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
    relaxation: float,
    x: wp.array(dtype=wp.vec3),
):
    """Jacobi: x += relaxation * (sum of corrections) / (number of constraints that moved x); then clear."""
    apply_delta(wp.tid(), delta, count, relaxation, x)


@wp.func
def apply_delta(i: int, delta: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), relaxation: float, x: wp.array(dtype=wp.vec3)):
    """Particle i of apply_jacobi_deltas."""
    n = count[i]
    if n > 0:
        x[i] = x[i] + delta[i] * (relaxation / float(n))
        delta[i] = wp.vec3(0.0)
        count[i] = 0


@wp.kernel
def apply_air_deltas(
    delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
    relaxation: float,
    net_sweep: wp.array(dtype=wp.vec3),
    net_push: wp.array(dtype=wp.vec3),
    push_sweep: wp.array(dtype=wp.vec3),
    push: wp.array(dtype=wp.vec3),
    x: wp.array(dtype=wp.vec3),
):
    """Jacobi's apply of an air sweep where Coulomb friction records the pushes: apply_jacobi_deltas, the sweep's
    pushes taken first (take_net_push)."""
    i = wp.tid()
    take_net_push(i, count, relaxation, net_sweep, net_push, push_sweep, push)
    apply_delta(i, delta, count, relaxation, x)


@wp.kernel
def take_net_pushes(count: wp.array(dtype=wp.int32), relaxation: float, net_sweep: wp.array(dtype=wp.vec3), net_push: wp.array(dtype=wp.vec3),
                    push_sweep: wp.array(dtype=wp.vec3), push: wp.array(dtype=wp.vec3)):
    """take_net_push of every particle, before apply_chebyshev_deltas (which clears the counts); the solver passes
    relaxation times the blend weight omega, the part of the sweep's move that the blend keeps (docs/LIMITS.md)."""
    take_net_push(wp.tid(), count, relaxation, net_sweep, net_push, push_sweep, push)


@wp.func
def take_net_push(i: int, count: wp.array(dtype=wp.int32), relaxation: float, net_sweep: wp.array(dtype=wp.vec3), net_push: wp.array(dtype=wp.vec3),
                  push_sweep: wp.array(dtype=wp.vec3), push: wp.array(dtype=wp.vec3)):
    """Jacobi: adds to particle i's net push (between free objects: constraints.record_push; empty ``net_sweep``: none) and push
    (against kinematic geometry) the part of the air sweep's corrections that the apply moves it by,
    relaxation / count of their sums (apply_delta), and clears the sweep's sums. Recorded before that average, a
    cloth vertex in a dozen pressed tets counted its load about count / relaxation times (docs/LIMITS.md, the
    inclined plane)."""
    n = count[i]
    if n > 0:
        share = relaxation / float(n)
        if net_sweep.shape[0] > 0:
            net_push[i] = net_push[i] + net_sweep[i] * share
            net_sweep[i] = wp.vec3(0.0)
        push[i] = push[i] + push_sweep[i] * share
        push_sweep[i] = wp.vec3(0.0)


@wp.kernel
def apply_chebyshev_deltas(
    delta: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=wp.int32),
    relaxation: float,
    omega: float,
    last: wp.array(dtype=wp.vec3),
    older: wp.array(dtype=wp.vec3),
    x: wp.array(dtype=wp.vec3),
):
    """Jacobi with Chebyshev acceleration, the last apply of a sweep: x += relaxation * (mean correction) as
    apply_jacobi_deltas, then x = chebyshev_blend(x, older, omega) (omega = 1: x as it is, no rounding); ``older``
    (the sweep before last's result) <- ``last`` <- x."""
    i = wp.tid()
    apply_delta(i, delta, count, relaxation, x)
    xi = x[i]
    if omega != 1.0:
        xi = chebyshev_blend(xi, older[i], omega)
        x[i] = xi
    older[i] = last[i]
    last[i] = xi


@wp.func
def chebyshev_blend(x_new: wp.vec3, x_older: wp.vec3, omega: float):
    """Wang 2015 eq. 8: q(k+1) = omega (q^(k+1) - q(k-1)) + q(k-1), from the sweep's plain result q^(k+1) and the
    accelerated iterate two sweeps back."""
    return x_older + omega * (x_new - x_older)


def chebyshev_omegas(sweeps: int, rho: float, start: int) -> list[float]:
    """The blend weights of a Chebyshev sequence of ``sweeps`` sweeps (Wang 2015 eq. 11): 1 for the first
    ``start`` (plain), 2 / (2 - rho^2) for the next, then omega(k+1) = 4 / (4 - rho^2 omega(k)); float64."""
    omegas = []
    for k in range(sweeps):
        if k < start:
            omegas.append(1.0)
        elif k == start:
            omegas.append(2.0 / (2.0 - rho * rho))
        else:
            omegas.append(4.0 / (4.0 - rho * rho * omegas[-1]))
    return omegas


@wp.kernel
def gather_corrections(rows: Rows, stored: wp.array(dtype=wp.vec3), stored_count: wp.array(dtype=wp.int32), p: Particles):
    """Deterministic Jacobi: particle i adds the corrections its constraints stored for it (move_particle with
    accumulate = 2) in its incidence rows' order (constraint ids ascending) to p.delta / p.count, then clears
    them; a non-empty ``p.push`` (the air, with Coulomb friction) also sums the ones marked against kinematic
    geometry, and a non-empty ``p.net_push`` those marked between free objects (constraints.record_push). The
    sums are the same on every run and device, and on the CPU the same as the atomic scatter's."""
    i = wp.tid()
    for j in range(rows.start[i], rows.start[i + 1]):
        code = rows.codes[j]
        if stored_count[code] != 0:
            p.delta[i] = p.delta[i] + stored[code]
            p.count[i] = p.count[i] + 1
            if p.push.shape[0] > 0 and stored_count[code] == KINEMATIC_PUSH:  # an element with a kinematic vertex (constraints.record_push)
                p.push[i] = p.push[i] + stored[code]
            if p.net_push.shape[0] > 0 and stored_count[code] == FREE_PUSH:  # a free objects' element
                p.net_push[i] = p.net_push[i] + stored[code]
            stored[code] = wp.vec3(0.0)
            stored_count[code] = 0


@wp.kernel
def kinematic_frame_velocities(
    kin: Kinematics, xform_end: wp.array(dtype=wp.transform), x: wp.array(dtype=wp.vec3), inv_frame_dt: float, v: wp.array(dtype=wp.vec3),
):
    """Each scripted particle's mean velocity over the coming frame: from where it is to where its body's
    transform at the frame's end (``xform_end``; kin.xforms is not read) puts it (for the substep bound)."""
    k = wp.tid()
    p = kin.particle[k]
    v[p] = (wp.transform_point(xform_end[kin.body[k]], kin.local[k]) - x[p]) * inv_frame_dt
