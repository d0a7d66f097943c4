"""``airmesh sweep``: run a scene over a grid (or a zip) of parameter values and tabulate the results.

    airmesh sweep SPEC --out DIR [--device D] [--batch N] [--jobs N] [--executor dask --scheduler ADDR]
                                 [--usd] [--plot METRIC:AXIS] [--restart] [--retry-failed] [--quiet]

``SPEC`` is a sweep file (TOML) or the name of a built-in one (``scenes/sweep_<name>.toml``)::

    scene = "stack_compress_2d"        # a built-in scene or a scene file (relative to this file)
    combine = "grid"                   # "grid": every combination of the axes; "zip": the i-th of each
    frames = 60                        # optional: the same as set.frames
    repeats = 1                        # each point this many times (timing statistics)
    metrics = ["max_inverted", "min_quality"]   # optional: default all of METRICS
    [set]                              # fixed overrides of scene or solver parameters
    layers = 3
    [axes]                             # a list, or a range: {start, stop, num [, log]} or {start, stop, step}
    min_area_fraction = [1e-4, 1e-3, 1e-2]
    substeps = { start = 4, stop = 12, step = 4 }
    [reference]                        # optional: overrides of each point's reference run (trajectory_error)
    solver = "serial"

Everything is checked before anything runs. Results go to ``DIR/results.jsonl`` and ``DIR/results.csv``,
one row per point, each row appended and synced whole; a re-run of the same command skips the points
already there (a kill at any moment loses at most the points in flight). Points that agree on the
solver's scalars run as replicas of one batched model (``airmesh_warp.replicas``); the rest run one after
another, in ``--jobs`` worker processes, or on a Dask cluster.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from ..errors import InputError, SimulationError

# Metrics every run gives (from the per-frame FrameMetrics, as RunSummary reduces them).
METRICS = ("max_inverted", "intersections", "flips", "min_quality", "max_air_violation", "max_distance_error")
TRAJECTORY_METRIC = "trajectory_error"  # needs airmesh_warp.error_metrics and a [reference] table
TIMING_COLUMNS = ("ms_per_frame", "wall_s")
_TOP_KEYS = {"scene", "description", "combine", "frames", "repeats", "metrics", "set", "axes", "reference"}
_RANGE_KEYS = {"start", "stop", "num", "step", "log"}
MAX_POINTS = 100_000
DEFAULT_BATCH = 16


# -- the sweep file ---------------------------------------------------------------------------------


@dataclass
class Point:
    """One run of the sweep: ``overrides`` (set + axes) resolved into ``values``; ``id`` names it in the
    results (a hash of the scene, every resolved value and the repeat), so that a re-run can skip it."""

    index: int
    repeat: int
    axes: dict[str, Any]
    overrides: dict[str, Any]
    values: dict[str, Any]
    id: str


@dataclass
class SweepSpec:
    path: str
    name: str
    scene_ref: str  # what load_scene takes, absolute for a scene file (workers load it again)
    scene: Any  # SceneDef
    fixed: dict[str, Any]
    axes: dict[str, list]
    combine: str
    repeats: int
    metrics: list[str]
    reference: dict[str, Any] | None
    points: list[Point] = field(default_factory=list)
    description: str = ""

    @property
    def columns(self) -> list[str]:
        return ["point", "repeat", *self.axes, "status", "ms_per_frame", "frames", *self.metrics, "batch", "wall_s", "device", "error", "id"]


def builtin_sweeps() -> dict[str, str]:
    """Built-in sweep files by name: ``scenes/sweep_<name>.toml`` answers to ``<name>`` and ``sweep_<name>``."""
    from .. import scenes

    folder = os.path.dirname(scenes.__file__)
    out = {}
    for f in sorted(os.listdir(folder)):
        if f.startswith("sweep_") and f.endswith(".toml"):
            stem = f[: -len(".toml")]
            out[stem[len("sweep_") :]] = out[stem] = os.path.join(folder, f)
    return out


def find_sweep_file(ref: str) -> str:
    if os.path.isfile(ref):
        return ref
    found = builtin_sweeps().get(ref)
    if found is None:
        names = sorted(k for k in builtin_sweeps() if not k.startswith("sweep_"))
        raise InputError(f"sweep '{ref}' is neither a file nor a built-in sweep (built-in: {', '.join(names) or 'none'})")
    return found


def _read_toml(path: str) -> dict:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"sweep file '{path}' cannot be parsed: {exc}") from None


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _tidy(v: float):
    """Range values rounded to 12 significant digits: 0.1 + 2 * 0.1 is 0.3, here and in the point ids."""
    return float(f"{v:.12g}")


def axis_values(where: str, spec) -> list:
    """The values of one axis: a non-empty list of scalars, or a range table (see the module docstring)."""
    if isinstance(spec, list):
        if not spec:
            raise InputError(f"{where}: the list is empty")
        for k, v in enumerate(spec):
            if not isinstance(v, (bool, int, float, str)):
                raise InputError(f"{where}[{k}]: {v!r} is not a number, string or boolean")
        return list(spec)
    if not isinstance(spec, dict):
        raise InputError(f"{where}: expected a list of values or a range {{start, stop, num}} / {{start, stop, step}}, got {spec!r}")
    unknown = sorted(set(spec) - _RANGE_KEYS)
    if unknown:
        raise InputError(f"{where}.{unknown[0]}: unknown range key (known: {', '.join(sorted(_RANGE_KEYS))})")
    for key in ("start", "stop"):
        if key not in spec:
            raise InputError(f"{where}: a range needs '{key}'")
        if not _is_number(spec[key]):
            raise InputError(f"{where}.{key}: {spec[key]!r} is not a number")
    if ("num" in spec) == ("step" in spec):
        raise InputError(f"{where}: a range needs exactly one of 'num' and 'step'")
    start, stop = spec["start"], spec["stop"]
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise InputError(f"{where}.log: {log!r} is not true or false")
    if "num" in spec:
        num = spec["num"]
        if not isinstance(num, int) or isinstance(num, bool) or num < 1:
            raise InputError(f"{where}.num: {num!r} is not a positive integer")
        if num > MAX_POINTS:
            raise InputError(f"{where}.num: {num} values are more than the {MAX_POINTS} a sweep may have")
        if log:
            if start <= 0 or stop <= 0:
                raise InputError(f"{where}: a log range needs start > 0 and stop > 0")
            values = [start * (stop / start) ** (k / (num - 1)) if num > 1 else start for k in range(num)]
        else:
            values = [start + (stop - start) * k / (num - 1) if num > 1 else start for k in range(num)]
        values = [_tidy(v) for v in values]
        if isinstance(start, int) and isinstance(stop, int) and all(v.is_integer() for v in values):
            values = [int(v) for v in values]
        return values
    if log:
        raise InputError(f"{where}.log: only a range with 'num' can be logarithmic")
    step = spec["step"]
    if not _is_number(step) or step == 0:
        raise InputError(f"{where}.step: {step!r} is not a non-zero number")
    span = (stop - start) / step
    if span < 0:
        raise InputError(f"{where}: step {step} does not lead from {start} to {stop}")
    count = int(math.floor(span + 1e-9)) + 1
    if count > MAX_POINTS:
        raise InputError(f"{where}: {count} values are more than the {MAX_POINTS} a sweep may have")
    if all(isinstance(v, int) for v in (start, stop, step)):
        return [start + k * step for k in range(count)]
    return [_tidy(start + k * step) for k in range(count)]


def _point_id(scene_name: str, values: dict, repeat: int) -> str:
    text = json.dumps({"scene": scene_name, "values": values, "repeat": repeat}, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def trajectory_available() -> bool:
    try:
        from .. import error_metrics  # noqa: F401  (written by another part of the project; optional)
    except ImportError:
        return False
    return True


def load_sweep(ref: str) -> SweepSpec:
    """Reads and checks a sweep file (path or built-in name) and expands its points; InputError names
    the key at fault. Nothing runs."""
    from ..scenes_api import load_scene

    path = find_sweep_file(ref)
    data = _read_toml(path)
    where = os.path.basename(path)
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise InputError(f"{where}: unknown key '{unknown[0]}' (known: {', '.join(sorted(_TOP_KEYS))})")
    if "scene" not in data or not isinstance(data["scene"], str):
        raise InputError(f"{where}: 'scene' (a built-in scene name or a scene file) is required")
    scene_ref = data["scene"]
    if os.path.splitext(scene_ref)[1].lower() in (".toml", ".json"):
        scene_ref = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(path)), scene_ref))
    try:
        scene = load_scene(scene_ref)
    except InputError as exc:
        raise InputError(f"{where}: scene: {exc}") from None
    params = scene.parameters()

    def table(key) -> dict:
        t = data.get(key, {})
        if not isinstance(t, dict):
            raise InputError(f"{where}: '{key}' must be a table ([{key}])")
        return t

    def check_param(loc: str, name: str, value):
        if name not in params:
            raise InputError(f"{where}: {loc}: scene '{scene.name}' has no parameter '{name}' (see 'airmesh scenes {scene.name}')")
        try:
            return params[name].parse(value)
        except InputError as exc:
            raise InputError(f"{where}: {loc}: {exc}") from None

    fixed = {k: check_param(f"set.{k}", k, v) for k, v in table("set").items()}
    if "frames" in data:
        if "frames" in fixed:
            raise InputError(f"{where}: frames: given both at the top and in [set]")
        fixed["frames"] = check_param("frames", "frames", data["frames"])
    axes = {}
    for k, spec in table("axes").items():
        if k in fixed:
            raise InputError(f"{where}: axes.{k}: also fixed in [set] (or by 'frames')")
        raw = axis_values(f"axes.{k}", spec)
        if k not in params:
            check_param(f"axes.{k}", k, None)
        axes[k] = [check_param(f"axes.{k}[{i}]", k, v) for i, v in enumerate(raw)]
    reference = None
    if "reference" in data:
        reference = {k: check_param(f"reference.{k}", k, v) for k, v in table("reference").items()}
        if not trajectory_available():
            raise InputError(f"{where}: reference: the trajectory error needs airmesh_warp.error_metrics, which is not installed")

    combine = data.get("combine", "grid")
    if combine not in ("grid", "zip"):
        raise InputError(f"{where}: combine: '{combine}' is not 'grid' or 'zip'")
    if combine == "zip" and axes:
        lengths = {k: len(v) for k, v in axes.items()}
        first = next(iter(lengths))
        for k, n in lengths.items():
            if n != lengths[first]:
                raise InputError(f"{where}: axes.{k}: {n} values, but axes.{first} has {lengths[first]} (combine = 'zip' needs equal lengths)")
    repeats = data.get("repeats", 1)
    if not isinstance(repeats, int) or isinstance(repeats, bool) or repeats < 1:
        raise InputError(f"{where}: repeats: {repeats!r} is not a positive integer")

    default_metrics = list(METRICS) + ([TRAJECTORY_METRIC] if reference is not None else [])
    metrics = data.get("metrics", default_metrics)
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        raise InputError(f"{where}: metrics: expected a list of metric names")
    for k, m in enumerate(metrics):
        if m == TRAJECTORY_METRIC and reference is None:
            raise InputError(f"{where}: metrics[{k}]: '{m}' needs a [reference] table (the overrides of the reference run, e.g. solver = \"serial\")")
        if m not in METRICS and m != TRAJECTORY_METRIC:
            raise InputError(f"{where}: metrics[{k}]: unknown metric '{m}' (known: {', '.join(METRICS + (TRAJECTORY_METRIC,))})")
    if len(set(metrics)) != len(metrics):
        raise InputError(f"{where}: metrics: a metric is named twice")

    if combine == "grid":
        count = math.prod(len(v) for v in axes.values()) * repeats
        combos = itertools.product(*axes.values())
    else:
        count = (len(next(iter(axes.values()))) if axes else 1) * repeats
        combos = zip(*axes.values()) if axes else iter([()])
    if count > MAX_POINTS:
        raise InputError(f"{where}: axes: {count} points are more than the {MAX_POINTS} a sweep may have")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise InputError(f"{where}: description: expected a string")
    spec = SweepSpec(
        path=os.path.abspath(path), name=os.path.splitext(os.path.basename(path))[0], scene_ref=scene_ref, scene=scene,
        fixed=fixed, axes=axes, combine=combine, repeats=repeats, metrics=list(metrics), reference=reference, description=description,
    )
    for combo in combos:
        point_axes = dict(zip(axes, combo))
        overrides = {**fixed, **point_axes}
        try:
            values = scene.resolve(overrides)
            if reference is not None:
                scene.resolve({**overrides, **reference})
        except InputError as exc:
            raise InputError(f"{where}: point {point_axes}: {exc}") from None
        for r in range(repeats):
            spec.points.append(Point(len(spec.points), r, point_axes, overrides, values, _point_id(scene.name, values, r)))
    return spec


# -- running points (in this process, a worker process or a Dask worker) -----------------------------


def _prepare_warp() -> None:
    from ..quiet import init_warp_quietly

    init_warp_quietly()  # no start-up banner or no-GPU warning from worker processes


def _frame_metrics_row(history, check_intersections: bool) -> dict[str, Any]:
    """RunSummary's reductions of the per-frame metrics (frame 0 included)."""
    return {
        "max_inverted": max(m.inverted for m in history),
        "intersections": sum(max(m.intersections, 0) for m in history) if check_intersections else None,
        "flips": sum(m.flips for m in history),
        "min_quality": min(m.min_quality for m in history),
        "max_air_violation": max(m.max_air_violation for m in history),
        "max_distance_error": max(m.max_distance_error for m in history),
    }


class _Recorder:
    """Per run: the USD stage (with --usd) and the positions a trajectory error needs, frame by frame."""

    def __init__(self, sim, path: str | None, write_air: bool, keep_positions: bool):
        self.sim, self.writer, self.positions = sim, None, [] if keep_positions else None
        if path is not None:
            from .. import __version__
            from ..runner import prims_of
            from ..usd_writer import StageWriter

            objects, colliders = prims_of(sim)
            v = sim.values
            self.writer = StageWriter(
                path, fps=v["fps"], scene_name=sim.scene.name, dimension=sim.scene.dimension, parameters=v,
                objects=objects, colliders=colliders, write_air=write_air, version=__version__,
            )

    def __call__(self, sim, m) -> None:
        if self.writer is not None:
            air = sim.model.air.elements if sim.topology_changed else None
            sim.topology_changed = False
            self.writer.add_frame(
                m.frame, sim.positions(), inverted_count=m.inverted, min_quality=m.min_quality, flips=m.flips,
                air_elements=air, air_quality=sim.air_quality.numpy(), substeps=m.substeps, retries=m.retries,
            )
        if self.positions is not None:
            self.positions.append(sim.positions().astype("float64"))

    def finish(self, ok_or_valid: bool) -> None:
        if self.writer is not None:
            (self.writer.save if ok_or_valid else self.writer.discard)()


_REFERENCE_CACHE: dict[str, Any] = {}


def _reference_record(scene, values: dict):
    """error_metrics.RunRecord of the reference run with ``values`` (cached per process: points often share one)."""
    from .. import error_metrics
    from ..simulation import Simulation

    key = json.dumps(values, sort_keys=True, default=str)
    if key not in _REFERENCE_CACHE:
        try:
            _REFERENCE_CACHE[key] = error_metrics.measure_run(Simulation(scene, values, device=_REFERENCE_DEVICE[0]), values["frames"])
        except InputError:
            _REFERENCE_CACHE[key] = None
    return _REFERENCE_CACHE[key]


_REFERENCE_DEVICE: list = [None]


def _trajectory_error(scene, point: dict, positions: list | None, status: str):
    if positions is None or status != "ok":
        return None
    from .. import error_metrics

    ref_values = scene.resolve({**point["overrides"], **point["reference"]})
    ref = _reference_record(scene, ref_values)
    if ref is None or ref.status != "ok" or ref.frames != len(positions) - 1:
        return None
    import numpy as np

    return error_metrics.trajectory_error(np.stack(positions)[1:], ref.trajectory()[1:], ref.scale, ref.mask)


def _base_row(point: dict, device: str) -> dict[str, Any]:
    return {"point": point["index"], "repeat": point["repeat"], **point["axes"], "device": device, "id": point["id"], "params": point["overrides"]}


def _finish_row(row: dict, history, values, status: str, error: str | None, ms: float, wall: float, batch: int) -> dict:
    row.update(status=status, error=error, frames=max(len(history) - 1, 0), ms_per_frame=ms, wall_s=wall, batch=batch)
    if history:
        row.update(_frame_metrics_row(history, bool(values["check_intersections"])))
    return row


def _usd_path(item: dict, point: dict) -> str | None:
    if item.get("usd_dir") is None:
        return None
    return os.path.join(item["usd_dir"], f"point_{point['index']:05d}.usdc")


def _run_single(item: dict, scene, point: dict, values: dict) -> dict:
    from ..simulation import Simulation

    device = item["device"]
    row = _base_row(point, str(device))
    t0 = time.perf_counter()
    try:
        sim = Simulation(scene, values, device=device)
    except InputError as exc:
        return _finish_row(row, [], values, "input-error", str(exc), None, time.perf_counter() - t0, 1)
    except Exception as exc:  # a scene that fails to build in an unforeseen way: this point fails, the sweep goes on
        return _finish_row(row, [], values, "input-error", f"{type(exc).__name__}: {exc}", None, time.perf_counter() - t0, 1)
    row["device"] = str(sim.device)
    rec = _Recorder(sim, _usd_path(item, point), item.get("write_air", True), "reference" in point)
    status, error = "ok", None
    try:
        rec(sim, sim.history[0])
        for _ in range(values["frames"]):
            rec(sim, sim.step_frame())
    except SimulationError as exc:
        status, error = "non-finite", str(exc)
    except Exception as exc:  # a bug in one point must not lose the sweep: record it
        rec.finish(False)
        return _finish_row(row, sim.history, values, "error", f"{type(exc).__name__}: {exc}", None, time.perf_counter() - t0, 1)
    rec.finish(True)
    steps = [m.step_ms for m in sim.history[1:]]
    row = _finish_row(row, sim.history, values, status, error, sum(steps) / len(steps) if steps else None, time.perf_counter() - t0, 1)
    if "reference" in point:
        row[TRAJECTORY_METRIC] = _trajectory_error(scene, point, rec.positions, status)
    return row


def _run_batch(item: dict, scene, points: list[dict], values_list: list[dict]) -> list[dict]:
    from ..simulation import Simulation

    device = item["device"]
    rows: list[dict | None] = [None] * len(points)
    built, keep = [], []
    t0 = time.perf_counter()
    for k, (p, v) in enumerate(zip(points, values_list)):
        try:
            b = scene.builder(v)
            built.append((b, b.finalize("cpu", min_area_fraction=v["min_area_fraction"])))
            keep.append(k)
        except Exception as exc:  # this point fails to build: recorded, the others go on
            error = str(exc) if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
            rows[k] = _finish_row(_base_row(p, str(device)), [], v, "input-error", error, None, 0.0, 1)
    if len(keep) == 1:  # one point left: a run of its own
        rows[keep[0]] = _run_single(item, scene, points[keep[0]], values_list[keep[0]])
    elif keep:
        try:
            batch = Simulation(scene, [values_list[k] for k in keep], device=device, built=built)
        except Exception:  # the replicas cannot be merged: run each on its own, so that each records its fate
            for k in keep:
                rows[k] = _run_single(item, scene, points[k], values_list[k])
            return rows
        recs = [
            _Recorder(rep, _usd_path(item, points[k]), item.get("write_air", True), "reference" in points[k])
            for rep, k in zip(batch.replicas, keep)
        ]
        failure = None
        try:
            batch.run(values_list[keep[0]]["frames"], on_frame=lambda rep, m: recs[rep.index](rep, m))
        except Exception as exc:  # a bug: every replica of the batch records it
            failure = f"{type(exc).__name__}: {exc}"
        wall = time.perf_counter() - t0
        n = len(keep)
        for rep, k, rec in zip(batch.replicas, keep, recs):
            p, v = points[k], values_list[k]
            status, error = ("error", failure) if failure else ("ok", None) if rep.alive else ("non-finite", str(rep.error))
            rec.finish(status != "error")
            steps = [m.step_ms for m in rep.history[1:]]
            ms = sum(steps) / len(steps) / n if steps else None  # the batch's time per frame, shared by its replicas
            row = _finish_row(_base_row(p, str(batch.device)), rep.history, v, status, error, ms, wall / n, n)
            if "reference" in p:
                row[TRAJECTORY_METRIC] = _trajectory_error(scene, p, rec.positions, status)
            rows[k] = row
    return rows


def run_item(item: dict) -> list[dict]:
    """Runs one work item (a list of points of one scene: one batch, or one point) and returns its rows.
    Top-level and plain-data in and out, so that worker processes and Dask workers can run it."""
    from ..scenes_api import load_scene

    _prepare_warp()
    _REFERENCE_DEVICE[0] = item["device"]
    scene = load_scene(item["scene_ref"])
    points = item["points"]
    values_list = [scene.resolve(p["overrides"]) for p in points]
    if item.get("usd_dir"):
        os.makedirs(item["usd_dir"], exist_ok=True)
    if len(points) == 1:
        return [_run_single(item, scene, p, v) for p, v in zip(points, values_list)]
    return _run_batch(item, scene, points, values_list)


def plan_items(spec: SweepSpec, points: list[Point], batch: int, workers: int, device, usd_dir, write_air) -> list[dict]:
    """Work items: points that agree on the solver's scalars (batch.batch_key) in batches of up to ``batch``,
    split further so that ``workers`` workers all get some; each other point alone."""
    from ..params import batch_key

    groups: dict[tuple, list[Point]] = {}
    for p in points:
        key = batch_key(p.values) if batch > 1 else ("point", p.index)
        groups.setdefault(key, []).append(p)
    items = []
    total = len(points)
    for group in groups.values():
        share = max(1, math.ceil(len(group) * workers / max(total, 1)))  # this group's fair share of workers
        size = max(1, min(batch, math.ceil(len(group) / share)))
        for k in range(0, len(group), size):
            chunk = group[k : k + size]
            items.append({
                "scene_ref": spec.scene_ref,
                "device": None if device is None else str(device),
                "usd_dir": usd_dir,
                "write_air": write_air,
                "points": [
                    {"index": p.index, "repeat": p.repeat, "id": p.id, "axes": p.axes, "overrides": p.overrides,
                     **({"reference": spec.reference} if spec.reference is not None and TRAJECTORY_METRIC in spec.metrics else {})}
                    for p in chunk
                ],
            })
    return items


# -- executors ---------------------------------------------------------------------------------------


def _execute_local(items, on_rows) -> None:
    for item in items:
        on_rows(item, run_item(item))


PARENT_POLL_S = 0.5  # how often a worker process checks that the sweep process is still there


def _watch_parent(parent_pid: int) -> None:
    """Worker-process initializer: the worker ends as soon as the process that started it is gone (a
    ``kill -9`` or ``kill -TERM`` of ``airmesh sweep`` runs no cleanup, and the workers would otherwise
    go on, orphaned, until their work was done). A daemon thread polls the parent's id: it changes when
    the parent dies and the worker is re-parented."""
    import threading

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="airmesh-parent-watch", daemon=True).start()


def process_pool(jobs: int):
    """The pool of ``--jobs`` worker processes: spawned (a forked child would inherit Warp's and CUDA's
    state from the parent), each ending when this process ends."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(
        max_workers=jobs, mp_context=multiprocessing.get_context("spawn"), initializer=_watch_parent, initargs=(os.getpid(),)
    )


def _execute_processes(items, jobs: int, on_rows) -> None:
    from concurrent.futures import as_completed

    with process_pool(jobs) as pool:
        futures = {pool.submit(run_item, item): item for item in items}
        for fut in as_completed(futures):
            on_rows(futures[fut], fut.result())


def dask_client(scheduler: str | None):
    """A dask.distributed Client of ``scheduler``; InputError without dask or without a reachable scheduler."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise InputError("--executor dask needs dask.distributed: pip install 'airmesh-warp[dist]'") from None
    if not scheduler:
        raise InputError("--executor dask needs --scheduler ADDRESS (e.g. tcp://head-node:8786)")
    try:
        return Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--scheduler '{scheduler}': cannot reach the Dask scheduler ({exc})") from None


def _execute_dask(items, client, on_rows) -> None:
    from dask.distributed import as_completed

    futures = client.map(run_item, items, pure=False)
    by_key = {f.key: item for f, item in zip(futures, items)}
    for fut in as_completed(futures):
        on_rows(by_key[fut.key], fut.result())


# -- results files -----------------------------------------------------------------------------------


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class ResultStore:
    """``DIR/results.jsonl`` (the record), ``DIR/results.csv`` (the same rows, the spec's columns) and
    ``DIR/sweep.json`` (which sweep wrote them). Rows are appended whole and synced; on opening, a trailing
    partial line (a kill mid-write) is cut off and the CSV is rebuilt from the JSONL."""

    def __init__(self, out_dir: str, spec: SweepSpec):
        self.dir, self.spec = out_dir, spec
        self.jsonl = os.path.join(out_dir, "results.jsonl")
        self.csv = os.path.join(out_dir, "results.csv")
        self.meta = os.path.join(out_dir, "sweep.json")
        self.rows: dict[str, dict] = {}  # by point id, latest row wins
        self._jf = self._cf = None

    def _meta(self) -> dict:
        ids = hashlib.sha1("\n".join(p.id for p in self.spec.points).encode()).hexdigest()
        return {"sweep": self.spec.name, "scene": self.spec.scene.name, "points": len(self.spec.points), "points_sha1": ids, "columns": self.spec.columns}

    def open(self, restart: bool = False, retry_failed: bool = False) -> None:
        try:
            os.makedirs(self.dir, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--out '{self.dir}': cannot create the directory ({exc.strerror})") from None
        if restart:
            for f in (self.jsonl, self.csv, self.meta):
                if os.path.exists(f):
                    os.remove(f)
        meta = self._meta()
        if os.path.exists(self.meta):
            try:
                with open(self.meta, encoding="utf-8") as f:
                    old = json.load(f)
            except ValueError:
                old = None
            if old is not None and (old.get("points_sha1") != meta["points_sha1"] or old.get("columns") != meta["columns"]):
                raise InputError(
                    f"--out '{self.dir}' holds the results of another sweep ('{old.get('sweep')}', {old.get('points')} points); "
                    "use another --out directory, or --restart to discard them"
                )
        _atomic_write(self.meta, json.dumps(meta, indent=1) + "\n")
        self.rows = self._read_jsonl()
        if retry_failed:
            self.rows = {k: r for k, r in self.rows.items() if r.get("status") == "ok"}
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.spec.columns, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for row in sorted(self.rows.values(), key=lambda r: r.get("point", 0)):
            w.writerow(self._csv_row(row))
        _atomic_write(self.csv, buf.getvalue())
        self._jf = open(self.jsonl, "a", encoding="utf-8")
        self._cf = open(self.csv, "a", encoding="utf-8", newline="")
        self._cw = csv.DictWriter(self._cf, fieldnames=self.spec.columns, extrasaction="ignore", lineterminator="\n")

    def _read_jsonl(self) -> dict[str, dict]:
        if not os.path.exists(self.jsonl):
            return {}
        with open(self.jsonl, "rb") as f:
            data = f.read()
        end = data.rfind(b"\n") + 1
        if end < len(data):  # killed mid-row: the partial row is dropped (its point runs again)
            with open(self.jsonl, "r+b") as f:
                f.truncate(end)
                f.flush()
                os.fsync(f.fileno())
        ids = {p.id for p in self.spec.points}
        rows = {}
        for line in data[:end].decode("utf-8", errors="replace").splitlines():
            try:
                row = json.loads(line)
            except ValueError:
                continue
            if isinstance(row, dict) and row.get("id") in ids:
                rows[row["id"]] = row
        return rows

    def _csv_row(self, row: dict) -> dict:
        return {k: ("" if row.get(k) is None else row.get(k)) for k in self.spec.columns}

    def append(self, row: dict) -> None:
        row = {k: _json_safe(v) for k, v in row.items()}
        self._jf.write(json.dumps(row, default=str) + "\n")
        self._jf.flush()
        os.fsync(self._jf.fileno())
        self._cw.writerow(self._csv_row(row))
        self._cf.flush()
        os.fsync(self._cf.fileno())
        self.rows[row["id"]] = row

    def close(self) -> None:
        for f in (self._jf, self._cf):
            if f is not None:
                f.close()


def _atomic_write(path: str, text: str) -> None:
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# -- the sweep as a whole ----------------------------------------------------------------------------


@dataclass
class SweepResult:
    rows: list[dict]  # one per point of the spec that has a result, by point index
    ran: int  # points run by this call
    skipped: int  # points found done in the results
    lost: int  # points whose work item died (worker crash): run the command again
    wall_s: float
    out: str

    @property
    def failed(self) -> int:
        return sum(1 for r in self.rows if r.get("status") != "ok")


class _Progress:
    """Points done of the total, with an estimate of the time left, on stderr (a terminal only)."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.t0 = total, enabled and sys.stderr.isatty(), time.perf_counter()
        self.done = self.failed = 0

    def update(self, done: int, failed: int) -> None:
        self.done, self.failed = self.done + done, self.failed + failed
        if not self.enabled or self.total == 0:
            return
        frac = self.done / self.total
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        fail = f", {self.failed} failed" if self.failed else ""
        sys.stderr.write(f"\r[{bar:<30}] {self.done}/{self.total} points{fail}, {eta:6.1f} s left ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def run_sweep(
    spec: SweepSpec,
    out_dir: str,
    *,
    device=None,
    batch: int = DEFAULT_BATCH,
    jobs: int = 1,
    executor: str = "local",
    scheduler: str | None = None,
    usd: bool = False,
    write_air: bool = True,
    restart: bool = False,
    retry_failed: bool = False,
    progress: bool = False,
    client=None,
) -> SweepResult:
    """Runs the points of ``spec`` that ``out_dir`` has no result for; returns every point's row.

    ``executor``: "local" (this process, or ``jobs`` worker processes) or "dask" (``scheduler`` address,
    or an existing ``client``). ``batch``: replicas per packed model (1: every point on its own).
    """
    if batch < 1:
        raise InputError(f"--batch {batch}: must be at least 1")
    if jobs < 1:
        raise InputError(f"--jobs {jobs}: must be at least 1")
    if executor not in ("local", "dask"):
        raise InputError(f"--executor '{executor}': choose local or dask")
    own_client = False
    if executor == "dask" and client is None:
        client = dask_client(scheduler)
        own_client = True
    store = ResultStore(out_dir, spec)
    store.open(restart=restart, retry_failed=retry_failed)
    t0 = time.perf_counter()
    pending = [p for p in spec.points if p.id not in store.rows]
    skipped = len(spec.points) - len(pending)
    workers = jobs
    if executor == "dask":
        workers = max(1, sum(client.nthreads().values()))
    usd_dir = os.path.abspath(os.path.join(out_dir, "usd")) if usd else None
    items = plan_items(spec, pending, batch, workers, device, usd_dir, write_air)
    bar = _Progress(len(pending), progress)
    ran = 0

    def on_rows(item, rows) -> None:
        nonlocal ran
        for row in rows:
            store.append(row)
        ran += len(rows)
        bar.update(len(rows), sum(1 for r in rows if r.get("status") != "ok"))

    lost = 0
    try:
        if executor == "dask":
            _execute_dask(items, client, on_rows)
        elif jobs > 1 and len(items) > 1:
            _execute_processes(items, jobs, on_rows)
        else:
            _execute_local(items, on_rows)
    except (OSError, RuntimeError) as exc:
        # a worker died (BrokenProcessPool is a RuntimeError) or the cluster went away: what finished is saved
        lost = len(pending) - ran
        print(f"error: {lost} points did not finish ({type(exc).__name__}: {exc}); run the same command again to resume", file=sys.stderr)
    finally:
        bar.close()
        store.close()
        if own_client:
            client.close()
    rows = sorted((store.rows[p.id] for p in spec.points if p.id in store.rows), key=lambda r: r["point"])
    return SweepResult(rows, ran, skipped, lost, time.perf_counter() - t0, out_dir)


# -- output ------------------------------------------------------------------------------------------


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def summary_table(spec: SweepSpec, rows: list[dict], limit: int = 40) -> list[str]:
    cols = ["point", *spec.axes, "status", "ms_per_frame", *spec.metrics]
    if spec.repeats > 1:
        cols.insert(1, "repeat")
    shown = rows[:limit]
    cells = [cols] + [[_fmt(r.get(c)) for c in cols] for r in shown]
    widths = [max(len(row[k]) for row in cells) for k in range(len(cols))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    if len(rows) > limit:
        lines.append(f"... {len(rows) - limit} more rows in results.csv")
    return lines


def _value_order(v):
    """Sort key: numbers by value first, then anything else by its text (4 < 8 < 12 < "abc")."""
    return (0, v, "") if _is_number(v) else (1, 0, str(v))


def plot_series(spec: SweepSpec, rows: list[dict], metric: str, axis: str) -> list[tuple[str | None, list, list[float]]]:
    """The lines of :func:`plot_metric`, in legend order: ``(label, xs, mean ys)`` per combination of
    the other axes, combinations and xs sorted by value (numbers numerically)."""
    others = [a for a in spec.axes if a != axis]
    series: dict[tuple, dict[Any, list[float]]] = {}
    for r in rows:
        y = r.get(metric)
        if r.get("status") != "ok" or not _is_number(y):
            continue
        series.setdefault(tuple(r.get(a) for a in others), {}).setdefault(r.get(axis), []).append(float(y))
    lines = []
    for key in sorted(series, key=lambda k: tuple(map(_value_order, k))):
        pts = series[key]
        xs = sorted(pts, key=_value_order)
        label = ", ".join(f"{a}={_fmt(v)}" for a, v in zip(others, key)) or None
        lines.append((label, xs, [sum(pts[x]) / len(pts[x]) for x in xs]))
    return lines


def plot_metric(spec: SweepSpec, rows: list[dict], metric: str, axis: str, out_dir: str) -> str:
    """``metric`` against ``axis``, one line per combination of the other axes (mean over repeats)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = plot_series(spec, rows, metric, axis)
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, xs, ys in series:
        ax.plot([str(x) if not _is_number(x) else x for x in xs], ys, marker="o", label=label)
    xs_all = [r.get(axis) for r in rows if _is_number(r.get(axis))]
    if xs_all and min(xs_all) > 0 and max(xs_all) / min(xs_all) >= 100:
        ax.set_xscale("log")
    ax.set_xlabel(axis)
    ax.set_ylabel(metric)
    ax.set_title(f"{spec.name}: {metric} vs {axis}")
    if any(label for label, _, _ in series):
        ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    path = os.path.join(out_dir, f"plot_{metric}_vs_{axis}.png")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _parse_plots(spec: SweepSpec, items: list[str]) -> list[tuple[str, str]]:
    plots = []
    numeric = set(spec.metrics) | set(TIMING_COLUMNS)
    for item in items or []:
        metric, sep, axis = item.partition(":")
        if not sep:
            raise InputError(f"--plot '{item}': expected METRIC:AXIS")
        if metric not in numeric:
            raise InputError(f"--plot '{item}': '{metric}' is not a metric of this sweep ({', '.join(sorted(numeric))})")
        if axis not in spec.axes:
            raise InputError(f"--plot '{item}': '{axis}' is not an axis of this sweep ({', '.join(spec.axes) or 'none'})")
        plots.append((metric, axis))
    if plots:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise InputError("--plot needs matplotlib: pip install 'airmesh-warp[viz]'") from None
    return plots


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("sweep", help="run a scene over a grid of parameter values (a sweep file)")
    p.add_argument("spec", help="sweep file (.toml) or the name of a built-in sweep")
    p.add_argument("--out", help="results directory (default out/<sweep name>)")
    p.add_argument("--device", help="cpu, cuda or cuda:N (default: Warp's default device)")
    p.add_argument("--batch", type=int, default=DEFAULT_BATCH, help=f"replicas per packed model (default {DEFAULT_BATCH}; 1: one point at a time)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1: this process)")
    p.add_argument("--executor", choices=("local", "dask"), default="local", help="local (default) or dask")
    p.add_argument("--scheduler", help="address of the Dask scheduler (with --executor dask)")
    p.add_argument("--usd", action="store_true", help="write a USD stage per point into DIR/usd/")
    p.add_argument("--no-air", action="store_true", help="with --usd: do not write the air mesh prim")
    p.add_argument("--plot", action="append", default=[], metavar="METRIC:AXIS", help="draw METRIC against AXIS into DIR (needs matplotlib)")
    p.add_argument("--restart", action="store_true", help="discard the results in DIR and run every point")
    p.add_argument("--retry-failed", action="store_true", help="run again the points recorded as failed")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(handler=_cmd_sweep)


def _cmd_sweep(args) -> int:
    from .cli import _resolve_device

    spec = load_sweep(args.spec)
    plots = _parse_plots(spec, args.plot)
    out = args.out or os.path.join("out", spec.name)
    device = _resolve_device(args.device) if args.device is not None else None
    result = run_sweep(
        spec, out, device=None if device is None else str(device), batch=args.batch, jobs=args.jobs,
        executor=args.executor, scheduler=args.scheduler, usd=args.usd, write_air=not args.no_air,
        restart=args.restart, retry_failed=args.retry_failed, progress=not args.quiet,
    )
    for line in summary_table(spec, result.rows):
        print(line)
    paths = [plot_metric(spec, result.rows, m, a, out) for m, a in plots]
    rate = result.ran / result.wall_s if result.wall_s > 0 else 0.0
    print(
        f"points={len(spec.points)} ok={len(result.rows) - result.failed} failed={result.failed} ran={result.ran} "
        f"skipped={result.skipped} wall_s={result.wall_s:.3f} points_per_s={rate:.3f} out={out}"
        + (f" plots={','.join(paths)}" if paths else "")
    )
    return 1 if result.lost else 0
