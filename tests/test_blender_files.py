"""Files that Blender 4.2 wrote (benchmarks/blender_roundtrip.py --write-data, bpy run headless; no bpy here):
the arm rigged in Blender and exported as UsdSkel is baked to what Blender itself evaluated, the scene on it
follows Blender's samples and stays clean, and what mesh_io misread of Blender's output before."""

import os

import numpy as np
import pytest

pytest.importorskip("meshio")  # a dependency, but not staged on the GPU machines (shared/gpu)

import airmesh_warp.scenes as scenes
from airmesh_warp import Simulation, load_scene
from airmesh_warp.errors import InputError
from airmesh_warp.geometry.intersections3d import count_triangle_intersections
from airmesh_warp.mesh_checks import check_surface
from airmesh_warp.mesh_io import read_mesh

SCENE_DATA = os.path.join(os.path.dirname(scenes.__file__), "data")
TEST_DATA = os.path.join(os.path.dirname(__file__), "data")
ARM = "/root/Rig/Arm/ArmMesh"  # Blender: /<Root Prim>/<armature object>/<mesh object>/<mesh data>
FPS = 24.0


@pytest.fixture(scope="module")
def blender_points():
    """Blender's own deformed arm at its frames 1..9 (export without Armatures: baked points), +Y up."""
    m = read_mesh(os.path.join(TEST_DATA, "blender_arm_points.usdc"), ARM)
    assert len(m.times) == 9 and np.allclose(m.times, np.arange(9) / FPS)
    return m


def test_usdskel_export_bakes_to_blenders_own_deformation(blender_points):
    skel = read_mesh(os.path.join(SCENE_DATA, "blender_arm_skel.usdc"), ARM)
    assert len(skel.times) == 49 and np.allclose(skel.times, np.arange(49) / FPS)  # Blender's frames 1..49
    assert np.array_equal(skel.triangles, blender_points.triangles) and len(skel.triangles) == 2 * 440 + 40  # quads split
    assert np.abs(skel.samples[:9] - blender_points.samples).max() < 1e-6
    assert np.abs(skel.samples - skel.points).max() > 0.1  # the forearm bends, the rig sways
    check_surface("arm", "blender", skel.points, skel.triangles, closed=True)


def test_scene_on_blenders_arm_follows_it_and_stays_clean(blender_points):
    scene = load_scene(os.path.join(SCENE_DATA, "sleeves_on_blender_arm.toml"))
    frames = 4
    sim = Simulation(scene, scene.resolve({"frames": frames}), device="cpu")
    arm = sim.model.colliders[0]
    sleeves = sim.model.objects
    assert arm.name == "arm" and [o.name for o in sleeves] == ["inner_sleeve", "outer_sleeve"]
    start = sim.positions()
    for f in range(1, frames + 1):
        metrics = sim.step_frame()
        assert metrics.inverted == 0 and metrics.intersections == 0, (f, metrics)
        x = sim.positions()
        assert np.abs(x[arm.start : arm.start + arm.count] - blender_points.samples[f]).max() < 1e-6  # Blender's frame f + 1
    assert count_triangle_intersections(x, sim.model.check_triangles, device="cpu") == 0
    assert max(np.abs(x[o.start : o.start + o.count] - start[o.start : o.start + o.count]).max() for o in sleeves) > 1e-3


def test_skinned_mesh_exported_without_its_armature_is_refused():
    """Blender's export of a skinned mesh selected without its armature keeps the weights, drops the skeleton
    (and so the animation): an error saying so, not a body that silently stands still."""
    with pytest.raises(InputError, match="no skeleton, so its animation is not in the file.*select both"):
        read_mesh(os.path.join(TEST_DATA, "blender_arm_mesh_only.usdc"), ARM)


def test_blender_obj_export_with_normals_and_uvs_per_corner():
    """Blender writes vn and vt per face corner (more than vertices), which meshio alone refused."""
    path = os.path.join(TEST_DATA, "blender_cube.obj")
    with open(path) as f:
        text = f.read()
    assert text.count("\nvn ") == 6 and text.count("\nvt ") == 14 and text.count("\nv ") == 8
    m = read_mesh(path)
    assert m.points.shape == (8, 3) and len(m.triangles) == 12
    assert np.allclose(np.abs(m.points), 0.5)
    check_surface("cube", path, m.points, m.triangles, closed=True)
