"""`airmesh bench`: result files, the suite list, and the error measures on cases with a known answer.

No test here asserts a timing."""

import csv
import json
import re
import sys

import numpy as np
import pytest
import warp as wp

from airmesh_warp import error_metrics as em
from airmesh_warp.tools.bench import CSV_META_KEYS, format_table, load_suites
from airmesh_warp.tools.bench_suites import ACCURACY_COLUMNS, BODY_GRID, count_launches, mark_fronts, suggest_defaults
from airmesh_warp.tools.cli import main
from airmesh_warp.scenes import BUILTIN
from airmesh_warp.simulation import Simulation

META_KEYS = ("suite", "device", "device_name", "warp_version", "git_commit", "date", "quick", "settings", "rows", "columns")


def test_tiny_suite_writes_json_and_csv_with_every_field(tmp_path, capsys):
    assert main(["bench", "tiny", "--device", "cpu", "--out", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    assert table.startswith("| ") and "trajectory_error" in table

    doc = json.loads((tmp_path / "tiny.json").read_text())
    for key in META_KEYS:
        assert key in doc, key
    assert doc["device"] == "cpu" and doc["device_name"] and doc["warp_version"] == wp.config.version
    assert doc["git_commit"] and doc["date"]
    assert doc["settings"]["reference"]["solver"] == "serial"
    rows = doc["rows"]
    assert len(rows) == 4 and rows[0]["reference"] and not any(r["reference"] for r in rows[1:])
    for r in rows:
        for key in ACCURACY_COLUMNS:
            assert key in r, key
        assert r["status"] == "ok" and r["inverted"] == 0 and r["intersections"] == 0
        assert r["trajectory_error"] >= 0.0 and r["ms_per_frame"] > 0.0
    assert rows[0]["trajectory_error"] == 0.0  # the reference against itself
    assert any(r["front_trajectory"] for r in rows)

    with open(tmp_path / "tiny.csv", newline="") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames
        crow = list(reader)
    assert header[: len(CSV_META_KEYS)] == list(CSV_META_KEYS)
    assert set(doc["columns"]) <= set(header)
    assert len(crow) == len(rows)
    for r in crow:
        for key in ("device", "device_name", "warp_version", "git_commit", "date"):
            assert r[key] == str(doc[key])
    assert float(crow[1]["trajectory_error"]) == pytest.approx(rows[1]["trajectory_error"])


def test_bench_list_names_the_suites(capsys):
    assert main(["bench", "--list"]) == 0
    names = [line.split("\t")[0] for line in capsys.readouterr().out.splitlines()]
    for name in ("tiny", "pareto", "scaling", "scaling_3d", "launch_overhead"):
        assert name in names
    assert set(load_suites()) == set(names)


def test_unknown_suite_is_an_input_error(capsys):
    assert main(["bench", "no_such_suite"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "no_such_suite" in err and "tiny" in err


def test_plot_without_matplotlib_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # makes `import matplotlib` raise ImportError
    assert main(["bench", "tiny", "--device", "cpu", "--out", str(tmp_path), "--plot"]) == 2
    assert capsys.readouterr().err.startswith("error: --plot needs matplotlib")
    assert not (tmp_path / "tiny.json").exists()


# -- error measures with a known answer -----------------------------------------------------------


def test_trajectory_error_of_a_run_against_itself_is_zero():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 30, 3))
    assert em.trajectory_error(x, x, scale=2.0) == 0.0


def test_trajectory_error_of_a_known_shift_is_its_size():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4, 50, 3))
    d = np.array([0.3, -0.4, 0.0])  # |d| = 0.5
    assert em.trajectory_error(x + d, x, scale=2.0) == pytest.approx(0.25)
    # shifting only half of the frames by |d| gives sqrt(1/2) |d| / L
    y = x.copy()
    y[:2] += d
    assert em.trajectory_error(y, x, scale=1.0) == pytest.approx(0.5 * np.sqrt(0.5))
    # masked-out particles do not count
    z = x.copy()
    z[:, :10] += 100.0
    mask = np.ones(50, bool)
    mask[:10] = False
    assert em.trajectory_error(z, x, scale=1.0, mask=mask) == 0.0


def test_recorded_simulation_against_itself_and_a_shifted_copy():
    scene = BUILTIN["pile_2d"]
    sim = Simulation(scene, scene.resolve({"bodies": 2, "width": 0.8, "substeps": 2, "iterations": 1}), device="cpu")
    rec = em.measure_run(sim, 3)
    assert rec.status == "ok" and rec.frames == 3
    assert rec.scale == pytest.approx(np.hypot(0.8, np.ptp(sim.model.rest_positions[sim.model.colliders[0].indices][:, 1])))
    assert em.compare(rec, rec) == {"trajectory_error": 0.0, "final_error": 0.0}
    shifted = em.RunRecord(positions=[p + np.array([0.0, 0.01, 0.0]) for p in rec.positions], scale=rec.scale, mask=rec.mask)
    assert em.compare(shifted, rec)["trajectory_error"] == pytest.approx(0.01 / rec.scale)
    s = rec.summary()
    assert s["inverted"] == 0 and s["intersections"] == 0 and s["ms_per_frame"] > 0.0


def test_constraint_errors_of_known_deformations():
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    pairs = np.array([[0, 1], [0, 2]])
    stretched = x.copy()
    stretched[1, 0] = 1.1  # edge 0-1 10 % longer
    assert em.relative_edge_errors(stretched, pairs, np.array([1.0, 1.0])) == pytest.approx([0.1, 0.0])

    tris = np.array([[0, 1, 2]])  # counter-clockwise, area 0.5
    assert em.signed_double_areas(x, tris) == pytest.approx([1.0])
    assert em.relative_area_errors(stretched, tris, np.array([0.5])) == pytest.approx([0.1])

    squashed = x.copy()
    squashed[2, 1] = 0.05  # C = 0.05 against c_min = 0.1 of rest C = 1: violation 0.05
    assert em.air_violations(squashed, tris, np.array([1.0]), np.array([0.1])) == pytest.approx([0.05])
    assert em.air_violations(x, tris, np.array([1.0]), np.array([0.1])) == pytest.approx([0.0])
    flipped = x.copy()
    flipped[2, 1] = -0.5
    assert em.inverted_count(flipped, tris) == 1 and em.inverted_count(x, tris) == 0


# -- Pareto front and suggestion ------------------------------------------------------------------


def _row(scene, solver, s, k, ms, err, robust=True):
    return {
        "scene": scene, "solver": solver, "relaxation": 1.0, "substeps": s, "iterations": k, "reference": False,
        "robust": robust, "ms_per_frame": ms, "trajectory_error": err, "constraint_error": err,
    }


def test_constraint_errors_of_known_deformations_in_3d():
    """The 3D air constraint C = det[p2-p1, p3-p1, p4-p1] against hand values, and a 3D run's record."""
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    tets = np.array([[0, 1, 2, 3]])  # positive orientation, C = 1 (six times the volume 1/6)
    assert em.air_values(x, tets) == pytest.approx([1.0])
    squashed = x.copy()
    squashed[3, 2] = 0.05  # C = 0.05 against c_min = 0.1 of rest C = 1: violation 0.05
    assert em.air_violations(squashed, tets, np.array([1.0]), np.array([0.1])) == pytest.approx([0.05])
    flipped = x.copy()
    flipped[3, 2] = -0.2
    assert em.inverted_count(flipped, tets) == 1 and em.inverted_count(x, tets) == 0

    scene = BUILTIN["layers_drop_3d"]
    sim = Simulation(scene, scene.resolve({"layers": 2, "resolution": 5, "substeps": 2, "iterations": 2}), device="cpu")
    rec = em.measure_run(sim, 2)
    p = sim.model.rest_positions
    assert rec.scale == pytest.approx(np.linalg.norm(np.ptp(p, axis=0)))  # no container in 3D: the scene's box
    assert em.compare(rec, rec) == {"trajectory_error": 0.0, "final_error": 0.0}
    s = rec.summary()
    assert s["inverted"] == 0 and s["intersections"] == 0 and s["order_violations"] == 0 and len(rec.order_violations) == 3


def test_pareto_3d_rows_carry_air_passes_and_layer_order(monkeypatch):
    """The 3D suite on a tiny grid: a row per setting and air-pass count plus the reference, with the 3D
    robustness fields, and settings named with their air passes in the suggestion lines."""
    import airmesh_warp.tools.bench_accuracy as bs

    monkeypatch.setattr(bs, "SCENES_3D", {"layers_drop_3d": {"layers": 2, "resolution": 5}})
    monkeypatch.setattr(bs, "SOLVERS_3D", (("gs", 1.0),))
    monkeypatch.setattr(bs, "SUBSTEPS_3D", (2,))
    monkeypatch.setattr(bs, "ITERATIONS_3D", (2,))
    monkeypatch.setattr(bs, "AIR_PASSES_3D", (0, 4))
    monkeypatch.setattr(bs, "PARETO_3D_FRAMES", {True: 2, False: 2})
    rows = bs.SUITES["pareto_3d"].run("cpu", True)
    assert [(r["reference"], r["air_passes"]) for r in rows] == [(True, 4), (False, 0), (False, 4)]
    for r in rows:
        assert r["order_violations"] == 0 and r["intersections"] == 0 and r["robust"] is True
    # Both settings have the same error here, so which one is suggested depends on which measured faster:
    # check only that the suggestion names a setting with its air passes, never which one.
    suggested = [line for line in suggest_defaults(rows) if line.startswith("suggested default: ")]
    assert len(suggested) == 1 and re.match(r"suggested default: gs 2x2\+[04]: ", suggested[0]), suggested


def test_pareto_front_needs_robustness_and_no_dominating_setting():
    rows = [
        _row("a", "gs", 2, 1, 1.0, 0.10),
        _row("a", "gs", 4, 1, 2.0, 0.05),
        _row("a", "gs", 4, 2, 3.0, 0.07),  # slower and less accurate than 4x1: dominated
        _row("a", "jacobi", 2, 1, 0.5, 0.01, robust=False),  # best numbers, but not robust
    ]
    mark_fronts(rows)
    assert [r["front_trajectory"] for r in rows] == [True, True, False, False]
    # a second scene where 2x1 is 3x less accurate than the best: within 2x on both scenes, 4x1 is cheapest
    other = [_row("b", "gs", 2, 1, 1.0, 0.3), _row("b", "gs", 4, 1, 2.0, 0.1), _row("b", "gs", 4, 2, 3.0, 0.1)]
    mark_fronts(other)
    lines = suggest_defaults(rows + other)
    assert any(line.startswith("suggested default: gs 4x1") for line in lines), lines


def test_suggestion_ties_break_by_error_then_name_not_by_row_order():
    """Equal cost: the smaller error wins; equal cost and error: the setting's name, whatever the row order."""
    tied = [_row("a", "gs", 4, 1, 1.0, 0.1), _row("a", "gs", 2, 2, 1.0, 0.1), _row("a", "gs", 8, 1, 1.0, 0.05)]
    for order in (tied, tied[::-1], [tied[1], tied[2], tied[0]]):
        rows = [dict(r) for r in order]
        mark_fronts(rows)
        assert any(line.startswith("suggested default: gs 8x1") for line in suggest_defaults(rows))
    same = [_row("a", "gs", 4, 1, 1.0, 0.1), _row("a", "gs", 2, 2, 1.0, 0.1)]
    for order in (same, same[::-1]):
        rows = [dict(r) for r in order]
        mark_fronts(rows)
        assert any(line.startswith("suggested default: gs 2x2") for line in suggest_defaults(rows))


def test_format_table_is_a_pipe_table():
    text = format_table([{"a": 1, "b": 0.5}, {"a": 22, "b": None}])
    lines = text.splitlines()
    assert lines[0].split("|")[1].strip() == "a" and lines[3].split("|")[2].strip() == "-"


# -- scaling and launch helpers -------------------------------------------------------------------


def test_body_grid_scene_builds_without_overlap():
    sim = Simulation(BODY_GRID, BODY_GRID.resolve({"bodies": 12}), device="cpu")
    assert sim.model.air.count > 12 * 4
    assert sim.count_intersections() == 0


def test_scaling_3d_rows_count_tets_and_their_bytes():
    from airmesh_warp.tools.bench_suites import AIR_TET_BYTES, SHEET_GRIDS, SUITES

    rows = SUITES["scaling_3d"].run("cpu", True)
    assert [r["solver"] for r in rows] == ["gs", "serial"]
    layers, resolution = SHEET_GRIDS[10_000]
    for r in rows:
        assert (r["layers"], r["resolution"]) == (layers, resolution)
        assert r["air_elements"] == 6 * (resolution - 1) ** 2 * layers  # a layered grid's tets
        air_bytes = (r["iterations"] + r["air_passes"]) * r["air_elements"] * AIR_TET_BYTES
        assert r["bytes_per_substep"] > air_bytes and r["ms_per_substep"] > 0.0


def test_count_launches_counts_and_restores():
    launch = wp.launch
    fm = wp.zeros(3, dtype=wp.float32, device="cpu")
    im = wp.zeros(3, dtype=wp.int32, device="cpu")
    from airmesh_warp.kernels import metrics as mk

    with count_launches() as counter:
        for _ in range(3):
            wp.launch(mk.reset_metrics, dim=1, inputs=[], outputs=[fm, im], device="cpu")
    assert counter.count == 3 and wp.launch is launch


def test_cuda_check_cpu_reference_is_current():
    """benchmarks/results/cuda_check_cpu.npz is what the GPU machine compares CUDA against (its Warp cannot
    run CPU kernels): it must be what the current code computes, or regenerate it with
    `python benchmarks/cuda_check.py --write-cpu-reference`."""
    import importlib.util
    import os

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = importlib.util.spec_from_file_location("cuda_check", os.path.join(root, "benchmarks", "cuda_check.py"))
    cc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cc)
    with np.load(os.path.join(cc.RESULTS, "cuda_check_cpu.npz")) as f:
        stored, metrics = f["box_rotate_2d/gs"], json.loads(str(f["metrics"]))["box_rotate_2d/gs"]
    x, m = cc.run(BUILTIN["box_rotate_2d"], {"solver": "gs"}, metrics["frames"], "cpu")
    assert np.array_equal(x, stored), "the CPU reference is stale: regenerate it"
    assert m["flips"] == metrics["flips"]
