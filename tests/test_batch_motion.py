"""A batch's scripted motions and frame hooks evaluated for all replicas at once equal one call per replica, bit for bit."""

from types import SimpleNamespace

import numpy as np

from airmesh_warp.batch_hooks import BatchHooks
from airmesh_warp.model import kinematic_bodies
from airmesh_warp.motion import Spin
from airmesh_warp.parts import ColliderInfo
from airmesh_warp.scenes._piston_plans import PistonPlans
from airmesh_warp.scenes.stack_compress_2d import Piston, PistonMotion, _shared_plan
from airmesh_warp.solver import Solver

from test_solver import _transforms_one_by_one

STACK = {"layers": 3, "gap": 0.015, "wait_time": 0.05, "press_speed": 0.3, "compress_ratio": 0.2, "hold_time": 0.05,
         "release_speed": 0.4, "fps": 60.0}


def _solver_of(colliders) -> Solver:
    solver = Solver.__new__(Solver)  # _transforms reads the model's scripted colliders only
    solver.model = SimpleNamespace(kinematics=SimpleNamespace(colliders=colliders, num_bodies=kinematic_bodies(colliders)))
    solver._layout = None
    return solver


def _piston(rng, k) -> Piston:
    """A piston with a plan of the types a run gives it: Python floats, float32 from measured gaps, -0.0."""
    piston = Piston(STACK, [], 0.0, 0.1)
    y0, speed = float(rng.uniform(-0.1, 0.01)), float(rng.uniform(-0.3, 0.3))
    y0 = np.float32(y0) if k % 4 in (1, 3) else y0
    speed = np.float32(speed) if k % 4 in (2, 3) else speed
    piston.t0, piston.y0, piston.speed = float(rng.uniform(0.0, 1.0)), y0, speed
    if k % 9 == 0:
        piston.y0, piston.speed = -0.0, 0.0
    return piston


def test_batched_motions_equal_one_call_per_collider():
    rng = np.random.default_rng(3)
    pistons = [_piston(rng, k) for k in range(40)]
    spins = [Spin(float(w)) for w in rng.uniform(-6.0, 6.0, 30)] + [Spin(0.0), Spin(-0.0)]
    motions = [p.motion for p in pistons] + spins
    rng.shuffle(motions)
    pivots = [(float(x), float(y), z) for x, y, z in zip(rng.uniform(-1, 1, len(motions)), rng.uniform(-1, 1, len(motions)),
                                                      rng.choice([0.0, -0.0, 0.25], len(motions)))]
    cols = [ColliderInfo(f"c{k}", 0, 4, np.zeros((0, 2)), True, motion=m, pivot=p) for k, (m, p) in enumerate(zip(motions, pivots))]
    cols.insert(5, ColliderInfo("anim", 0, 3, np.zeros((0, 2)), True, animation=lambda t: np.arange(9.0).reshape(3, 3) * t))
    solver = _solver_of(cols)
    groups, animated, _ = solver._kinematic_layout()
    assert {cls for cls, *_ in groups} == {PistonMotion, Spin} and len(animated) == 1
    times = [float(t) for t in rng.uniform(0.0, 2.0, 11)]
    for ts in (times, times[:1]):
        assert solver._transforms(ts).tobytes() == _transforms_one_by_one(cols, ts).tobytes()
    # as a batch's pistons: their plans rows of one PistonPlans, read from its arrays
    PistonPlans.joined(pistons[::-1])
    assert _shared_plan([m for m in motions if isinstance(m, PistonMotion)]) is not None
    for ts in (times, times[:1]):
        assert solver._transforms(ts).tobytes() == _transforms_one_by_one(cols, ts).tobytes()


def test_a_pistons_plan_keeps_its_values_and_types_in_its_row():
    piston = Piston(STACK, [], 0.0, 0.1)
    values = [0.25, -0.0, np.float32(-0.003), float("inf"), None, np.float64(0.5), 2]
    for field in ("t0", "y0", "speed", "hold_until", "min_gaps", "now"):
        for v in values:
            setattr(piston, field, v)
            assert type(getattr(piston, field)) is type(v) and repr(getattr(piston, field)) == repr(v)
    for phase in ("wait", "done", "stalled"):
        piston.phase = phase
        assert piston.phase == phase
    fresh = Piston(STACK, [], 0.0, 0.1)
    assert not hasattr(fresh, "now")  # set by the first plan
    PistonPlans.joined([fresh, piston])
    assert (piston.row, piston.phase, piston.y0, piston.speed) == (1, "stalled", 2, 2) and fresh.hold_until is None


def test_motions_of_other_types_are_called_one_by_one():
    # a plan of float64 scalars and an integer spin: placements declines them, the per-collider calls give the rows
    pistons = [Piston(STACK, [], 0.0, 0.1) for _ in range(3)]
    pistons[1].y0, pistons[1].speed = np.float64(-0.01), np.float64(0.2)
    assert PistonMotion.placements([p.motion for p in pistons], np.zeros((3, 3)), np.array([0.1])) is None
    assert Spin.placements([Spin(2), Spin(1.0)], np.zeros((2, 3)), np.array([0.1])) is None
    cols = [ColliderInfo(f"c{k}", 0, 4, np.zeros((0, 2)), True, motion=m, pivot=(0.1 * k, 0.5, 0.0))
            for k, m in enumerate([p.motion for p in pistons] + [Spin(2), Spin(1.0)])]
    times = [0.1, 0.35, 1.0]
    assert _solver_of(cols)._transforms(times).tobytes() == _transforms_one_by_one(cols, times).tobytes()


def _plan_of(piston) -> tuple:
    return tuple(repr(getattr(piston, k)) for k in ("phase", "t0", "y0", "speed", "min_gaps", "hold_until"))


def test_batched_piston_hooks_equal_one_call_per_replica():
    """Pistons of four replicas (of 3 and 2 strips) through wait, press, hold and release on random strips, hooked
    one by one and as a batch: the same plans, float32 values included."""
    rng = np.random.default_rng(5)
    count, per = 4, 10  # replicas, particles each
    layers = [[(0, 1), (2, 3), (4, 5)], [(0, 1), (2, 3)]]  # replicas of 3 and of 2 strips: two passes
    one = [Piston(dict(STACK, press_speed=0.1 * (k + 1)), layers[k % 2], 0.0, 0.1) for k in range(count)]
    many = [Piston(dict(STACK, press_speed=0.1 * (k + 1)), layers[k % 2], 0.0, 0.1) for k in range(count)]
    state = SimpleNamespace(time=0.0)
    reps = [SimpleNamespace(index=k, span=SimpleNamespace(particles=(k * per, (k + 1) * per)), state=state, frame_hooks=[h])
            for k, h in enumerate(many)]
    assert Piston.batched(many, reps) is not None  # one pass for the four, not the fallback
    hooks = BatchHooks()
    phases, float32_plans = set(), 0
    for frame in range(60):
        state.time = (frame + 1) / 60.0
        # the strips thin as the pistons press, so that the gaps reach the target and the pistons hold and release
        x = rng.uniform(0.0, 0.004 * (1.0 - frame / 80.0), (count * per, 3)).astype(np.float32)
        x[1::2, 1] += 0.005
        for k, piston in enumerate(one):
            piston(SimpleNamespace(state=state, positions=lambda k=k: x[k * per : (k + 1) * per].copy()))
        hooks.run(reps, x)
        assert [_plan_of(p) for p in many] == [_plan_of(p) for p in one]
        phases |= {p.phase for p in one}
        float32_plans += sum(np.float32 in (type(p.y0), type(p.speed)) for p in one)
    assert phases == {"wait", "press", "hold", "release", "done"} and float32_plans > 0


def test_substeps_transforms_made_with_the_frame_end_are_the_ones_set():
    """frame_velocities makes the likely substeps' transforms with the frame end's (one pass); set_kinematics takes
    them where the frame takes that many, and they equal its own (a batch of pistons with hooks, adaptive substeps)."""
    from airmesh_warp import Simulation
    from airmesh_warp.scenes_api import load_scene

    scene = load_scene("stack_compress_2d")
    sim = Simulation(scene, [scene.resolve({"layers": 2, "segments": 6, "compliance": c}) for c in (2e-5, 1e-4)], device="cpu")
    solver, taken = sim.solver, []
    own = solver._transforms

    def set_kinematics(t0, dt, substeps, control=None, frame_end=None):
        ahead = solver._rows_ahead
        times = [t0 + (s + 1) * dt for s in range(substeps)]
        taken.append(ahead is not None and ahead[0] == times)
        if ahead is not None and ahead[0] == times:
            assert np.array_equal(ahead[1], own(times))
        return type(solver).set_kinematics(solver, t0, dt, substeps, control, frame_end)

    solver.set_kinematics = set_kinematics
    sim.run(12)
    assert any(taken)


def test_vectorized_piston_plans_equal_each_pistons_plan():
    """The plans of 48 pistons of mixed parameters and plan types (float32 and Python floats, -0.0, gaps near the
    target and the top speed, pistons past their hold), made at once by _PistonPlans, equal _plan's one by one at
    every frame, types included; a plan holding a float64 scalar makes the batch plan one by one, with the same result."""
    from airmesh_warp.scenes import _piston_plans

    rng = np.random.default_rng(11)
    count, per = 48, 6
    layers = [(0, 1), (2, 3), (4, 5)]

    def pistons():
        rng_k = np.random.default_rng(7)
        out = []
        for k in range(count):
            p = dict(STACK, press_speed=float(rng_k.uniform(0.05, 0.5)), fps=float(rng_k.choice([24.0, 60.0, 100.0])),
                     compress_ratio=float(rng_k.uniform(0.05, 0.6)), hold_time=float(rng_k.uniform(0.0, 0.1)))
            piston = Piston(p, layers, 0.0, float(rng_k.uniform(0.05, 0.1)))
            piston.phase = ("wait", "press", "hold", "release", "done")[k % 5]
            piston.t0, piston.y0 = float(rng_k.uniform(0.0, 0.05)), [0.0, -0.0, np.float32(-0.004), -0.002][k % 4]
            piston.speed = [0.0, np.float32(-0.07), -0.1, 0.3][(k // 4) % 4]
            piston.hold_until = None if piston.phase in ("wait", "press") else float(rng_k.uniform(0.0, 0.3))
            piston.min_gaps = float("inf") if k % 3 else np.float32(rng_k.uniform(0.0, 0.03))
            out.append(piston)
        return out

    one, many = pistons(), pistons()
    state = SimpleNamespace(time=0.0)
    reps = [SimpleNamespace(index=k, span=SimpleNamespace(particles=(k * per, (k + 1) * per)), state=state, frame_hooks=[h])
            for k, h in enumerate(many)]
    step = Piston.batched(many, reps)
    at_once = []
    run = _piston_plans.BatchedPlans.run

    def recorded(self, t, strips):
        at_once.append(run(self, t, strips))
        return at_once[-1]

    _piston_plans.BatchedPlans.run = recorded
    try:
        phases = set()
        for frame in range(40):
            state.time = (frame + 1) / 60.0
            x = rng.uniform(0.0, 0.01 * (1.0 - frame / 50.0), (count * per, 3)).astype(np.float32)
            x[1::2, 1] += 0.003
            if frame == 30:  # a plan of another type: every piston of the batch plans on its own
                one[5].y0 = many[5].y0 = np.float64(one[5].y0)
            for k, piston in enumerate(one):
                piston(SimpleNamespace(state=state, positions=lambda k=k: x[k * per : (k + 1) * per].copy()))
            step(x)
            assert [_plan_of(p) + (repr(p.now),) for p in many] == [_plan_of(p) + (repr(p.now),) for p in one], frame
            phases |= {p.phase for p in one}
    finally:
        _piston_plans.BatchedPlans.run = run
    assert phases == {"wait", "press", "hold", "release", "done"}
    assert all(at_once[:30]) and not any(at_once[31:])
    assert sum(type(p.speed) is np.float32 for p in one) > 0


def test_batched_plate_hooks_equal_each_plates_own_call():
    """layers_squeeze_3d's plates of five replicas (columns of 3 and 2 sheets: two passes) through wait, press, hold,
    release and done on random sheets, hooked one by one and as a batch: the same plans and reports, float for float;
    a plan of another type makes that pass call each plate."""
    from airmesh_warp.scenes import layers_squeeze_3d
    from airmesh_warp.scenes.layers_squeeze_3d import Plate

    rng = np.random.default_rng(9)
    count, per = 5, 8
    params = [dict(wait_time=0.05, hold_time=0.02 * k, press_speed=0.05 + 0.02 * k, release_speed=0.2, fps=60.0, gap=0.005,
                   compress_ratio=0.3 + 0.1 * k) for k in range(count)]

    def plates():
        out = []
        for k, p in enumerate(params):
            sheets = 3 if k % 2 else 2
            plate = Plate(p, np.arange(sheets) + 1, 0.0, (sheets + 1) * p["gap"])
            out.append(plate)
        return out

    one, many = plates(), plates()
    state, current = SimpleNamespace(time=0.0), {}
    reps = [SimpleNamespace(index=k, span=SimpleNamespace(particles=(k * per, (k + 1) * per)), state=state, frame_hooks=[h],
                            positions=lambda k=k: current["x"][k * per : (k + 1) * per].copy()) for k, h in enumerate(many)]
    step = Plate.batched(many, reps)
    assert step is not None
    fields = ("phase", "t0", "y0", "t1", "y1", "hold_until", "min_gaps", "min_single_gap", "recovered", "now")
    phases, at_once, run = set(), [], layers_squeeze_3d._PlatePlans.run

    def recorded(self, t, x):
        at_once.append(run(self, t, x))
        return at_once[-1]

    layers_squeeze_3d._PlatePlans.run = recorded
    try:
        _plates_through_their_phases(one, many, step, state, current, per, count, rng, fields, phases)
    finally:
        layers_squeeze_3d._PlatePlans.run = run
    assert phases == {"wait", "press", "hold", "release", "done"}
    assert all(at_once[: 2 * 70]) and not all(at_once[2 * 70 :])


def _plates_through_their_phases(one, many, step, state, current, per, count, rng, fields, phases):
    for frame in range(90):
        state.time = (frame + 1) / 60.0
        x = np.zeros((count * per, 3), np.float32)
        for k, plate in enumerate(one):  # the sheets follow the plate down, with noise
            top = plate.bottom_y + plate.offset(state.time)
            n = len(plate.column)
            x[k * per + 1 : k * per + 1 + n, 1] = np.sort(rng.uniform(0.0, max(top, 1e-4), n)).astype(np.float32)
        current["x"] = x
        if frame == 70:
            one[1].y1 = many[1].y1 = np.float64(one[1].y1)  # not a Python float: that pass calls each plate
        for k, plate in enumerate(one):
            plate(SimpleNamespace(state=state, positions=lambda k=k: x[k * per : (k + 1) * per].copy()))
        step(x)
        assert [[repr(getattr(p, f)) for f in fields] for p in many] == [[repr(getattr(p, f)) for f in fields] for p in one], frame
        phases |= {p.phase for p in one}
