import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from airmesh_warp.errors import InputError
from airmesh_warp.geometry.predicates import (
    insphere,
    insphere_exact,
    insphere_np,
    orient3d,
    orient3d_exact,
    orient3d_np,
)
from airmesh_warp.geometry.tetrahedralize import (
    _FACE_LIST,
    _FlipMesh,
    _skey,
    _tet_face_keys,
    air_region_tets,
    boundary_faces,
    check_conforming,
    conform,
    delaunay_tets,
    layered_tets,
    mesh_report,
    orient_tets,
    shell_tets,
)
from grids import grid_sheet


def stack(n, layers, gap):
    pts, tris = grid_sheet(n)
    P = np.concatenate([pts + [0.0, gap * k, 0.0] for k in range(layers)])
    ids = [np.arange(n * n) + n * n * k for k in range(layers)]
    return P, ids, tris


def volume(P, T):
    a, b, c, d = (P[T[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a).sum() / 6.0


# ----------------------------------------------------------------------------- predicates


def test_predicate_conventions():
    a, b, c, d = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    assert orient3d(a, b, c, d) == 1 and orient3d(a, c, b, d) == -1
    assert orient3d(a, b, c, (0.3, 0.3, 0.0)) == 0
    assert insphere(a, b, c, d, (0.2, 0.2, 0.2)) == 1
    assert insphere(a, b, c, d, (2.0, 2.0, 2.0)) == -1
    assert insphere(a, b, c, d, (1.0, 1.0, 1.0)) == 0  # cube corner: co-spherical
    assert insphere(a, c, b, d, (0.2, 0.2, 0.2)) == -1  # flips with the orientation


def test_predicates_near_degenerate_match_exact():
    rng = np.random.default_rng(0)
    m = 400
    a, b, c = rng.random((3, m, 3))
    w = rng.random((m, 2))
    d = a + w[:, :1] * (b - a) + w[:, 1:] * (c - a)  # on the plane, up to rounding
    d = d + rng.integers(-2, 3, size=(m, 1)) * np.spacing(d)
    s = orient3d_np(a, b, c, d)
    ref = [orient3d_exact(*(x[i].tolist() for x in (a, b, c, d))) for i in range(m)]
    assert s.tolist() == ref
    assert [orient3d(*(x[i] for x in (a, b, c, d))) for i in range(m)] == ref
    # points near the unit sphere around the origin, e near it too
    q = rng.standard_normal((5, m, 3))
    q /= np.linalg.norm(q, axis=2, keepdims=True)
    q[4] *= 1.0 + rng.integers(-2, 3, size=(m, 1)) * 2.0**-52
    s = insphere_np(*q)
    ref = [insphere_exact(*(x[i].tolist() for x in q)) for i in range(m)]
    assert s.tolist() == ref
    assert [insphere(*(x[i] for x in q)) for i in range(m)] == ref


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(-3, 3), min_size=15, max_size=15), st.sampled_from([1.0, 1e-3, 0.1, 1e7]))
def test_predicates_integer_grid_degeneracies(coords, scale):
    pts = [tuple(float(v) * scale for v in coords[i : i + 3]) for i in range(0, 15, 3)]
    assert orient3d(*pts[:4]) == orient3d_exact(*pts[:4])
    assert insphere(*pts) == insphere_exact(*pts)


# ----------------------------------------------------------------------------- layered


def test_layered_stack_is_valid_and_conforming():
    P, ids, tris = stack(5, 5, 0.7)
    T = layered_tets(ids, tris, P)
    assert T.dtype == np.int32 and T.shape == (3 * 4 * len(tris), 4)
    rep = mesh_report(P, T)
    assert rep["ok"]
    all_tris = np.concatenate([tris + 25 * k for k in range(5)])
    assert len(check_conforming(T, all_tris)) == 0
    # the tets tile the slab exactly: 4 x 4 x (4 * 0.7)
    assert volume(P, T) == pytest.approx(16 * 4 * 0.7)
    # boundary = top + bottom sheets + 4 sides (each side: 4 gaps x 4 quads x 2 triangles)
    assert len(rep["boundary_faces"]) == 2 * len(tris) + 4 * 4 * 4 * 2


def test_layered_random_ids_and_shuffled_layers_stay_conforming():
    rng = np.random.default_rng(3)
    pts, tris = grid_sheet(6)
    perm = rng.permutation(4 * 36)  # arbitrary global numbering
    P = np.zeros((4 * 36, 3))
    ids = []
    for k in range(4):
        g = perm[36 * k : 36 * (k + 1)]
        P[g] = pts + [0.0, 0.5 * k, 0.0] + 0.02 * rng.standard_normal((36, 3))
        ids.append(g)
    T = layered_tets(ids, tris, P)
    assert mesh_report(P, T)["ok"]
    all_tris = np.concatenate([ids[k][tris] for k in range(4)])
    assert len(check_conforming(T, all_tris)) == 0


def test_shell_and_errors():
    pts, tris = grid_sheet(3)
    P = np.concatenate([pts, pts + [0.0, 0.2, 0.0]])
    T = shell_tets(np.arange(9), np.arange(9, 18), tris, P)
    assert mesh_report(P, T)["ok"] and len(T) == 3 * len(tris)
    flat = np.concatenate([pts, pts])  # zero gap: flat prisms
    with pytest.raises(InputError):
        shell_tets(np.arange(9), np.arange(9, 18), tris, flat)
    with pytest.raises(InputError):
        layered_tets([np.arange(9)], tris)
    with pytest.raises(InputError):
        layered_tets([np.arange(9), np.arange(9)], tris)  # shared ids


def test_orient_tets_flips_and_rejects_flat():
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]], dtype=float)
    T = orient_tets(P, [[0, 2, 1, 3]])
    assert orient3d(*P[T[0]]) == 1
    with pytest.raises(InputError, match="zero volume"):
        orient_tets(P, [[0, 1, 2, 4]])


# ----------------------------------------------------------------------------- Delaunay


def test_delaunay_random_empty_sphere_and_deterministic():
    rng = np.random.default_rng(5)
    X = rng.random((60, 3))
    T = delaunay_tets(X)
    assert mesh_report(X, T)["ok"]
    assert np.array_equal(T, delaunay_tets(X))
    # empty circumsphere: no input point strictly inside any tet's sphere
    m = len(T)
    for v in range(len(X)):
        s = insphere_np(X[T[:, 0]], X[T[:, 1]], X[T[:, 2]], X[T[:, 3]], np.repeat(X[v : v + 1], m, 0))
        assert not np.any(s > 0)
    # boundary is convex: no point in front of a boundary face
    for f in boundary_faces(T):
        s = orient3d_np(*(np.repeat(X[f[i] : f[i] + 1], len(X), 0) for i in range(3)), X)
        assert not np.any(s > 0)


def test_delaunay_regular_grid_cospherical():
    g = np.stack(np.meshgrid(*[np.arange(4.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    T = delaunay_tets(g * 0.1)
    rep = mesh_report(g, T)
    assert rep["ok"]
    assert volume(g, T) == pytest.approx(27.0)  # fills the cube, no slivers, no holes


def test_delaunay_tie_broken_grid_fills_the_cube():
    """With ties broken symbolically, the Delaunay mesh of a regular grid (every cube's 8 corners co-spherical)
    is that of the perturbed points: no tet negative on the real ones, but some flat, still filling the cube."""
    g = np.stack(np.meshgrid(*[np.arange(4.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    T = delaunay_tets(g, tie_break=True)
    assert np.array_equal(T, delaunay_tets(g, tie_break=True))
    six = np.einsum("ij,ij->i", np.cross(g[T[:, 1]] - g[T[:, 0]], g[T[:, 2]] - g[T[:, 0]]), g[T[:, 3]] - g[T[:, 0]])
    assert six.min() == 0.0 and volume(g, T) == pytest.approx(27.0)
    rep = mesh_report(g, T)
    assert len(rep["overshared"]) == 0 and len(rep["same_orientation"]) == 0


def test_delaunay_rejects_bad_input():
    with pytest.raises(InputError, match="duplicate"):
        delaunay_tets(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0]], float))
    with pytest.raises(InputError, match="coplanar"):
        delaunay_tets(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0]], float))


# ----------------------------------------------------------------------------- conform


@pytest.mark.parametrize("apexes, tri, tets_before, tets_after", [
    # u, v close to the triangle on opposite sides: Delaunay takes the 3 tets around edge uv, a 3-2 flip the face
    ([[0.5, 0.5, 0.1], [0.5, 0.5, -0.1]], [0, 1, 2], 3, 2),
    # required triangle (3, 4, 0): its edge 3-4 crosses face (0, 1, 2), a 2-3 flip makes the edge
    ([[0.5, 0.5, 1.5], [0.5, 0.5, -1.5]], [3, 4, 0], 2, 3),
], ids=["face_by_3_2_flip", "edge_by_2_3_flip"])
def test_conform_recovers_by_one_flip(apexes, tri, tets_before, tets_after):
    P = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], *apexes], float)
    T = delaunay_tets(P)
    tri = np.array([tri])
    assert len(T) == tets_before and len(check_conforming(T, tri)) == 1
    T2 = conform(P, T, tri)
    assert len(T2) == tets_after and len(check_conforming(T2, tri)) == 0 and mesh_report(P, T2)["ok"]


def test_conform_never_returns_nonconforming():
    rng = np.random.default_rng(7)
    P, ids, tris = stack(6, 2, 0.3)
    P = P + 0.05 * rng.standard_normal(P.shape) * [1.0, 0.1, 1.0]
    all_tris = np.concatenate([tris + 36 * k for k in range(2)])
    T = delaunay_tets(P)
    try:
        T2 = conform(P, T, all_tris)
    except InputError as e:
        assert "object triangles could not be recovered as air-mesh faces" in str(e)
    else:
        assert len(check_conforming(T2, all_tris)) == 0 and mesh_report(P, T2)["ok"]


def test_conform_unrecoverable_raises():
    # a required triangle whose vertices are not even in the mesh's tets cannot be recovered
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [5, 5, 5]], float)
    T = np.array([[0, 1, 2, 3]])
    with pytest.raises(InputError, match="1 of 1 object triangles"):
        conform(P, T, np.array([[0, 1, 4]]))


# ----------------------------------------------------------------------------- region


def test_air_region_drops_corner_only_tets():
    P, ids, tris = stack(3, 2, 0.5)
    n = len(P)
    corners = np.array([[x, y, z] for x in (-1, 3) for y in (-1, 1.5) for z in (-1, 3)], float)
    X = np.concatenate([P, corners])
    T = delaunay_tets(X)
    R = air_region_tets(T, n)
    assert len(R) <= len(T)
    assert np.all((R < n).sum(axis=1) >= 1)
    assert np.all((air_region_tets(T, n, min_particle_vertices=2) < n).sum(axis=1) >= 2)
    dropped = T[(T < n).sum(axis=1) == 0]
    assert len(R) + len(dropped) == len(T)


@given(st.lists(st.integers(0, 10**6), min_size=4, max_size=4, unique=True))
def test_tet_face_keys_are_the_sorted_faces(tv):
    assert _tet_face_keys(tuple(tv)) == tuple(_skey([tv[i] for i in f]) for f in _FACE_LIST)


def _incidence_is_consistent(mesh) -> bool:
    alive = [k for k, a in enumerate(mesh.alive) if a]
    faces = {}
    for k in alive:
        assert mesh.FK[k] == _tet_face_keys(mesh.T[k])
        for key in mesh.FK[k]:
            faces.setdefault(key, set()).add(k)
    verts = [set() for _ in mesh.vert]
    for k in alive:
        for v in mesh.T[k]:
            verts[v].add(k)
    return dict(mesh.face) == faces and mesh.vert == verts


def test_flips_keep_incidence_and_never_destroy_a_protected_face():
    """The flip mesh's face keys and incidence stay those of its live tets through flips; an edge removal that
    would destroy a protected face (one through the edge) is refused, where the same removal unprotected is done."""
    x = np.random.default_rng(5).random((60, 3))
    tets = delaunay_tets(x).astype(np.int64)
    mesh = _FlipMesh(x, tets, set())
    interior = sorted(key for key, ts in mesh.face.items() if len(ts) == 2)
    bnd, inner = mesh._sides(sorted(mesh.face[interior[0]]))
    assert inner == {interior[0]} and len(bnd) == 6 and all(_skey(f) == key for key, f in bnd.items())
    done = 0
    for key in interior:
        for u, v in ((key[0], key[1]), (key[1], key[2]), (key[0], key[2])):
            protected = _FlipMesh(x, tets, {key})
            assert not protected.flip_edge(u, v) and key in protected.face
            free = _FlipMesh(x, tets, set())
            if free.flip_edge(u, v):
                assert key not in free.face and _incidence_is_consistent(free) and mesh_report(x, free.tets())["ok"]
                done += 1
        if done >= 3:
            break
    assert done >= 3
