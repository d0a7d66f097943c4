"""A 3D batch's points of one geometry built and finalized once (shared_build.py, the 3D scenes' geometry and dress
stages): each replica's model equals its point's model built alone, array by array, with its own motions,
animations and layer checks; a point of other geometry builds its own; a mixed batch steps as its points alone."""

import functools

import numpy as np
import pytest

from airmesh_warp.params import air_minimum
from airmesh_warp.replicas import merge_models
from airmesh_warp.scenes import BUILTIN
from airmesh_warp.scenes_api import load_scene
from airmesh_warp.shared_build import NUMBERS, GeometryMemo, SharedFinalize, share_topology
from airmesh_warp.simulation import Simulation
from test_shared_build import _assert_owns_numbers, _leaves, _points, assert_batch_runs_as_its_points, assert_same_model

GARMENT = {"around": 6, "along": 3, "inner_around": 8, "inner_rings": 4, "outer_around": 6, "outer_rings": 3, "margin": 0.045,
           "period": 0.6, "ramp": 0.1}  # its smallest conforming air (about 0.3 s)
DROP = {"resolution": 6, "layers": 2}
BODY = {"around": 8, "along": 3, "cap_rings": 2, "layers": 2}
SLIDE = {"resolution": 6}
# per scene: points that differ in dress numbers or solver settings (group 0) and one of other geometry (group 1)
CASES = {
    "garment_on_body_3d": [GARMENT, {**GARMENT, "density": 0.37, "stretch_compliance": 3e-5, "bend_compliance": 2e-3, "bend": 20.0,
                                     "sway": 0.01, "min_area_fraction": 0.05, "air_min_height": 0.0005, "quality_floor": 0.01}, {**GARMENT, "seed": 3}],
    "layers_drop_3d": [DROP, {**DROP, "density": 0.7, "bend_compliance": 1e-3, "min_area_fraction": 0.02, "air_min_height": 0.0002}, {**DROP, "gap": 0.03}],
    "cloth_on_moving_body_3d": [BODY, {**BODY, "density": 0.5, "sway": 0.02, "turn": 10.0, "period": 1.0}, {**BODY, "layers": 3}],
    "layers_slide_3d": [SLIDE, {**SLIDE, "slide": 0.05, "stretch_compliance": 1e-5, "density": 0.3, "quality_floor": 0.05},
                        {**SLIDE, "seed": 2}],
}
GROUPS = {name: [0] * (len(points) - 1) + [1] for name, points in CASES.items()}
# The parameters each scene's dress stage reads (its geometry stage must read none of them).
SHEETS = {"density", "stretch_compliance", "bend_compliance"}
DRESSED = {"garment_on_body_3d": SHEETS | {"bend", "sway", "period", "ramp"}, "layers_drop_3d": SHEETS,
           "cloth_on_moving_body_3d": SHEETS | {"sway", "turn", "period", "ramp"}, "layers_slide_3d": SHEETS | {"slide", "slide_time"}}


@functools.cache
def points(name):
    """(builders, models the batch's way, models built alone) of CASES[name], made once for this module's tests."""
    return _points(BUILTIN[name], CASES[name])


def assert_same_parts(got, want):
    """The parts arrays_of does not compare: motions and animations (at a few times) and the layer checks."""
    for c, d in zip(got.colliders, want.colliders):
        for t in (0.0, 0.07, 0.3):
            if d.motion is not None:
                assert np.array_equal(np.concatenate([np.ravel(v) for v in c.motion(t)]), np.concatenate([np.ravel(v) for v in d.motion(t)]))
            if d.animation is not None:
                assert c.animation(t).tobytes() == d.animation(t).tobytes()
        assert (c.motion is None, c.animation is None) == (d.motion is None, d.animation is None)
    assert len(got.layer_checks) == len(want.layer_checks)
    for c, d in zip(got.layer_checks, want.layer_checks):
        assert (c.name, c.kind, c.sides, c.device_meshes) == (d.name, d.kind, None, None)
        assert all(np.array_equal(a, b) for a, b in zip(c.layers, d.layers)) and np.array_equal(c.triangles, d.triangles)


@pytest.mark.parametrize("name", CASES)
def test_every_replica_equals_its_model_built_alone(name):
    builders, shared, alone = points(name)
    for got, want in zip(shared, alone):
        assert_same_model(got, want)
        assert_same_parts(got, want)
    for b, m in zip(builders, shared):
        assert m.colliders is b.colliders and m.objects is b.objects


@pytest.mark.parametrize("name", CASES)
def test_points_of_other_geometry_do_not_share(name):
    """Points that differ in dress numbers or solver settings share one geometry stage and one finalize (the same
    arrays, their own layer checks); a point that differs in a geometry parameter gets its own of both."""
    groups = GROUPS[name]
    builders, shared, _ = points(name)
    stages = [b._points[0] for b in builders]  # a geometry stage's arrays, shared by the copies it dressed
    assert all((stages[i] is stages[j]) == (groups[i] == groups[j]) for i in range(len(stages)) for j in range(len(stages)))
    same = lambda i, j: shared[i].air.elements is shared[j].air.elements and shared[i].check_triangles is shared[j].check_triangles
    assert all(same(i, j) == (groups[i] == groups[j]) for i in range(len(shared)) for j in range(len(shared)))
    assert not share_topology(shared) and share_topology([m for m, g in zip(shared, groups) if g == 0])
    checks = [c for m in shared for c in m.layer_checks]
    assert len({id(c) for c in checks}) == len(checks)  # a check keeps device meshes and sides: one a replica


@pytest.mark.parametrize("name", CASES)
def test_a_geometry_stage_reads_no_dress_parameter_and_stays_undressed(name):
    scene = BUILTIN[name]
    memo = GeometryMemo()
    scene.builder(scene.resolve(CASES[name][0]), memo)
    (names, _, stage), = memo._entries
    assert not set(names) & DRESSED[name]
    assert all(np.all(block[1] == 0.0) for block in stage.distances) or name == "garment_on_body_3d"
    assert all(c.animation is None for c in stage.colliders)


def test_a_shared_3d_point_owns_its_numbers_and_shares_the_rest():
    _, shared, _ = points("cloth_on_moving_body_3d")  # a moving body, a nested layer check
    _assert_owns_numbers(_leaves(shared[0]), _leaves(shared[1]))
    assert shared[1].kinematics is not None and "layer_checks" in NUMBERS


@pytest.mark.parametrize("name", ["garment_on_body_3d", "layers_slide_3d"])
def test_tiled_3d_merge_equals_the_merge_of_models_built_alone(name):
    _, shared, alone = points(name)
    same = [k for k, g in enumerate(GROUPS[name]) if g == 0]
    assert_same_model(merge_models([shared[k] for k in same], "cpu"), merge_models([alone[k] for k in same], "cpu"))


# per scene: the frames a mixed batch (CASES' points) runs; the garment's points with its test's timing
BATCHES = {"garment_on_body_3d": 3, "layers_slide_3d": 4, "cloth_on_moving_body_3d": 3}


@pytest.mark.parametrize("name", BATCHES)
def test_a_mixed_3d_batch_runs_as_its_points_alone(name):
    """Replicas that share a geometry (other dress numbers, solver settings that a batch may mix) and one that does
    not step bit for bit as their own runs: positions, checks, flips (layers_slide_3d's 3D remeshing)."""
    scene, frames = BUILTIN[name], BATCHES[name]
    batch = assert_batch_runs_as_its_points([scene.resolve({**p, "frames": frames, "adaptive_substeps": False}) for p in CASES[name]], scene, frames)
    assert sum(m.flips for rep in batch.replicas for m in rep.history) > 0 or name != "layers_slide_3d"


def test_a_garment_scene_file_builds_its_conforming_air_once(tmp_path):
    """A 3D scene file's build reads no value: a batch's points (solver settings) share its geometry and model."""
    from airmesh_warp.scenes.garment_on_body_3d import write_example_files

    toml = next(p for p in write_example_files(str(tmp_path), BUILTIN["garment_on_body_3d"].resolve({**GARMENT, "frames": 3})) if p.endswith(".toml"))
    scene = load_scene(toml)
    values = [scene.resolve({"collider_friction": f}) for f in (0.0, 0.5)]
    memo, finalize = GeometryMemo(), SharedFinalize()
    shared = [finalize(scene.builder(v, memo), **air_minimum(v)) for v in values]
    assert len(memo._entries) == 1 and share_topology(shared)
    assert_same_model(shared[1], scene.builder(values[1]).finalize("cpu", **air_minimum(values[1])))


def test_a_sweeps_points_that_run_apart_build_their_geometry_once_a_process(monkeypatch):
    """Points that differ in a solver scalar (collider_friction: params.batch_key) run in items of their own; a
    process builds their geometry once for the sweep, and each point's row is that of its run alone."""
    from airmesh_warp.tools import sweep_run

    scene, calls = BUILTIN["layers_slide_3d"], []
    geometry = scene.geometry
    monkeypatch.setattr(scene, "geometry", lambda p: calls.append(1) or geometry(p))
    monkeypatch.setattr(sweep_run, "_GEOMETRY", {})
    overrides = [{**SLIDE, "frames": 2, "collider_friction": f} for f in (0.0, 0.4)]
    rows = [sweep_run.run_item({"scene_ref": scene.name, "sweep": "one sweep", "device": "cpu", "usd_dir": None, "points": [
        {"index": k, "repeat": 0, "id": str(k), "axes": {}, "overrides": o}]})[0] for k, o in enumerate(overrides)]
    assert len(calls) == 1
    for row, o in zip(rows, overrides):
        sim = Simulation(scene, scene.resolve(o), device="cpu")
        sim.run(2)
        assert row["status"] == "ok" and (row["flips"], row["min_quality"]) == (sum(m.flips for m in sim.history), min(m.min_quality for m in sim.history))
