"""Benchmark suites of speed against error (``airmesh bench tiny | pareto | pareto_3d``): ms per frame against
trajectory and constraint error (docs/ERROR.md) over solver x substeps x iterations, the Pareto front marked."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..error_metrics import RunRecord, compare, measure_run
from ..scene import SceneDef
from ..scenes import BUILTIN
from ..simulation import Simulation
from .common import log, save_figure
from .suite import Suite

SCENES_2D = ("stack_compress_2d", "pile_2d", "box_rotate_2d", "mixer_2d")
# The reference: one constraint at a time in id order, many substeps and iterations. Always on the CPU: the
# serial solver is one thread, which a GPU runs far slower, and the reference must not depend on the device
# under test (Warp's kernels are float32 on both).
REFERENCE = {"solver": "serial", "substeps": 64, "iterations": 32}
REFERENCE_DEVICE = "cpu"
SOLVERS = (("gs", 1.0), ("jacobi", 0.5), ("jacobi", 1.0), ("jacobi", 1.5), ("serial", 1.0))
SUBSTEPS = (2, 4, 8, 16)
ITERATIONS = (1, 2, 4, 8)
PARETO_FRAMES = {False: 90, True: 30}  # 1.5 s and 0.5 s of simulated time at 60 fps



def _recorded(scene: SceneDef, overrides: dict, frames: int, device: str) -> tuple[RunRecord, Simulation]:
    sim = Simulation(scene, scene.resolve(overrides), device=device)
    return measure_run(sim, frames), sim


def accuracy_rows(
    scene_name: str, settings: list[dict], frames: int, device: str, reference: dict = REFERENCE, scene_overrides: dict | None = None
) -> list[dict]:
    """One row per setting (solver, relaxation, substeps, iterations) of ``scene_name``: its ms per frame on
    ``device`` and its errors against the reference run, plus a row for the reference itself."""
    scene = BUILTIN[scene_name]
    base = dict(scene_overrides or {})
    ref, ref_sim = _recorded(scene, {**base, **reference}, frames, REFERENCE_DEVICE)
    if ref.status != "ok":
        raise RuntimeError(f"the reference run of {scene_name} went non-finite")
    rows = [_row(scene_name, {**reference, "relaxation": 1.0}, frames, ref, {"trajectory_error": 0.0, "final_error": 0.0}, REFERENCE_DEVICE, True, ref_sim)]
    for s in settings:
        rec, sim = _recorded(scene, {**base, **s}, frames, device)
        row = _row(scene_name, s, frames, rec, compare(rec, ref), device, False, sim)
        rows.append(row)
        log(
            f"  {scene_name} {s['solver']} w={s.get('relaxation', 1.0)} {s['substeps']}x{s['iterations']}: "
            f"{row['ms_per_frame']:.2f} ms/frame, trajectory error {row['trajectory_error']}"
        )
    mark_fronts(rows)
    return rows


def _row(scene_name, s, frames, rec: RunRecord, traj: dict, device, is_reference, sim) -> dict[str, Any]:
    summary = rec.summary()
    row = {
        "scene": scene_name,
        "solver": s["solver"],
        "relaxation": float(s.get("relaxation", 1.0)),
        "substeps": int(s["substeps"]),
        "iterations": int(s["iterations"]),
        "air_passes": int(sim.values["air_passes"]),
        "frames": frames,
        "run_device": device,
        "reference": is_reference,
        "particles": sim.model.num_particles,
        "air_elements": sim.model.air.count,
        "scene_size": rec.scale,
        "ms_per_frame": summary["ms_per_frame"],
        "ms_per_frame_median": summary["ms_per_frame_median"],
        "remesh_ms_per_frame": summary["remesh_ms_per_frame"],
        "flips": summary["flips"],
        "trajectory_error": traj["trajectory_error"],
        "final_error": traj["final_error"],
        "constraint_error": summary["constraint_error"],
    }
    for key in ("edge_max", "edge_rms", "area_max", "area_rms", "air_max", "air_rms", "inverted", "intersections", "order_violations", "status"):
        row[key] = summary[key]
    row["robust"] = summary["status"] == "ok" and row["inverted"] == 0 and row["intersections"] == 0 and row["order_violations"] == 0
    return row


def _dominated(a: tuple, b: tuple) -> bool:
    """b dominates a: no worse in every objective and better in one."""
    return all(y <= x for x, y in zip(a, b)) and any(y < x for x, y in zip(a, b))


def mark_fronts(rows: list[dict]) -> None:
    """Marks ``front_trajectory`` / ``front_constraint``: robust settings (zero intersections and inversions,
    finite) that no other robust setting beats in both ms per frame and that error."""
    for key, flag in (("trajectory_error", "front_trajectory"), ("constraint_error", "front_constraint")):
        candidates = [r for r in rows if not r["reference"] and r["robust"] and r[key] is not None]
        for r in rows:
            r[flag] = False
        for r in candidates:
            a = (r["ms_per_frame"], r[key])
            r[flag] = not any(_dominated(a, (o["ms_per_frame"], o[key])) for o in candidates if o is not r)


def _grid(solvers=SOLVERS, substeps=SUBSTEPS, iterations=ITERATIONS) -> list[dict]:
    return [
        {"solver": solver, "relaxation": w, "substeps": s, "iterations": k}
        for solver, w in solvers
        for s in substeps
        for k in iterations
    ]


def _setting_key(r: dict) -> tuple:
    return (r["solver"], r["relaxation"], r["substeps"], r["iterations"], r.get("air_passes"))


def _setting_name(key: tuple) -> str:
    solver, w, s, k, passes = key
    return f"{solver}{f' w={w:g}' if solver == 'jacobi' else ''} {s}x{k}{'' if passes is None else f'+{passes}'}"


def suggest_defaults(rows: list[dict], tolerance: float = 2.0) -> list[str]:
    """Lines that name the setting the fronts suggest as defaults, and why.

    Rule: among parallel settings (gs, jacobi) robust on every scene, those whose trajectory error is within ``tolerance`` x the
    smallest robust error of the grid on every scene; of these, the one with the least total ms per frame
    (each scene's ms divided by that scene's fastest robust setting, then averaged: no scene dominates).
    """
    runs = [r for r in rows if not r["reference"]]
    scenes = sorted({r["scene"] for r in runs})
    if not scenes:
        return []
    by_key: dict[tuple, dict[str, dict]] = {}
    for r in runs:
        by_key.setdefault(_setting_key(r), {})[r["scene"]] = r
    lines = []
    for scene in scenes:
        front = sorted((r for r in runs if r["scene"] == scene and r["front_trajectory"]), key=lambda r: r["ms_per_frame"])
        lines.append(f"{scene}: trajectory front " + ", ".join(f"{_setting_name(_setting_key(r))} ({r['ms_per_frame']:.2f} ms, {r['trajectory_error']:.2e})" for r in front))
        bad = [r for r in runs if r["scene"] == scene and not r["robust"]]
        if bad:
            lines.append(f"{scene}: not robust (inversions, intersections or non-finite): " + ", ".join(_setting_name(_setting_key(r)) for r in bad))
    # The serial solver is the reference: one thread, as fast as gs only on the CPU (whose backend runs every
    # launch's threads one after another anyway). It is on the fronts, but never a default.
    robust_everywhere = {
        k: v for k, v in by_key.items() if k[0] != "serial" and len(v) == len(scenes) and all(r["robust"] for r in v.values())
    }
    if not robust_everywhere:
        lines.append("no setting of the grid is robust on every scene")
        return lines
    best_err = {s: min(v[s]["trajectory_error"] for v in robust_everywhere.values()) for s in scenes}
    fastest = {s: min(v[s]["ms_per_frame"] for v in robust_everywhere.values()) for s in scenes}

    def cost(v):
        return float(np.mean([v[s]["ms_per_frame"] / fastest[s] for s in scenes]))

    def err_ratio(v):
        return max(v[s]["trajectory_error"] / max(best_err[s], 1e-12) for s in scenes)

    accurate = {k: v for k, v in robust_everywhere.items() if err_ratio(v) <= tolerance}
    if not accurate:
        lines.append(f"no setting keeps the trajectory error within {tolerance:g}x the best on every scene")
        return lines
    # ties (equal cost) go to the smaller error, then to the setting's name: never to the order of the rows
    key = min(accurate, key=lambda k: (cost(accurate[k]), err_ratio(accurate[k]), _setting_name(k)))
    v = accurate[key]
    on_fronts = sum(1 for s in scenes if v[s]["front_trajectory"])
    lines.append(
        f"suggested default: {_setting_name(key)}: the cheapest setting (mean {cost(v):.2f}x the fastest robust "
        f"parallel setting per scene) that is robust on all {len(scenes)} scenes and keeps the trajectory error within "
        f"{tolerance:g}x the grid's best on each (worst ratio {err_ratio(v):.2f}); on the trajectory front in "
        f"{on_fronts} of {len(scenes)} scenes"
    )
    cheapest = min(robust_everywhere, key=lambda k: (cost(robust_everywhere[k]), err_ratio(robust_everywhere[k]), _setting_name(k)))
    lines.append(
        f"cheapest robust everywhere: {_setting_name(cheapest)} (mean {cost(robust_everywhere[cheapest]):.2f}x the fastest, "
        f"error up to {err_ratio(robust_everywhere[cheapest]):.1f}x the best)"
    )
    return lines


ACCURACY_COLUMNS = (
    "scene", "solver", "relaxation", "substeps", "iterations", "ms_per_frame", "remesh_ms_per_frame", "trajectory_error", "final_error",
    "constraint_error", "edge_rms", "area_rms", "air_max", "inverted", "intersections", "status",
    "front_trajectory", "front_constraint",
)


ACCURACY_COLUMNS_3D = (
    "scene", "solver", "relaxation", "substeps", "iterations", "air_passes", "ms_per_frame", "trajectory_error", "final_error",
    "constraint_error", "edge_rms", "air_max", "inverted", "intersections", "order_violations", "status",
    "front_trajectory", "front_constraint",
)


def _run_tiny(device: str, quick: bool) -> list[dict]:
    settings = [
        {"solver": "gs", "relaxation": 1.0, "substeps": 2, "iterations": 2},
        {"solver": "jacobi", "relaxation": 1.0, "substeps": 2, "iterations": 2},
        {"solver": "serial", "relaxation": 1.0, "substeps": 4, "iterations": 2},
    ]
    return accuracy_rows("pile_2d", settings, TINY["frames"], device, reference=TINY["reference"], scene_overrides=TINY["scene"])


TINY = {"scene": {"bodies": 3, "width": 0.8}, "frames": 4, "reference": {"solver": "serial", "substeps": 8, "iterations": 8}}


def _tiny_settings(quick: bool) -> dict:
    return {"scene": "pile_2d", "scene_overrides": TINY["scene"], "frames": TINY["frames"], "reference": TINY["reference"], "reference_device": REFERENCE_DEVICE}


# 3D: the scenes at the small sizes of the tests; the grid adds the extra air passes (0, 4, or 12 as in the
# squeeze and moving-body scenes), which the Dancer-size drop showed to be half of a 3D frame's cost.
SCENES_3D = {
    "layers_drop_3d": {"layers": 3, "resolution": 10},
    "layers_squeeze_3d": {"layers": 3, "resolution": 8},
    "cloth_on_moving_body_3d": {"around": 12, "along": 6, "cap_rings": 3},
}
SOLVERS_3D = (("gs", 1.0), ("jacobi", 1.5), ("serial", 1.0))
SUBSTEPS_3D = (4, 8, 16)
ITERATIONS_3D = (2, 4, 8)
AIR_PASSES_3D = (0, 4, 12)
PARETO_3D_FRAMES = {False: 90, True: 20}


def _run_pareto_3d(device: str, quick: bool) -> list[dict]:
    rows = []
    frames = PARETO_3D_FRAMES[quick]
    for name, overrides in SCENES_3D.items():
        grid = [{**g, "air_passes": p} for g in _grid(SOLVERS_3D, SUBSTEPS_3D, ITERATIONS_3D) for p in AIR_PASSES_3D]
        log(f"pareto_3d: {name} {overrides}, {frames} frames, {len(grid)} settings, reference {REFERENCE} on {REFERENCE_DEVICE}")
        rows += accuracy_rows(name, grid, frames, device, scene_overrides=overrides)
    return rows


def _pareto_3d_settings(quick: bool) -> dict:
    return {
        "scenes": SCENES_3D, "frames": PARETO_3D_FRAMES[quick], "reference": REFERENCE, "reference_device": REFERENCE_DEVICE,
        "solvers": [{"solver": s, "relaxation": w} for s, w in SOLVERS_3D], "substeps": list(SUBSTEPS_3D),
        "iterations": list(ITERATIONS_3D), "air_passes": list(AIR_PASSES_3D),
        "robust": "no inverted tet, no intersecting triangle pair (exact check) and no vertex out of layer order in any frame",
    }


def _run_pareto(device: str, quick: bool) -> list[dict]:
    rows = []
    frames = PARETO_FRAMES[quick]
    for name in SCENES_2D:
        log(f"pareto: {name}, {frames} frames, reference {REFERENCE} on {REFERENCE_DEVICE}")
        rows += accuracy_rows(name, _grid(), frames, device)
    return rows


def _pareto_settings(quick: bool) -> dict:
    return {
        "scenes": list(SCENES_2D),
        "frames": PARETO_FRAMES[quick],
        "reference": REFERENCE,
        "reference_device": REFERENCE_DEVICE,
        "solvers": [{"solver": s, "relaxation": w} for s, w in SOLVERS],
        "substeps": list(SUBSTEPS),
        "iterations": list(ITERATIONS),
        "scene_parameters": "each scene's defaults (airmesh scenes NAME) apart from solver, relaxation, substeps, iterations",
        "timing": "mean Simulation.step_frame time of frames 2..N (solve, remesh, device metrics; not the host error checks)",
    }


def _plot_pareto(rows: list[dict], out_dir: str, name: str = "pareto") -> list[str]:
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    paths = []
    for key, flag, label in (("trajectory_error", "front_trajectory", "trajectory error"), ("constraint_error", "front_constraint", "constraint error")):
        fig, axes = plt.subplots(1, len(scenes), figsize=(4.2 * len(scenes), 3.8), squeeze=False)
        for ax, scene in zip(axes[0], scenes):
            sr = [r for r in rows if r["scene"] == scene and not r["reference"] and r[key] is not None]
            for solver, w in SOLVERS:
                pts = [r for r in sr if r["solver"] == solver and r["relaxation"] == w]
                if pts:
                    ax.scatter([r["ms_per_frame"] for r in pts], [max(r[key], 1e-9) for r in pts], s=14, label=f"{solver}" + (f" w={w:g}" if solver == "jacobi" else ""))
            bad = [r for r in sr if not r["robust"]]
            if bad:
                ax.scatter([r["ms_per_frame"] for r in bad], [max(r[key], 1e-9) for r in bad], marker="x", c="k", s=30, label="not robust")
            front = sorted((r for r in sr if r[flag]), key=lambda r: r["ms_per_frame"])
            ax.plot([r["ms_per_frame"] for r in front], [max(r[key], 1e-9) for r in front], "k-", lw=1, label="front")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())  # log minor labels overlap on a narrow axis
            ax.set_title(scene)
            ax.set_xlabel("ms per frame")
            ax.set_ylabel(label)
        axes[0][0].legend(fontsize=7)
        paths.append(save_figure(fig, f"{out_dir}/{name}_{key}.png"))
    return paths


SUITES = {
    "tiny": Suite(
        "tiny", "three settings of a 3-body pile for 4 frames against a serial 8x8 reference (seconds; the tests use it)",
        _run_tiny, ACCURACY_COLUMNS, _tiny_settings, None, lambda rows, out: _plot_pareto(rows, out, "tiny"),
    ),
    "pareto": Suite(
        "pareto", "each 2D scene, solver x substeps x iterations: ms per frame against trajectory and constraint error",
        _run_pareto, ACCURACY_COLUMNS, _pareto_settings, suggest_defaults, _plot_pareto,
    ),
    "pareto_3d": Suite(
        "pareto_3d", "each 3D scene (small), solver x substeps x iterations x air passes: ms per frame against error",
        _run_pareto_3d, ACCURACY_COLUMNS_3D, _pareto_3d_settings, suggest_defaults,
        lambda rows, out_dir: _plot_pareto(rows, out_dir, "pareto_3d"),
    ),
}
