"""A batch's set-up done at once (particle sizes, merged colliders, settings) equals the one-by-one forms, bit for bit."""

from dataclasses import fields, replace

import numpy as np
import pytest

from airmesh_warp.replicas import merge_models
from airmesh_warp.scenes_api import load_scene
from airmesh_warp.substeps import NO_SIZE, particle_sizes


def _sizes_one_by_one(model) -> np.ndarray:
    """particle_sizes as it was: each object's sums on its own."""
    x = model.rest_positions
    size = np.full(model.num_particles, NO_SIZE, np.float32)
    for o in model.objects:
        s = 0.0
        if o.kind == "solid" and model.dimension == 2 and len(o.boundary):
            a, b = x[o.boundary[:, 0], :2], x[o.boundary[:, 1], :2]
            area = 0.5 * abs(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
            s = 2.0 * area / max(np.linalg.norm(b - a, axis=1).sum(), 1e-30)
        elif o.kind == "solid" and o.faces is not None and len(o.faces):
            f = x[o.start + np.asarray(o.faces)]
            cross = np.cross(f[:, 1] - f[:, 0], f[:, 2] - f[:, 0])
            volume = abs(np.einsum("ij,ij->i", f[:, 0], cross).sum()) / 6.0
            s = 3.0 * volume / max(0.5 * np.linalg.norm(cross, axis=1).sum(), 1e-30)
        size[o.start : o.start + o.count] = s
    return size


def _models(name, overrides):
    scene = load_scene(name)
    return [scene.builder(scene.resolve(o)).finalize("cpu") for o in overrides]


@pytest.mark.parametrize("name, overrides", [
    ("pile_2d", [{"bodies": 3}, {"bodies": 5}]),
    ("stack_compress_2d", [{"layers": 2, "segments": 6}, {"layers": 3, "segments": 6}, {"layers": 2, "segments": 9}]),
    ("box_rotate_2d", [{}]),
    ("mixer_2d", [{"bodies": 4}]),
    ("layers_drop_3d", [{"layers": 2, "resolution": 5}]),
])
def test_particle_sizes_equal_each_objects_own_sums(name, overrides):
    models = _models(name, overrides)
    for model in models + [merge_models(models, "cpu")]:
        assert particle_sizes(model).tobytes() == _sizes_one_by_one(model).tobytes()


def test_merged_colliders_are_the_replicas_offset():
    models = _models("stack_compress_2d", [{"layers": 2, "segments": 6}, {"layers": 3, "segments": 6}])
    merged = merge_models(models, "cpu")
    offsets = [0, models[0].num_particles]
    expected = [replace(c, name=f"r{r}/{c.name}", start=c.start + off, boundary=c.boundary + off)
                for r, (m, off) in enumerate(zip(models, offsets)) for c in m.colliders]
    assert len(merged.colliders) == len(expected)
    for got, want in zip(merged.colliders, expected):
        for f in fields(want):
            a, b = getattr(got, f.name), getattr(want, f.name)
            assert (np.array_equal(a, b) if isinstance(b, np.ndarray) else a is b or a == b), f.name
