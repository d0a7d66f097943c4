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
