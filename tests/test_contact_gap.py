"""Which pressed air element is a contact of its owners (kernels/friction.py owners_gap, smallest_height), against
float64 references, and a curtain dropped on a floor: its folds are pressed beside the floor's far corners, which
must not hold it up."""

import numpy as np
import warp as wp
from floor_scenes import cloth_on_floor_file

from airmesh_warp.kernels import friction as fk


@wp.kernel
def eval_tets(x: wp.array(dtype=wp.vec3), owner: wp.array(dtype=wp.int32), gap: wp.array(dtype=float), low: wp.array(dtype=float)):
    e = wp.tid()
    t = wp.vec4i(4 * e, 4 * e + 1, 4 * e + 2, 4 * e + 3)
    gap[e] = fk.owners_gap(t, owner, x)
    low[e] = fk.smallest_height(t, x)


@wp.kernel
def eval_triangles(x: wp.array(dtype=wp.vec3), owner: wp.array(dtype=wp.int32), gap: wp.array(dtype=float), low: wp.array(dtype=float)):
    e = wp.tid()
    t = wp.vec3i(3 * e, 3 * e + 1, 3 * e + 2)
    gap[e] = fk.owners_gap(t, owner, x)
    low[e] = fk.smallest_height(t, x)


def point_plane(p, a, b, c):
    n = np.cross(b - a, c - a)
    return abs(np.dot(p - a, n)) / np.linalg.norm(n)


def line_line(a, b, c, d):
    n = np.cross(b - a, d - c)
    return abs(np.dot(c - a, n)) / np.linalg.norm(n)


def point_line(p, a, b):
    u = (b - a) / np.linalg.norm(b - a)
    r = p - a
    return np.linalg.norm(r - u * np.dot(r, u))


def tet_reference(P, o):
    """(owners' gap, smallest height) in float64 by the definitions: distances of vertices to opposite faces'
    planes and of edges to opposite edges' lines; the gap is the one between the owners' parts (0: 3+ owners)."""
    faces = [(1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2)]
    pairs = [((0, 1), (2, 3)), ((0, 2), (1, 3)), ((0, 3), (1, 2))]
    heights = [point_plane(P[k], *P[list(f)]) for k, f in enumerate(faces)]
    cross = [line_line(P[i], P[j], P[k], P[m]) for (i, j), (k, m) in pairs]
    gap = 0.0
    for k, f in enumerate(faces):
        if len({o[i] for i in f}) == 1 and o[k] != o[f[0]]:
            gap = heights[k]
    for n, ((i, j), (k, m)) in enumerate(pairs):
        if o[i] == o[j] and o[k] == o[m] and o[i] != o[k]:
            gap = cross[n]
    return gap, min(heights + cross)


def triangle_reference(P, o):
    heights = [point_line(P[k], P[(k + 1) % 3], P[(k + 2) % 3]) for k in range(3)]
    gap = 0.0
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        if o[i] == o[j] and o[k] != o[i]:
            gap = heights[k]
    return gap, min(heights)


def run(kernel, P, owners, per):
    n = len(P) // per
    gap, low = wp.zeros(n, dtype=float, device="cpu"), wp.zeros(n, dtype=float, device="cpu")
    wp.launch(kernel, n, inputs=[wp.array(P.astype(np.float32), dtype=wp.vec3, device="cpu"),
                                 wp.array(owners.astype(np.int32), device="cpu"), gap, low], device="cpu")
    return gap.numpy(), low.numpy()


def test_tet_gap_and_smallest_height_match_float64_distances():
    rng = np.random.default_rng(3)
    n = 400
    P = rng.normal(size=(n, 4, 3))
    P[: n // 4, 3] = P[: n // 4, :3].mean(axis=1) + rng.normal(size=(n // 4, 3)) * 1e-2  # nearly flat ones too
    owners = rng.integers(0, 3, size=(n, 4))
    gap, low = run(eval_tets, P.reshape(-1, 3), owners.reshape(-1), 4)
    ref = np.array([tet_reference(P[e], owners[e]) for e in range(n)])
    assert (ref[:, 0] > 0).sum() > n // 3 and (ref[:, 0] == 0).sum() > n // 10  # both kinds of split drawn
    np.testing.assert_allclose(gap, ref[:, 0], rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(low, ref[:, 1], rtol=2e-4, atol=1e-6)


def test_triangle_gap_and_smallest_height_match_float64_distances():
    rng = np.random.default_rng(4)
    n = 300
    P = np.concatenate([rng.normal(size=(n, 3, 2)), np.zeros((n, 3, 1))], axis=2)
    owners = rng.integers(0, 3, size=(n, 3))
    gap, low = run(eval_triangles, P.reshape(-1, 3), owners.reshape(-1), 3)
    ref = np.array([triangle_reference(P[e], owners[e]) for e in range(n)])
    np.testing.assert_allclose(gap, ref[:, 0], rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(low, ref[:, 1], rtol=2e-4, atol=1e-6)


def test_a_vertex_pressed_onto_a_face_is_a_contact_a_fold_beside_a_far_corner_is_not():
    floor = np.array([[0.0, 0, 0], [0.2, 0, 0], [0.1, 0, 0.17]])
    cloth_on_floor = np.array([[[0.1, 0.004, 0.06], *floor]])  # a cloth vertex 4 mm over a floor triangle
    a, b, c = [0.0, 0.3, 0.0], [0.04, 0.3, 0.0], [0.02, 0.303, 0.005]  # three cloth vertices of two folds 3 mm apart
    fold = np.array([[[1.0, -0.1, 1.0], a, b, c]])  # and the floor's corner a metre away
    P = np.concatenate([cloth_on_floor, fold]).reshape(-1, 3)
    owners = np.array([[0, 1, 1, 1], [1, 0, 0, 0]]).reshape(-1)
    gap, low = run(eval_tets, P, owners, 4)
    assert gap[0] <= fk.CONTACT_GAP_RATIO * low[0]
    assert gap[1] > 10.0 * fk.CONTACT_GAP_RATIO * low[1]


def curtain_scene(tmp_path, n=12, size=0.5):
    """A square cloth hung upright, slightly waved, 5 cm over a floor slab (a scene file, as a user writes one)."""
    xs = np.linspace(-size / 2, size / 2, n + 1)
    v = [(x, 0.05 + j / n * size, 0.03 * np.sin((0.05 + j / n * size) * 9) + 0.01 * np.sin(x * 7)) for j in range(n + 1) for x in xs]
    f = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            f += [(a, a + 1, a + n + 2), (a, a + n + 2, a + n + 1)] if (i + j) % 2 == 0 else [(a, a + 1, a + n + 1), (a + 1, a + n + 2, a + n + 1)]
    return cloth_on_floor_file(tmp_path, "curtain_drop", v, f, 60)


def test_a_curtain_dropped_on_a_floor_folds_down_instead_of_standing_on_its_folds(tmp_path):
    """The floor's corners are a vertex of many tets whose other three are the curtain's, across two of its folds:
    pressed as the folds close, they were taken for contacts with the floor and their friction pulled the folds
    toward the floor's velocity, 0, so the curtain stood on them for seconds (here its top 0.21 m from frame 60 on; 0.07
    m once they are not)."""
    from airmesh_warp import Simulation, load_scene

    scene = load_scene(curtain_scene(tmp_path))
    sim = Simulation(scene, scene.resolve({"frames": 75}), device="cpu")
    sim.run(75)
    assert all(m.intersections == 0 and m.inverted == 0 for m in sim.history)
    top = float(sim.positions()[:, 1][sim.model.objects[0].indices].max())
    assert top < 0.12, top
