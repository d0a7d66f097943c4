"""Each built-in 2D scene on every available device (CPU, CUDA where present: the ``device`` fixture), long enough to reach its hard part.

Every frame: zero intersections by the independent exact segment check (no use of the air mesh) and
zero inverted air triangles at the end of the frame. Plus what each scene is about: layer order and
spring-back (stack), rest (pile), locking without remeshing and free turning with it (box), stirring
(mixer).
"""

import numpy as np

from airmesh_warp import Simulation, load_scene


def run(name, device, frames=None, **overrides):
    scene = load_scene(name)
    values = scene.resolve(overrides)
    sim = Simulation(scene, values, device=device)
    frames = values["frames"] if frames is None else frames
    states = [sim.positions()]
    for _ in range(frames):
        sim.step_frame()
        states.append(sim.positions())
    return sim, states


def assert_clean(sim):
    bad = [(m.frame, m.inverted, m.intersections) for m in sim.history if m.inverted or m.intersections]
    assert not bad, f"(frame, inverted, intersections) where not clean: {bad[:5]}"
    assert all(m.intersections == 0 for m in sim.history)  # the check ran on every frame


def box_turn(states, start):
    """Accumulated rotation [rad] of the box whose corners start at particle ``start``."""
    edge = np.array([s[start + 1, :2] - s[start, :2] for s in states])
    return float(np.unwrap(np.arctan2(edge[:, 1], edge[:, 0]))[-1] - np.arctan2(edge[0, 1], edge[0, 0]))


def test_stack_compress_keeps_order_and_springs_back(device):
    sim, states = run("stack_compress_2d", device, frames=200, layers=3, segments=12, press_speed=0.3, hold_time=0.1, release_speed=0.4)
    assert_clean(sim)
    piston = sim.frame_hooks[0]
    assert piston.phase == "done", "the piston pressed, held and withdrew"
    assert piston.min_gaps <= 0.01 * piston.rest_gaps * 1.0001, "gaps closed to compress_ratio of rest"
    # order of the layers along the middle column, at every frame
    for x in states:
        ys = [(x[b, 1], x[t, 1]) for b, t in piston.layers]
        for (b0, t0), (b1, t1) in zip(ys, ys[1:]):
            assert t0 < b1, "a layer passed the one above it"
    # "air meshes have a memory": the layers come back near their rest heights
    rest, end = states[0], states[-1]
    gap = sim.values["gap"]
    for b, t in piston.layers:
        assert abs(end[b, 1] - rest[b, 1]) < 0.2 * gap


def test_pile_comes_to_rest_without_intersections(device):
    sim, states = run("pile_2d", device, frames=150, bodies=6, drop_speed=3.0)
    assert_clean(sim)
    dynamic = sim.model.inv_mass_np > 0
    speed = np.linalg.norm(sim.state.v.numpy()[dynamic], axis=1)
    assert speed.max() < 0.1, f"still moving at {speed.max():.3f} m/s"
    assert states[-1][dynamic, 1].max() < states[0][dynamic, 1].min() + 0.5, "the bodies fell and piled"


def test_box_rotate_locks_without_remeshing_and_turns_with_it(device):
    sim, states = run("box_rotate_2d", device, frames=300)
    assert_clean(sim)
    start = sim.model.objects[0].start
    assert box_turn(states, start) > 2 * 2 * np.pi, "at least two full turns with remeshing"
    locked, states_locked = run("box_rotate_2d", device, frames=300, remesh_interval=0, quality_floor=0.0)
    assert box_turn(states_locked, start) < 0.5 * np.pi, "without remeshing the air mesh locks the box"
    assert sum(m.flips for m in sim.history) > 0 and sum(m.flips for m in locked.history) == 0


def test_mixer_stirs_without_intersections(device):
    sim, states = run("mixer_2d", device)
    assert_clean(sim)
    dynamic = sim.model.inv_mass_np > 0
    moved = np.linalg.norm(states[-1][dynamic, :2] - states[0][dynamic, :2], axis=1)
    assert np.median(moved) > 0.05, "the blade moved the bodies"
    assert sum(m.flips for m in sim.history) > 0


def test_stack_piston_motion_is_its_offset_clamped_at_zero():
    from airmesh_warp.scenes.stack_compress_2d import Piston

    piston = Piston({"layers": 1, "gap": 0.01}, [], 0.0, 0.1)
    for y0, speed, t0 in [(0.0, -0.15, 0.1), (-0.02, 0.3, 1.0), (-0.0, 0.0, 0.0), (0.0, 0.3, 0.2)]:
        piston.y0, piston.speed, piston.t0 = y0, speed, t0
        for t in np.linspace(0.0, 2.0, 41):
            (dx, dy, dz), angle = piston.motion(float(t))
            assert (dx, dz, angle) == (0.0, 0.0, 0.0)
            assert repr(dy) == repr(min(0.0, piston.offset(float(t))))  # -0.0 and 0.0 apart
