"""Distances from points to a triangle mesh (the margin of the conforming air mesh)."""

import warp as wp


@wp.kernel
def distance_to_mesh(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), max_dist: float, out: wp.array(dtype=float)):
    """out[i] = the distance from points[i] to the nearest point of the mesh, or max_dist if none is nearer."""
    i = wp.tid()
    q = wp.mesh_query_point_no_sign(mesh, points[i], max_dist)
    d = max_dist
    if q.result:
        d = wp.length(wp.mesh_eval_position(mesh, q.face, q.u, q.v) - points[i])
    out[i] = d


@wp.kernel
def nearest_face(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), max_dist: float, face: wp.array(dtype=wp.int32)):
    """face[i] = the mesh's triangle nearest to points[i], or -1 if none lies within max_dist."""
    i = wp.tid()
    q = wp.mesh_query_point_no_sign(mesh, points[i], max_dist)
    f = int(-1)
    if q.result:
        f = q.face
    face[i] = f
