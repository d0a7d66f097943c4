"""The quality floor on the device (device_flips.DeviceFlips.below_floor): flip rounds of kernels/flips.py that run
only in the replicas whose air quality is below their ``quality_floor``, decided on the device, so that the host
neither waits for the quality nor flips.

``floor_gate`` writes each replica's minimum air quality (the frame metrics' float32 quality) into ``gate``;
``mark_flips_below_floor`` is ``mark_flips`` where gate[r] < floors[r]; ``count_flippable_below_floor`` counts, in
those replicas, the flips that the host remesher's rule still allows (rows with room or not), which tells the host
whether its remesher could do more than the device rounds did.
"""

import warp as wp

from .flips import FlipAir, FlipMesh, legal_gain, mark_flip
from .geometry import triangle_quality

NO_QUALITY = wp.constant(1.0e30)  # above every floor: a replica without air triangles never opens its gate


@wp.kernel
def reset_gate(gate: wp.array(dtype=wp.float32)):
    gate[wp.tid()] = NO_QUALITY


@wp.kernel
def clear_claims(claims: wp.array(dtype=wp.int64)):
    """claims.zero_() as a kernel, whose launch can be recorded (a round's claims start at 0)."""
    claims[wp.tid()] = wp.int64(0)


@wp.kernel
def floor_gate(tris: wp.array(dtype=wp.vec3i), x: wp.array(dtype=wp.vec3), replica_of: wp.array(dtype=wp.int32),
               gate: wp.array(dtype=wp.float32)):
    """gate[r] = the minimum quality of replica r's air triangles (as kernels/metrics.py measures it)."""
    t = wp.tid()
    tri = tris[t]
    wp.atomic_min(gate, replica_of[t], triangle_quality(x[tri[0]], x[tri[1]], x[tri[2]]))


@wp.func
def below_floor(e: int, m: FlipMesh, air: FlipAir, gate: wp.array(dtype=wp.float32), floors: wp.array(dtype=wp.float32)):
    """Edge e's replica (its first triangle's) where that replica has a floor and is below it, else -1."""
    r = air.replica_of[m.edge_triangles[e, 0]]
    if floors[r] > 0.0 and gate[r] < floors[r]:
        return r
    return -1


@wp.kernel
def mark_flips_below_floor(candidates: wp.array(dtype=wp.int32), m: FlipMesh, air: FlipAir, x: wp.array(dtype=wp.vec3),
                           ahead: wp.array(dtype=wp.vec3), flip_quality: float, flip_hysteresis: float,
                           gate: wp.array(dtype=wp.float32), floors: wp.array(dtype=wp.float32),
                           keys: wp.array(dtype=wp.int64), claims: wp.array(dtype=wp.int64)):
    """mark_flips over the candidates of the replicas below their floor (keys[i] = 0 elsewhere)."""
    i = wp.tid()
    if below_floor(candidates[i], m, air, gate, floors) < 0:
        keys[i] = wp.int64(0)
        return
    mark_flip(i, candidates, m, x, ahead, flip_quality, flip_hysteresis, keys, claims)


@wp.kernel
def count_flippable_below_floor(candidates: wp.array(dtype=wp.int32), m: FlipMesh, air: FlipAir, x: wp.array(dtype=wp.vec3),
                                ahead: wp.array(dtype=wp.vec3), flip_quality: float, flip_hysteresis: float,
                                gate: wp.array(dtype=wp.float32), floors: wp.array(dtype=wp.float32),
                                flippable: wp.array(dtype=wp.int32)):
    """flippable[r] += the candidates of replica r (below its floor) that the host remesher would still flip (the
    host flips every legal candidate once the floor calls it, not only the pairs below the floor)."""
    e = candidates[wp.tid()]
    r = below_floor(e, m, air, gate, floors)
    if r < 0:
        return
    gain, c, d = legal_gain(e, m, x, ahead, flip_quality, flip_hysteresis)
    if gain > wp.float64(0.0):
        wp.atomic_add(flippable, r, 1)
