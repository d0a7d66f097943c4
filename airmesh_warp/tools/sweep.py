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
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Any

from ..errors import InputError
from .common import Progress, resolve_device, save_figure, write_atomic
from .sweep_run import _execute_dask, _execute_local, _execute_processes, dask_client, plan_items, run_item
from .sweep_spec import (
    DEFAULT_BATCH,
    METRICS,
    TIMING_COLUMNS,
    TRAJECTORY_METRIC,
    Point,
    SweepSpec,
    axis_values,
    builtin_sweeps,
    is_number,
    load_sweep,
)

__all__ = [  # with the names of sweep_spec.py and sweep_run.py that users of the sweep import from here
    "DEFAULT_BATCH", "METRICS", "TIMING_COLUMNS", "TRAJECTORY_METRIC", "Point", "ResultStore", "SweepResult", "SweepSpec",
    "add_parser", "axis_values", "builtin_sweeps", "load_sweep", "plan_items", "plot_metric", "plot_series", "run_item",
    "run_sweep", "summary_table",
]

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
        write_atomic(self.meta, json.dumps(meta, indent=1) + "\n")
        self.rows = self._read_jsonl()
        if retry_failed:
            self.rows = {k: r for k, r in self.rows.items() if r.get("status") == "ok"}
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.spec.columns, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for row in sorted(self.rows.values(), key=lambda r: r.get("point", 0)):
            w.writerow(self._csv_row(row))
        write_atomic(self.csv, buf.getvalue())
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

    def append(self, rows: list[dict]) -> None:
        """Writes a work item's rows, then syncs each file once (a sync per row cost a fifth of a batched CPU
        sweep's wall time: BENCHMARKS.md)."""
        rows = [{k: _json_safe(v) for k, v in row.items()} for row in rows]
        for row in rows:
            self._jf.write(json.dumps(row, default=str) + "\n")
            self._cw.writerow(self._csv_row(row))
        for f in (self._jf, self._cf):
            f.flush()
            os.fsync(f.fileno())
        self.rows.update((row["id"], row) for row in rows)

    def close(self) -> None:
        for f in (self._jf, self._cf):
            if f is not None:
                f.close()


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
    bar = Progress(len(pending), "points", progress)
    ran = failed = 0

    def on_rows(item, rows) -> None:
        nonlocal ran
        store.append(rows)
        nonlocal failed
        ran += len(rows)
        failed += sum(1 for r in rows if r.get("status") != "ok")
        bar.update(ran, failed)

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
    return (0, v, "") if is_number(v) else (1, 0, str(v))


def plot_series(spec: SweepSpec, rows: list[dict], metric: str, axis: str) -> list[tuple[str | None, list, list[float]]]:
    """The lines of :func:`plot_metric`, in legend order: ``(label, xs, mean ys)`` per combination of
    the other axes, combinations and xs sorted by value (numbers numerically)."""
    others = [a for a in spec.axes if a != axis]
    series: dict[tuple, dict[Any, list[float]]] = {}
    for r in rows:
        y = r.get(metric)
        if r.get("status") != "ok" or not is_number(y):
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
        ax.plot([str(x) if not is_number(x) else x for x in xs], ys, marker="o", label=label)
    xs_all = [r.get(axis) for r in rows if is_number(r.get(axis))]
    if xs_all and min(xs_all) > 0 and max(xs_all) / min(xs_all) >= 100:
        ax.set_xscale("log")
    ax.set_xlabel(axis)
    ax.set_ylabel(metric)
    ax.set_title(f"{spec.name}: {metric} vs {axis}")
    if any(label for label, _, _ in series):
        ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return save_figure(fig, os.path.join(out_dir, f"plot_{metric}_vs_{axis}.png"), dpi=120)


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
    spec = load_sweep(args.spec)
    plots = _parse_plots(spec, args.plot)
    out = args.out or os.path.join("out", spec.name)
    device = resolve_device(args.device) if args.device is not None else None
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
