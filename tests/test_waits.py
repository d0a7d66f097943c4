"""The host's waits on the device a frame: reads of device arrays (``wp.array.numpy``, ``Readback.result``) and
uploads (``transfer.upload`` / ``upload_rows``, ``transfer.Packed.write``), counted by call site as benchmarks/bench_floor.py
counts them (on the CPU they cost nothing; on CUDA each is a wait), so that a removed one cannot creep back."""

import sys
import traceback
from collections import Counter
from contextlib import contextmanager

import numpy as np
import warp as wp

from airmesh_warp import Simulation, readback, transfer
from airmesh_warp.coloring import color_groups
from airmesh_warp.remesh3d import TetRemesher
from airmesh_warp.scenes_api import load_scene
from airmesh_warp.substeps import BoundAhead, clamped, substep_bound


@contextmanager
def counted_waits():
    """A Counter of (kind, caller's file, caller's function): kind 'read' or 'upload'."""
    sites = Counter()

    def counting(kind, original, skip=()):
        def wrapped(*args, **kwargs):
            caller = traceback.extract_stack(limit=2)[0]
            where = caller.filename.rsplit("/", 1)[-1]
            if where not in skip:  # Readback.result's own reads are of pinned host buffers on CUDA
                sites[(kind, where, caller.name)] += 1
            return original(*args, **kwargs)
        return wrapped

    uploads = {"upload": transfer.upload, "upload_rows": transfer.upload_rows}  # every module's binding of them
    bound = [(m, name, f) for mod_name, m in sys.modules.items() if mod_name.startswith("airmesh_warp")
             for name, f in uploads.items() if getattr(m, name, None) is f]
    saved = [(wp.array, "numpy", wp.array.numpy), (readback.Readback, "result", readback.Readback.result),
             (transfer.Packed, "write", transfer.Packed.write)]
    wp.array.numpy = counting("read", wp.array.numpy, skip=("readback.py", "transfer.py"))
    readback.Readback.result = counting("read", readback.Readback.result, skip=("readback.py",))
    transfer.Packed.write = counting("upload", transfer.Packed.write)
    for m, name, f in bound:  # upload's own call of upload_rows is no second upload
        setattr(m, name, counting("upload", f, skip=("transfer.py",)))
    try:
        yield sites
    finally:
        for owner, name, original in saved:
            setattr(owner, name, original)
        for m, name, f in bound:
            setattr(m, name, f)


def total(sites, kind, where=None, name=None):
    return sum(n for (k, w, f), n in sites.items() if k == kind and where in (None, w) and name in (None, f))


def sim_of(name, device="cpu", **overrides):
    scene = load_scene(name)
    return Simulation(scene, scene.resolve(overrides), device=device)


def test_device_flips_frame_reads_three_times_and_uploads_once():
    """pile_2d with the flips on the device (as CUDA runs it): a frame reads back its flips, its metrics (the
    substep bound with them) and its exact check, and a frame that flipped uploads the slotted layout with the
    new color order and incidence rows in one copy; the device's order and rows are the host's."""
    sim = sim_of("pile_2d", bodies=6, remesh_on="device", quality_floor=0.0)
    sim.step_frame()
    frames = 6
    with counted_waits() as sites:
        for _ in range(frames):
            sim.step_frame()
    flipped = sum(m.flips > 0 for m in sim.history[-frames:])
    assert flipped >= 3
    assert total(sites, "read", "substeps.py") == 0  # the bound came with the metrics
    assert total(sites, "read") == 3 * frames, sites
    assert total(sites, "upload") == total(sites, "upload", "launch_ranges.py") == flipped, sites
    rows = sim.solver.air_incidence
    np.testing.assert_array_equal(rows.start.numpy(), rows.host[0])
    np.testing.assert_array_equal(rows.codes.numpy(), rows.host[1])
    air = sim.model.air
    np.testing.assert_array_equal(air.order.numpy(), air.order_host)
    np.testing.assert_array_equal(air.order_host, color_groups(air.colors, len(air.offsets) - 1)[0])


def test_3d_flips_read_no_rest_and_upload_once_a_pass():
    """layers_slide_3d: a remesh pass reads the positions (the host's exact checks need them) but not the air's
    rest values, which the host keeps; a pass that flipped uploads the air (elements, rest, minimum, order), its
    incidence rows and color ranges in one buffer, one upload."""
    sim = sim_of("layers_slide_3d")
    sim.step_frame()
    with counted_waits() as sites:
        for _ in range(2):
            sim.step_frame()
    passes = total(sites, "upload", "model.py", "write_packed")
    assert passes > 0
    assert total(sites, "read", "run_remesh.py") == 0 and total(sites, "read", "substeps.py") == 0, sites
    assert total(sites, "upload", "incidence.py") == total(sites, "upload", "launch_ranges.py") == 0, sites
    assert total(sites, "upload") == passes + total(sites, "upload", "remesh3d.py", "_upload") + total(sites, "upload", "solver.py", "set_kinematics"), sites


def test_3d_remesher_reads_and_uploads_once_a_round_as_on_cuda(device, monkeypatch):
    """layers_slide_3d with the remesher's reads as on CUDA (reads_together): a round reads its marks in one
    read-back (a pass's positions come with its first round's), and uploads the candidates it marks in one
    buffer: every candidate at a pass's first round (none where the pass before flipped nothing: the device has
    them), the tets it rewrote and its new candidates after; a frame adds one upload a flipping pass (the air),
    the colliders' transforms, the metrics' and the exact check's reads. The same flips as a run not counted.
    The adjacency as on CUDA: the sorted entries (the CPU's hash tables, remesh3d_switching, mark every candidate
    after a move, so that the pass after finds the device's lists current)."""
    monkeypatch.setattr(TetRemesher, "default_adjacency", "sorted")
    passes = []
    remesh = TetRemesher.remesh
    monkeypatch.setattr(TetRemesher, "remesh", lambda self, *a, **k: passes.append(remesh(self, *a, **k)) or passes[-1])
    sim = sim_of("layers_slide_3d", device)
    sim.remesher.reads_together = True
    sim.step_frame()
    before, frames = len(passes), 3
    with counted_waits() as sites:
        for _ in range(frames):
            sim.step_frame()
    counted = passes[before:]
    rounds = sum(r.rounds for r in counted)
    current = sum(r.flips == 0 for r in passes[before - 1 : -1])  # passes whose device lists were current
    flipping = sum(r.flips > 0 for r in counted)
    assert flipping > 3 and rounds > len(counted) and current > 0
    assert total(sites, "read", "remesh3d.py", "_read") == rounds, sites
    assert total(sites, "read", "remesh3d.py", "remesh") == 0, sites
    assert total(sites, "upload", "remesh3d.py", "_upload") == rounds - current, sites
    assert total(sites, "upload") == rounds - current + flipping + frames, sites
    outside = {k: n for k, n in sites.items() if k[0] == "read" and k[1] not in ("remesh3d.py", "kept_buffers.py")}  # KeptBuffers: the CPU's own
    assert sum(outside.values()) == 2 * frames, outside  # the metrics, the exact check
    assert [m.flips for m in sim.history] == [m.flips for m in sim_run("layers_slide_3d", frames + 1, device).history]


def sim_run(name, frames, device="cpu", **overrides):
    sim = sim_of(name, device, **overrides)
    for _ in range(frames):
        sim.step_frame()
    return sim


def test_the_bound_read_with_the_metrics_is_the_bound_of_the_next_frame(device):
    """The bound the last metrics brought back is what a fresh read at the frame's start gives, frame after
    frame (pile_2d on both remesh paths, with scripted colliders: mixer_2d)."""
    for name, extra in (("pile_2d", {"bodies": 6}), ("pile_2d", {"bodies": 6, "remesh_on": "device"}), ("mixer_2d", {})):
        sim = sim_of(name, device, **extra)
        for _ in range(4):
            known = sim._ahead.known
            assert known is not None and known[0] == BoundAhead.key(sim.state)
            sim.solver.motion_changed()  # the frame end's transforms computed again, not those set_kinematics wrote
            fresh = substep_bound(sim.model, sim.solver, sim.state, sim.frame_dt, sim._sizes, sim._bound_v, sim._bound, 1, 10**6)
            assert clamped(known[1], 1, 10**6) == fresh
            sim.step_frame()


def test_an_edit_of_the_state_or_a_frame_hook_reads_the_bound_afresh():
    """state_edited drops the bound the metrics brought (it is of the state before the edit), and so does a frame
    hook (stack_compress_2d's piston changes its motion): the next frame reads its own."""
    sim = sim_of("pile_2d", bodies=6, drop_speed=8.0)
    sim.step_frame()
    x = sim.positions()
    x[:, 1] += 0.01
    sim.state.x.assign(x)
    sim.state_edited()
    with counted_waits() as sites:
        n = sim.required_substeps()
    assert total(sites, "read", "substeps.py") == 1
    hooked = sim_of("stack_compress_2d")
    hooked.step_frame()
    assert hooked._ahead.known is None
    with counted_waits() as sites:
        hooked.step_frame()
    assert total(sites, "read", "substeps.py") == 1
    assert n >= sim.settings.substeps and np.isfinite(sim.positions()).all()


def test_scripted_colliders_upload_once_a_frame():
    """mixer_2d: the substeps' collider transforms and the frame end's (for the next frame's bound) go up in one
    upload a frame; frame_velocities uploads nothing of its own."""
    sim = sim_of("mixer_2d")
    sim.step_frame()
    with counted_waits() as sites:
        for _ in range(3):
            sim.step_frame()
    assert total(sites, "upload", "solver.py", "set_kinematics") == 3
    assert total(sites, "upload", "solver.py") == 3 and total(sites, "read", "substeps.py") == 0, sites


def test_3d_marks_read_together_make_the_same_flips():
    """TetRemesher.reads_together (CUDA's way: a marking's outputs and a pass's positions in one read-back each)
    on the CPU: the same flips, positions and tets as the views of the buffers, with one read a marking."""
    runs = []
    for together in (False, True):
        sim = sim_of("layers_slide_3d")
        sim.remesher.reads_together = together
        with counted_waits() as sites:
            for _ in range(2):
                sim.step_frame()
        runs.append((sim.positions(), sim.model.air.elements.copy(), [m.flips for m in sim.history], sites))
    (x0, t0, f0, _), (x1, t1, f1, sites) = runs
    assert sum(f0) > 0 and f0 == f1
    np.testing.assert_array_equal(x0, x1)
    np.testing.assert_array_equal(t0, t1)
    assert total(sites, "read", "remesh3d.py", "_read") > 0 and total(sites, "read", "remesh3d.py", "remesh") == 0, sites


def test_staged_packed_writes_give_the_same_runs(monkeypatch):
    """Every Packed written as on a GPU (a host staging array, one copy) on the CPU: the same flips and
    positions as writing the buffers in place (pile_2d with the device flips, layers_slide_3d); the 3D air's
    device arrays, incidence rows and color ranges (one buffer, one upload a pass) hold the host's values."""
    def run(name, frames, **overrides):
        sim = sim_run(name, frames, **overrides)
        return sim.positions(), [m.flips for m in sim.history], sim

    cases = [("pile_2d", 5, {"bodies": 6, "remesh_on": "device"}), ("layers_slide_3d", 2, {})]
    in_place = [run(name, frames, **extra)[:2] for name, frames, extra in cases]
    init = transfer.Packed.__init__
    monkeypatch.setattr(transfer.Packed, "__init__", lambda self, dtypes, capacity, device, staged=None, **kw: init(self, dtypes, capacity, device, True, **kw))
    for (name, frames, extra), (x, flips) in zip(cases, in_place):
        x_staged, flips_staged, sim = run(name, frames, **extra)
        assert sum(flips) > 0 and flips_staged == flips
        np.testing.assert_array_equal(x_staged, x)
    air, solver = sim.model.air, sim.solver
    assert air.packed.staged and solver.air_incidence.shared is air.packed
    np.testing.assert_array_equal(air.elements_wp.numpy(), air.elements)
    np.testing.assert_array_equal(air.rest.numpy(), air.packed.host("rest"))
    np.testing.assert_array_equal(air.order.numpy(), air.order_host)
    np.testing.assert_array_equal(air.order_host, color_groups(air.colors, len(air.offsets) - 1)[0])
    rows = solver.air_incidence
    np.testing.assert_array_equal(rows.start.numpy(), rows.host[0])
    np.testing.assert_array_equal(rows.codes.numpy(), rows.host[1])
    ranges = solver._ranges[id(air)].ranges.numpy().reshape(-1, 2)
    np.testing.assert_array_equal(ranges[: len(air.offsets) - 1], np.stack([air.offsets[:-1], air.offsets[1:]], axis=1))
