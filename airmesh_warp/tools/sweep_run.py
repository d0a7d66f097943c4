"""Running the points of a sweep (sweep.py): in this process, in worker processes or on Dask workers;
each work item is one point or a batch of replicas, and gives one result row per point."""

from __future__ import annotations

import gc
import json
import math
import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from typing import Any

import numpy as np

from .. import __version__, error_metrics
from ..errors import InputError, SimulationError
from ..params import air_minimum, batch_key
from ..quiet import init_warp_quietly
from ..runner import prims_of
from ..scenes_api import load_scene
from ..shared_build import GeometryMemo, SharedFinalize
from ..simulation import Simulation
from ..usd_writer import StageWriter
from .sweep_spec import TRAJECTORY_METRIC, Point, SweepSpec


# -- running points (in this process, a worker process or a Dask worker) -----------------------------


def _prepare_warp() -> None:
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
            objects, colliders = prims_of(sim)
            v = sim.values
            self.writer = StageWriter(
                path, fps=v["fps"], scene_name=sim.scene.name, dimension=sim.scene.dimension, parameters=v,
                objects=objects, colliders=colliders, write_air=write_air, version=__version__,
            )

    @property
    def wants_frames(self) -> bool:
        """Whether it records anything of a frame (a stage or positions to keep)."""
        return self.writer is not None or self.positions is not None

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


_COLLECTIONS = {"held": 0, "thresholds": None}  # _no_full_collections: how many hold them off, the thresholds before
_COLLECTIONS_LOCK = threading.Lock()


@contextmanager
def _no_full_collections():
    """The frames run without Python's full (oldest-generation) collections; the young ones go on. A full
    collection traverses every tracked object: Warp's kernels and modules and a batch's build are some 200,000
    at 256 replicas, one pass of 0.1 s, which the frames' allocations triggered once in a 30-frame batch. The
    collector's own bookkeeping is left as it was (gc.freeze would shrink its count of old objects, and so
    make full collections more frequent after the frames), and one is due where the frames' objects call for it.
    Counted, so that points run in threads of one process (Dask) give the thresholds back once, as they were."""
    with _COLLECTIONS_LOCK:
        if _COLLECTIONS["held"] == 0:
            _COLLECTIONS["thresholds"] = gc.get_threshold()
            gc.set_threshold(*_COLLECTIONS["thresholds"][:2], 1 << 30)
        _COLLECTIONS["held"] += 1
    try:
        yield
    finally:
        with _COLLECTIONS_LOCK:
            _COLLECTIONS["held"] -= 1
            if _COLLECTIONS["held"] == 0:
                gc.set_threshold(*_COLLECTIONS["thresholds"])


_REFERENCE_CACHE: dict[str, Any] = {}


def _reference_record(scene, values: dict):
    """error_metrics.RunRecord of the reference run with ``values`` (cached per process: points often share one)."""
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
    ref_values = scene.resolve({**point["overrides"], **point["reference"]})
    ref = _reference_record(scene, ref_values)
    if ref is None or ref.status != "ok" or ref.frames != len(positions) - 1:
        return None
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


# This process's geometry stages of the sweep it runs items of (shared_build.GeometryMemo): points that differ in
# a solver scalar (params.batch_key) run in items of their own, yet a scene of two stages builds the geometry of
# equal scene numbers once a process (the garments' conforming air: seconds a point). The last few are kept.
_GEOMETRY: dict[tuple, GeometryMemo] = {}
GEOMETRIES_KEPT = 4


def _geometry_memo(item: dict) -> GeometryMemo:
    """The memo of ``item``'s sweep and scene (one at a time: an item of another sweep starts a new one)."""
    key = (item.get("sweep"), item["scene_ref"])
    memo = _GEOMETRY.get(key)
    if memo is None:
        _GEOMETRY.clear()
        memo = _GEOMETRY[key] = GeometryMemo(keep=GEOMETRIES_KEPT)
    return memo


def _run_single(item: dict, scene, point: dict, values: dict) -> dict:
    device = item["device"]
    row = _base_row(point, str(device))
    t0 = time.perf_counter()
    try:
        b = scene.builder(values, _geometry_memo(item))
        sim = Simulation(scene, values, device=device, built=[(b, b.finalize(device, **air_minimum(values)))])
    except InputError as exc:
        return _finish_row(row, [], values, "input-error", str(exc), None, time.perf_counter() - t0, 1)
    except Exception as exc:  # a scene that fails to build in an unforeseen way: this point fails, the sweep goes on
        return _finish_row(row, [], values, "input-error", f"{type(exc).__name__}: {exc}", None, time.perf_counter() - t0, 1)
    row["device"] = str(sim.device)
    rec = _Recorder(sim, _usd_path(item, point), item.get("write_air", True), "reference" in point)
    status, error = "ok", None
    try:
        with _no_full_collections():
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
    device = item["device"]
    rows: list[dict | None] = [None] * len(points)
    built, keep = [], []
    geometry, finalize = _geometry_memo(item), SharedFinalize()  # points of one geometry built and finalized once (shared_build.py)
    t0 = time.perf_counter()
    for k, (p, v) in enumerate(zip(points, values_list)):
        try:
            b = scene.builder(v, geometry)
            built.append((b, finalize(b, **air_minimum(v))))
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
        # no call per replica and frame where none records anything (the rows come from the histories)
        on_frame = (lambda rep, m: recs[rep.index](rep, m)) if any(rec.wants_frames for rec in recs) else None
        try:
            with _no_full_collections():
                batch.run(values_list[keep[0]]["frames"], on_frame=on_frame)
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
    _prepare_warp()
    _REFERENCE_DEVICE[0] = item["device"]
    scene = load_scene(item["scene_ref"])
    points = item["points"]
    values_list = scene.resolve_each([p["overrides"] for p in points])
    if item.get("usd_dir"):
        os.makedirs(item["usd_dir"], exist_ok=True)
    if len(points) == 1:
        return [_run_single(item, scene, p, v) for p, v in zip(points, values_list)]
    return _run_batch(item, scene, points, values_list)


def plan_items(spec: SweepSpec, points: list[Point], batch: int, workers: int, device, usd_dir, write_air) -> list[dict]:
    """Work items: points that agree on the solver's scalars (params.batch_key) in batches of up to ``batch``,
    split further so that ``workers`` workers all get some; each other point alone."""
    groups: dict[tuple, list[Point]] = {}
    for p in points:
        key = batch_key(p.values) if batch > 1 else ("point", p.index)
        groups.setdefault(key, []).append(p)
    items = []
    total = len(points)
    sweep = f"{os.getpid()}-{time.time_ns()}"  # the items' sweep: a process shares geometry stages within one (_geometry_memo)
    for group in groups.values():
        share = max(1, math.ceil(len(group) * workers / max(total, 1)))  # this group's fair share of workers
        size = max(1, min(batch, math.ceil(len(group) / share)))
        for k in range(0, len(group), size):
            chunk = group[k : k + size]
            items.append({
                "scene_ref": spec.scene_ref,
                "sweep": sweep,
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
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="airmesh-parent-watch", daemon=True).start()


def process_pool(jobs: int):
    """The pool of ``--jobs`` worker processes: spawned (a forked child would inherit Warp's and CUDA's
    state from the parent), each ending when this process ends."""
    return ProcessPoolExecutor(
        max_workers=jobs, mp_context=multiprocessing.get_context("spawn"), initializer=_watch_parent, initargs=(os.getpid(),)
    )


def _execute_processes(items, jobs: int, on_rows) -> None:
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
