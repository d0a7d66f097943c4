"""2D edge flips on the device (device_flips.py, kernels/flips.py): the float64 rule against the host's, and a
flipping scene whose topology, colors, launch layout and incidence rows stay consistent mid-frame."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp import Simulation
from airmesh_warp.errors import InputError
from airmesh_warp.incidence import incidence_rows
from airmesh_warp.kernels import flips as kf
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


def test_the_host_remesher_below_the_quality_floor_and_the_device_flips_share_one_topology():
    """A floor above every quality makes the host remesh after each frame too; the device flips then go on from
    the host's topology (reset) and the next frames stay consistent and clean."""
    scene = load_scene("pile_2d")
    sim = Simulation(scene, scene.resolve({"remesh_on": "device", "quality_floor": 1.0, "frames": 6}), device="cpu")
    summary = sim.run(6)
    assert summary.max_inverted == 0 and summary.intersections == 0 and summary.flips > 0
    _check_device_state(sim)
