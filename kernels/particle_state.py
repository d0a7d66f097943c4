"""What the kernel modules share of the particles: their state with the solver's per-particle buffers, and
incidence rows (which constraints each particle is in)."""

import warp as wp

# deterministic jacobi's marks of a stored air correction whose push is recorded (constraints.record_push, read by
# integrate.gather_corrections): into ``push`` (against kinematic geometry) or ``net_push`` (between free objects)
KINEMATIC_PUSH = wp.constant(3)
FREE_PUSH = wp.constant(2)


@wp.struct
class Particles:
    """The particles' state and the solver's per-particle buffers."""

    x: wp.array(dtype=wp.vec3)
    v: wp.array(dtype=wp.vec3)
    x_prev: wp.array(dtype=wp.vec3)
    inv_mass: wp.array(dtype=wp.float32)
    push: wp.array(dtype=wp.vec3)  # the air's moves summed as vectors over elements with a kinematic vertex (constraints.record_push); empty without Coulomb friction
    net_push: wp.array(dtype=wp.vec3)  # their vector sum over free objects' elements (constraints.record_push); empty without object_friction
    delta: wp.array(dtype=wp.vec3)  # Jacobi sums (constraints.move_particle), and the friction's pulls
    count: wp.array(dtype=wp.int32)
    dv_coulomb: wp.array(dtype=wp.vec3)  # the friction's Coulomb parts (friction.damp_particle)
    count_coulomb: wp.array(dtype=wp.int32)



@wp.struct
class Rows:
    """Incidence rows (incidence.py): particle i's constraints are ``codes[start[i]:start[i + 1]]``, each code
    e * 4 + slot (constraint e, the particle's slot in it)."""

    start: wp.array(dtype=wp.int32)
    codes: wp.array(dtype=wp.int32)
