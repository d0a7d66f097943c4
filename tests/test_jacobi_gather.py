"""jacobi_gather: the Jacobi air sweep as a per-particle gather (kernels/air_gather.py) against the atomic scatter
it replaces, its determinism, robustness of small scenes with it, and the setting reaching the solver."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp import Simulation, Solver, SolverSettings, load_scene
from airmesh_warp.kernel_args import particles_of
from airmesh_warp.tools.cli import main

SWEEP_SCENES = {  # small, each with kinematic corners (w = 0): the sphere in 3D, the container in 2D
    "layers_drop_3d": {"layers": 3, "resolution": 8},
    "pile_2d": {"bodies": 12},
}


def _pressed_state(name, device, seed=3):
    """A small scene's model and state with many violated air elements (positions jittered by about an
    element's size) and inverse masses spread over 1:10^4 (so that contact_mass_ratio binds)."""
    scene = load_scene(name)
    sim = Simulation(scene, scene.resolve({"solver": "jacobi", "check_intersections": False, **SWEEP_SCENES[name]}), device=device)
    model, state = sim.model, sim.state
    rng = np.random.default_rng(seed)
    w = model.inv_mass_np.copy()
    moving = w > 0.0
    w[moving] *= 10.0 ** rng.uniform(-2.0, 2.0, int(moving.sum()))
    model.inv_mass_np = w
    model.inv_mass.assign(wp.array(w.astype(np.float32), dtype=wp.float32, device="cpu"))
    x = state.x.numpy()
    corners = model.air.elements
    size = float(np.median(np.linalg.norm(x[corners[:, 1]] - x[corners[:, 0]], axis=1)))
    jitter = rng.normal(0.0, 0.3 * size, (int(moving.sum()), 3))
    if model.dimension == 2:
        jitter[:, 2] = 0.0
    x[moving] += jitter
    state.x.assign(wp.array(x, dtype=wp.vec3, device="cpu"))
    return model, state


def _one_air_sweep(model, state, gather: bool):
    """Positions and pushes (against kinematic geometry, and between free objects, end to end) after one Jacobi
    sweep of the air (and its apply) from ``state``, which is kept."""
    solver = Solver(model, SolverSettings(solver="jacobi", jacobi_gather=gather, collider_friction=0.5, object_friction=0.5))
    x0 = wp.clone(state.x)
    solver._project_air(particles_of(solver, state))
    out = state.x.numpy().copy(), np.concatenate([solver._push.numpy(), solver._net_push.numpy()], axis=1)
    wp.copy(state.x, x0)
    return solver, out


@pytest.mark.parametrize("name", sorted(SWEEP_SCENES))
def test_one_gather_sweep_is_the_scatter_sweep_to_float32_rounding(name, device):
    """The same corrections, mass ratios and pushes as project's atomic scatter, summed in another order."""
    model, state = _pressed_state(name, device)
    scatter_solver, (x_scatter, push_scatter) = _one_air_sweep(model, state, False)
    gather_solver, (x_gather, push_gather) = _one_air_sweep(model, state, True)
    assert gather_solver.mass_ratio > 0.0  # the limit binds: masses 10^4 apart
    x0 = state.x.numpy()
    moved = np.abs(x_scatter - x0).max(axis=1) > 0.0
    pushed = np.abs(push_scatter).max(axis=1) > 0.0
    assert moved.sum() > 20 and pushed.sum() == moved.sum()  # not vacuous: many particles pushed
    assert np.abs(push_scatter[:, :3]).max(axis=1).astype(bool).sum() >= 8  # some against kinematic geometry
    scale = np.abs(x_scatter - x0).max()
    np.testing.assert_allclose(x_gather, x_scatter, rtol=0.0, atol=1e-5 * scale + 1e-6 * np.abs(x0).max())
    np.testing.assert_allclose(push_gather, push_scatter, rtol=1e-5, atol=1e-5 * np.abs(push_scatter).max())
    w0 = model.inv_mass_np == 0.0
    assert w0.any() and np.array_equal(x_gather[w0], x0[w0]), "a corner with w = 0 does not move"


def _run(name, device, frames, check=False, **settings):
    scene = load_scene(name)
    values = scene.resolve({"solver": "jacobi", "jacobi_gather": True, "check_intersections": check, **settings})
    sim = Simulation(scene, values, device=device)
    for _ in range(frames):
        sim.step_frame()
    return sim


def test_two_gather_runs_are_bit_identical(device):
    """No atomics in the air's sums (3D, collider friction on: the pushes gathered too)."""
    runs = [_run("layers_drop_3d", device, 4, layers=3, resolution=8, collider_friction=0.5).positions() for _ in range(2)]
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("name, small", [("pile_2d", {"bodies": 4, "collider_friction": 0.5}),
                                         ("layers_squeeze_3d", {"layers": 3, "resolution": 6, "remesh_interval": 1})])
def test_with_deterministic_the_gather_is_the_stored_path_bit_for_bit_on_the_cpu(name, small):
    """deterministic=true's stored corrections and the gather add the same corrections in the same order (the
    incidence rows'), so on the CPU the air's part is the same bits; the other constraint sets keep the stored path.
    Through remeshing: pile_2d's flips under replayed graphs, layers_squeeze_3d's 3D flips (rows change size)."""
    stored = _run(name, "cpu", 20, jacobi_gather=False, deterministic=True, **small)
    gathered = _run(name, "cpu", 20, deterministic=True, **small)
    assert id(gathered.model.air) not in gathered.solver._stored and len(gathered.solver._stored) >= 1
    assert sum(m.flips for m in gathered.history) > 0
    np.testing.assert_array_equal(stored.positions(), gathered.positions())


@pytest.mark.parametrize("name, small, frames", [("layers_drop_3d", {"layers": 3, "resolution": 10}, 30),
                                                 ("stack_compress_2d", {"layers": 3}, 60)])
def test_small_scenes_with_the_gather_stay_clean(name, small, frames):
    """At the scenes' defaults (jacobi with the gather): no inverted air element and no intersecting pair by
    the exact check, every frame."""
    sim = _run(name, "cpu", frames, check=True, **small)
    assert len(sim.history) == frames + 1
    assert [m.inverted for m in sim.history] == [0] * len(sim.history)
    assert [m.intersections for m in sim.history] == [0] * len(sim.history)


def test_the_setting_reaches_the_solver(monkeypatch):
    """jacobi_gather=true: the air is swept by the gather kernel and never by the scatter kernel (and the
    launch count says one launch a sweep plus its apply); false: the other way round."""
    scene = load_scene("layers_drop_3d")
    launched = []
    real_launch = wp.launch

    def recording_launch(kernel, *args, **kwargs):
        launched.append(kernel.key)
        return real_launch(kernel, *args, **kwargs)

    for gather in (True, False):
        sim = Simulation(scene, scene.resolve({"layers": 2, "resolution": 5, "solver": "jacobi", "jacobi_gather": gather,
                                               "deterministic": True, "check_intersections": False}), device="cpu")
        s = sim.solver.settings
        launched.clear()
        monkeypatch.setattr(wp, "launch", recording_launch)
        sim.solver.substep(sim.state, 1.0 / 480.0)
        monkeypatch.setattr(wp, "launch", real_launch)
        sweeps = s.iterations + s.air_passes
        assert launched.count("gather_air_tets") == (sweeps if gather else 0)
        assert launched.count("solve_air_tets") == (0 if gather else sweeps)
        assert len(launched) == sim.solver.launches_per_substep()


def test_a_bad_value_is_an_input_error(tmp_path, capsys, monkeypatch):
    """One error line naming the setting, exit 2, no file."""
    monkeypatch.chdir(tmp_path)
    code = main(["run", "layers_drop_3d", "--device", "cpu", "--frames", "1", "--quiet", "--set", "jacobi_gather=sometimes"])
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert code == 2 and len(errors) == 1 and "jacobi_gather" in errors[0]
    assert not list(tmp_path.rglob("*.usd*"))


def test_a_batch_with_the_gather_does_each_replicas_own_run():
    """A batch's replicas share one merged air; each particle's row holds its own replica's elements in the same
    order as its single run's, so on the CPU each replica is its single run bit for bit."""
    scene = load_scene("layers_drop_3d")
    values = [scene.resolve({"layers": 2, "resolution": 6, "frames": 4, "solver": "jacobi", "jacobi_gather": True, "min_area_fraction": f})
              for f in (1e-3, 1e-2)]
    batch = Simulation(scene, values, device="cpu")
    batch.run(4)
    assert batch.model.num_replicas == 2 and batch.solver.gathers_air
    for rep, v in zip(batch.replicas, values):
        single = Simulation(scene, v, device="cpu")
        single.run(4)
        np.testing.assert_array_equal(rep.positions(), single.positions())
