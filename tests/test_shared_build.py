"""A batch's points of one geometry built and finalized once (shared_build.py): each replica's model equals the model
its point builds alone, array by array; a point of other geometry gets its own; the tiled merge equals the merge."""

from dataclasses import fields, is_dataclass

import numpy as np
import pytest
import warp as wp

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.params import air_minimum
from airmesh_warp.replicas import merge_models
from airmesh_warp.scenes import BUILTIN
from airmesh_warp.scene import SceneDef
from airmesh_warp.scenes.stack_compress_2d import Piston
from airmesh_warp.shared_build import NUMBERS, GeometryMemo, SharedFinalize, share_topology
from airmesh_warp.simulation import Simulation

SKIPPED = ("device", "objects", "colliders", "replica_models")  # the point's own parts (checked apart)


def arrays_of(value, name="model", out=None) -> dict:
    """Every array, number and list of numbers or names of a Model, its sets and parts, by dotted name."""
    out = {} if out is None else out
    if isinstance(value, wp.array):
        out[name] = value.numpy()
    elif isinstance(value, np.ndarray):
        out[name] = value
    elif isinstance(value, (int, float, str)) or (isinstance(value, list) and all(isinstance(e, (int, float, str)) for e in value)):
        out[name] = np.asarray(value)
    elif is_dataclass(value):
        for f in fields(value):
            if f.name not in SKIPPED:
                arrays_of(getattr(value, f.name), f"{name}.{f.name}", out)
    return out


def assert_same_model(got, want):
    a, b = arrays_of(got), arrays_of(want)
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].dtype == b[name].dtype and a[name].shape == b[name].shape, name
        assert a[name].tobytes() == b[name].tobytes(), name
    for own, alone in ((got.objects, want.objects), (got.colliders, want.colliders)):
        assert len(own) == len(alone)
        for p, q in zip(own, alone):
            for key, value in arrays_of(q).items():
                assert arrays_of(p)[key].tobytes() == value.tobytes(), key


def _points(scene, overrides):
    """Each point's builder and model the batch's way (one geometry stage and one finalize for the points of a
    geometry) and built alone."""
    values = [scene.resolve(o) for o in overrides]
    finalize, geometry = SharedFinalize(), GeometryMemo()
    builders = [scene.builder(v, geometry) for v in values]
    shared = [finalize(b, **air_minimum(v)) for b, v in zip(builders, values)]
    alone = [scene.builder(v).finalize("cpu", **air_minimum(v)) for v in values]
    return builders, shared, alone


BASE = {"layers": 2, "segments": 6}
CASES = {
    "stack_compress_2d": [BASE, {**BASE, "compliance": 1e-4}, {**BASE, "density": 80.0, "min_area_fraction": 1e-2},
                          {**BASE, "area_compliance": 1e-6, "press_speed": 0.3}, {**BASE, "gap": 0.02}, {**BASE, "segments": 7}],
    "mixer_2d": [{"bodies": 3}, {"bodies": 3, "spin": 3.0, "density": 2.0}, {"bodies": 4}, {"bodies": 3, "seed": 5}],
    "pile_2d": [{"bodies": 3}, {"bodies": 3, "drop_speed": 2.5}, {"bodies": 3, "density": 40.0, "blob_compliance": 1e-3},
                {"bodies": 3, "seed": 5}, {"bodies": 3, "size": 0.25}],
    "box_rotate_2d": [{}, {"spin": 2.0, "drive_strength": 0.7, "min_area_fraction": 1e-2}, {"density": 5.0, "spin": -1.0},
                      {"box_size": 0.3}],
}
# Which of CASES' points share a geometry (the same group number): those that differ in a dress parameter only.
GROUPS = {"stack_compress_2d": [0, 0, 0, 0, 1, 2], "mixer_2d": [0, 0, 1, 2], "pile_2d": [0, 0, 0, 1, 2], "box_rotate_2d": [0, 0, 0, 1]}
# The parameters each scene's dress stage reads (its geometry stage must read none of them).
DRESSED = {"stack_compress_2d": {"compliance", "area_compliance", "density", "wait_time", "press_speed", "hold_time", "release_speed",
                                 "compress_ratio", "fps"},
           "mixer_2d": {"spin", "density"}, "pile_2d": {"drop_speed", "blob_compliance", "density"},
           "box_rotate_2d": {"spin", "drive_strength", "density"}}


@pytest.mark.parametrize("name", CASES)
def test_every_replica_equals_its_model_built_alone(name):
    builders, shared, alone = _points(BUILTIN[name], CASES[name])
    for got, want in zip(shared, alone):
        assert_same_model(got, want)
    for b, m in zip(builders, shared):  # the point's own parts: its motions and hooks
        assert m.colliders is b.colliders and m.objects is b.objects
        if m.kinematics is not None:
            assert all(c.motion is d.motion for c, d in zip(m.kinematics.colliders, [c for c in b.colliders if c.motion is not None]))


def _leaves(model) -> dict:
    """Model fields, and the fields of its sets, by dotted name (the objects themselves)."""
    out = {}
    for f in fields(model):
        value = getattr(model, f.name)
        if is_dataclass(value) and not isinstance(value, type):
            out.update({f"{f.name}.{g.name}": getattr(value, g.name) for g in fields(value)})
        else:
            out[f.name] = value
    return out


def test_a_shared_point_owns_its_numbers_and_shares_the_rest():
    """NUMBERS is what a replica has of its own; every other field is the template's object."""
    for name in ("mixer_2d", "box_rotate_2d"):  # a moving collider; a spin driver
        _, shared, _ = _points(BUILTIN[name], CASES[name])
        _assert_owns_numbers(_leaves(shared[0]), _leaves(shared[1]))
    assert shared[1].drivers is not None


def _assert_owns_numbers(template, own):
    for name, value in own.items():
        if name in ("replica_models", "replica_ranges"):
            continue
        if name in NUMBERS:
            assert value is not template[name], name
        elif isinstance(value, (np.ndarray, wp.array, list)):
            assert value is template[name], name


@pytest.mark.parametrize("name", CASES)
def test_points_of_other_geometry_do_not_share(name):
    """Points that differ in a dress parameter share one geometry stage and one finalize; a point that differs in
    a geometry parameter gets its own of both."""
    scene, groups = BUILTIN[name], GROUPS[name]
    values = [scene.resolve(o) for o in CASES[name]]
    memo = GeometryMemo()
    stages = [memo.geometry_of(scene, v) for v in values]
    assert len(memo._entries) == len(set(groups))
    assert all((stages[i] is stages[j]) == (groups[i] == groups[j]) for i in range(len(values)) for j in range(len(values)))
    _, shared, _ = _points(scene, CASES[name])
    same = lambda i, j: shared[i].air.elements is shared[j].air.elements
    assert all(same(i, j) == (groups[i] == groups[j]) for i in range(len(values)) for j in range(len(values)))
    assert not share_topology(shared) and share_topology([m for m, g in zip(shared, groups) if g == 0])


@pytest.mark.parametrize("name", CASES)
def test_a_geometry_stage_reads_no_dress_parameter_and_stays_undressed(name):
    scene = BUILTIN[name]
    memo = GeometryMemo()
    built = scene.builder(scene.resolve(CASES[name][0]), memo)
    (names, _, stage), = memo._entries
    assert not set(names) & DRESSED[name]
    assert not stage.spin_drivers and not stage.frame_hooks and all(c.motion is None for c in stage.colliders)
    assert built.spin_drivers or built.frame_hooks or any(c.motion is not None for c in built.colliders) or name == "pile_2d"


def test_set_density_and_velocity_give_what_add_gives():
    """A builder's masses and velocities made anew (a dress stage's set_density, set_velocity) are bit for bit those
    its add_* make for these numbers: polygons, boxes, blobs and pinned strips; a collider's stay 0."""
    def scene(density, velocity):
        b = SceneBuilder("numbers")
        b.add_box("box", (0.3, 0.4), (0.21, 0.13), angle=0.7, velocity=velocity, density=density)
        b.add_collider("wall", [(0.0, 0.0), (0.1, 0.0), (0.1, 0.1)])
        b.add_blob("blob", (0.8, 0.5), 0.11, segments=7, velocity=velocity, density=density)
        b.add_rigid_polygon("tri", [(1.0, 1.0), (1.3, 1.05), (1.1, 1.2)], velocity=velocity, density=density)
        b.add_strip("strip", 0.0, 1.0, 0.05, 0.01, 5, density=density)
        return b

    dressed = scene(1.0, (0.0, 0.0))
    dressed.set_density(37.3)
    dressed.set_velocity((0.25, -1.5), names={"box", "blob", "tri"})
    for got, want in zip(dressed.arrays(), scene(37.3, (0.25, -1.5)).arrays()):
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
    assert dressed.arrays()[2][4:7].tolist() == [0.0] * 3  # the wall (after the box's 4 corners)
    geometry = scene(1.0, (0.0, 0.0))  # copies of one geometry, the density again (its result kept), another, again
    for density in (37.3, 37.3, 5.0, 37.3):
        copy = geometry.copy()
        copy.set_density(density)
        assert copy.arrays()[2].tobytes() == scene(density, (0.0, 0.0)).arrays()[2].tobytes()
    assert geometry.arrays()[2].tobytes() == scene(1.0, (0.0, 0.0)).arrays()[2].tobytes()


@pytest.mark.parametrize("name", CASES)
def test_tiled_merge_equals_the_merge_of_models_built_alone(name):
    _, shared, alone = _points(BUILTIN[name], CASES[name])
    same = [k for k, m in enumerate(shared) if m.air.elements is shared[0].air.elements]
    assert len(same) >= 2 and share_topology([shared[k] for k in same])
    merged, want = merge_models([shared[k] for k in same], "cpu"), merge_models([alone[k] for k in same], "cpu")
    assert_same_model(merged, want)
    if want.kinematics is not None:  # each replica's own motions, offset as the merge offsets them
        own = [c.motion for k in same for c in shared[k].kinematics.colliders]
        assert [c.motion for c in merged.kinematics.colliders] == own
        for c, d in zip(merged.kinematics.colliders, want.kinematics.colliders):
            assert (c.name, c.start) == (d.name, d.start) and np.array_equal(c.boundary, d.boundary)


BATCHES = {  # per scene: points of one geometry (other dress numbers) and one of another, and the frames run
    "stack_compress_2d": ([BASE, {**BASE, "compliance": 1e-4, "density": 80.0}, {**BASE, "gap": 0.02, "min_area_fraction": 1e-2}], 12),
    "pile_2d": ([{"bodies": 3}, {"bodies": 3, "density": 40.0, "drop_speed": 1.0, "blob_compliance": 1e-3}, {"bodies": 3, "seed": 5}], 6),
    "mixer_2d": ([{"bodies": 2}, {"bodies": 2, "spin": -3.0, "density": 30.0}, {"bodies": 3}], 6),
    "box_rotate_2d": ([{}, {"spin": 5.0, "drive_strength": 0.6, "density": 20.0}, {"box_size": 0.3}], 6),
}


@pytest.mark.parametrize("name", BATCHES)
def test_a_batch_of_shared_and_own_geometry_runs_as_its_points_alone(name):
    """Replicas that share a geometry stage and a model (other dress numbers) and one that does not (other
    geometry) step bit for bit as their own runs (the shared path under Simulation's batch)."""
    scene, (points, frames) = BUILTIN[name], BATCHES[name]
    assert_batch_runs_as_its_points([scene.resolve({**p, "frames": frames}) for p in points], scene, frames)


def assert_batch_runs_as_its_points(values, scene, frames):
    """The batch of ``values`` (built the batch's way) and each point's run alone step bit for bit alike; the batch."""
    batch = Simulation(scene, values, device="cpu")
    batch.run(frames)
    for rep, v in zip(batch.replicas, values):
        sim = Simulation(scene, v, device="cpu")
        sim.run(frames)
        assert rep.alive and np.array_equal(rep.positions(), sim.positions())
        key = lambda m: (m.inverted, m.min_quality, m.max_air_violation, m.max_distance_error, m.intersections, m.order_violations, m.flips)
        assert [key(m) for m in rep.history] == [key(m) for m in sim.history]
    return batch


def test_a_geometry_stage_runs_once_for_the_points_that_agree_on_what_it_reads():
    """stack_compress_2d's geometry stage reads no density, compliance or timing: points that differ in those (and
    in solver settings) dress copies of one geometry, each with its own compliances, piston hook and motion; other
    gap or segments build anew; the stage's builder itself stays undressed."""
    scene = BUILTIN["stack_compress_2d"]
    values = [scene.resolve(o) for o in CASES["stack_compress_2d"] + [{**BASE, "density": 80.0}]]
    memo = GeometryMemo()
    builders = [scene.builder(v, memo) for v in values]
    assert len(memo._entries) == 3  # BASE (also other compliance, density, area_compliance, press_speed), gap, segments
    first = memo._entries[0][2]
    assert not first.frame_hooks and all(c.motion is None for c in first.colliders)
    assert all(np.all(block[1] == 0.0) for block in first.distances)
    for b, v in zip(builders, values):
        (piston,) = b.frame_hooks
        assert isinstance(piston, Piston) and piston.p is v
        assert next(c for c in b.colliders if c.name == "piston").motion is piston.motion
        assert b.distances[0][1][0] == v["compliance"] and b.areas[0][1][0] == v["area_compliance"]
    assert len({id(b.frame_hooks[0]) for b in builders}) == len(builders)


def _two_stage(geometry):
    return SceneDef(name="two_stages", dimension=2, summary="", params=(), build=lambda v: None, geometry=geometry,
                    dress=lambda b, v: None)


def test_a_geometry_stage_that_keeps_its_values_fails_loudly():
    """A geometry stage whose parts read the values after it returned would read one point's values for all."""
    kept = {}

    def geometry(p):
        kept["p"] = p
        b = BUILTIN["pile_2d"].build(dict(p.items()))  # reads every value: keyed on all of them
        return b

    scene = BUILTIN["pile_2d"]
    shared = _two_stage(geometry)
    memo = GeometryMemo()
    a, b = scene.resolve({"bodies": 3}), scene.resolve({"bodies": 3, "min_area_fraction": 1e-2})
    shared.builder(a, memo)
    shared.builder(b, memo)
    assert len(memo._entries) == 2  # iterating the values keys the stage on every one of them
    with pytest.raises(RuntimeError, match="kept its parameters"):
        kept["p"]["bodies"]
