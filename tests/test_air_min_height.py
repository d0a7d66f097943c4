"""The air's minimum capped at a height (air_min_height): the largest heights against float64 distances, the
fractions it gives, and a cloth dropped on a floor coming to rest within it instead of at a tenth of its drop."""

import numpy as np

from airmesh_warp.geometry.measures import air_min_fractions, largest_heights


def point_plane(p, a, b, c):
    n = np.cross(b - a, c - a)
    return abs(np.dot(p - a, n)) / np.linalg.norm(n)


def point_line_2d(p, a, b):
    u = (b - a) / np.linalg.norm(b - a)
    r = p - a
    return abs(r[0] * u[1] - r[1] * u[0])


def test_largest_heights_are_the_vertex_across_from_the_smallest_face():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(200, 3))
    tets = np.array([rng.choice(200, 4, replace=False) for _ in range(300)])
    faces = [(1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2)]
    want = []
    for t in tets:
        p = x[t]
        areas = [np.linalg.norm(np.cross(p[b] - p[a], p[c] - p[a])) for a, b, c in faces]
        k = int(np.argmin(areas))
        want.append(point_plane(p[k], *p[list(faces[k])]))
    np.testing.assert_allclose(largest_heights(x, tets), want, rtol=1e-9)
    x2 = np.concatenate([rng.normal(size=(200, 2)), np.zeros((200, 1))], axis=1)
    tris = np.array([rng.choice(200, 3, replace=False) for _ in range(300)])
    want2 = []
    for t in tris:
        p = x2[t, :2]
        lengths = [np.linalg.norm(p[(k + 1) % 3] - p[k]) for k in range(3)]
        k = int(np.argmin(lengths))  # edge k -> k+1; the vertex across is k+2
        want2.append(point_line_2d(p[(k + 2) % 3], p[k], p[(k + 1) % 3]))
    np.testing.assert_allclose(largest_heights(x2, tris), want2, rtol=1e-9)


def test_the_cap_lowers_only_tall_elements_fractions():
    x = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.005], [0, 0, 0.3]], float)
    tets = np.array([[0, 1, 2, 3], [0, 1, 2, 4]])  # 5 mm and 0.3 m over a 1 cm corner
    np.testing.assert_array_equal(air_min_fractions(x, tets, 0.1, 0.0), [0.1, 0.1])
    f = air_min_fractions(x, tets, 0.1, 0.002)
    assert f[0] == 0.1  # a tenth of 5 mm is below 2 mm already
    np.testing.assert_allclose(f[1], 0.002 / 0.3)  # the 0.3 m corner may come within 2 mm


def flat_cloth_scene(tmp_path, n=8, size=0.4, height=0.3):
    """A level cloth 0.3 m over a floor slab (a scene file with the garment defaults)."""
    xs = np.linspace(-size / 2, size / 2, n + 1)
    v = [(a, height, b) for b in xs for a in xs]
    f = [t for j in range(n) for i in range(n) for a in [j * (n + 1) + i] for t in ((a, a + n + 2, a + 1), (a, a + n + 1, a + n + 2))]
    with open(tmp_path / "cloth.obj", "w") as fh:
        fh.writelines("v %.6f %.6f %.6f\n" % p for p in v)
        fh.writelines("f %d %d %d\n" % (t[0] + 1, t[1] + 1, t[2] + 1) for t in f)
    corners = [(x, y, z) for x in (-1, 1) for y in (-0.1, 0.0) for z in (-1, 1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    with open(tmp_path / "floor.obj", "w") as fh:
        fh.writelines("v %g %g %g\n" % p for p in corners)
        fh.writelines("f %d %d %d %d\n" % tuple(k + 1 for k in q) for q in quads)
    path = tmp_path / "flat_drop.toml"
    path.write_text('name = "flat_drop"\ndimension = 3\n[[cloth]]\nname = "cloth"\nmesh = "cloth.obj"\ndensity = 0.2\n'
                    '[[collider]]\nname = "floor"\nmesh = "floor.obj"\n[parameters]\nframes = 45\n')
    return str(path)


def test_a_cloth_dropped_on_a_floor_comes_to_rest_on_it(tmp_path):
    """At a tenth of its rest volume the air between a cloth and a floor's far corners held the cloth a tenth of
    its drop above the floor (3 cm from 0.3 m); capped at air_min_height (the scene files' 2 mm) it lies within that."""
    from airmesh_warp import Simulation, load_scene

    scene = load_scene(flat_cloth_scene(tmp_path))
    cap = scene.resolve({})["air_min_height"]
    assert cap == 0.002
    tops = {}
    for h in (0.0, cap):
        sim = Simulation(scene, scene.resolve({"frames": 45, "air_min_height": h}), device="cpu")
        sim.run(45)
        assert all(m.intersections == 0 and m.inverted == 0 for m in sim.history)
        tops[h] = float(sim.positions()[sim.model.objects[0].indices, 1].max())
    assert tops[0.0] > 0.02  # before: resting at 3 cm
    assert tops[cap] < cap, tops
