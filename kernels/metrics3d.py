"""The nested-layer order check of 3D scenes: points inside a closed body or on one side of an open
surface. (The 3D air metrics are kernels/metrics.py's, generic over triangles and tets.)"""

import warp as wp


@wp.func
def side_of(mesh: wp.uint64, p: wp.vec3, max_dist: float, closed: int):
    """+1 / -1 where p lies outside / inside a closed mesh (``closed``: its winding number below / above 1/2),
    or on the side of an open surface that its closest point's normal points to / away from; 0 where the
    query finds no point within max_dist."""
    if closed != 0:
        inside = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist, 2.0, 0.5)
        if inside.result:
            return inside.sign
        return 0.0
    near = wp.mesh_query_point_sign_normal(mesh, p, max_dist)
    if near.result:
        return near.sign
    return 0.0


@wp.kernel
def count_pairs_off_side(
    meshes: wp.array(dtype=wp.uint64),
    pair: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3),
    ids: wp.array(dtype=wp.int32),
    expected: wp.array(dtype=wp.float32),
    closed: int,
    max_dist: float,
    count: wp.array(dtype=wp.int32),
):
    """Counts, for every layer pair at once, the points x[ids[k]] not on the side ``expected[k]`` (side_of: +1 /
    -1; 0: not checked) of their pair's surface: probe k belongs to pair[k], whose surface is meshes[pair[k]];
    each pair's count in count[pair[k]]."""
    k = wp.tid()
    if expected[k] != 0.0:
        c = pair[k]
        if side_of(meshes[c], x[ids[k]], max_dist, closed) * expected[k] <= 0.0:
            wp.atomic_add(count, c, 1)


@wp.kernel
def gather_points(x: wp.array(dtype=wp.vec3), ids: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.vec3)):
    """out[k] = x[ids[k]]: a layer's points for its kept surface mesh."""
    k = wp.tid()
    out[k] = x[ids[k]]
