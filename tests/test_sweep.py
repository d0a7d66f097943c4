"""airmesh sweep: the sweep file, batched replicas, resuming after a kill, failures, Dask (CPU, small)."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from airmesh_warp.params import BATCH_KEY, SolverSettings, batch_key
from airmesh_warp.tools.cli import main
from airmesh_warp.errors import InputError
from airmesh_warp.scenes import BUILTIN
from airmesh_warp.simulation import Simulation
from airmesh_warp.tools.sweep import METRICS, axis_values, load_sweep, run_sweep

SMALL = 'scene = "stack_compress_2d"\nframes = {frames}\nset = {{ layers = 2, segments = 8 }}\n'


def write_spec(tmp_path, body, frames=8, name="s.toml"):
    path = tmp_path / name
    path.write_text(SMALL.format(frames=frames) + body)
    return str(path)


def result_lines(out):
    with open(os.path.join(out, "results.jsonl")) as f:
        return [json.loads(line) for line in f]


def metric_view(rows):
    return sorted((r["point"], r["status"], *(r.get(m) for m in METRICS)) for r in rows)


# -- the sweep file ---------------------------------------------------------------------------------


def test_grid_and_zip_expansion(tmp_path):
    grid = load_sweep(write_spec(tmp_path, "[axes]\nmin_area_fraction = [1e-3, 1e-2]\nsubsteps = {start = 4, stop = 8, step = 2}\n"))
    assert len(grid.points) == 6
    assert [(p.axes["min_area_fraction"], p.axes["substeps"]) for p in grid.points][:3] == [(1e-3, 4), (1e-3, 6), (1e-3, 8)]
    assert all(p.values["layers"] == 2 and p.values["frames"] == 8 for p in grid.points)
    assert len({p.id for p in grid.points}) == 6

    z = load_sweep(write_spec(tmp_path, 'combine = "zip"\nrepeats = 2\n[axes]\ncompliance = [1e-5, 1e-4]\nsolver = ["gs", "jacobi"]\n', name="z.toml"))
    assert [(p.axes["compliance"], p.axes["solver"], p.repeat) for p in z.points] == [
        (1e-5, "gs", 0), (1e-5, "gs", 1), (1e-4, "jacobi", 0), (1e-4, "jacobi", 1)
    ]
    assert len({p.id for p in z.points}) == 4  # repeats are distinct points


def test_ranges():
    assert axis_values("a", {"start": 0.0, "stop": 0.3, "step": 0.1}) == [0.0, 0.1, 0.2, 0.3]
    assert axis_values("a", {"start": 1, "stop": 9, "num": 3}) == [1, 5, 9]
    assert axis_values("a", {"start": 1e-4, "stop": 1e-2, "num": 3, "log": True}) == [1e-4, 1e-3, 1e-2]
    assert axis_values("a", {"start": 3, "stop": 3, "num": 1}) == [3]
    for bad in ({"start": 0, "stop": 1}, {"start": 0, "stop": 1, "num": 2, "step": 1}, {"start": 1, "stop": 0, "step": 1}, {"start": 0, "stop": 1, "num": 0}, []):
        with pytest.raises(InputError):
            axis_values("a", bad)


@pytest.mark.parametrize(
    "body, names",
    [
        ("colour = 1\n", "colour"),
        ("[axes]\nmin_area_frac = [1e-3]\n", "axes.min_area_frac"),
        ("[axes]\nsubsteps = {start = 1, stop = 4, stride = 1}\n", "axes.substeps.stride"),
        ("[axes]\nmin_area_fraction = [1e-3, 0.9]\n", "axes.min_area_fraction[1]"),
        ("[axes]\nsolver = ['gs', 'newton']\n", "axes.solver[1]"),
        ("metrics = ['max_inverted', 'speed']\n", "metrics[1]"),
        ("combine = 'zip'\n[axes]\nsubsteps = [1, 2]\niterations = [1]\n", "axes.iterations"),
        ("[axes]\nlayers = [2]\n", "axes.layers"),  # also fixed in [set]
    ],
)
def test_bad_spec_rejected_before_running(tmp_path, capsys, body, names):
    spec = tmp_path / "bad.toml"
    spec.write_text(SMALL.format(frames=4) + body)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--device", "cpu", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and names in err, err
    assert not out.exists()  # nothing ran, nothing written


def test_builtin_sweep_found_by_name():
    spec = load_sweep("stack_min_area")
    assert spec.scene.name == "stack_compress_2d" and len(spec.points) >= 4
    assert {"min_area_fraction", "substeps"} <= set(spec.axes)


# -- batched replicas -------------------------------------------------------------------------------


@pytest.mark.parametrize("scene_name, extra", [("stack_compress_2d", {"layers": 2, "segments": 8}), ("mixer_2d", {}),
                                               ("stack_compress_2d", {"layers": 2, "segments": 8, "remesh_on": "device"})])
def test_batched_replicas_match_separate_runs(scene_name, extra):
    """On the CPU a replica does exactly its own run's arithmetic: we get bitwise-equal positions and metrics."""
    scene = BUILTIN[scene_name]
    frames = 16
    points = [
        {**extra, "frames": frames, "min_area_fraction": 1e-3},
        {**extra, "frames": frames, "min_area_fraction": 2e-2},
        {**extra, "frames": frames, "min_area_fraction": 5e-3, "quality_floor": 0.0, "check_intersections": False},
    ]
    if scene_name == "stack_compress_2d":
        points[1]["compliance"] = 1e-4
    values = [scene.resolve(p) for p in points]
    assert len({batch_key(v) for v in values}) == 1
    batch = Simulation(scene, values, device="cpu")
    batch.run(frames)
    for rep, v in zip(batch.replicas, values):
        sim = Simulation(scene, v, device="cpu")
        sim.run(frames)
        assert rep.alive
        np.testing.assert_allclose(rep.positions(), sim.positions(), rtol=0, atol=1e-6)
        assert np.array_equal(rep.positions(), sim.positions())  # what we get on the CPU
        key = lambda m: (m.inverted, m.min_quality, m.max_air_violation, m.max_distance_error, m.intersections, m.flips)
        assert [key(m) for m in rep.history] == [key(m) for m in sim.history]


def test_batch_and_one_at_a_time_give_the_same_rows(tmp_path):
    spec = load_sweep(write_spec(tmp_path, "[axes]\nmin_area_fraction = [1e-3, 1e-2]\ncompliance = [1e-5, 1e-4]\n"))
    a = run_sweep(spec, str(tmp_path / "a"), device="cpu", batch=4)
    b = run_sweep(spec, str(tmp_path / "b"), device="cpu", batch=1)
    assert {r["batch"] for r in a.rows} == {4} and {r["batch"] for r in b.rows} == {1}
    assert metric_view(a.rows) == metric_view(b.rows)


def test_3d_points_batch_and_give_the_rows_of_single_runs(tmp_path):
    path = tmp_path / "drop.toml"
    path.write_text('scene = "layers_drop_3d"\nframes = 4\nset = { layers = 2, resolution = 5 }\n[axes]\nmin_area_fraction = [1e-3, 1e-2]\n')
    a = run_sweep(load_sweep(str(path)), str(tmp_path / "a"), device="cpu", batch=2)
    b = run_sweep(load_sweep(str(path)), str(tmp_path / "b"), device="cpu", batch=1)
    assert {r["batch"] for r in a.rows} == {2} and {r["batch"] for r in b.rows} == {1}
    assert metric_view(a.rows) == metric_view(b.rows)
    assert all(r["status"] == "ok" for r in a.rows)


# -- failures and resuming --------------------------------------------------------------------------


def test_failing_points_are_recorded(tmp_path):
    # press_speed 1e30 drives the piston to overflow (non-finite, inside a batch); piston_width 2 overlaps the
    # container (an InputError that only shows when the scene is built); gravity 1e38 fails on its own.
    spec = load_sweep(write_spec(tmp_path, 'combine = "zip"\n[axes]\npress_speed = [0.15, 1e30, 0.15, 0.15]\npiston_width = [0.4, 0.4, 2.0, 0.4]\ngravity = [0.0, 0.0, 0.0, 1e38]\n', frames=12))
    res = run_sweep(spec, str(tmp_path / "out"), device="cpu")
    status = [r["status"] for r in res.rows]
    assert status == ["ok", "non-finite", "input-error", "non-finite"]
    assert "non-finite at frame" in res.rows[1]["error"] and "overlap" in res.rows[2]["error"]
    assert res.rows[0]["frames"] == 12 and res.rows[1]["frames"] < 12
    # a re-run counts failed points as done; --retry-failed runs them again
    assert run_sweep(spec, str(tmp_path / "out"), device="cpu").ran == 0
    assert run_sweep(spec, str(tmp_path / "out"), device="cpu", retry_failed=True).ran == 3


def test_resume_after_truncated_row(tmp_path):
    spec = load_sweep(write_spec(tmp_path, "[axes]\nmin_area_fraction = [1e-3, 3e-3, 1e-2]\n"))
    out = str(tmp_path / "out")
    first = run_sweep(spec, out, device="cpu", batch=1)
    path = os.path.join(out, "results.jsonl")
    with open(path, "rb") as f:
        data = f.read()
    lines = data.split(b"\n")
    with open(path, "wb") as f:  # a kill in the middle of writing the third row
        f.write(b"\n".join(lines[:2]) + b"\n" + lines[2][: len(lines[2]) // 2])
    again = run_sweep(spec, out, device="cpu", batch=1)
    assert again.ran == 1 and again.skipped == 2
    rows = result_lines(out)
    assert len(rows) == 3 and len({r["id"] for r in rows}) == 3
    assert metric_view(rows) == metric_view(first.rows)
    with open(os.path.join(out, "results.csv")) as f:
        assert len(f.read().strip().split("\n")) == 4


def test_resume_after_sigkill(tmp_path):
    spec = write_spec(tmp_path, "[axes]\nmin_area_fraction = {start = 1e-3, stop = 1e-2, num = 8}\n", frames=24)
    out = str(tmp_path / "out")
    cmd = [sys.executable, "-m", "airmesh_warp", "sweep", spec, "--out", out, "--batch", "1", "--device", "cpu", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=str(tmp_path), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    path = os.path.join(out, "results.jsonl")
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if os.path.exists(path) and open(path).read().count("\n") >= 2:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = open(path).read().count("\n")
    assert 2 <= done < 8, "the sweep finished before it could be killed: make it longer"
    again = run_sweep(load_sweep(spec), out, device="cpu", batch=1)
    assert again.skipped >= 2 and again.ran == 8 - again.skipped
    rows = result_lines(out)
    assert len(rows) == 8 and sorted(r["point"] for r in rows) == list(range(8))
    assert all(r["status"] == "ok" for r in rows)


def test_other_sweep_in_out_dir_is_refused(tmp_path):
    out = str(tmp_path / "out")
    run_sweep(load_sweep(write_spec(tmp_path, "[axes]\nmin_area_fraction = [1e-3]\n", frames=2)), out, device="cpu")
    other = load_sweep(write_spec(tmp_path, "[axes]\nmin_area_fraction = [2e-3]\n", frames=2, name="t.toml"))
    with pytest.raises(InputError, match="another sweep"):
        run_sweep(other, out, device="cpu")
    assert run_sweep(other, out, device="cpu", restart=True).ran == 1


def test_cli_writes_usd_and_plot(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    spec = write_spec(tmp_path, "[axes]\nmin_area_fraction = [1e-3, 1e-2]\n", frames=3)
    out = tmp_path / "out"
    assert main(["sweep", spec, "--out", str(out), "--device", "cpu", "--quiet", "--usd", "--plot", "min_quality:min_area_fraction"]) == 0
    text = capsys.readouterr().out
    assert "points=2 ok=2 failed=0" in text
    assert sorted(os.listdir(out / "usd")) == ["point_00000.usdc", "point_00001.usdc"]
    assert (out / "plot_min_quality_vs_min_area_fraction.png").stat().st_size > 0
    from pxr import Usd

    stage = Usd.Stage.Open(str(out / "usd" / "point_00001.usdc"))
    assert stage.GetEndTimeCode() == 3 and stage.GetPrimAtPath("/World/Air")


# -- Dask -------------------------------------------------------------------------------------------


def test_dask_local_cluster_equals_local_run(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = load_sweep(write_spec(tmp_path, "[axes]\nmin_area_fraction = [1e-3, 1e-2]\nsubsteps = [4, 6]\n", frames=6))
    local = run_sweep(spec, str(tmp_path / "local"), device="cpu")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        res = run_sweep(spec, str(tmp_path / "dask"), device="cpu", executor="dask", scheduler=cluster.scheduler_address)
    assert res.ran == 4
    assert metric_view(res.rows) == metric_view(local.rows)


def test_dask_missing_scheduler_is_an_input_error(tmp_path, capsys):
    pytest.importorskip("distributed")
    spec = write_spec(tmp_path, "[axes]\nmin_area_fraction = [1e-3]\n", frames=2)
    assert main(["sweep", spec, "--out", str(tmp_path / "o"), "--executor", "dask", "--quiet"]) == 2
    assert "--scheduler" in capsys.readouterr().err


def test_trajectory_error_against_reference(tmp_path):
    pytest.importorskip("airmesh_warp.error_metrics")
    # the reference of a gs point with reference solver = "gs" is the point itself: zero error; a batched
    # replica against its own separate reference run: zero as well (bitwise-equal trajectories on the CPU)
    spec = load_sweep(write_spec(tmp_path, '[axes]\nmin_area_fraction = [1e-3, 1e-2]\nsolver = ["gs", "jacobi"]\n[reference]\nsolver = "gs"\n', frames=6))
    assert "trajectory_error" in spec.metrics
    rows = run_sweep(spec, str(tmp_path / "out"), device="cpu").rows
    by_solver = {(r["min_area_fraction"], r["solver"]): r["trajectory_error"] for r in rows}
    assert by_solver[(1e-3, "gs")] == 0.0 and by_solver[(1e-2, "gs")] == 0.0
    assert by_solver[(1e-3, "jacobi")] > 0.0


def test_points_differing_in_a_solver_setting_never_share_a_batch():
    """The merged solver applies one SolverSettings to every replica: each shared setting is in the batch key."""
    scene = BUILTIN["pile_2d"]
    base = scene.resolve({})
    changed = {"solver": "jacobi", "iterations": 5, "relaxation": 1.2, "gravity": -5.0, "damping": 0.1, "air_passes": 2,
               "air_friction": 0.3, "collider_friction": 0.25, "object_friction": 0.4, "contact_mass_ratio": 5.0, "deterministic": True, "jacobi_gather": True, "object_min_area": 0.2,
               "chebyshev_rho": 0.9, "chebyshev_start": 3, "chebyshev_air": "restart",
               "frames": 7, "fps": 30.0, "substeps": 3, "adaptive_substeps": False, "max_substeps": 9, "remesh_interval": 2,
               "remesh_lookahead": 1.0, "flip_quality": 0.7, "flip_hysteresis": 0.1, "measure_every": 3, "remesh_on": "device",
               "gs_launch": "block", "rescue_flips": False}
    assert set(BATCH_KEY) == set(changed), "a new shared setting needs a row here"
    for key, value in changed.items():
        other = {**base, key: value}
        assert SolverSettings.from_values(other) != SolverSettings.from_values(base), key
        assert batch_key(other) != batch_key(base), f"{key} is not in the batch key"
    # per replica: a batch may mix them
    for key, value in {"min_area_fraction": 0.01, "quality_floor": 0.0, "check_intersections": False, "max_particles": 10**5}.items():
        assert batch_key({**base, key: value}) == batch_key(base), key


def test_3d_batch_of_two_replicas_matches_two_single_runs(device):
    """3D scenes batch too: each replica of a layers_drop_3d batch does its own run's arithmetic (bit for bit
    on the CPU; on CUDA to float32 rounding, colors launched over both replicas at once)."""
    scene = BUILTIN["layers_drop_3d"]
    values = [scene.resolve({"layers": 2, "resolution": 6, "frames": 6, "min_area_fraction": f}) for f in (1e-3, 1e-2)]
    batch = Simulation(scene, values, device=device)
    batch.run(6)
    assert batch.model.num_replicas == 2 and batch.model.air.elements.shape[1] == 4
    for rep, v in zip(batch.replicas, values):
        sim = Simulation(scene, v, device=device)
        sim.run(6)
        assert all(m.intersections == 0 and m.inverted == 0 for m in rep.history)
        if device != "cpu":
            np.testing.assert_allclose(rep.positions(), sim.positions(), rtol=0, atol=1e-5)
            continue
        assert np.array_equal(rep.positions(), sim.positions())
        key = lambda m: (m.inverted, m.min_quality, m.max_air_violation, m.intersections, m.order_violations, m.substeps)
        assert [key(m) for m in rep.history] == [key(m) for m in sim.history]


def test_plot_legend_sorts_numbers_numerically():
    from types import SimpleNamespace

    from airmesh_warp.tools.sweep import plot_series

    spec = SimpleNamespace(axes={"size": [0.1, 0.2], "segments": [12, 4, 8]})
    rows = [
        {"status": "ok", "size": size, "segments": seg, "m": float(seg) + size}
        for seg in (12, 4, 8) for size in (0.2, 0.1)
    ]
    lines = plot_series(spec, rows, "m", "size")
    assert [label for label, _, _ in lines] == ["segments=4", "segments=8", "segments=12"]
    assert all(xs == [0.1, 0.2] for _, xs, _ in lines)


def test_a_batch_with_device_flips_checks_the_others_when_one_goes_non_finite(tmp_path):
    """With the device flips the 2D check is issued with the frame's metrics, before anyone knows a replica
    went non-finite: that replica fails alone and the others are checked and recorded as when run alone."""
    body = 'combine = "zip"\n[axes]\npress_speed = [0.15, 1e30, 0.3]\nremesh_on = ["device", "device", "device"]\n'
    batch = run_sweep(load_sweep(write_spec(tmp_path, body, frames=10)), str(tmp_path / "b"), device="cpu")
    alone = run_sweep(load_sweep(write_spec(tmp_path, body, frames=10, name="a.toml")), str(tmp_path / "a"), device="cpu", batch=1)
    assert [r["status"] for r in batch.rows] == ["ok", "non-finite", "ok"]
    assert metric_view(batch.rows) == metric_view(alone.rows)


def test_frames_hold_off_full_collections_and_give_the_thresholds_back():
    """A sweep's frames run without full collections (the oldest generation's threshold raised), nested or from
    threads alike; the thresholds are as they were after the last one."""
    import gc
    import threading

    from airmesh_warp.tools.sweep_run import _no_full_collections

    before = gc.get_threshold()
    seen, ready = [], threading.Barrier(2)

    def frames():
        with _no_full_collections():
            ready.wait()
            seen.append(gc.get_threshold()[2])
            ready.wait()

    threads = [threading.Thread(target=frames) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(t2 > 10**6 for t2 in seen) and len(seen) == 2
    assert gc.get_threshold() == before
