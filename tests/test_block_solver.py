"""The 2D gs substeps as one block launch (gs_launch=block, block_solver.py): the same arithmetic as a launch
per color, bit for bit, with one thread and with a block of cooperative threads meeting at its barriers."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp import Simulation
from airmesh_warp.block_solver import wanted
from airmesh_warp.errors import InputError
from airmesh_warp.params import SolverSettings
from airmesh_warp.scenes_api import load_scene

# what each scene exercises: stack (a kinematic piston pressing at once: active air, object areas and their
# minimum, Coulomb friction),
# box_rotate (a spin driver), mixer (kinematics and drivers, device flips in its slotted layout)
CASES = [
    ("stack_compress_2d", {"layers": 3, "segments": 12, "collider_friction": 0.5, "wait_time": 0.0, "press_speed": 1.5}),
    ("box_rotate_2d", {}),
    ("mixer_2d", {"remesh_on": "device"}),
]


def _final(name, overrides, gs_launch, frames=4, threads=None, device="cpu"):
    scene = load_scene(name)
    values = scene.resolve({**overrides, "gs_launch": gs_launch, "frames": frames, "check_intersections": False})
    sim = Simulation(scene, values, device=device)
    if threads is not None:
        sim.solver.block.block_dim = threads
    for _ in range(frames):
        sim.step_frame()
    return sim


@pytest.mark.parametrize("name,overrides", CASES, ids=[c[0] for c in CASES])
def test_block_is_the_per_color_arithmetic(name, overrides):
    """On the CPU the block's one thread walks the colors in order: the per-color path's result exactly."""
    colors = _final(name, overrides, "colors")
    block = _final(name, overrides, "block")
    assert colors.solver.block is None and block.solver.block is not None
    assert block.solver.launches_per_substep() == 1
    np.testing.assert_array_equal(block.positions(), colors.positions())
    np.testing.assert_array_equal(block.state.v.numpy(), colors.state.v.numpy())


@pytest.mark.parametrize("name,overrides", CASES, ids=[c[0] for c in CASES])
def test_block_barriers_order_the_colors(name, overrides):
    """16 cooperative threads (Warp's CPU blocks) striding over each color, meeting at the barriers between
    colors and phases: still the per-color result bit for bit (a missing barrier lets a thread run ahead into
    the next color and read positions its neighbours have not yet written)."""
    colors = _final(name, overrides, "colors")
    before = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = True
    try:
        block = _final(name, overrides, "block", threads=16)
    finally:
        wp.config.enable_cpu_blocks = before
    np.testing.assert_array_equal(block.positions(), colors.positions())


def test_auto_and_refusals():
    """auto: the block for 2D gs (on CUDA up to a size); gs_launch=block with jacobi or in 3D is an error, not ignored."""
    model2d = Simulation(load_scene("box_rotate_2d"), device="cpu").model
    assert wanted(SolverSettings(gs_launch="auto"), model2d)
    assert not wanted(SolverSettings(gs_launch="colors"), model2d)
    assert wanted(SolverSettings(gs_launch="block"), model2d)
    assert not wanted(SolverSettings(gs_launch="auto", solver="jacobi"), model2d)
    with pytest.raises(InputError, match="gs_launch=block needs solver gs"):
        wanted(SolverSettings(gs_launch="block", solver="jacobi"), model2d)
    scene3d = load_scene("layers_drop_3d")
    with pytest.raises(InputError, match="a 3D scene"):
        Simulation(scene3d, scene3d.resolve({"gs_launch": "block", "resolution": 8}), device="cpu")


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs CUDA")
def test_block_on_cuda():
    """On CUDA auto picks the block; two runs are bit-identical and agree with the per-color launches."""
    name, overrides = "mixer_2d", {}
    a = _final(name, overrides, "auto", frames=10, device="cuda:0")
    b = _final(name, overrides, "auto", frames=10, device="cuda:0")
    c = _final(name, overrides, "colors", frames=10, device="cuda:0")
    assert a.solver.block is not None and c.solver.block is None
    np.testing.assert_array_equal(a.positions(), b.positions())
    assert np.abs(a.positions() - c.positions()).max() < 1e-3
    assert max(m.inverted for m in a.history) == 0 and a.count_intersections() == 0


def _batch(name, fractions, gs_launch, frames=4, threads=None, **overrides):
    scene = load_scene(name)
    values = [scene.resolve({**overrides, "gs_launch": gs_launch, "frames": frames, "min_area_fraction": f, "adaptive_substeps": False,
                             "check_intersections": False}) for f in fractions]
    sim = Simulation(scene, values, device="cpu")
    if threads is not None:
        sim.solver.block.block_dim = threads
    for _ in range(frames):
        sim.step_frame()
    return sim


@pytest.mark.parametrize("remesh_on", ["device", "host"])
def test_a_batch_runs_a_block_per_replica(remesh_on):
    """A batch: one block per replica, each over its replica's part of every color (device flips: slots per color
    and replica; host flips: each color's per-replica ranges, recomputed after a recoloring). The per-color result,
    bit for bit, with one thread and with 16 cooperative ones per block, and flips in every replica."""
    fractions = (1e-3, 2e-3, 5e-3)
    colors = _batch("mixer_2d", fractions, "colors", remesh_on=remesh_on)
    block = _batch("mixer_2d", fractions, "block", remesh_on=remesh_on)
    assert block.solver.block.replicas == 3
    assert (block.device_flips.ranges.groups == 3) if remesh_on == "device" else block.device_flips is None
    assert all(sum(m.flips for m in rep.history) > 0 for rep in block.replicas)
    np.testing.assert_array_equal(block.positions(), colors.positions())
    before = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = True
    try:
        threaded = _batch("mixer_2d", fractions, "block", threads=16, remesh_on=remesh_on)
    finally:
        wp.config.enable_cpu_blocks = before
    np.testing.assert_array_equal(threaded.positions(), colors.positions())


def test_a_grown_layout_forgets_the_block_graphs(monkeypatch):
    """The block reads the air's color ranges: when a recoloring outgrows the layout (new arrays), the captured
    graphs must go, on the CPU too, where the per-color path's one ordered launch reads no capacity."""
    sim = _final("mixer_2d", {}, "block", frames=3)
    sim.solver.capture_after = 1
    sim.step_frame()
    assert sim.solver._graphs
    r = sim.solver._ranges[id(sim.model.air)]
    monkeypatch.setattr(r, "update", lambda *args, **kwargs: False)
    sim.solver.topology_changed()
    assert not sim.solver._graphs
