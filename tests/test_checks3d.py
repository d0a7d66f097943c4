"""A checked 3D frame's two exact checks issued together (checks3d.FrameChecks3D, a batch's BatchChecks3D): the same
pairs and order counts as each check alone and as the host reference, through a pair buffer that overflows, and one
memset and one read a frame (a batch: for all its replicas)."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp import readback
from airmesh_warp.checks3d import FrameChecks3D
from airmesh_warp.errors import InputError
from airmesh_warp.geometry.intersections3d import find_triangle_intersections
from airmesh_warp.model3d import layer_order_violations_3d
from airmesh_warp.replicas import batch_checks3d
from airmesh_warp.scenes import BUILTIN
from airmesh_warp.simulation import Simulation


def _squeezed(device):
    scene = BUILTIN["layers_squeeze_3d"]
    return Simulation(scene, scene.resolve({"layers": 3, "resolution": 8, "frames": 1}), device=device)


def _tangled(sim) -> np.ndarray:
    """Rest positions with two vertices of the top sheet pushed through the sheets below (pairs and order off)."""
    x = sim.model.rest_positions.astype(np.float32).copy()
    (check,) = sim.model.layer_checks
    top = check.layers[2]
    x[top[[10, 20]], 1] -= 0.2
    return x


def test_both_checks_at_once_match_each_alone_and_the_reference(device):
    sim = _squeezed(device)
    m = sim.model
    checks = FrameChecks3D(m, device)
    for x in (m.rest_positions.astype(np.float32), _tangled(sim)):
        xd = wp.array(x, dtype=wp.vec3, device=device)
        reference = find_triangle_intersections(x, m.check_triangles, m.check_triangle_owner, device=device, prefilter=False)
        order = layer_order_violations_3d(m, x)
        assert checks.run(xd) == (len(reference), order)
        assert np.array_equal(checks.checker.find(xd), reference)
    assert len(reference) > 0 and order > 0  # the tangled positions test something


def test_an_overflowing_pair_buffer_is_grown_and_the_counts_stay(device):
    sim = _squeezed(device)
    m = sim.model
    x = _tangled(sim)
    reference = find_triangle_intersections(x, m.check_triangles, m.check_triangle_owner, device=device, prefilter=False)
    checks = FrameChecks3D(m, device)
    checks.checker.pairs = wp.empty((1, 2), dtype=wp.int32, device=device)  # room for one undecided pair
    got = checks.run(wp.array(x, dtype=wp.vec3, device=device))
    assert got == (len(reference), layer_order_violations_3d(m, x)) and checks.checker.pairs.shape[0] > 1


def test_a_non_finite_position_is_reported(device):
    sim = _squeezed(device)
    x = sim.model.rest_positions.astype(np.float32).copy()
    x[5, 0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        FrameChecks3D(sim.model, device).run(wp.array(x, dtype=wp.vec3, device=device))


def test_a_checked_frame_zeroes_and_reads_its_counts_once(monkeypatch):
    """On a clean state: one memset and one read (Readback.result; no other array read) for both checks."""
    sim = _squeezed("cpu")
    sim.exact_checks()  # builds the BVH and the layer meshes
    calls = {"read": 0, "other_read": 0, "memset": 0}
    numpy, result, zero = wp.array.numpy, readback.Readback.result, wp.array.zero_
    inside = [False]

    def counted_result(self):
        calls["read"] += 1
        inside[0] = True
        try:
            return result(self)
        finally:
            inside[0] = False

    def counted_numpy(self):
        calls["other_read"] += not inside[0]
        return numpy(self)

    def counted_zero(self):
        calls["memset"] += 1
        return zero(self)

    monkeypatch.setattr(readback.Readback, "result", counted_result)
    monkeypatch.setattr(wp.array, "numpy", counted_numpy)
    monkeypatch.setattr(wp.array, "zero_", counted_zero)
    assert sim.exact_checks() == (0, 0)
    assert calls == {"read": 1, "other_read": 0, "memset": 1}


def test_a_batch_checks_its_replicas_with_one_read_and_replayed_launches(monkeypatch):
    """A checked frame of a batch of two: one read of both replicas' counts, and (each replica's view of the
    positions kept) their launches replayed frame after frame; the counts are each replica's own."""
    from airmesh_warp import simulation

    scene = BUILTIN["layers_drop_3d"]
    values = scene.resolve({"layers": 2, "resolution": 4})
    sim = Simulation(scene, [values, dict(values)], device="cpu")
    sim.step_frame()
    calls, inside = {"packed": 0, "read": 0}, [False]
    launch, result, record_checks = wp.launch, readback.Readback.result, simulation.record_checks

    def counted_launch(*args, **kwargs):
        calls["packed"] += inside[0]
        return launch(*args, **kwargs)

    def counted_result(self):
        calls["read"] += inside[0]
        return result(self)

    def checks(*args):
        inside[0] = True
        try:
            return record_checks(*args)
        finally:
            inside[0] = False

    monkeypatch.setattr(wp, "launch", counted_launch)
    monkeypatch.setattr(readback.Readback, "result", counted_result)
    monkeypatch.setattr(simulation, "record_checks", checks)
    frames = [sim.step_frame() for _ in range(2)]
    assert calls == {"packed": 0, "read": 2}
    assert [[m.intersections, m.order_violations] for f in frames for m in f] == [[0, 0]] * 4
    x = sim.state.x.numpy().copy()  # replica 1's top sheet pushed through the sheet below, replica 0 as it is
    (check,) = sim.replicas[1].model.layer_checks
    x[sim.replicas[1].span.particles[0] + check.layers[1], 1] -= 0.2
    sim.state.x.assign(x)
    found = batch_checks3d(sim).run({r: rep.device_positions() for r, rep in enumerate(sim.replicas)})
    assert found[0] == (0, 0) and found[1] == sim.replicas[1].exact_checks() and min(found[1]) > 0
