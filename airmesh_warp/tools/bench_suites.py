"""The benchmark suites of ``airmesh bench``: speed against error, cost against size, launch overhead.

- ``tiny``: a few settings of a small pile for a few frames (seconds on the CPU; the tests run it).
- ``pareto``: for each 2D scene, every solver x substeps x iterations of a grid: ms per frame against
  trajectory and constraint error (docs/ERROR.md), with the Pareto front marked.
- ``scaling``: ms per substep against the number of air triangles (a grid of small bodies in a big
  container), cost per element and achieved bytes per second against the device's memory bandwidth.
- ``launch_overhead``: the share of a frame that is launching kernels: graph against no graph.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
import warp as wp

from .bench import Suite
from ..builder import SceneBuilder
from ..error_metrics import RunRecord, compare, measure_run
from ..params import Param
from ..scene import SceneDef
from ..simulation import Simulation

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


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _scene(name: str) -> SceneDef:
    from ..scenes import BUILTIN

    return BUILTIN[name]


# -- speed against error --------------------------------------------------------------------------


def _recorded(scene: SceneDef, overrides: dict, frames: int, device: str) -> tuple[RunRecord, Simulation]:
    sim = Simulation(scene, scene.resolve(overrides), device=device)
    return measure_run(sim, frames), sim


def accuracy_rows(
    scene_name: str, settings: list[dict], frames: int, device: str, reference: dict = REFERENCE, scene_overrides: dict | None = None
) -> list[dict]:
    """One row per setting (solver, relaxation, substeps, iterations) of ``scene_name``: its ms per frame on
    ``device`` and its errors against the reference run, plus a row for the reference itself."""
    scene = _scene(scene_name)
    base = dict(scene_overrides or {})
    ref, ref_sim = _recorded(scene, {**base, **reference}, frames, REFERENCE_DEVICE)
    if ref.status != "ok":
        raise RuntimeError(f"the reference run of {scene_name} went non-finite")
    rows = [_row(scene_name, {**reference, "relaxation": 1.0}, frames, ref, {"trajectory_error": 0.0, "final_error": 0.0}, REFERENCE_DEVICE, True, ref_sim)]
    for s in settings:
        rec, sim = _recorded(scene, {**base, **s}, frames, device)
        row = _row(scene_name, s, frames, rec, compare(rec, ref), device, False, sim)
        rows.append(row)
        _log(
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
        _log(f"pareto_3d: {name} {overrides}, {frames} frames, {len(grid)} settings, reference {REFERENCE} on {REFERENCE_DEVICE}")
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
        _log(f"pareto: {name}, {frames} frames, reference {REFERENCE} on {REFERENCE_DEVICE}")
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
        fig.tight_layout()
        path = f"{out_dir}/{name}_{key}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# -- cost against size ----------------------------------------------------------------------------

GRID_PARAMS = (
    Param("bodies", 100, "", "number of bodies", low=1, high=10_000_000),
    Param("size", 0.1, "m", "typical body size", low=1e-4),
    Param("blob_fraction", 0.75, "", "fraction of the bodies that are soft blobs", low=0.0, high=1.0),
    Param("blob_segments", 24, "", "ring particles of a blob", low=3, high=64),
    Param("seed", 3, "", "random seed", low=0),
)


class _ManyBodiesBuilder(SceneBuilder):
    """SceneBuilder whose duplicate-name check is a set look-up: the base class compares each new name with
    every earlier one, which is quadratic and takes minutes at 10^5 bodies."""

    def __init__(self, name: str):
        super().__init__(name)
        self._names: set[str] = set()

    def _check_name(self, name: str) -> None:
        if name in self._names:
            super()._check_name(name)  # raises the base class's error
        self._names.add(name)


def build_body_grid(p) -> SceneBuilder:
    """Many small boxes and blobs on a square grid in one big container: the air mesh grows with the bodies."""
    b = _ManyBodiesBuilder("bench_grid_2d")
    rng = np.random.default_rng(p["seed"])
    n, s = p["bodies"], p["size"]
    cols = max(1, math.ceil(math.sqrt(n)))
    rows = math.ceil(n / cols)
    cell = 1.6 * s
    blobs = rng.random(n) < p["blob_fraction"]
    scales = rng.uniform(0.6, 1.0, n)
    angles = rng.uniform(0.0, np.pi, n)
    for k in range(n):
        r, c = divmod(k, cols)
        center = ((c + 0.5) * cell + 0.5 * s, (r + 0.5) * cell + 0.5 * s)
        if blobs[k]:
            b.add_blob(f"blob_{k}", center, 0.5 * s * scales[k], segments=p["blob_segments"], density=100.0, compliance=1e-4)
        else:
            b.add_box(f"box_{k}", center, (s * scales[k], 0.8 * s * scales[k]), angle=angles[k], density=100.0)
    b.set_container(0.0, 0.0, cols * cell + s, rows * cell + s, spacing=0.8 * s)
    return b


BODY_GRID = SceneDef(
    name="bench_grid_2d", dimension=2, summary="a square grid of small boxes and blobs in one container (benchmarks)",
    params=GRID_PARAMS, build=build_body_grid, solver_defaults={"damping": 1.0, "remesh_interval": 0, "quality_floor": 0.0, "check_intersections": False},
)

# Air triangles to aim at; the grid of bodies gets about this many (the table gives the exact count).
SCALING_TARGETS = {"cpu": (1_000, 10_000, 100_000), "cpu_quick": (1_000, 10_000), "cuda": (1_000, 10_000, 100_000, 1_000_000), "cuda_quick": (1_000, 10_000, 100_000)}
# serial is the reference the GPU solvers are measured against (issue #5: gs and jacobi on CUDA >= 100x it)
SCALING_SOLVERS = {"cpu": ("gs", "serial"), "cuda": ("gs", "jacobi")}
# 3D: sheets of layers_drop_3d at about 10k, 100k and 1M air tets (layers, resolution), falling apart (no contact yet)
SHEETS_3D = "layers_drop_3d"
SHEET_GRIDS = {10_000: (4, 22), 100_000: (10, 42), 1_000_000: (25, 83)}  # 6 (resolution-1)^2 layers tets
SCALING_TARGETS_3D = {"cpu": (10_000, 100_000, 1_000_000), "cpu_quick": (10_000,), "cuda": (10_000, 100_000, 1_000_000),
                      "cuda_quick": (10_000, 100_000)}
AIR_TRIANGLES_PER_BODY = 21.5  # measured on the grid above (3/4 blobs of 24 segments): 22.5 at 100 bodies, 21.1 at 4000

# Bytes each projection reads and writes (float32 = int32 = 4 B, vec3 = 12 B), counting an element's own data
# and every particle it touches once per projection, i.e. as if no cache shared particles between elements:
AIR_BYTES = 4 + 12 + 4 + 3 * 4 + 3 * 12  # order id, triangle, c_min, 3 inverse masses, 3 positions read
AIR_TET_BYTES = 4 + 16 + 4 + 4 * 4 + 4 * 12  # the same for an air tetrahedron
# (an air triangle writes only while violated, which few are: the writes are not counted)
DISTANCE_BYTES = 4 + 8 + 4 + 4 + 2 * 4 + 2 * 4 + 2 * 12 * 2  # order, pair, rest, compliance, masses, lambda r+w, 2 positions r+w
AREA_BYTES = 4 + 12 + 4 + 4 + 3 * 4 + 2 * 4 + 3 * 12 * 2  # order, triangle, rest, compliance, masses, lambda r+w, 3 positions r+w
PARTICLE_BYTES = (4 + 12 * 5) + (12 * 3)  # predict (mass, x r+w, v r+w, x_prev w) + update velocities (x, x_prev, v w)

# Nominal peak memory bandwidth [B/s] by GPU name.
NOMINAL_BANDWIDTH = (("H200", 4.8e12), ("H100 PCIe", 2.0e12), ("H100", 3.35e12), ("A100", 2.0e12))


def projections_per_substep(model, iterations: int, air_passes: int) -> int:
    """Constraint projections of one substep: every constraint once per iteration, air once more per pass."""
    d = model.distances.count if model.distances is not None else 0
    a = model.areas.count if model.areas is not None else 0
    return iterations * (d + a + model.air.count) + air_passes * model.air.count


def bytes_per_substep(model, iterations: int, air_passes: int) -> int:
    """Bytes moved in one gs substep by the count above."""
    d = model.distances.count if model.distances is not None else 0
    a = model.areas.count if model.areas is not None else 0
    t = model.air.count
    air = AIR_TET_BYTES if model.dimension == 3 else AIR_BYTES
    return iterations * (d * DISTANCE_BYTES + a * AREA_BYTES + t * air) + air_passes * t * air + model.num_particles * PARTICLE_BYTES


def copy_bandwidth(device: str, megabytes: int = 256) -> float:
    """Measured copy bandwidth [B/s] (bytes read + written): numpy on the CPU, wp.copy on a GPU."""
    dev = wp.get_device(device)
    n = megabytes * (1 << 20) // 4
    best = float("inf")
    if dev.is_cuda:
        src = wp.zeros(n, dtype=wp.float32, device=dev)
        dst = wp.empty(n, dtype=wp.float32, device=dev)
        wp.copy(dst, src)
        wp.synchronize_device(dev)
        for _ in range(10):
            t0 = time.perf_counter()
            wp.copy(dst, src)
            wp.synchronize_device(dev)
            best = min(best, time.perf_counter() - t0)
    else:
        src = np.ones(n, dtype=np.float32)
        dst = np.empty_like(src)
        np.copyto(dst, src)
        for _ in range(5):
            t0 = time.perf_counter()
            np.copyto(dst, src)
            best = min(best, time.perf_counter() - t0)
    return 2.0 * n * 4 / best


def nominal_bandwidth(device: str) -> float | None:
    dev = wp.get_device(device)
    if not dev.is_cuda:
        return None
    for key, bw in NOMINAL_BANDWIDTH:
        if key in dev.name:
            return bw
    return None


def time_substeps(sim: Simulation, substeps: int, use_graph: bool, min_seconds: float = 0.5) -> tuple[float, int]:
    """Mean wall time [ms] of one substep, the solver stepping whole frames of ``substeps`` substeps
    (graph captured on the first call when ``use_graph``); returns it and the number of frames timed."""
    solver, dev = sim.solver, sim.device
    solver.settings.use_graph = use_graph
    solver.capture_after = 1
    solver.invalidate_graphs()

    def frame():
        solver.set_kinematics(sim.state.time, sim.dt, substeps)
        solver.advance(sim.state, sim.dt, substeps)

    frame()  # warm-up (and graph capture)
    wp.synchronize_device(dev)
    t0 = time.perf_counter()
    frame()
    wp.synchronize_device(dev)
    once = time.perf_counter() - t0
    reps = max(3, min(200, math.ceil(min_seconds / max(once, 1e-6))))
    t0 = time.perf_counter()
    for _ in range(reps):
        frame()
    wp.synchronize_device(dev)
    return (time.perf_counter() - t0) * 1e3 / (reps * substeps), reps


def _device_kind(device: str) -> str:
    return "cuda" if wp.get_device(device).is_cuda else "cpu"


def _run_scaling(device: str, quick: bool) -> list[dict]:
    targets = SCALING_TARGETS[_device_kind(device) + ("_quick" if quick else "")]
    return _scaling_rows(device, [(BODY_GRID, {"bodies": max(1, round(t / AIR_TRIANGLES_PER_BODY))}) for t in targets])


def _run_scaling_3d(device: str, quick: bool) -> list[dict]:
    targets = SCALING_TARGETS_3D[_device_kind(device) + ("_quick" if quick else "")]
    grids = [{"layers": SHEET_GRIDS[t][0], "resolution": SHEET_GRIDS[t][1], "check_intersections": False} for t in targets]
    return _scaling_rows(device, [(_scene(SHEETS_3D), g) for g in grids])


def _scaling_rows(device: str, scenes: list) -> list[dict]:
    """One row per (scene, overrides) and solver of SCALING_SOLVERS, each scene built once."""
    kind = _device_kind(device)
    measured_bw = copy_bandwidth(device)
    nominal = nominal_bandwidth(device)
    _log(f"scaling: copy bandwidth {measured_bw / 1e9:.1f} GB/s" + (f", nominal {nominal / 1e12:.2f} TB/s" if nominal else ""))
    rows = []
    for scene, overrides in scenes:
        t0 = time.perf_counter()
        sim = Simulation(scene, scene.resolve(overrides), device=device)
        build_s = time.perf_counter() - t0
        for solver in SCALING_SOLVERS[kind]:
            sim.solver.settings.solver = solver
            rows.append(_scaling_row(sim, build_s, measured_bw, nominal))
        del sim
    return rows


def _scaling_row(sim: Simulation, build_s: float, measured_bw: float, nominal: float | None) -> dict[str, Any]:
    v, m, solver = sim.values, sim.model, sim.solver.settings.mode
    ms, reps = time_substeps(sim, v["substeps"], use_graph=True)
    projections = projections_per_substep(m, v["iterations"], v["air_passes"])
    nbytes = bytes_per_substep(m, v["iterations"], v["air_passes"])
    achieved = nbytes / (ms * 1e-3)
    row = {
        "scene": sim.scene.name,
        "bodies": v.get("bodies"),
        "layers": v.get("layers"),
        "resolution": v.get("resolution"),
        "air_elements": m.air.count,
        "particles": m.num_particles,
        "distances": m.distances.count if m.distances is not None else 0,
        "areas": m.areas.count if m.areas is not None else 0,
        "air_colors": m.air.num_colors,
        "solver": solver,
        "substeps": v["substeps"],
        "iterations": v["iterations"],
        "air_passes": v["air_passes"],
        "build_s": build_s,
        "frames_timed": reps,
        "ms_per_substep": ms,
        "ns_per_air_element": ms * 1e6 / m.air.count,
        "projections_per_substep": projections,
        "ns_per_projection": ms * 1e6 / projections,
        "bytes_per_substep": nbytes,
        "achieved_GBps": achieved / 1e9,
        "copy_GBps": measured_bw / 1e9,
        "share_of_copy": achieved / measured_bw,
        "nominal_GBps": nominal / 1e9 if nominal else None,
        "share_of_nominal": achieved / nominal if nominal else None,
    }
    _log(f"  {m.air.count} air {'tets' if m.dimension == 3 else 'triangles'}, {solver}: {ms:.3f} ms/substep, {row['ns_per_air_element']:.1f} ns per air element, "
         f"{row['achieved_GBps']:.2f} GB/s (build {build_s:.1f} s)")
    return row


def _scaling_settings(quick: bool, dimension: int = 2) -> dict:
    if dimension == 3:
        scene, targets = _scene(SHEETS_3D), SCALING_TARGETS_3D
    else:
        scene, targets = BODY_GRID, SCALING_TARGETS
    return {
        "scene": scene.name,
        "scene_parameters": {k: p.default for k, p in scene.parameters().items() if k not in ("frames",)},
        "sheet_grids": {str(k): list(v) for k, v in SHEET_GRIDS.items()} if dimension == 3 else None,
        "targets": {k: list(v) for k, v in targets.items()},
        "solvers": {k: list(v) for k, v in SCALING_SOLVERS.items()},
        "timing": "mean wall time of whole frames of `substeps` substeps stepped by Solver.advance (graph captured), "
        "divided by substeps; remeshing and metrics off",
        "bytes_model": {
            "air_projection": AIR_TET_BYTES if dimension == 3 else AIR_BYTES, "distance_projection": DISTANCE_BYTES, "area_projection": AREA_BYTES,
            "per_particle": PARTICLE_BYTES,
            "formula": "iterations*(D*distance + A*area + T*air) + air_passes*T*air + N*per_particle",
            "note": "each element's data and every particle it touches counted once per projection (no cache reuse)",
        },
        "bandwidth": "copy: bytes read + written by the best of several copies of a 256 MiB float32 array "
        "(numpy on the CPU, one thread like Warp's CPU kernels; wp.copy on a GPU); nominal: the GPU's datasheet peak",
    }


def _plot_scaling(rows: list[dict], out_dir: str, name: str = "scaling", elements: str = "air triangles") -> list[str]:
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.8))
    for solver in dict.fromkeys(r["solver"] for r in rows):
        mine = [r for r in rows if r["solver"] == solver]
        n = [r["air_elements"] for r in mine]
        a.loglog(n, [r["ms_per_substep"] for r in mine], "o-", label=solver)
        b.semilogx(n, [r["achieved_GBps"] for r in mine], "o-", label=f"{solver} achieved")
    a.set_xlabel(elements)
    a.set_ylabel("ms per substep")
    a.legend()
    b.axhline(rows[0]["copy_GBps"], ls="--", c="k", label="copy")
    if rows[0].get("nominal_GBps"):
        b.axhline(rows[0]["nominal_GBps"], ls=":", c="r", label="nominal")
    b.set_xlabel(elements)
    b.set_ylabel("GB/s")
    b.legend()
    fig.tight_layout()
    path = f"{out_dir}/{name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


# -- launch overhead ------------------------------------------------------------------------------


class count_launches:
    """Counts wp.launch calls made inside the ``with`` block (the solver launches through ``wp.launch``)."""

    def __enter__(self):
        self.count = 0
        self._launch = wp.launch

        def counting(*args, **kwargs):
            self.count += 1
            return self._launch(*args, **kwargs)

        wp.launch = counting
        return self

    def __exit__(self, *exc):
        wp.launch = self._launch
        return False


def launch_cost_us(device: str, n: int = 2000) -> float:
    """Wall time [us] of one launch of a one-thread kernel (metrics reset), launches queued back to back."""
    from ..kernels import metrics as mk

    fm = wp.zeros(3, dtype=wp.float32, device=device)
    im = wp.zeros(3, dtype=wp.int32, device=device)
    wp.launch(mk.reset_metrics, dim=1, inputs=[], outputs=[fm, im], device=device)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(n):
        wp.launch(mk.reset_metrics, dim=1, inputs=[], outputs=[fm, im], device=device)
    wp.synchronize_device(device)
    return (time.perf_counter() - t0) * 1e6 / n


def _run_launch_overhead(device: str, quick: bool) -> list[dict]:
    per_launch = launch_cost_us(device)
    _log(f"launch_overhead: one empty launch {per_launch:.2f} us")
    rows = []
    for name in SCENES_2D:
        scene = _scene(name)
        for solver in ("gs", "jacobi"):
            values = scene.resolve({"solver": solver, "remesh_interval": 0, "quality_floor": 0.0, "check_intersections": False})
            sim = Simulation(scene, values, device=device)
            s = values["substeps"]
            sim.solver.settings.use_graph = False
            sim.solver.set_kinematics(sim.state.time, sim.dt, s)
            with count_launches() as counter:
                sim.solver.advance(sim.state, sim.dt, s)
            ms_plain, _ = time_substeps(sim, s, use_graph=False, min_seconds=0.2 if quick else 0.5)
            ms_graph, _ = time_substeps(sim, s, use_graph=True, min_seconds=0.2 if quick else 0.5)
            m = sim.model
            row = {
                "scene": name,
                "solver": solver,
                "substeps": s,
                "iterations": values["iterations"],
                "air_passes": values["air_passes"],
                "air_colors": m.air.num_colors,
                "distance_colors": m.distances.num_colors if m.distances is not None else 0,
                "area_colors": m.areas.num_colors if m.areas is not None else 0,
                "air_elements": m.air.count,
                "launches_per_frame": counter.count,
                "ms_per_frame_no_graph": ms_plain * s,
                "ms_per_frame_graph": ms_graph * s,
                "overhead_share": max(0.0, (ms_plain - ms_graph) / ms_plain),
                "us_saved_per_launch": (ms_plain - ms_graph) * s * 1e3 / counter.count,
                "empty_launch_us": per_launch,
                "launch_share_estimate": min(1.0, counter.count * per_launch * 1e-3 / (ms_plain * s)),
            }
            rows.append(row)
            _log(f"  {name} {solver}: {counter.count} launches/frame, {row['ms_per_frame_no_graph']:.3f} ms without graph, {row['ms_per_frame_graph']:.3f} ms with")
    return rows


def _launch_settings(quick: bool) -> dict:
    return {
        "scenes": list(SCENES_2D),
        "solvers": ["gs", "jacobi"],
        "scene_parameters": "each scene's defaults, remeshing off (it would invalidate the graphs)",
        "timing": "whole frames stepped by Solver.advance, graph off then on (captured once, replayed)",
        "launches": "wp.launch calls of one frame, counted (lambda resets are memsets, not counted)",
        "overhead_share": "(no graph - graph) / no graph",
        "launch_share_estimate": "launches x one empty launch's time / frame time without graph",
    }


def _plot_launch(rows: list[dict], out_dir: str) -> list[str]:
    import matplotlib.pyplot as plt

    labels = [f"{r['scene']}\n{r['solver']}" for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(rows)), 3.8))
    ax.bar(x - 0.2, [r["ms_per_frame_no_graph"] for r in rows], 0.4, label="no graph")
    ax.bar(x + 0.2, [r["ms_per_frame_graph"] for r in rows], 0.4, label="graph")
    ax.set_xticks(x)
    ax.set_xticklabels(labels, fontsize=7)
    ax.set_ylabel("ms per frame")
    ax.legend()
    fig.tight_layout()
    path = f"{out_dir}/launch_overhead.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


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
    "scaling": Suite(
        "scaling", "ms per substep against air triangles (1k to 1M on CUDA), cost per element, bytes per second",
        _run_scaling,
        ("air_elements", "particles", "distances", "areas", "air_colors", "solver", "build_s", "ms_per_substep", "ns_per_air_element", "ns_per_projection", "achieved_GBps", "copy_GBps", "share_of_copy", "nominal_GBps", "share_of_nominal"),
        _scaling_settings, None, _plot_scaling,
    ),
    "scaling_3d": Suite(
        "scaling_3d", "ms per substep against air tetrahedra (10k to 1M): falling sheets, cost per element, bytes per second",
        _run_scaling_3d,
        ("air_elements", "layers", "resolution", "particles", "distances", "air_colors", "solver", "build_s", "ms_per_substep", "ns_per_air_element", "ns_per_projection", "achieved_GBps", "copy_GBps", "share_of_copy", "nominal_GBps", "share_of_nominal"),
        lambda quick: _scaling_settings(quick, dimension=3), None,
        lambda rows, out_dir: _plot_scaling(rows, out_dir, "scaling_3d", "air tetrahedra"),
    ),
    "launch_overhead": Suite(
        "launch_overhead", "share of a frame spent launching kernels: captured graph against plain launches",
        _run_launch_overhead,
        ("scene", "solver", "air_colors", "distance_colors", "launches_per_frame", "ms_per_frame_no_graph", "ms_per_frame_graph", "overhead_share", "us_saved_per_launch", "empty_launch_us", "launch_share_estimate"),
        _launch_settings, None, _plot_launch,
    ),
}
