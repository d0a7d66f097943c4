"""The shell of air outside the outermost garment (geometry/outer_air.py): where its points lie, how they move,
and the air they make, at the small size of test_garments.py."""

import numpy as np
import pytest
import warp as wp

pytest.importorskip("meshio")  # garment scenes (as test_garments.py)

from airmesh_warp.garments import SHELL_OFFSET
from airmesh_warp.geometry.conforming_air import Surface, conforming_air
from airmesh_warp.geometry.outer_air import SHELL_CLEARANCE, shell_points
from airmesh_warp.geometry.tetrahedralize import mesh_report
from airmesh_warp.kernel_args import particles_with
from airmesh_warp.kernels import integrate as ik
from airmesh_warp.kernels.particle_state import Particles
from airmesh_warp import Simulation, load_scene
from airmesh_warp.errors import InputError
from airmesh_warp.geometry.intersections3d import count_triangle_intersections
from airmesh_warp.scenes.garment_on_body_3d import SCENE, garment_meshes, write_example_files

from test_garments import SMALL


@pytest.fixture(scope="module")
def small():
    return SCENE.resolve(SMALL)


def _surfaces(p):
    arm, arm_tris, sleeves = garment_meshes(p)
    parts = [(pts, tris, True) for _, pts, tris in sleeves] + [(arm, arm_tris, False)]
    points, surfaces, start = [], [], 0
    for k, (pts, tris, free) in enumerate(parts):
        surfaces.append(Surface(f"s{k}", start, len(pts), tris + start, free))
        points.append(pts)
        start += len(pts)
    return np.vstack(points), surfaces


def test_shell_lies_outside_the_outermost_garment_only(small):
    points, surfaces = _surfaces(small)
    offset = SHELL_OFFSET * small["margin"]
    shell, carriers = shell_points(points, surfaces, offset)
    outer = surfaces[1]
    assert len(shell) > 0 and np.all((carriers >= outer.start) & (carriers < outer.start + outer.count))  # the outer sleeve's
    radius = np.linalg.norm(shell[:, 1:], axis=1)
    outer_radius = np.linalg.norm(points[outer.start : outer.start + outer.count, 1:], axis=1).max()
    assert radius.min() > outer_radius  # outside it, none between the layers or in the arm
    assert np.allclose(np.linalg.norm(shell - points[carriers], axis=1), offset)
    gaps = np.linalg.norm(shell[:, None] - shell[None], axis=2) + np.eye(len(shell))
    assert gaps.min() > 0.5 * offset * SHELL_CLEARANCE


def test_air_with_the_shell_conforms_and_every_tet_has_a_cloth_vertex(small):
    points, surfaces = _surfaces(small)
    shell, _ = shell_points(points, surfaces, SHELL_OFFSET * small["margin"])
    n = len(points)
    air = conforming_air(np.vstack([points, shell]), surfaces + [Surface("shell", n, len(shell), np.zeros((0, 3), np.int64), True, air_only=True)],
                         small["margin"])
    tets = air.tets
    assert mesh_report(np.vstack([points, shell]), tets)["ok"]
    cloth = np.zeros(n + len(shell), bool)
    cloth[: surfaces[2].start] = True  # the two sleeves
    assert cloth[tets].any(axis=1).all()  # the shell's own tets (alone or with the arm's) constrain no garment: cut
    with_shell = (tets >= n).any(axis=1)
    assert with_shell.sum() > 0.2 * len(tets)  # the air now goes on outside the outer sleeve


def _particles(x, x_prev, v, device="cpu"):
    p = Particles()
    p.x, p.x_prev, p.v = (wp.array(np.asarray(a, np.float32), dtype=wp.vec3, device=device) for a in (x, x_prev, v))
    p.inv_mass = wp.ones(len(x), dtype=wp.float32, device=device)
    empty3, empty1, emptyi = (wp.zeros(0, dtype=d, device=device) for d in (wp.vec3, wp.float32, wp.int32))
    return particles_with(p, push=empty1, delta=empty3, count=emptyi, dv_coulomb=empty3, count_coulomb=emptyi)


def test_a_shell_point_moves_as_its_carrier_is_predicted_to_and_takes_its_velocity():
    x_prev = np.array([[0.0, -0.1, 0.0], [1.0, 2.0, 3.0], [0.25, 0.5, 0.5]])
    x = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [9.0, 9.0, 9.0]])  # point 2's own prediction is overwritten
    v = np.array([[0.0, -6.0, 0.0], [0.0, 0.0, 0.0], [7.0, 8.0, 9.0]])
    p = _particles(x, x_prev, v)
    ids, carriers = (wp.array(np.array([a], np.int32), dtype=wp.int32, device="cpu") for a in (2, 0))
    wp.launch(ik.carry_air_points, dim=1, inputs=[ids, carriers, p], device="cpu")
    assert np.allclose(p.x.numpy()[2], [0.25, 0.6, 0.5]) and np.allclose(p.v.numpy()[2], v[0])  # moved by point 0's step
    assert np.allclose(p.x.numpy()[:2], x[:2])  # the others as they were
    p.v.assign(np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [50.0, 0.0, 0.0]], np.float32))  # after the velocity update
    wp.launch(ik.carry_air_velocities, dim=1, inputs=[ids, carriers, p], device="cpu")
    assert np.allclose(p.v.numpy()[2], [1.0, 2.0, 3.0])  # the carrier's, not the push's (friction reads it)


def test_small_scene_with_outer_air_is_clean_every_frame(small):
    values = SCENE.resolve({**SMALL, "outer_air": True, "bend": 60.0})
    sim = Simulation(SCENE, values, device="cpu")
    m = sim.model
    outer = m.objects[-1]
    assert len(m.air_points) > 0 and np.all((m.air_carriers >= outer.start) & (m.air_carriers < outer.start + outer.count))
    for _ in range(values["frames"]):
        metrics = sim.step_frame()
        assert metrics.inverted == 0 and metrics.intersections == 0, metrics
    x = sim.positions()
    assert count_triangle_intersections(x, m.check_triangles, device="cpu") == 0
    # the shell stays outside the outer sleeve, within the margin (no point flung off)
    assert np.linalg.norm(x[m.air_points] - x[m.air_carriers], axis=1).max() < values["margin"]


def test_outer_air_is_off_by_default_and_a_scene_file_key(tmp_path):
    assert not SCENE.resolve(SMALL)["outer_air"] and len(SCENE.builder(SCENE.resolve(SMALL)).air_points) == 0
    write_example_files(str(tmp_path), SCENE.resolve({**SMALL, "outer_air": True}))
    path = tmp_path / "garment_on_body_3d.toml"
    scene = load_scene(str(path))
    assert len(scene.builder(scene.resolve()).air_points[0][0]) > 0
    path.write_text(path.read_text().replace("outer_air = true", 'outer_air = "yes"'))
    with pytest.raises(InputError, match="air.outer_air"):
        load_scene(str(path)).builder({})
