"""Settings declared once, one run loop for one run and for batches, metrics read back without stalls."""

from dataclasses import fields

import numpy as np
import pytest
import warp as wp
from pxr import Usd, UsdGeom

from airmesh_warp import Simulation, SolverSettings, load_scene
from airmesh_warp.errors import InputError
from airmesh_warp.model import Model
from airmesh_warp.params import SOLVER_PARAMS
from airmesh_warp.readback import Readback
from airmesh_warp.replicas import intersection_counts
from airmesh_warp.replicas import MERGE_RULES
from airmesh_warp.tools.cli import main


def test_python_api_defaults_run_what_airmesh_run_runs(tmp_path, capsys):
    """Simulation(scene) with no values and `airmesh run` give bit-identical CPU positions."""
    frames = 3
    out = tmp_path / "pile.usda"
    assert main(["run", "pile_2d", "--device", "cpu", "--frames", str(frames), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    sim = Simulation(load_scene("pile_2d"), device="cpu")
    for _ in range(frames):
        sim.step_frame()
    stage = Usd.Stage.Open(str(out))
    air = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Air"))
    written = np.array(air.GetPointsAttr().Get(frames), dtype=np.float32)
    assert np.array_equal(written, sim.positions())


def test_each_setting_is_declared_once(tmp_path):
    """The CLI's parameter table, the solver's defaults and the checks all come from SolverSettings' fields."""
    path = tmp_path / "plain.toml"  # a scene file that sets no solver parameter: the CLI resolves the bare defaults
    path.write_text('[container]\nbounds = [0.0, 0.0, 1.0, 1.0]\n[[box]]\nname = "b"\ncenter = [0.5, 0.5]\nsize = [0.2, 0.2]\n')
    assert SolverSettings.from_values(load_scene(str(path)).resolve({})) == SolverSettings()
    declared = [f for f in fields(SolverSettings) if f.metadata["parameter"]]
    assert [p.name for p in SOLVER_PARAMS] == [f.name for f in declared]
    for p, f in zip(SOLVER_PARAMS, declared):
        assert (p.default, p.unit, p.meaning, p.low, p.high, p.choices) == (
            f.default, f.metadata["unit"], f.metadata["meaning"], f.metadata["low"], f.metadata["high"], f.metadata["choices"])
    with pytest.raises(InputError, match="iterations"):
        SolverSettings(iterations=0)  # checked like --set iterations=0
    with pytest.raises(InputError, match="solver"):
        SolverSettings(solver="newton")


def test_every_model_field_has_a_merge_rule():
    assert set(MERGE_RULES) == {f.name for f in fields(Model)}


def test_kinematic_targets_are_the_steps_input_not_model_state():
    scene = load_scene("mixer_2d")
    sim = Simulation(scene, scene.resolve({"frames": 1}), device="cpu")
    sim.step_frame()
    assert sim.control.kinematic_xforms is not None and sim.control.kinematic_xforms.shape[0] >= sim.substeps
    assert "xforms" not in {f.name for f in fields(type(sim.model.kinematics))}


def test_measure_every_checks_the_chosen_frames_and_says_so():
    scene = load_scene("stack_compress_2d")
    values = {"layers": 2, "segments": 8, "frames": 7}
    every = Simulation(scene, scene.resolve(values), device="cpu")
    sparse = Simulation(scene, scene.resolve({**values, "measure_every": 3}), device="cpu")
    a, b = every.run(7), sparse.run(7)
    assert np.array_equal(every.positions(), sparse.positions())  # checking is not simulating
    assert [m.frame for m in sparse.history if m.intersections >= 0] == [0, 3, 6, 7]
    assert all(m.intersections >= 0 for m in every.history)
    assert (a.measure_every, a.frames_checked, b.measure_every, b.frames_checked) == (1, 8, 3, 4)
    assert "checked=" not in a.line() and "checked=4/8 (every 3 frames)" in b.line()


def test_a_batch_redoes_a_frame_when_any_replica_must():
    """Fast drops (adaptive substeps): a batch redoes a frame as a whole, so both replicas report its retries."""
    scene = load_scene("pile_2d")
    values = [scene.resolve({"bodies": 3, "drop_speed": 60.0, "frames": 4, "min_area_fraction": f}) for f in (1e-3, 2e-3)]
    batch = Simulation(scene, values, device="cpu")
    batch.run(4)
    retries = [[m.retries for m in rep.history] for rep in batch.replicas]
    assert retries[0] == retries[1] and sum(retries[0]) >= 1
    assert all(m.inverted == 0 and m.intersections == 0 for rep in batch.replicas for m in rep.history)


def test_readback_reads_the_values_at_start(device):
    """On CUDA the copy runs on its own stream: later work that overwrites the array waits for it (on the device)."""
    a = wp.array(np.array([1, 2, 3], np.int32), device=device)
    rb = Readback([a], device)
    rb.start()
    first = rb.result()[0].copy()
    rb.before_write()
    a.fill_(7)
    rb.start()
    assert first.tolist() == [1, 2, 3] and rb.result()[0].tolist() == [7, 7, 7]


def test_metrics_read_a_frame_late_equal_those_read_at_once(device):
    """run() without on_frame leaves a frame's metrics in flight while the next frame is issued (on CUDA by default; here on
    every device, read_late set) where nothing decides on them at once: 3D, fixed substeps, the exact check on
    every 4th frame. They, the checks and the positions equal step_frame's, read at once."""
    scene = load_scene("layers_drop_3d")
    values = scene.resolve({"layers": 2, "resolution": 6, "frames": 9, "adaptive_substeps": False, "air_friction": 0.0,
                            "measure_every": 4})
    late = Simulation(scene, values, device=device)
    late.read_late = True
    assert late._defers(1) and not late._defers(4) and not late._defers(9)
    late.run(9)
    now = Simulation(scene, values, device=device)
    for _ in range(9):
        now.step_frame()
    key = lambda m: (m.frame, m.inverted, m.min_quality, m.max_air_violation, m.max_distance_error, m.intersections,
                     m.order_violations, m.substeps)
    assert [key(m) for m in late.history] == [key(m) for m in now.history]
    assert [m.frame for m in late.history if m.intersections >= 0] == [0, 4, 8, 9]
    assert np.array_equal(late.positions(), now.positions())


def test_cli_summary_names_the_frames_checked(tmp_path, capsys):
    import json

    argv = ["run", "box_rotate_2d", "--device", "cpu", "--frames", "5", "--quiet", "--out", str(tmp_path / "a.usda")]
    assert main(argv + ["--set", "measure_every=2", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["measure_every"], summary["frames_checked"]) == (2, 4)  # frames 0, 2, 4, 5
    assert main(argv) == 0
    line = capsys.readouterr().out
    assert "checked=" not in line  # the default checks every frame and the line is as before


def test_a_2d_batch_is_checked_in_one_pass_with_each_replicas_count():
    """The exact check of a 2D batch runs over all replicas at once (replicas.intersection_counts): each replica's
    count equals its own check, with crossings made in two of three replicas."""
    scene = load_scene("pile_2d")
    values = [scene.resolve({"bodies": 4, "frames": 1, "seed": s}) for s in (1, 2, 3)]
    batch = Simulation(scene, values, device="cpu")
    x = batch.state.x.numpy()
    rng = np.random.default_rng(0)
    for rep, scale in zip(batch.replicas[1:], (0.3, 0.15)):
        lo, hi = rep.span.particles
        x[lo:hi, :2] += rng.normal(scale=scale, size=(hi - lo, 2))
    batch.state.x.assign(x)
    counts = dict(enumerate(intersection_counts(batch, [rep.index for rep in batch.replicas])))
    alone = {rep.index: rep.count_intersections() for rep in batch.replicas}
    assert counts == alone and alone[0] == 0 and alone[1] > 0 and alone[2] > 0
