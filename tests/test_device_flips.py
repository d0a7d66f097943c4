"""2D edge flips on the device (device_flips.py, kernels/flips.py): the float64 rule against the host's, and a
flipping scene whose topology, colors, launch layout and incidence rows stay consistent mid-frame."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp import Simulation, device_flips
from airmesh_warp.coloring import color_groups
from airmesh_warp.errors import InputError
from airmesh_warp.incidence import incidence_rows
from airmesh_warp.kernels import flips as kf
from airmesh_warp.kernels import remesh as kr
from airmesh_warp.remesh import Remesher, validate_triangulation
from airmesh_warp.scenes_api import load_scene


@wp.kernel
def _gains64(p: wp.array(dtype=wp.vec3), hysteresis: float, out: wp.array(dtype=wp.float64)):
    i = wp.tid()
    a, b, c, d = kf.xy64(p[4 * i]), kf.xy64(p[4 * i + 1]), kf.xy64(p[4 * i + 2]), kf.xy64(p[4 * i + 3])
    out[i] = kf.flip_gain64(a, b, c, d, a, b, c, d, hysteresis)


def test_flip_gain64_is_the_host_float64_check():
    """On random quads a, b, c, d (t0 = a b c, t1 = b a d): legal exactly where Remesher._check64 says so, with its gain."""
    rng = np.random.default_rng(3)
    n = 400
    quads = rng.normal(size=(n, 4, 2)).astype(np.float32)
    tris = np.array([[0, 1, 2], [1, 0, 3]], np.int32)
    rem = Remesher(tris, None, "cpu")
    e = np.array([rem.edge_id(0, 1)], np.int64)
    ok_host, gain_host = np.zeros(n, bool), np.zeros(n)
    for i in range(n):
        ok, gain, _ = rem._check64(quads[i].astype(np.float64), e)
        ok_host[i], gain_host[i] = ok[0], gain[0]
    p = np.zeros((4 * n, 3), np.float32)
    p[:, :2] = quads.reshape(-1, 2)
    out = wp.zeros(n, dtype=wp.float64, device="cpu")
    wp.launch(_gains64, dim=n, inputs=[wp.array(p, dtype=wp.vec3, device="cpu"), 0.05], outputs=[out], device="cpu")
    gain = out.numpy()
    assert ok_host.sum() > 20 and (~ok_host).sum() > 20  # both outcomes exercised
    np.testing.assert_array_equal(gain > 0.0, ok_host)
    np.testing.assert_allclose(gain[ok_host], gain_host[ok_host], rtol=1e-12)


def _check_device_state(sim):
    """The device topology, colors, slotted layout and rows as the kernels left them (before the frame's pull)."""
    flips, air = sim.device_flips, sim.model.air
    tris = air.elements_wp.numpy()
    n = sim.model.num_particles
    ev, et, te = flips.edge_vertices.numpy(), flips.edge_triangles.numpy(), flips.tri_edges.numpy()
    problems = validate_triangulation(sim.positions(), tris, sim.model.constrained_edges, adjacency=(ev, et, te))
    assert problems == [], problems
    colors = flips.colors.numpy()
    for c in np.unique(colors):
        members = tris[colors == c].ravel()
        assert members.size == np.unique(members).size, f"color {c} has two triangles sharing a particle"
    r = flips.ranges
    slots, pos, pairs = r.slots.numpy(), r.pos.numpy(), r.ranges.numpy().reshape(-1, 2)
    placed = slots[slots >= 0]
    assert np.array_equal(np.sort(placed), np.arange(air.count)), "every triangle in exactly one slot"
    assert np.array_equal(slots[pos], np.arange(air.count))
    block = np.searchsorted(r.base, pos, side="right") - 1
    assert np.array_equal(block, colors), "each triangle in its color's block"
    assert (pos < pairs[colors, 1]).all() and (pairs[:, 1] <= r.limits.numpy()).all()
    start, codes = flips.rows.start.numpy(), flips.rows.codes.numpy()
    fresh_start, fresh_codes = incidence_rows(tris, n)
    for i in range(n):
        row = codes[start[i]:start[i + 1]]
        np.testing.assert_array_equal(row[row >= 0], fresh_codes[fresh_start[i]:fresh_start[i + 1]])


def test_device_flips_keep_topology_colors_and_rows_consistent_mid_frame():
    scene = load_scene("pile_2d")
    sim = Simulation(scene, scene.resolve({"remesh_on": "device", "adaptive_substeps": False}), device="cpu")
    assert sim.device_flips is not None
    s = sim.settings
    done = 0
    for frame in range(6):
        sim.solver.set_kinematics(sim.state.time, sim.dt, s.substeps, sim.control)
        for k in range(s.substeps):
            sim.solver.advance(sim.state, sim.dt, 1, first=k, control=sim.control)
            sim.device_flips.launch(sim.state.x, sim.state.v, 0.0, s.flip_quality, s.flip_hysteresis)
        done += int(sim.device_flips.counts.numpy()[1:].sum())
        _check_device_state(sim)
        flips, overflowed = sim.device_flips.pull()
        assert not overflowed
        if flips.sum():
            sim._air_rewritten(sim.model.air.elements, np.flatnonzero(flips))
        _check_device_state(sim)  # and after the frame's new layout
        # the layout is made from the host's colors (Solver.topology_changed): the order the device holds
        np.testing.assert_array_equal(color_groups(sim.model.air.colors, len(sim.model.air.offsets) - 1)[0], sim.model.air.order.numpy())
    assert done > 0, "the pile flips in its first frames"


def test_a_flipping_scene_on_device_flips_is_clean_and_flips_as_often_as_the_host():
    scene = load_scene("pile_2d")
    runs = {}
    for where in ("host", "device"):
        sim = Simulation(scene, scene.resolve({"remesh_on": where, "frames": 16}), device="cpu")
        runs[where] = sim.run(16)
    device, host = runs["device"], runs["host"]
    assert device.max_inverted == 0 and device.intersections == 0 and device.frames_checked == 17
    assert 0.8 * host.flips <= device.flips <= 1.25 * host.flips, (host.flips, device.flips)


def test_a_full_color_block_reruns_the_frame_with_more_room(monkeypatch):
    from airmesh_warp import launch_ranges

    monkeypatch.setattr(launch_ranges, "SLACK", 1.0)
    monkeypatch.setattr(launch_ranges, "PAD", 1)  # every block full from the start: the first flip overflows
    scene = load_scene("pile_2d")
    sim = Simulation(scene, scene.resolve({"remesh_on": "device", "frames": 4}), device="cpu")
    summary = sim.run(4)
    assert sim.device_flips.ranges.grown > 0
    assert summary.flips > 0 and summary.max_inverted == 0 and summary.intersections == 0


def test_device_flips_need_gs():
    scene = load_scene("pile_2d")
    with pytest.raises(InputError, match="remesh_on=device needs solver gs"):
        Simulation(scene, scene.resolve({"remesh_on": "device", "solver": "jacobi"}), device="cpu")


def test_auto_flips_on_the_host_on_the_cpu_and_on_the_device_on_cuda(device):
    scene = load_scene("box_rotate_2d")
    sim = Simulation(scene, scene.resolve({}), device=device)
    assert (sim.device_flips is not None) == wp.get_device(device).is_cuda


def test_device_flips_in_a_captured_graph_equal_plain_launches():
    scene = load_scene("mixer_2d")
    out = []
    for graph in (True, False):
        sim = Simulation(scene, scene.resolve({"remesh_on": "device", "frames": 12}), device="cpu")
        sim.solver.settings.use_graph = graph
        sim.solver.capture_after = 1  # the CPU captures from the first frame
        sim.run(12)
        out.append((sim.positions(), sim.model.air.elements.copy(), sum(m.flips for m in sim.history)))
    assert out[0][2] > 0
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])


def test_the_host_remesher_below_the_quality_floor_and_the_device_flips_share_one_topology(monkeypatch):
    """A floor above every quality, and the device's count of flips left below it forced up, make the host remesh
    after each frame too; the device flips then go on from the host's topology (reset) and the next frames stay
    consistent and clean."""
    pull = device_flips.DeviceFlips.pull

    def pull_leaving_flips(self):
        out = pull(self)
        self.flippable_below_floor[:] = 1
        return out

    monkeypatch.setattr(device_flips.DeviceFlips, "pull", pull_leaving_flips)
    scene = load_scene("pile_2d")
    sim = Simulation(scene, scene.resolve({"remesh_on": "device", "quality_floor": 1.0, "frames": 6}), device="cpu")
    summary = sim.run(6)
    assert sim.floor_remeshes_on_host > 0
    assert summary.max_inverted == 0 and summary.intersections == 0 and summary.flips > 0
    _check_device_state(sim)


# pile_2d's air quality falls from 0.088 to 0.075 in its first 8 frames (0.003 at frame 12): a floor of 0.085 is crossed at frame 3
FLOOR = 0.085


def _floor_only(monkeypatch, device, frames=12, floors=(FLOOR,)):
    """pile_2d with the substeps' device flips off (0 rounds), so that only the quality floor flips; the host
    remesher must not be called."""
    monkeypatch.setattr(device_flips, "DEVICE_ROUNDS", 0)

    def no_host_remesher(self, *args):
        raise AssertionError("the host remesher was called below the quality floor")

    monkeypatch.setattr(Simulation, "_remesh_whole", no_host_remesher)
    monkeypatch.setattr(Simulation, "_remesh_own", no_host_remesher)
    scene = load_scene("pile_2d")
    values = [scene.resolve({"remesh_on": "device", "quality_floor": f, "frames": frames}) for f in floors]
    return Simulation(scene, values if len(values) > 1 else values[0], device=device)


def test_the_quality_floor_flips_on_the_device_and_raises_the_quality(monkeypatch, device):
    sim = _floor_only(monkeypatch, device)
    raised = 0
    for _ in range(sim.settings.frames):
        m = sim.step_frame()
        before = float(sim.device_flips.gate.numpy()[0])  # the minimum quality before the frame's last floor rounds
        assert m.min_quality >= before  # flips only raise a pair's minimum
        raised += before < FLOOR and m.min_quality > before
        assert m.inverted == 0 and m.intersections == 0
    assert sim.floor_remeshes_on_host == 0
    assert sum(m.flips for m in sim.history) > 0, "below the floor, the device flipped"
    assert raised > 0, "and raised the minimum quality"
    assert len(sim.history) == sim.settings.frames + 1 and all(m.intersections == 0 for m in sim.history)
    _check_device_state(sim)


def test_flips_the_floor_rounds_leave_are_made_on_the_device_after_the_frames_new_layout(monkeypatch, device):
    """One floor round a frame leaves part of a cascade of flips: the rounds run again after the frame's read-back
    (Simulation._floor_on_device) and make them, still without the host remesher."""
    monkeypatch.setattr(device_flips, "FLOOR_ROUNDS", 1)
    sim = _floor_only(monkeypatch, device)
    pull, again = Simulation._pull_flips, []

    def pull_recorded(self, measure, check):
        done, ms = pull(self, measure, check)
        if not check:  # a retry: the frame's first read-back issues the check
            again.append(int(done.sum()))
        return done, ms

    monkeypatch.setattr(Simulation, "_pull_flips", pull_recorded)
    summary = sim.run(sim.settings.frames)
    assert sum(again) > 0 and sim.floor_remeshes_on_host == 0
    assert summary.max_inverted == 0 and summary.intersections == 0 and summary.frames_checked == sim.settings.frames + 1
    _check_device_state(sim)


def test_the_floor_count_is_what_the_host_remesher_would_flip(monkeypatch):
    """count_flippable_below_floor against the host remesher's own rule (its float32 mark, then its float64
    re-check and the edge index) on a jittered pile: the same number of legal flips."""
    monkeypatch.setattr(device_flips, "FLOOR_ROUNDS", 0)  # the count alone
    scene = load_scene("pile_2d")
    sim = Simulation(scene, scene.resolve({"remesh_on": "device", "quality_floor": 1.0}), device="cpu")
    s, rem = sim.settings, sim.remesher
    x = sim.positions()
    x[:, :2] += np.random.default_rng(5).normal(scale=0.01, size=(x.shape[0], 2)).astype(np.float32)
    sim.state.x.assign(wp.array(x, dtype=wp.vec3, device="cpu"))
    sim.device_flips.below_floor(sim.state.x, sim.state.v, 0.0, s.flip_quality, s.flip_hysteresis, sim._floors())
    count = int(sim.device_flips.flippable.numpy()[0])
    ids = rem._candidates
    flags = wp.zeros(ids.size, dtype=wp.int32, device="cpu")
    gains = wp.zeros(ids.size, dtype=float, device="cpu")
    wp.launch(kr.mark_flip_candidates, dim=ids.size, inputs=[sim.state.x, sim.state.x, rem.triangles_device, rem._ev_dev, rem._et_dev,
              rem._candidates_dev, s.flip_quality, s.flip_hysteresis], outputs=[flags, gains], device="cpu")
    marked = ids[flags.numpy() != 0].astype(np.int64)
    ok, _, _ = rem._check64(x[:, :2].astype(np.float64), marked)
    assert ok.sum() > 10
    assert count == int(ok.sum())


def test_the_floor_rounds_flip_only_the_replicas_below_their_floor(monkeypatch):
    """A batch: replica 0 with the floor, replica 1 without; only replica 0 flips (the substeps flip nothing)."""
    sim = _floor_only(monkeypatch, "cpu", frames=6, floors=(FLOOR, 0.0))
    sim.run(6)
    flips = [sum(m.flips for m in rep.history) for rep in sim.replicas]
    assert flips[0] > 0 and flips[1] == 0
    assert all(m.inverted == 0 and m.intersections == 0 for rep in sim.replicas for m in rep.history)


def test_flips_the_floor_rounds_leave_undone_go_to_the_host_remesher(monkeypatch):
    """No floor rounds and no substep flips: the count of what the host's rule still flips below the floor sends
    the frames to the host remesher, which flips them."""
    monkeypatch.setattr(device_flips, "DEVICE_ROUNDS", 0)
    monkeypatch.setattr(device_flips, "FLOOR_ROUNDS", 0)
    scene = load_scene("pile_2d")
    sim = Simulation(scene, scene.resolve({"remesh_on": "device", "quality_floor": FLOOR, "frames": 6}), device="cpu")
    summary = sim.run(6)
    assert sim.floor_remeshes_on_host > 0 and summary.flips > 0
    assert summary.max_inverted == 0 and summary.intersections == 0
    _check_device_state(sim)


def test_incidence_rows_equal_a_row_by_row_reference():
    """incidence_rows (a flipping batch's host rows, rebuilt each frame) against rows made particle by particle."""
    rng = np.random.default_rng(7)
    for n, k, a, room in [(30, 40, 3, 4), (12, 9, 2, 0), (50, 20, 4, 2), (5, 0, 3, 4), (40, 60, 3, 1)]:
        elements = rng.integers(0, n, (k, a))
        elements[rng.random((k, a)) < 0.1] = -1  # padding is left out
        start, codes = incidence_rows(elements, n, room)
        ref_start, ref_codes = [0], []
        for p in range(n):
            row = [e * 4 + slot for e in range(k) for slot in range(a) if elements[e, slot] == p]
            ref_codes += row + ([-1] * room if row else [])
            ref_start.append(len(ref_codes))
        assert start.dtype == codes.dtype == np.int32
        assert start.tolist() == ref_start and codes.tolist() == ref_codes


def test_rows_after_edits_equal_a_full_rebuild():
    """The rows after some elements changed (rows_after_edits: only their particles' rows sorted again) equal
    incidence_rows of the new elements: flips (each particle's use moved), padding, particles that lose their
    last element or gain a first one, and edits in a row."""
    from airmesh_warp.incidence import rows_after_edits

    rng = np.random.default_rng(11)
    for n, k, a, room in [(40, 60, 3, 4), (40, 60, 3, 0), (25, 30, 4, 2), (200, 300, 3, 4)]:
        elements = rng.integers(0, n - 5, (k, a))  # the last 5 particles start unused
        elements[rng.random((k, a)) < 0.05] = -1
        rows = incidence_rows(elements, n, room)
        for _ in range(6):
            after = elements.copy()
            edit = rng.choice(k, size=max(1, k // 10), replace=False)
            after[edit] = rng.integers(0, n, (edit.size, a))
            after[edit[:1], 0] = -1
            got = rows_after_edits(rows, elements, after, room)
            full = incidence_rows(after, n, room)
            assert got is not None and all(np.array_equal(x, y) and x.dtype == y.dtype for x, y in zip(got, full))
            elements, rows = after, got
        same = rows_after_edits(rows, elements, elements, room)  # nothing changed: the same rows
        assert same is not None and all(np.array_equal(x, y) for x, y in zip(same, incidence_rows(elements, n, room)))
        assert rows_after_edits(rows, elements, elements[::-1].copy(), room) is None  # most changed: the caller rebuilds


def test_slotted_layout_per_group_counts_and_slots():
    """A batch's slotted layout (a block per color and replica): each block holds its color's ids of its group,
    ascending, counted by bisection (groups id-contiguous) as a count of (color, group) pairs would."""
    from airmesh_warp.launch_ranges import ColorRanges

    rng = np.random.default_rng(5)
    group_of = np.repeat(np.arange(6), rng.integers(0, 9, 6))  # id-contiguous groups, some empty
    for _ in range(3):
        colors = rng.integers(0, 4, group_of.size)
        order, offsets = color_groups(colors, 4)
        r = ColorRanges(offsets, group_of.size, "cpu", order=order, group_of=group_of)
        unit = colors * r.groups + group_of
        assert r._unit_counts(offsets, order).tolist() == np.bincount(unit, minlength=4 * r.groups).tolist()
        slots, ranges = r.slots.numpy(), r.ranges.numpy().reshape(-1, 2)
        for u in range(4 * r.groups):
            assert slots[ranges[u, 0] : ranges[u, 1]].tolist() == np.flatnonzero(unit == u).tolist()
