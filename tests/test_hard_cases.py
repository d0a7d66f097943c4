"""The hard-case catalogue (2D and 3D) at test size (CPU), the non-finite guard, and determinism.

Each catalogue row is a test: it passes when what the case says must hold, held. Rows that fail at
the current defaults are listed in ``hard_cases.KNOWN_FAILURES`` with the settings where they pass
(docs/LIMITS.md); they run as non-strict xfails, so that a fix shows as XPASS.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from airmesh_warp.tools import hard_cases as hc
from airmesh_warp.errors import InputError

ROWS = {
    "total_compression": ["total_compression"],
    "fast_impact": [f"impact_{kind}_{s}" for kind in ("shot", "pile") for s in (10, 50, 100)],
    "large_steps": ["large_steps_passes_0", "large_steps_passes_4"],
    "mass_ratio": ["mass_ratio_1000_heavy_top", "mass_ratio_1000_light_top"],
    "many_layers": ["many_layers_12"],
    "entangled": ["entangled_hold_0", "entangled_hold_10"],
    "long_run": ["long_run"],
    "degenerate": [f"degenerate_{n}" for n in hc.degenerate_scenes()],
    "3d_total_compression": ["3d_total_compression"],
    "3d_fast_impact": [f"3d_impact_{s}" for s in (10, 50, 100)],
    "3d_many_layers": ["3d_many_layers_20"],
    "3d_entangled": ["3d_entangled_hold_0", "3d_entangled_hold_10"],
}


@functools.lru_cache(maxsize=None)
def case_rows(case: str) -> dict[str, dict]:
    return {r["case"]: r for r in hc.CASES[case]("cpu", "quick")}


def _params():
    for case, rows in ROWS.items():
        for name in rows:
            marks = ()
            if name in hc.KNOWN_FAILURES:
                marks = pytest.mark.xfail(reason=hc.KNOWN_FAILURES[name], strict=False)
            yield pytest.param(case, name, marks=marks, id=name)


@pytest.mark.parametrize("case,name", list(_params()))
def test_hard_case(case, name):
    row = case_rows(case)[name]
    assert set(hc.COLUMNS) <= set(row)
    assert row["finite"], row.get("error")
    assert row["ok"], row["detail"]


def _case_of(name: str) -> str:
    return next(case for case, rows in ROWS.items() if name in rows)


@pytest.mark.parametrize("name", sorted(hc.PASSING_SETTINGS))
def test_known_failure_passes_at_its_setting(name):
    """What LIMITS.md says a failing case needs is enough: the row passes at that setting."""
    assert name in hc.KNOWN_FAILURES
    settings = hc.PASSING_SETTINGS[name]
    rows = {r["case"]: r for r in hc.settings_sweep("cpu", _case_of(name), [settings])}
    assert rows[name]["ok"], (settings, rows[name]["detail"])


def test_every_case_row_is_listed():
    """ROWS above names every row the catalogue produces (so none goes untested)."""
    assert set(ROWS) == set(hc.CASES)


def test_suite_shape():
    suite = hc.SUITES["hard"]
    assert suite.name == "hard" and suite.description and callable(suite.run)


def test_entangled_recovers_quickly():
    """The untangling: after the crossing the air mesh restores the order within 5 frames."""
    rows = case_rows("entangled")
    for name in ("entangled_hold_0", "entangled_hold_10"):
        assert rows[name]["recovery_frames"] is not None and rows[name]["recovery_frames"] <= 5, rows[name]["detail"]


def test_3d_entangled_recovers_quickly():
    """3D untangling: after part of a sheet was dragged through the next, the order is back, with no
    inverted tet and no intersection, within 5 frames of the release."""
    rows = case_rows("3d_entangled")
    for name in ("3d_entangled_hold_0", "3d_entangled_hold_10"):
        assert rows[name]["recovery_frames"] is not None and rows[name]["recovery_frames"] <= 5, rows[name]["detail"]


def test_3d_rows_report_order_violations():
    for case in [c for c in hc.CASES if c.startswith("3d_")]:
        for row in case_rows(case).values():
            assert isinstance(row["order_violations"], int) and row["order_violations"] >= 0, row


def test_impact_drop_3d_starts_with_the_drop_speed():
    """The variant scene gives every sheet particle (and no sphere vertex) the downward speed."""
    from airmesh_warp.scenes.hard_3d import IMPACT_DROP
    from airmesh_warp.simulation import Simulation

    sim = Simulation(IMPACT_DROP, IMPACT_DROP.resolve({"layers": 2, "resolution": 5, "drop_speed": 7.0}), device="cpu")
    v = sim.state.v.numpy()
    sheets = np.concatenate([o.indices for o in sim.model.objects])
    others = np.setdiff1d(np.arange(len(v)), sheets)
    assert np.allclose(v[sheets], [0.0, -7.0, 0.0])
    assert np.all(v[others] == 0.0)


def test_degenerate_refusals_are_input_errors():
    """Each refused degenerate input raises InputError with a message naming the object."""
    for name, (fn, expect) in hc.degenerate_scenes().items():
        if not expect:
            continue
        with pytest.raises(InputError) as err:
            fn().finalize("cpu")
        assert expect.lower() in str(err.value).lower()
        assert "'" in str(err.value), "the message names the object at fault"


# -- the non-finite guard ----------------------------------------------------------------------------


def _run_cli(tmp_path, capsys, *extra):
    from airmesh_warp.tools.cli import main

    out = tmp_path / "nonfinite.usda"
    code = main(["run", "pile_2d", "--device", "cpu", "--frames", "5", "--quiet", "--set", "bodies=2",
                 "--out", str(out), *extra])
    captured = capsys.readouterr()
    return code, captured, out


def test_non_finite_exits_1_and_keeps_the_good_frames(tmp_path, capsys):
    code, captured, out = _run_cli(tmp_path, capsys, "--set", "gravity=-3e38")
    assert code == 1
    err = captured.err.strip().splitlines()[-1]
    assert err.startswith("error:") and "non-finite at frame 1" in err, err
    assert "of 'box_" in err or "of 'blob_" in err, err
    assert "frames 0 to 0" in err
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(out))
    assert stage is not None
    assert stage.GetEndTimeCode() == 0
    mesh = next(p for p in stage.Traverse() if p.GetPath().pathString.startswith("/World/Objects/"))
    points = UsdGeom.Mesh(mesh).GetPointsAttr() if mesh.IsA(UsdGeom.Mesh) else UsdGeom.BasisCurves(mesh).GetPointsAttr()
    times = points.GetTimeSamples()
    assert times == [0.0]
    assert np.all(np.isfinite(np.array(points.Get(0.0))))
    assert '"status": "non-finite"' not in captured.out  # the text summary line, not JSON
    assert "frames=0" in captured.out


def test_non_finite_json_status(tmp_path, capsys):
    import json

    code, captured, _ = _run_cli(tmp_path, capsys, "--set", "gravity=-3e38", "--json")
    assert code == 1
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["status"] == "non-finite" and summary["frames"] == 0


def test_simulation_error_names_frame_and_object():
    from airmesh_warp.errors import SimulationError
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.simulation import Simulation

    scene = BUILTIN["pile_2d"]
    sim = Simulation(scene, scene.resolve({"bodies": 2, "gravity": -3e38}), device="cpu")
    with pytest.raises(SimulationError) as err:
        for _ in range(3):
            sim.step_frame()
    assert err.value.frame == 1
    assert "frame 1" in str(err.value) and ("'box_" in str(err.value) or "'blob_" in str(err.value))


# -- determinism ---------------------------------------------------------------------------------------


def _points(solver: str, frames: int = 20) -> np.ndarray:
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.simulation import Simulation

    scene = BUILTIN["pile_2d"]
    sim = Simulation(scene, scene.resolve({"bodies": 6, "solver": solver}), device="cpu")
    for _ in range(frames):
        sim.step_frame()
    return sim.positions()


@pytest.mark.parametrize("solver", ["gs", "jacobi", "serial"])
def test_cpu_runs_are_bit_identical(solver):
    """Same scene, same device: the same bits, run to run (jacobi's atomics included: Warp's CPU backend
    runs a launch's threads in index order, so the atomic sums are always added in the same order)."""
    a, b = _points(solver), _points(solver)
    assert a.tobytes() == b.tobytes()
