"""The solver's building blocks: one air projection, colorings, and gs / jacobi against serial."""

from types import SimpleNamespace

import numpy as np
import pytest
import warp as wp

from airmesh_warp import Simulation, Solver, SolverSettings, load_scene
from airmesh_warp.coloring import validate_coloring
from airmesh_warp.kernel_args import StructMemo, launch_of
from airmesh_warp.kernels import constraints as ck
from airmesh_warp.model import kinematic_bodies
from airmesh_warp.motion import axis_angle_quaternion, rotation_quaternion
from airmesh_warp.parts import ColliderInfo
from projection import project_air_once


def c2d(p, t):
    a, b, c = p[t[0]], p[t[1]], p[t[2]]
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


@pytest.mark.parametrize("w", [(1.0, 1.0, 1.0), (0.5, 2.0, 1.0), (0.0, 0.0, 3.0)])
def test_one_projection_restores_an_inverted_triangle_and_conserves_momentum(device, w):
    p0 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.3, -0.4, 0.0]])
    rest = 0.8
    c_min = 0.01 * rest
    assert c2d(p0, [0, 1, 2]) < 0
    p1 = project_air_once(device, p0, w, c_min)
    assert c2d(p1, [0, 1, 2]) == pytest.approx(c_min, rel=1e-3)
    moving = np.array(w) > 0
    masses = 1.0 / np.array(w)[moving]
    dp = (p1 - p0)[moving]
    if moving.all():  # no kinematic corner: the corrections carry no momentum
        np.testing.assert_allclose((masses[:, None] * dp).sum(0), 0.0, atol=1e-6)
    assert np.all(p1[~moving] == p0[~moving]), "kinematic corners never move"


def test_contact_mass_ratio_limits_how_much_the_light_vertex_moves():
    """1:1000 masses: exact weights move the light vertex 1000x the heavy ones; contact_mass_ratio 10 makes it
    at most 10x (in proportion to their gradients), and the projection still lands on c_min."""
    p0 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, -0.2, 0.0]])
    w = (1e-3, 1e-3, 1.0)
    for ratio, expected in ((0.0, 1000.0), (10.0, 10.0)):
        p1 = project_air_once("cpu", p0, w, 0.01, mass_ratio=ratio)
        assert c2d(p1, [0, 1, 2]) == pytest.approx(0.01, rel=1e-3)
        # each vertex moves s * w_i * |grad_i C|, with |grad_3 C| = |p2 - p1| and |grad_1 C| = |p3 - p2|
        light = np.linalg.norm(p1[2] - p0[2]) / np.linalg.norm(p0[1] - p0[0])
        heavy = np.linalg.norm(p1[0] - p0[0]) / np.linalg.norm(p0[2] - p0[1])
        assert light / heavy == pytest.approx(expected, rel=0.05)


def test_colorings_are_valid_before_and_after_remeshing():
    scene = load_scene("box_rotate_2d")
    sim = Simulation(scene, scene.resolve({}), device="cpu")
    m = sim.model

    def check():
        for cs in (m.air, m.distances):
            colors = np.empty(cs.count, np.int32)
            order = cs.order.numpy()
            for c in range(cs.num_colors):
                colors[order[cs.offsets[c] : cs.offsets[c + 1]]] = c
            assert sorted(order) == list(range(cs.count))
            assert validate_coloring(cs.elements, colors)

    check()
    flips = 0
    for _ in range(40):
        flips += sim.step_frame().flips
        check()
    assert flips > 0


def squeezed_state():
    """A stack mid-press: many air and object constraints active and in conflict."""
    scene = load_scene("stack_compress_2d")
    values = scene.resolve({"layers": 3, "segments": 12, "press_speed": 0.3})
    sim = Simulation(scene, values, device="cpu")
    for _ in range(14):
        sim.step_frame()
    return sim


def one_substep(sim, **settings):
    state = sim.model.state()
    state.x.assign(sim.state.x)
    state.v.assign(sim.state.v)
    state.time = sim.state.time
    v = sim.values
    solver = Solver(sim.model, SolverSettings(gravity=v["gravity"], damping=v["damping"], air_passes=0, use_graph=False, **settings))
    solver.set_kinematics(state.time, sim.dt, 1)
    solver.advance(state, sim.dt, 1)
    return state.x.numpy().astype(np.float64)


def test_gs_agrees_with_serial_as_iterations_grow():
    sim = squeezed_state()
    diffs = []
    for k in (1, 4, 64):
        gs = one_substep(sim, solver="gs", iterations=k)
        serial = one_substep(sim, solver="serial", iterations=k)
        diffs.append(np.abs(gs - serial).max())
    assert diffs[0] > 0.0, "colored and id order really are different sweeps"
    assert diffs[2] < diffs[0] and diffs[2] < 1e-4, diffs


def test_jacobi_converges():
    """Jacobi approaches the converged solution of the substep (serial with many iterations)."""
    sim = squeezed_state()
    reference = one_substep(sim, solver="serial", iterations=256)
    errors = [np.abs(one_substep(sim, solver="jacobi", iterations=k, relaxation=1.0) - reference).max() for k in (1, 8, 64)]
    assert errors[2] < errors[1] < errors[0], errors


def sliding_box_distance(friction: float, v0: float, frames: int = 20, **settings) -> tuple[float, float]:
    """A 0.2 m box resting on the floor (wall vertices every 0.1 m), pushed at v0 [m/s] (no other friction
    or damping): how far it slides and its speed at the end."""
    from airmesh_warp.builder import SceneBuilder
    from airmesh_warp.tools.hard_cases import scene_of

    def build():
        b = SceneBuilder("sliding_box")
        b.set_container(0.0, 0.0, 2.0, 0.6, spacing=0.1)
        b.add_box("box", (0.4, 0.051), (0.2, 0.1), velocity=(v0, 0.0), density=100.0)
        return b

    scene = scene_of(build, name="sliding_box")
    sim = Simulation(scene, scene.resolve({"collider_friction": friction, "air_friction": 0.0, "damping": 0.0, **settings}), device="cpu")
    x0 = sim.positions()[-4:, 0].mean()
    for _ in range(frames):
        assert sim.step_frame().intersections == 0
    return float(sim.positions()[-4:, 0].mean() - x0), float(sim.state.v.numpy()[-4:, 0].mean())


@pytest.mark.parametrize("friction, v0", [(0.5, 0.5), (0.5, 0.7), (0.25, 0.5)])
def test_collider_friction_stops_a_sliding_box_as_coulomb_friction_does(friction, v0):
    """Coulomb friction against the floor decelerates at friction * g: the box stops after v0^2 / (2 friction g).
    (Kept within the first 0.1 m: a box in contact catches on the next floor vertex, see docs/LIMITS.md.)"""
    distance, v_end = sliding_box_distance(friction, v0)
    assert distance == pytest.approx(v0 * v0 / (2.0 * friction * 9.81), rel=0.08)
    assert abs(v_end) < 1e-3


def test_without_collider_friction_a_box_keeps_sliding():
    distance, v_end = sliding_box_distance(0.0, 0.5, frames=10)
    assert distance == pytest.approx(0.5 * 10 / 60, rel=0.05) and v_end == pytest.approx(0.5, rel=0.02)


def test_remesh_lookahead_lets_a_box_slide_past_wall_vertices():
    """Without lookahead the box catches on the next floor vertex (docs/LIMITS.md, sliding contact); flipping
    pairs about to invert one substep ahead carries the vertex under the box."""
    caught, v_caught = sliding_box_distance(0.0, 1.0, frames=24)
    assert caught < 0.11 and abs(v_caught) < 0.1
    slid, v_slid = sliding_box_distance(0.0, 1.0, frames=24, remesh_lookahead=1.0)
    assert slid == pytest.approx(24 / 60, rel=0.02) and v_slid == pytest.approx(1.0, rel=0.01)


@pytest.mark.parametrize("name, overrides", [("mixer_2d", {}), ("layers_drop_3d", {"layers": 3, "resolution": 8})])
def test_per_color_launches_at_capacity_match_one_ordered_launch_through_remeshing(name, overrides):
    """The GPU's gs layout (one launch per color: at a fixed capacity with the range read on the device for the
    remeshed 2D air, at the host's offsets from copies in color order for sets never recolored) does the same arithmetic as the CPU's
    single launch over the colored order, also after remeshing recolored the air; the captured graph survives
    the recoloring (no capacity grew)."""
    scene = load_scene(name)
    values = scene.resolve({**overrides, "frames": 12, "check_intersections": False, "gs_launch": "colors"})
    runs = []
    for per_color in (False, True):
        sim = Simulation(scene, values, device="cpu")
        sim.solver.per_color_launches = per_color
        sim.solver.capture_after = 1
        flips = sum(sim.step_frame().flips for _ in range(12))
        runs.append(sim.positions())
    assert flips > 0 or sim.model.dimension == 3, "the 2D scene must remesh for this test to mean anything"
    # sets never recolored launch from copies in color order (colored_copy.py): the 3D air and the distances
    copied = {id(sim.model.distances)} | ({id(sim.model.air)} if sim.model.dimension == 3 else set())
    assert set(sim.solver._colored) == copied
    np.testing.assert_array_equal(runs[0], runs[1])
    assert sim.solver.recaptures == 0


def test_particle_colored_gs_converges():
    """vgs (each particle takes its share of every constraint it is in, particles colored) approaches the
    converged solution of the substep too, slower than gs (docs/LIMITS.md)."""
    sim = squeezed_state()
    reference = one_substep(sim, solver="serial", iterations=256)
    errors = [np.abs(one_substep(sim, solver="vgs", iterations=k, relaxation=1.0) - reference).max() for k in (1, 16, 256)]
    assert errors[2] < errors[1] < errors[0], errors


@pytest.mark.parametrize("mode", ["gs", "vgs"])
def test_object_constraints_take_no_momentum(mode):
    """A rigid box (six zero-compliance distances) with one corner pushed 5 mm into it, at rest, weightless, its air
    untouched: a substep restores it and leaves its centre of mass where it was. gs exactly; vgs within 0.1 mm now
    that each distance keeps one multiplier (kernels/particles.py; measured 5.7 um: its partners' steps are caught up
    along the present direction), where a multiplier per particle moved it 0.84 mm (docs/LIMITS.md)."""
    from airmesh_warp.builder import SceneBuilder
    from airmesh_warp.scene import SceneDef

    def build(_):
        b = SceneBuilder("box")
        b.set_container(0.0, 0.0, 1.0, 1.0, spacing=0.1)
        b.add_rigid_polygon("box", [(0.4, 0.4), (0.6, 0.4), (0.6, 0.5), (0.4, 0.5)], density=100.0)
        return b

    scene = SceneDef("box", 2, "a box", (), build, {})
    sim = Simulation(scene, scene.resolve({"solver": mode, "gravity": 0.0, "adaptive_substeps": False}), device="cpu")
    box = sim.model.objects[0].indices
    m = 1.0 / sim.model.inv_mass_np[box]
    x = sim.state.x.numpy().copy()  # on the CPU numpy() is a view
    x[box[0]] += np.array([0.004, 0.003, 0.0], np.float32)
    sim.state.x.assign(x)
    sim.solver.substep(sim.state, 1.0 / 480.0)
    after = sim.state.x.numpy()
    moved = np.abs((m[:, None] * (after[box] - x[box])).sum(axis=0) / m.sum()).max()
    assert moved < (1e-6 if mode == "gs" else 1e-4), moved
    assert np.linalg.norm(after[box[1]] - after[box[0]]) == pytest.approx(0.2, abs=1e-3)


def test_particle_coloring_separates_particles_that_share_a_constraint():
    sim = squeezed_state()
    solver = Solver(sim.model, SolverSettings(solver="vgs"))
    ps = solver._particles
    order, pairs = ps.order.numpy(), ps.ranges.ranges.numpy().reshape(-1, 2)
    color = np.full(sim.model.num_particles, -1)
    for c, (first, end) in enumerate(pairs):
        color[order[first:end]] = c
    assert (color[sim.model.inv_mass_np > 0] >= 0).all() and (color[sim.model.inv_mass_np == 0] == -1).all()
    for cs in (sim.model.distances, sim.model.areas, sim.model.air):
        if cs is None:
            continue
        for el in cs.elements:
            c = color[el[color[el] >= 0]]
            assert len(set(c.tolist())) == len(c), el


@pytest.mark.parametrize("mode", ["gs", "vgs"])
def test_gauss_seidel_is_bit_identical_run_to_run(device, mode):
    """No float atomics in the Gauss-Seidel passes or the friction gather: two runs agree bit for bit,
    on CUDA too (collider friction on, so the air's push is recorded)."""
    scene = load_scene("pile_2d")
    values = scene.resolve({"bodies": 4, "solver": mode, "collider_friction": 0.5, "check_intersections": False})
    runs = []
    for _ in range(2):
        sim = Simulation(scene, values, device=device)
        for _ in range(6):
            sim.step_frame()
        runs.append(sim.positions())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_deterministic_jacobi_gathers_the_same_sums(device):
    """deterministic jacobi (corrections stored per constraint and slot, gathered per particle in id order):
    on the CPU bit-identical to the atomic scatter here; on CUDA two runs agree."""
    scene = load_scene("stack_compress_2d")
    runs = {}
    for det in ([False, True] if device == "cpu" else [True, True]):
        values = scene.resolve({"layers": 3, "solver": "jacobi", "deterministic": det, "check_intersections": False})
        sim = Simulation(scene, values, device=device)
        for _ in range(8):
            sim.step_frame()
        runs.setdefault(det, []).append(sim.positions())
    first, *rest = [p for ps in runs.values() for p in ps]
    for other in rest:
        np.testing.assert_array_equal(first, other)


def test_deterministic_jacobi_records_the_push_for_collider_friction(device):
    """With collider friction the gather also sums the air's push: deterministic jacobi then follows the atomic
    scatter (up to the order of the sums), and not the run without the push; on CUDA two runs agree."""
    scene = load_scene("pile_2d")  # the bodies land and slide on the floor: collider friction acts

    def run(det, friction):
        values = scene.resolve({"bodies": 4, "solver": "jacobi", "deterministic": det, "collider_friction": friction,
                                "check_intersections": False})
        sim = Simulation(scene, values, device=device)
        for _ in range(30):
            sim.step_frame()
        return sim.positions()

    gathered = run(True, 0.5)
    if device != "cpu":
        np.testing.assert_array_equal(gathered, run(True, 0.5))
        return
    scattered, frictionless = run(False, 0.5), run(True, 0.0)
    assert np.abs(gathered - scattered).max() < 1e-3  # measured 8.8e-6 (sums in another order)
    assert np.abs(gathered - frictionless).max() > 1e-2  # measured 2.4e-2


def test_the_mass_ratio_limit_is_skipped_only_where_it_cannot_bind():
    """contact_mass_ratio reaches the kernels only where two moving masses are further apart than it (else
    the limit leaves every weight as it is): equal masses pass 0, a 1:1000 stack passes the ratio; kinematic
    particles (inverse mass 0) count as none."""
    from airmesh_warp.solver import effective_mass_ratio

    assert effective_mass_ratio(10.0, np.array([0.0, 2.0, 2.0, 3.0])) == 0.0
    assert effective_mass_ratio(10.0, np.array([0.0, 1.0, 1000.0])) == 10.0
    assert effective_mass_ratio(10.0, np.array([1.0, 10.0])) == 10.0  # at the ratio: the float32 test may bind
    assert effective_mass_ratio(0.0, np.array([1.0, 1000.0])) == 0.0


def test_struct_memo_fills_a_launch_once_while_its_fields_stay_the_same():
    """The solver's launches reuse their struct arguments (kernel_args.StructMemo): the same instance for the
    same arrays and values, a new one when an array is replaced or a value changes, and the memo is bounded."""
    memo = StructMemo(limit=3)
    order, ranges = (wp.zeros(4, dtype=wp.int32, device="cpu") for _ in range(2))
    first = memo(launch_of, order, ranges, 0, 4, ck.GS)
    assert memo(launch_of, order, ranges, 0, 4, ck.GS) is first
    assert first.first == 0 and first.stop == 4 and first.layout.order.ptr == order.ptr
    assert memo(launch_of, order, ranges, 0, 3, ck.GS) is not first
    assert memo(launch_of, wp.zeros(4, dtype=wp.int32, device="cpu"), ranges, 0, 4, ck.GS) is not first
    memo(launch_of, order, ranges, 1, 4, ck.GS)  # a fourth distinct launch: the memo starts afresh
    assert memo(launch_of, order, ranges, 0, 4, ck.GS) is not first


def _transforms_one_by_one(colliders, times) -> np.ndarray:
    """The scripted transforms written row by row, one call per collider and time (the reference)."""
    host = np.zeros((len(times), kinematic_bodies(colliders), 7), dtype=np.float32)
    for s, t in enumerate(times):
        b = 0
        for col in colliders:
            if col.animation is not None:
                host[s, b : b + col.count, :3] = col.animation(t)
                host[s, b : b + col.count, 6] = 1.0
                b += col.count
            else:
                (dx, dy, dz), rotation = col.motion(t)
                px, py, pz = col.pivot
                host[s, b] = (px + dx, py + dy, pz + dz) + rotation_quaternion(rotation)
                b += 1
    return host


def test_scripted_transforms_match_one_call_per_collider_bit_for_bit():
    # rigid motions (angle, quaternion, numpy and int values) around an animated collider of 3 vertices
    motions = [
        lambda t: ((0.1 * t, -0.3 * t, 0), 0.7 * t),
        lambda t: ((np.float32(t), 0.0, 0.0), axis_angle_quaternion((1, 2, 3), t)),
        lambda t: (np.array([t, 2 * t, 0.5]), np.float64(-t)),
    ]
    cols = [ColliderInfo(f"c{k}", 0, 4, np.zeros((0, 2)), True, motion=m, pivot=(0.3 * k, 1.0 / 3, -0.2)) for k, m in enumerate(motions)]
    cols.insert(2, ColliderInfo("anim", 0, 3, np.zeros((0, 2)), True, animation=lambda t: np.arange(9.0).reshape(3, 3) * t))
    solver = Solver.__new__(Solver)  # _transforms reads the model's scripted colliders only
    solver.model = SimpleNamespace(kinematics=SimpleNamespace(colliders=cols, num_bodies=kinematic_bodies(cols)))
    solver._layout = None
    times = [0.01 * s + 0.1 for s in range(7)]
    assert solver._transforms(times).tobytes() == _transforms_one_by_one(cols, times).tobytes()
    assert solver._transforms(times[:1]).tobytes() == _transforms_one_by_one(cols, times[:1]).tobytes()


def test_jacobi_walks_its_elements_in_locality_order_through_remeshing():
    """Jacobi launches each set by its elements' lowest particle (Solver._locality_order), rewritten when the host
    remesher flips; the order changes only the rounding of the sums against the color-sorted order."""
    from airmesh_warp.solver import locality_order

    scene = load_scene("stack_compress_2d")
    values = scene.resolve({"layers": 3, "solver": "jacobi", "check_intersections": False})
    runs, sims = [], []
    for color_order in (False, True):
        sim = Simulation(scene, values, device="cpu")
        sim.solver.jacobi_color_order = color_order
        flips = 0
        for _ in range(12):
            flips += sim.step_frame().flips
        runs.append(sim.positions())
        sims.append(sim)
    assert flips > 0  # the remesher rewrote the air
    sim = sims[0]
    air = sim.model.air
    kept = sim.solver._locality[id(air)]
    order = sim.solver._locality_order(air)
    assert order is kept  # rewritten in place, not made anew
    order = order.numpy()
    np.testing.assert_array_equal(order, locality_order(air.elements))
    lowest = np.asarray(air.elements).min(axis=1)[order]
    assert np.all(np.diff(lowest) >= 0) and sorted(order.tolist()) == list(range(air.count))
    assert np.abs(runs[0] - runs[1]).max() < 1e-4


@pytest.mark.parametrize("solver", ["jacobi", "gs"])
def test_launch_orders_are_made_before_the_first_captured_loop(device, solver):
    """The locality orders (jacobi) and colored copies (gs per color) are made before a loop that is captured at
    once, not inside the capture, where a CUDA upload would be recorded from a staging buffer instead of done: a
    loop captured on its first call gives the uncaptured loop's result (on the CPU, where uploads write through,
    this guards the arithmetic only)."""
    scene = load_scene("layers_drop_3d")
    values = scene.resolve({"layers": 2, "resolution": 6, "solver": solver, "check_intersections": False})
    runs = []
    for use_graph in (False, True):
        sim = Simulation(scene, values, device=device)
        sim.solver.per_color_launches = True
        sim.solver.settings.use_graph = use_graph
        sim.solver.capture_after = 1
        for _ in range(4):
            sim.step_frame()
        runs.append(sim.positions())
    if device == "cpu" or solver == "gs":  # gs has no atomics: bit-identical on CUDA too
        np.testing.assert_array_equal(runs[0], runs[1])
    else:
        np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-4)
