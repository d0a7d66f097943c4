"""Open colliders: a floor or a table top as a few triangles, a body mesh with holes. The air needs no closed
collider: no tet of a flat one's vertices alone has volume, and where a body's holes leave tets of its vertices
alone, they are cut like those inside a closed body, and no cloth vertex can leave its own tets' star into them."""

import numpy as np
import pytest
from floor_scenes import cloth_on_floor_file, grid

from airmesh_warp import Simulation, SceneBuilder, load_scene
from airmesh_warp.errors import InputError
from airmesh_warp.shapes import box_surface


def test_the_builder_takes_an_open_surface_and_refuses_a_non_manifold_one():
    points, tris = box_surface((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (2, 2, 2))
    SceneBuilder("open", dimension=3).add_surface_collider("box", points, tris[1:])  # a box with a hole
    with pytest.raises(InputError, match=r"collider 'box': the surface is not a manifold \(3 edges in more than two triangles\)"):
        SceneBuilder("doubled", dimension=3).add_surface_collider("box", points, np.vstack([tris, tris[:1]]))


def test_a_cloth_drapes_over_an_open_table_top(tmp_path):
    """A 0.5 m cloth dropped 5 cm onto a 0.3 m table top of 2 x 2 cells, open (its border edges in one triangle):
    clean at every frame by the exact check, it lies on the top and hangs over its edges."""
    top = grid(2, 0.3, 0.0)
    scene = load_scene(cloth_on_floor_file(tmp_path, "table", *grid(8, 0.5, 0.05), 40, floor=top))
    sim = Simulation(scene, scene.resolve({"frames": 40}), device="cpu")
    sim.run(40)
    assert all(m.intersections == 0 and m.inverted == 0 for m in sim.history)
    x = sim.positions()[sim.model.objects[0].indices]
    over = (np.abs(x[:, 0]) < 0.13) & (np.abs(x[:, 2]) < 0.13)
    assert over.sum() >= 9 and x[over, 1].min() > 0.0  # on the top
    assert x[:, 1].min() < -0.05  # over its edges


def test_long_collider_edges_are_split_longest_first():
    """mesh_io.refine_long_edges on a 2 m quad of two triangles: every edge at most the length asked, the same
    surface (area, one orientation, manifold), the file's vertices first with their ids, each new vertex (and
    its time samples) the midpoint of its parents; a mesh already fine comes back as it is."""
    from airmesh_warp.mesh_checks import check_surface
    from airmesh_warp.mesh_io import MeshData, refine_long_edges

    quad = np.array([[-1.0, 0.0, -1.0], [1.0, 0.0, -1.0], [1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]])
    tris = np.array([[0, 2, 1], [0, 3, 2]])
    samples = np.stack([quad, quad + [0.0, 0.5, 0.0], quad * 2.0])
    mesh, parents = refine_long_edges(MeshData(quad, tris, "quad", np.array([0.0, 0.5, 1.0]), samples), 0.09)
    p, t = mesh.points, mesh.triangles
    lengths = np.linalg.norm(p[t] - p[np.roll(t, 1, axis=1)], axis=2)
    assert lengths.max() <= 0.09 and lengths.min() > 0.06  # right isosceles halves: 0.0884 and 0.0625
    normals = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    assert (normals[:, 1] > 0.0).all() and np.isclose(0.5 * np.linalg.norm(normals, axis=1).sum(), 4.0)
    check_surface("collider 'quad'", "quad", p, t)
    assert np.array_equal(p[:4], quad) and len(parents) == len(p) - 4 == 1085
    for j, (a, b) in enumerate(parents):
        assert a < 4 + j and b < 4 + j  # parents come before
        assert np.array_equal(p[4 + j], 0.5 * (p[a] + p[b])) and np.allclose(mesh.samples[:, 4 + j], 0.5 * (mesh.samples[:, a] + mesh.samples[:, b]))
    assert np.array_equal(mesh.samples[:, :4], samples)
    fine = MeshData(p, t, "fine")
    assert refine_long_edges(fine, 0.09) == (fine, [])
    near = refine_long_edges(MeshData(quad, tris, "quad"), lambda ends: np.where(np.abs(ends.mean(axis=1)).max(axis=1) < 0.5, 0.2, 9.0))[0]
    assert 4 < len(near.points) < len(p)  # a length per edge: split near the middle only


def test_a_cloth_just_over_a_floor_quad_stays_on_it(tmp_path):
    """A 0.5 m cloth 1 cm over a 2 m floor of two triangles: its air was flat tets of a cloth triangle and a far
    corner, all cut by the build (no cloth triangle in an air tet), and the cloth fell through the floor from
    frame 3 (2,166 intersecting pairs over 30 frames). The build then splits the floor's edges near the bare
    cloth and builds again: clean at every frame, resting on the floor. ``refine = false`` keeps the quad's
    triangles (and the old failure)."""
    path = cloth_on_floor_file(tmp_path, "quad", *grid(11, 0.5, 0.01), 20, floor=grid(1, 2.0, 0.0))
    scene = load_scene(path)
    sim = Simulation(scene, scene.resolve({}), device="cpu")
    assert sim.model.colliders[0].count > 100  # the 4 corners and the split edges' midpoints
    sim.run(20)
    assert all(m.intersections == 0 and m.inverted == 0 for m in sim.history)
    x = sim.positions()[sim.model.objects[0].indices]
    assert 0.0 < x[:, 1].min() and x[:, 1].max() < 0.01
    with open(path) as fh:
        text = fh.read()
    with open(path, "w") as fh:
        fh.write(text.replace('mesh = "floor.obj"\n', 'mesh = "floor.obj"\nrefine = false\n'))
    kept = Simulation(load_scene(path), scene.resolve({}), device="cpu")
    assert kept.model.colliders[0].count == 4
    kept.run(6)
    assert sum(m.intersections for m in kept.history) > 0
    with open(path, "w") as fh:
        fh.write(text.replace('mesh = "floor.obj"\n', 'mesh = "floor.obj"\nrefine = "yes"\n'))
    with pytest.raises(InputError, match="collider 'floor' 'refine': 'yes' is not true or false"):
        load_scene(path)


def test_a_refined_animated_collider_moves_its_new_vertices_with_their_parents():
    """A collider with an animation (t -> the file's vertices) and long edges, 1 cm under the cloth (no air between
    before the split): the builder's collider has the split mesh, and its animation gives each new vertex the
    midpoint of its parents at every time."""
    from airmesh_warp.garments import Body, Garment, build_garments
    from airmesh_warp.mesh_io import MeshData

    cloth_v, cloth_f = grid(6, 0.3, 0.01)
    floor_v, floor_f = grid(1, 3.0, 0.0)
    floor = np.asarray(floor_v, dtype=np.float64)

    def rise(t):
        return floor + [0.0, 0.01 * t, 0.0] + np.outer(floor[:, 0], [0.0, 0.02 * t, 0.0])  # lifts and tilts

    body = Body("floor", MeshData(floor, np.asarray(floor_f), "floor"), animation=rise)
    b = build_garments("lift", [Garment("cloth", MeshData(np.asarray(cloth_v, dtype=np.float64), np.asarray(cloth_f), "cloth"))], [body], None)
    c = b.colliders[0]
    assert c.count > 20 and len(c.faces) > 2
    rest = b.arrays()[0][c.start : c.start + c.count]
    assert np.array_equal(c.animation(0.0), rest)
    x = c.animation(0.7)
    assert np.array_equal(x[:4], rise(0.7))
    assert np.allclose(x[:, 1], 0.007 + 0.014 * rest[:, 0])  # the rise is affine in x: its midpoints are exact
