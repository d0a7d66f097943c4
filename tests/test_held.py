"""Pinned cloth vertices a moving collider carries (a scene file's ``pin_to``; airmesh_warp/held.py)."""

import numpy as np
import pytest
from floor_scenes import grid
from test_garments import SMALL

from airmesh_warp import Simulation, load_scene
from airmesh_warp.errors import InputError
from airmesh_warp.held import embed_on_triangles, place_on_triangles
from airmesh_warp.scenes.garment_on_body_3d import SCENE, write_example_files


def test_a_place_on_triangles_is_the_point_it_was_taken_from():
    """embed_on_triangles then place_on_triangles: the query points again (float64), the weights summing to 1,
    the heights their signed distances to the faces' planes."""
    rng = np.random.default_rng(3)
    points = rng.uniform(-1.0, 1.0, (30, 3))
    tris = np.array([rng.choice(30, 3, replace=False) for _ in range(20)])
    queries = rng.uniform(-1.0, 1.0, (50, 3))
    face, weights, height = embed_on_triangles(points, tris, queries)
    assert np.abs(place_on_triangles(points, tris, face, weights, height) - queries).max() < 1e-9
    assert np.allclose(weights.sum(axis=1), 1.0)
    a, b, c = (points[tris[face, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    np.testing.assert_allclose(height, np.einsum("ij,ij->i", queries - a, n) / np.linalg.norm(n, axis=1), atol=1e-12)


@pytest.fixture
def sleeve_files(tmp_path):
    write_example_files(str(tmp_path), SCENE.resolve(SMALL))
    return tmp_path


def _pin_shoulder_ring(files, pin_to: str) -> str:
    """The inner sleeve's first ring (vertices 0-11, 12 mm off the arm at its shoulder end) pinned, carried by
    ``pin_to`` ('' for none: pinned in the world)."""
    toml = files / "garment_on_body_3d.toml"
    carried = f'pin_to = "{pin_to}"\n' if pin_to else ""
    text = "".join(line for line in toml.read_text().splitlines(True) if not line.startswith(("pinned =", "pin_to =")))
    toml.write_text(text.replace('mesh = "inner_sleeve.obj"\n', f'mesh = "inner_sleeve.obj"\npinned = {list(range(12))}\n{carried}', 1))
    return str(toml)


def test_an_animated_arm_carries_the_pinned_ring_on_its_triangles(sleeve_files):
    """Pinned to the arm (time-sampled points), the ring stays on the arm's triangles where it started, frame after
    frame, while the arm moves it by centimetres; pinned in the world, it stays put. Clean at every frame."""
    scene = load_scene(_pin_shoulder_ring(sleeve_files, "arm"))
    sim = Simulation(scene, scene.resolve({"frames": 12}), device="cpu")
    m = sim.model
    arm, ring = m.colliders[0], m.objects[0].start + np.arange(12)
    x0 = sim.positions()
    tris = np.asarray(arm.faces, np.int64)
    embedding = embed_on_triangles(x0[arm.indices], tris, x0[ring])
    moved = 0.0
    for _ in range(12):
        sim.step_frame()
        x = sim.positions()
        assert np.abs(x[ring] - place_on_triangles(x[arm.indices].astype(np.float64), tris, *embedding)).max() < 2e-6
        moved = max(moved, float(np.abs(x[ring] - x0[ring]).max()))
    assert moved > 0.01
    assert all(h.intersections == 0 and h.inverted == 0 for h in sim.history)
    still = load_scene(_pin_shoulder_ring(sleeve_files, ""))
    sim = Simulation(still, still.resolve({"frames": 3}), device="cpu")
    sim.run(3)
    assert np.array_equal(sim.positions()[ring], x0[ring])


def test_a_swaying_box_carries_the_pinned_row_rigidly(tmp_path):
    """A cloth hanging from its top row pinned to a box that sways and turns (a scripted, rigid motion): every
    pinned vertex keeps its distances to the box's corners, while the box moves it."""
    v, f = grid(6, 0.3, 0.0)
    v = [(x, z, 0.0) for x, _, z in v]  # upright in the plane z = 0, its top row at y = 0.15, 2 cm under the bar
    with open(tmp_path / "cloth.obj", "w") as fh:
        fh.writelines("v %.6f %.6f %.6f\n" % p for p in v)
        fh.writelines("f %d %d %d\n" % (a + 1, b + 1, c + 1) for a, b, c in f)
    corners = [(x, y, z) for x in (-0.2, 0.2) for y in (0.17, 0.21) for z in (-0.05, 0.05)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    with open(tmp_path / "bar.obj", "w") as fh:
        fh.writelines("v %g %g %g\n" % p for p in corners)
        fh.writelines("f %d %d %d %d\n" % tuple(k + 1 for k in q) for q in quads)
    top = [i for i, p in enumerate(v) if abs(p[1] - 0.15) < 1e-9]
    (tmp_path / "hang.toml").write_text(
        f'dimension = 3\n[[cloth]]\nname = "cloth"\nmesh = "cloth.obj"\npinned = {top}\npin_to = "bar"\n'
        '[[collider]]\nname = "bar"\nmesh = "bar.obj"\nmotion = { sway = [0.05, 0, 0.03], turn = 20.0, period = 0.5, ramp = 0.05 }\n')
    scene = load_scene(str(tmp_path / "hang.toml"))
    sim = Simulation(scene, scene.resolve({"frames": 15}), device="cpu")
    bar, pins = sim.model.colliders[0].indices, sim.model.objects[0].start + np.array(top)
    x0 = sim.positions().astype(np.float64)
    rest = np.linalg.norm(x0[pins][:, None] - x0[bar][None], axis=2)
    moved = 0.0
    for _ in range(15):
        sim.step_frame()
        x = sim.positions().astype(np.float64)
        assert np.abs(np.linalg.norm(x[pins][:, None] - x[bar][None], axis=2) - rest).max() < 1e-5
        moved = max(moved, float(np.abs(x[pins] - x0[pins]).max()))
    assert moved > 0.02
    assert all(h.intersections == 0 and h.inverted == 0 for h in sim.history)


def test_pin_to_names_a_collider_and_needs_pinned_vertices(sleeve_files):
    with pytest.raises(InputError, match=r"cloth 'inner_sleeve': pin_to 'body' is not a collider of the scene \(arm\)"):
        scene = load_scene(_pin_shoulder_ring(sleeve_files, "body"))
        scene.builder(scene.resolve())
    toml = sleeve_files / "garment_on_body_3d.toml"
    toml.write_text(toml.read_text().replace('pin_to = "body"', 'pin_to = "arm"').replace("pinned = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]\n", ""))
    with pytest.raises(InputError, match=r"cloth 'inner_sleeve': pin_to 'arm' needs pinned vertices"):
        scene = load_scene(str(toml))
        scene.builder(scene.resolve())


def test_a_batch_carries_each_replicas_ring_as_its_run_alone(sleeve_files):
    """Replicas of one geometry (shared_build) carry their rings as runs of their own do, bit for bit."""
    scene = load_scene(_pin_shoulder_ring(sleeve_files, "arm"))
    values = [scene.resolve({"frames": 3, "min_area_fraction": f}) for f in (0.1, 0.05)]
    batch = Simulation(scene, values, device="cpu")
    batch.run(3)
    for r, v in enumerate(values):
        alone = Simulation(scene, v, device="cpu")
        alone.run(3)
        n = alone.model.num_particles
        assert np.array_equal(batch.positions()[r * n : (r + 1) * n], alone.positions())


def test_the_builder_carries_pinned_particles_once():
    from airmesh_warp import SceneBuilder
    from airmesh_warp.shapes import box_surface, square_sheet

    b = SceneBuilder("t", dimension=3)
    b.add_sheet("c", *square_sheet((0.0, 0.5, 0.0), 0.3, 4), 0.2, 1e-6, 1e-2, pinned=[0, 1])
    box = box_surface((0.0, 0.0, 0.0), (0.2, 0.2, 0.2), (1, 1, 1))
    b.add_surface_collider("a", *box)
    b.add_surface_collider("b", box[0] + [1.0, 0.0, 0.0], box[1])
    b.hold_by_collider("a", [0, 1])
    with pytest.raises(InputError, match="particle 1 is carried by collider 'a' already"):
        b.hold_by_collider("b", [1])
    with pytest.raises(InputError, match="pin_to carries pinned vertices only"):
        b.hold_by_collider("b", [2])
