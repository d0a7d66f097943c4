"""The solver's building blocks: one air projection, colorings, and gs / jacobi against serial."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp import Simulation, Solver, SolverSettings, load_scene
from airmesh_warp.coloring import validate_coloring
from airmesh_warp.kernels import constraints as ck


def c2d(p, t):
    a, b, c = p[t[0]], p[t[1]], p[t[2]]
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def project_triangle(device, p0, w, c_min, mass_ratio=0.0):
    x = wp.array(p0.astype(np.float32), dtype=wp.vec3, device=device)
    args = [
        wp.array([0], dtype=wp.int32, device=device), 0, 0, 0,
        wp.array(np.array([[0, 1, 2]], np.int32), dtype=wp.vec3i, device=device),
        wp.array([c_min], dtype=wp.float32, device=device), mass_ratio,
        wp.array(np.array(w, np.float32), device=device),
    ]
    delta = wp.zeros(3, dtype=wp.vec3, device=device)
    count = wp.zeros(3, dtype=wp.int32, device=device)
    wp.launch(ck.solve_air_triangles, dim=1, inputs=args, outputs=[x, delta, count], device=device)
    return x.numpy().astype(np.float64)


@pytest.mark.parametrize("w", [(1.0, 1.0, 1.0), (0.5, 2.0, 1.0), (0.0, 0.0, 3.0)])
def test_one_projection_restores_an_inverted_triangle_and_conserves_momentum(device, w):
    p0 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.3, -0.4, 0.0]])
    rest = 0.8
    c_min = 0.01 * rest
    assert c2d(p0, [0, 1, 2]) < 0
    p1 = project_triangle(device, p0, w, c_min)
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
        p1 = project_triangle("cpu", p0, w, 0.01, mass_ratio=ratio)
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
        gs = one_substep(sim, mode="gs", iterations=k)
        serial = one_substep(sim, mode="serial", iterations=k)
        diffs.append(np.abs(gs - serial).max())
    assert diffs[0] > 0.0, "colored and id order really are different sweeps"
    assert diffs[2] < diffs[0] and diffs[2] < 1e-4, diffs


def test_jacobi_converges():
    """Jacobi approaches the converged solution of the substep (serial with many iterations)."""
    sim = squeezed_state()
    reference = one_substep(sim, mode="serial", iterations=256)
    errors = [np.abs(one_substep(sim, mode="jacobi", iterations=k, relaxation=1.0) - reference).max() for k in (1, 8, 64)]
    assert errors[2] < errors[1] < errors[0], errors


ACTIVE_SET_CASES = {
    "pile_2d": {"frames": 30},
    "stack_compress_2d": {"layers": 3, "segments": 12, "press_speed": 0.3, "frames": 20},
    "layers_drop_3d": {"layers": 3, "resolution": 10, "frames": 30},
}


def air_c(model, x):
    """C of every air element in float64 (x: positions)."""
    t = model.air.elements
    if model.dimension == 3:
        e1, e2, e3 = x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]], x[t[:, 3]] - x[t[:, 0]]
        return np.einsum("ij,ij->i", np.cross(e1, e2), e3)
    e1, e2 = x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]]
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]


@pytest.mark.parametrize("name", sorted(ACTIVE_SET_CASES))
def test_air_active_set_leaves_out_only_elements_that_stay_satisfied(monkeypatch, name):
    """The active set's guarantee, checked after every substep: where no particle moved further than its reach,
    every element left out of the sweeps still has C >= c_min; elements are really left out; and the run ends
    close to the one that sweeps every element."""
    from airmesh_warp.active_air import ActiveAir

    checked = {"substeps": 0, "left_out": 0}
    finish = ActiveAir.finish

    def checking_finish(self, x):
        reach = self.reach.numpy().copy()
        finish(self, x)
        moved = np.linalg.norm(x.numpy() - self.x_ref.numpy(), axis=1)
        assert bool(self.overflow.numpy()[0]) == bool(np.any(moved > reach))
        if not self.overflow.numpy()[0]:
            left_out = self.flags.numpy() == 0
            c = air_c(self.model, x.numpy().astype(np.float64))[left_out]
            c_min = self.model.air.c_min.numpy()[left_out].astype(np.float64)
            assert np.all(c >= c_min - 1e-6 * np.abs(c_min)), f"{np.sum(c < c_min)} elements left out but violated"
            checked["substeps"] += 1
            checked["left_out"] += int(left_out.sum())

    monkeypatch.setattr(ActiveAir, "finish", checking_finish)
    scene = load_scene(name)
    overrides = {k: v for k, v in ACTIVE_SET_CASES[name].items() if k != "frames"}
    ends = {}
    for choice in ("on", "off"):
        sim = Simulation(scene, scene.resolve({**overrides, "air_active_set": choice}), device="cpu")
        sim.solver.settings.use_graph = False  # the check runs in Python after every substep
        frames = [sim.step_frame() for _ in range(ACTIVE_SET_CASES[name]["frames"])]
        assert all(m.intersections == 0 and m.inverted == 0 for m in frames), name
        ends[choice] = sim.positions()
        if choice == "on":
            summary = sim.solver.active.summary()
            assert summary["substeps"] == sim.substeps * len(frames)
            assert summary["active_fraction"] < 0.9
            assert checked["substeps"] >= summary["substeps"] - summary["overflows"]
            assert checked["left_out"] > 0
    p = sim.model.rest_positions
    size = np.max(p.max(axis=0) - p.min(axis=0))
    assert np.abs(ends["on"] - ends["off"]).max() < 0.02 * size


def test_air_active_set_with_every_element_active_is_the_full_sweep(monkeypatch):
    """A reach so large that every element is active and no substep overflows: bit-identical to the full sweep."""
    import airmesh_warp.active_air as active_air

    monkeypatch.setattr(active_air, "FLOOR_FRACTION", 10.0)
    scene = load_scene("stack_compress_2d")
    ends = []
    for choice in ("on", "off"):
        sim = Simulation(scene, scene.resolve({"layers": 3, "segments": 12, "air_active_set": choice}), device="cpu")
        for _ in range(5):
            sim.step_frame()
        ends.append(sim.positions())
        if choice == "on":
            assert sim.solver.active.summary() == {"substeps": 5 * sim.substeps, "overflows": 0, "active_fraction": 1.0}
    assert np.array_equal(ends[0], ends[1])


@pytest.mark.parametrize("mode", ["gs", "jacobi", "serial"])
def test_air_active_set_runs_every_solver_mode(device, mode):
    """Every mode's active-set launches (per color for gs on CUDA) keep the run collision-free and close to the
    full sweep."""
    scene = load_scene("stack_compress_2d")
    ends = []
    for choice in ("on", "off"):
        sim = Simulation(scene, scene.resolve({"layers": 3, "segments": 12, "press_speed": 0.3, "solver": mode, "air_active_set": choice}),
                         device=device)
        frames = [sim.step_frame() for _ in range(12)]
        assert all(m.intersections == 0 and m.inverted == 0 for m in frames)
        ends.append(sim.positions())
    assert np.abs(ends[0] - ends[1]).max() < 1e-2
