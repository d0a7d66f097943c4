"""Robust by default (issue 12): substeps from the motion, frames verified and redone, object triangles
that cannot invert. Small 2D scenes on the CPU; no timing assertions."""

import numpy as np
import warp as wp

from airmesh_warp import Simulation, load_scene
from airmesh_warp.runner import record_run


def sim_of(name, **overrides):
    scene = load_scene(name)
    return Simulation(scene, scene.resolve(overrides), device="cpu")


def test_fast_drop_takes_more_substeps_calm_start_does_not():
    """The bound raises a fast frame's substeps above the minimum and leaves a calm one at it; with
    adaptive_substeps off every frame takes exactly ``substeps``."""
    fast = sim_of("pile_2d", bodies=3, drop_speed=60.0)
    m = fast.step_frame()
    assert 8 < m.substeps <= 64
    calm = sim_of("pile_2d", bodies=3)
    assert calm.step_frame().substeps == 8
    fixed = sim_of("pile_2d", bodies=3, drop_speed=60.0, adaptive_substeps=False)
    assert fixed.step_frame().substeps == 8 and fixed.history[-1].retries == 0


def test_kinematic_collider_motion_counts():
    """A scripted collider's speed over the coming frame enters the bound (it has no velocity yet at rest)."""
    sim = sim_of("mixer_2d")
    assert sim.model.kinematics is not None
    v = sim.solver.frame_velocities(sim.state, sim.frame_dt, sim._bound_v).numpy()
    kin = sim.model.kinematics.particle.numpy()
    assert np.abs(sim.state.v.numpy()[kin]).max() == 0.0
    assert np.linalg.norm(v[kin], axis=1).max() > 0.0


def test_inverted_frame_is_redone_and_reported(monkeypatch):
    """A first attempt at 1 substep of a 60 m/s drop inverts air: the frame is restored from its start and
    redone at twice the substeps until clean; the redone frame is the frame a run at that count computes."""
    sim = sim_of("pile_2d", bodies=3, drop_speed=60.0, substeps=1)
    monkeypatch.setattr(sim, "required_substeps", lambda: 1)
    for _ in range(3):
        m = sim.step_frame()
        if m.retries:
            break
    assert m.retries >= 1 and m.substeps == 2 ** m.retries and m.inverted == 0 and not m.unresolved
    assert sim.summary(0.0).retries == sum(h.retries for h in sim.history)
    # the same frames, each at the substeps the redone run ended with: the same positions
    ref = sim_of("pile_2d", bodies=3, drop_speed=60.0, adaptive_substeps=False, substeps=1)
    for h in sim.history[1:]:
        ref.substeps = h.substeps
        ref.step_frame()
    assert np.array_equal(ref.positions(), sim.positions())
    assert ref.model.air.elements.tolist() == sim.model.air.elements.tolist()


def test_frame_inverted_at_the_cap_is_kept_and_counted(monkeypatch):
    sim = sim_of("pile_2d", bodies=3, drop_speed=60.0, substeps=1, max_substeps=1)
    monkeypatch.setattr(sim, "required_substeps", lambda: 1)
    for _ in range(5):
        sim.step_frame()
    bad = [m for m in sim.history if m.unresolved]
    assert bad and all(m.inverted > 0 and m.substeps == 1 for m in bad)
    s = sim.summary(0.0)
    assert s.unresolved_frames == len(bad) and s.max_inverted > 0


def test_exact_signs_decide_what_float32_cannot():
    """An air triangle made exactly flat counts as inverted, through the exact fallback."""
    sim = sim_of("box_rotate_2d")
    assert sim.history[0].inverted == 0 and sim.exact_inverted() == 0
    x = sim.state.x.numpy()
    i, _, k = sim.model.air.elements[0]
    x[k] = x[i]  # coincident: exactly zero area, whatever the rounding
    sim.state.x.assign(wp.array(x, dtype=wp.vec3, device="cpu"))
    assert sim.exact_inverted() >= 1
    assert sim.measure(0, 0.0, 0.0).inverted == sim.exact_inverted()


def test_pressed_strip_triangles_keep_positive_area():
    """Ten strips pressed to 0.5 % of their gaps (issue 12): no object triangle reaches zero or negative area
    and no boundary crosses another (the XPBD area constraint alone lets the top strip fold)."""
    sim = sim_of("stack_compress_2d", layers=10, compress_ratio=0.005, frames=130)
    tris = sim.model.areas.elements
    worst = np.inf
    for _ in range(130):
        m = sim.step_frame()
        p = sim.positions()
        a, b, c = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
        area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        worst = min(worst, float(area.min()))
        assert m.intersections == 0, m
    assert worst > 0.0


def test_usd_and_summary_report_substeps(tmp_path):
    from pxr import Usd

    sim = sim_of("pile_2d", bodies=3, drop_speed=60.0, frames=2)
    summary = record_run(sim, str(tmp_path / "run.usda"))
    d = summary.as_dict()
    assert d["substeps_max"] > 8 and d["substeps_mean"] > 8 and "retries" in d and "unresolved_frames" in d
    assert "substeps=" in summary.line()
    stage = Usd.Stage.Open(str(tmp_path / "run.usda"))
    world = stage.GetPrimAtPath("/World")
    used = [world.GetAttribute("airmesh:substeps").Get(f) for f in (1, 2)]
    assert used == [m.substeps for m in sim.history[1:]]
    assert world.GetAttribute("airmesh:retries").Get(1) == sim.history[1].retries
