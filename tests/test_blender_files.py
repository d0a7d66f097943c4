"""Files that Blender 4.2 wrote (benchmarks/blender_roundtrip.py --write-data, bpy run headless; no bpy here):
the arm rigged in Blender and exported as UsdSkel is baked to what Blender itself evaluated, the scene on it
follows Blender's samples and stays clean, and what mesh_io misread of Blender's output before."""

import json
import os

import numpy as np
import pytest

pytest.importorskip("meshio")  # a dependency, but not staged on the GPU machines (shared/gpu)

import airmesh_warp.scenes as scenes
from airmesh_warp import Simulation, load_scene
from airmesh_warp.errors import InputError
from airmesh_warp.geometry.intersections3d import count_triangle_intersections
from airmesh_warp.geometry.tetrahedralize import check_conforming, face_keys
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
    # the garment defaults before 10 % air and 24 air passes, under which the lock happens (at the present ones
    # the air does not lock there: no frame needs a rescue)
    locking = {"air_passes": 12, "min_area_fraction": 0.05}
    sim = Simulation(scene, scene.resolve({"frames": frames, **locking}), device="cpu")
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


def test_round_arm_from_blender_unlocks_by_rescue_flips(tmp_path, monkeypatch):
    """Blender's arm exactly round (benchmarks/blender_roundtrip.py --jitter 0 --keep: its UsdSkel export, quads split
    one way, rings co-circular) under the project's sleeves: at frame 34 the air between the sleeves' ends and the
    arm's last ring locks (two tets on one arm edge pressed flat, their volumes summing below their two minima,
    docs/LIMITS.md), and one stayed inverted at max_substeps (frames 34-35). rescue_flips runs that frame again
    after flipping the air's slivers at its start: no inverted tet, no intersecting pair, every new tet with a cloth
    vertex, the air still conforming.

    The sleeves' vertices go in in their own order, as the conforming air inserted them when this lock was found:
    its biased randomized order (insertion.brio_order) builds the same tets here, in another row order, which
    changes the solver's order enough that the air does not lock (no flip in 35 frames at 8, 10 and 12 air passes,
    nor in 48 at 12)."""
    from airmesh_warp.geometry import conforming_air

    monkeypatch.setattr(conforming_air, "brio_order", lambda points, ids: np.asarray(ids))
    text = open(os.path.join(SCENE_DATA, "sleeves_on_blender_arm.toml"), encoding="utf-8").read()
    for name in ("inner_sleeve.obj", "outer_sleeve.obj"):
        text = text.replace(f'"{name}"', json.dumps(os.path.join(SCENE_DATA, name)))  # a TOML string: the same quoting
    text = text.replace('"blender_arm_skel.usdc"', json.dumps(os.path.join(TEST_DATA, "blender_round_arm_skel.usdc")))
    path = tmp_path / "round_arm.toml"
    path.write_text(text, encoding="utf-8")
    scene = load_scene(str(path))
    frames = 35
    # the garment defaults before 10 % air and 24 air passes, under which the lock happens (at the present ones
    # the air does not lock there: no frame needs a rescue)
    locking = {"air_passes": 12, "min_area_fraction": 0.05}
    sim = Simulation(scene, scene.resolve({"frames": frames, **locking}), device="cpu")
    built = sim.model.air.elements.copy()
    flips = 0
    for f in range(1, frames + 1):
        metrics = sim.step_frame()
        assert metrics.inverted == 0 and metrics.intersections == 0 and not metrics.unresolved, (f, metrics)
        flips += metrics.flips
    assert flips > 0  # the lock happened and was flipped away (without the rescue: 1 tet inverted at frames 34-35)
    tets = sim.model.air.elements.astype(np.int64)
    assert not (sim.model.inv_mass_np[tets] == 0.0).all(axis=1).any()
    cut = np.isin(face_keys(sim.model.check_triangles), face_keys(sim.model.check_triangles[check_conforming(built, sim.model.check_triangles)]))
    assert len(check_conforming(tets, sim.model.check_triangles[~cut])) == 0
    assert count_triangle_intersections(sim.positions(), sim.model.check_triangles, device="cpu") == 0
