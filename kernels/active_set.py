"""Kernels of the air active set (see airmesh_warp/active_air.py): which air elements a substep must sweep.

Each particle has a ``reach``: how far it is expected to move in a substep. At the start of a substep
every air element is marked *active* unless it keeps C >= c_min however its vertices move within the
largest reach of the four (air_*_reach_bound); the active ones are compacted, region by region, into a
list that the air kernels walk instead of all elements. At the end of the substep each particle's
displacement is measured: if one exceeded its reach, the substep *overflowed* and one repair sweep over
all elements follows; either way each reach follows its particle's measured displacement.
"""

import warp as wp

from .geometry import air_tet_c, air_tet_reach_bound, air_triangle_c, air_triangle_reach_bound

# float32 rounding of C, relative to the product of the edge lengths: kept out of the guarantee
ROUNDING = wp.constant(1.0e-5)


@wp.kernel
def mark_active_air_triangles(
    tris: wp.array(dtype=wp.vec3i),
    c_min: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    reach: wp.array(dtype=wp.float32),
    flags: wp.array(dtype=wp.int32),
):
    e = wp.tid()
    t = tris[e]
    p1 = x[t[0]]
    p2 = x[t[1]]
    p3 = x[t[2]]
    d = wp.max(reach[t[0]], wp.max(reach[t[1]], reach[t[2]]))
    margin = air_triangle_reach_bound(p1, p2, p3, d) + ROUNDING * wp.length(p2 - p1) * wp.length(p3 - p1)
    flags[e] = wp.where(air_triangle_c(p1, p2, p3) - margin < c_min[e], 1, 0)


@wp.kernel
def mark_active_air_tets(
    tets: wp.array(dtype=wp.vec4i),
    c_min: wp.array(dtype=wp.float32),
    x: wp.array(dtype=wp.vec3),
    reach: wp.array(dtype=wp.float32),
    flags: wp.array(dtype=wp.int32),
):
    e = wp.tid()
    t = tets[e]
    p1 = x[t[0]]
    p2 = x[t[1]]
    p3 = x[t[2]]
    p4 = x[t[3]]
    rounding = ROUNDING * wp.length(p2 - p1) * wp.length(p3 - p1) * wp.length(p4 - p1)
    d = wp.max(wp.max(reach[t[0]], reach[t[1]]), wp.max(reach[t[2]], reach[t[3]]))
    margin = air_tet_reach_bound(p1, p2, p3, p4, d) + rounding
    flags[e] = wp.where(air_tet_c(p1, p2, p3, p4) - margin < c_min[e], 1, 0)


@wp.kernel
def compact_active(
    order: wp.array(dtype=wp.int32),
    offset: int,
    serial_count: int,
    slot: int,
    flags: wp.array(dtype=wp.int32),
    active: wp.array(dtype=wp.int32),
    active_count: wp.array(dtype=wp.int32),
):
    """Appends the flagged elements of order[offset:offset+n] to active[offset:], counting in active_count[slot].

    Launched like the constraint kernels (one thread per element, or dim = 1 with serial_count = n): one
    thread, or Warp's CPU backend, keeps the order; parallel CUDA threads within a Gauss-Seidel color do not,
    which cannot change the result (no two elements of a color share a particle).
    """
    tid = wp.tid()
    n = wp.max(serial_count, 1)
    for k in range(n):
        e = order[offset + tid + k]
        if flags[e] != 0:
            j = wp.atomic_add(active_count, slot, 1)
            active[offset + j] = e


@wp.kernel
def snapshot_positions(x: wp.array(dtype=wp.vec3), x_ref: wp.array(dtype=wp.vec3), overflow: wp.array(dtype=wp.int32)):
    i = wp.tid()
    x_ref[i] = x[i]
    if i == 0:
        overflow[0] = 0


@wp.kernel
def check_displacements(
    x: wp.array(dtype=wp.vec3),
    x_ref: wp.array(dtype=wp.vec3),
    floor: float,
    safety: float,
    decay: float,
    reach: wp.array(dtype=wp.float32),
    overflow: wp.array(dtype=wp.int32),
):
    """Flags an overflow where a particle moved further than its reach; the next reach is safety x this
    displacement, but shrinks by at most ``decay`` per substep (contacts come in bursts), and is at least floor."""
    i = wp.tid()
    moved = wp.length(x[i] - x_ref[i])
    if moved > reach[i]:
        overflow[0] = 1
    reach[i] = wp.max(wp.max(floor, safety * moved), decay * reach[i])


@wp.kernel
def finish_substep(
    overflow: wp.array(dtype=wp.int32),
    region_size: wp.array(dtype=wp.int32),
    active_count: wp.array(dtype=wp.int32),
    repair_limit: wp.array(dtype=wp.int32),
    stats: wp.array(dtype=wp.float64),
):
    """One thread: the repair sweep's sizes (all elements after an overflow, else none); stats = [substeps,
    overflows, active elements summed over substeps]."""
    total = int(0)
    for r in range(region_size.shape[0]):
        total += active_count[r]
        repair_limit[r] = wp.where(overflow[0] != 0, region_size[r], 0)
    stats[0] = stats[0] + wp.float64(1.0)
    if overflow[0] != 0:
        stats[1] = stats[1] + wp.float64(1.0)
    stats[2] = stats[2] + wp.float64(total)
