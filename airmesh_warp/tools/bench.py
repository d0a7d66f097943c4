"""``airmesh bench``: benchmark suites that print a table and write JSON, CSV and (optionally) PNG charts.

    airmesh bench --list
    airmesh bench SUITE [--device D] [--out DIR] [--plot] [--quick]

Suites live in bench_suites.py and hard_cases.py, each with ``SUITES: dict[str, Suite]`` (suite.py). Every
result file carries the device, Warp version, git commit, date and the
suite's settings, so that a number can be traced to what produced it. Benchmarks never assert timings.
"""

from __future__ import annotations

import csv
import datetime
import io
import json
import math
import os
import platform
import subprocess
import sys
from typing import Any

import warp as wp

from .. import __version__
from ..errors import InputError
from . import bench_suites, hard_cases
from .common import resolve_device, write_atomic
from .suite import Suite

DEFAULT_OUT = os.path.join("benchmarks", "results")


def load_suites() -> dict[str, Suite]:
    """Every suite, by name."""
    return {**bench_suites.SUITES, **hard_cases.SUITES}


# -- what produced the numbers --------------------------------------------------------------------


def git_commit() -> str:
    """HEAD of the repository this package lives in, with "-dirty" when it has uncommitted changes; on a
    machine without the repository (a GPU machine gets a copy of the tree), the AIRMESH_COMMIT variable."""
    if os.environ.get("AIRMESH_COMMIT"):
        return os.environ["AIRMESH_COMMIT"]
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, capture_output=True, text=True, timeout=10)
        return head.stdout.strip() + ("-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def write_rows_json(path: str, device, rows: list[dict]) -> None:
    """A benchmark script's rows as JSON at ``path``, with the commit, Warp's version and the device's name."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump({"commit": git_commit(), "warp": wp.config.version, "device_name": wp.get_device(device).name, "rows": rows}, f, indent=1)
    print(f"wrote {path}")


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_info(device) -> dict[str, Any]:
    """Names the device: Warp's alias and name, and for the CPU its model and core count."""
    d = wp.get_device(device)
    if d.is_cuda:  # the GPU's name, e.g. "NVIDIA H100 80GB HBM3"
        return {"device": d.alias, "device_name": d.name, "cuda_arch": getattr(d, "arch", None)}
    return {"device": d.alias, "device_name": f"{_cpu_name()} ({os.cpu_count()} cores)"}


def run_metadata(suite: Suite, device, quick: bool, command: str | None = None) -> dict[str, Any]:
    meta = {"suite": suite.name, "description": suite.description}
    meta.update(device_info(device))
    meta.update(
        {
            "warp_version": wp.config.version,
            "airmesh_version": __version__,
            "git_commit": git_commit(),
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "quick": quick,
            "command": command,
        }
    )
    meta["settings"] = suite.settings(quick) if suite.settings else {}
    return meta


# -- output ---------------------------------------------------------------------------------------

# Copied into every CSV row, so that a row taken out of its file still says where it came from.
CSV_META_KEYS = ("suite", "device", "device_name", "warp_version", "git_commit", "date", "quick")


def _columns(rows: list[dict]) -> list[str]:
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    return cols


def _clean(value):
    """JSON has no inf or nan: they become None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_results(out_dir: str, suite: Suite, meta: dict, rows: list[dict], report: list[str] | None = None) -> tuple[str, str]:
    """Writes ``<out_dir>/<suite>.json`` (metadata, settings, report lines, rows) and ``<out_dir>/<suite>.csv``."""
    os.makedirs(out_dir, exist_ok=True)
    json_path = os.path.join(out_dir, f"{suite.name}.json")
    csv_path = os.path.join(out_dir, f"{suite.name}.csv")
    clean_rows = [{k: _clean(v) for k, v in r.items()} for r in rows]
    doc = dict(meta)
    doc["report"] = list(report or [])
    doc["columns"] = _columns(rows)
    doc["rows"] = clean_rows
    write_atomic(json_path, json.dumps(doc, indent=1, default=str) + "\n")
    cols = list(CSV_META_KEYS) + [c for c in _columns(rows) if c not in CSV_META_KEYS]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols)
    w.writeheader()
    for r in clean_rows:
        full = {k: meta.get(k) for k in CSV_META_KEYS}
        full.update(r)
        w.writerow({k: "" if full.get(k) is None else full.get(k) for k in cols})
    write_atomic(csv_path, buf.getvalue())
    return json_path, csv_path


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else ""
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        if v == 0.0:
            return "0"
        a = abs(v)
        if a >= 1e5 or a < 1e-3:
            return f"{v:.2e}"
        if a >= 100:
            return f"{v:.0f}"
        return f"{v:.3g}"
    return str(v)


def format_table(rows: list[dict], columns: tuple[str, ...] | list[str] = ()) -> str:
    """A plain-text table (Markdown pipe syntax, so that it pastes into BENCHMARKS.md as it is)."""
    cols = [c for c in (columns or _columns(rows)) if any(c in r for r in rows)]
    cells = [[_fmt(r.get(c)) for c in cols] for r in rows]
    widths = [max([len(c)] + [len(row[i]) for row in cells]) for i, c in enumerate(cols)]
    line = lambda items: "| " + " | ".join(s.rjust(w) for s, w in zip(items, widths)) + " |"
    out = [line(cols), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(row) for row in cells]
    return "\n".join(out)


# -- the command ----------------------------------------------------------------------------------


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("bench", help="run a benchmark suite: speed against error, scaling, launch overhead")
    p.add_argument("suite", nargs="?", help="suite to run (see --list)")
    p.add_argument("--list", action="store_true", help="name the suites and stop")
    p.add_argument("--device", help="cpu, cuda or cuda:N (default: Warp's default device)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"folder of the result files (default {DEFAULT_OUT})")
    p.add_argument("--plot", action="store_true", help="also write PNG charts (needs matplotlib)")
    p.add_argument("--quick", action="store_true", help="a shorter version of the suite")
    p.set_defaults(handler=cmd_bench)


def cmd_bench(args) -> int:
    suites = load_suites()
    if args.list:
        for name, s in suites.items():
            print(f"{name}\t{s.description}")
        return 0
    if not args.suite:
        raise InputError("bench: name a suite (see 'airmesh bench --list')")
    suite = suites.get(args.suite)
    if suite is None:
        raise InputError(f"bench: unknown suite '{args.suite}'; choose one of {', '.join(suites)}")
    if args.plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise InputError("--plot needs matplotlib, which is not installed (pip install matplotlib)") from None
    device = resolve_device(args.device)
    command = f"airmesh bench {suite.name} --device {device.alias}" + (" --quick" if args.quick else "")
    meta = run_metadata(suite, device, args.quick, command)
    print(f"suite {suite.name} on {meta['device']} ({meta['device_name']}), warp {meta['warp_version']}, commit {meta['git_commit']}", file=sys.stderr)
    rows = suite.run(device.alias, args.quick)
    print(format_table(rows, suite.columns))
    report = suite.report(rows) if suite.report else []
    for line in report:
        print(line)
    json_path, csv_path = write_results(args.out, suite, meta, rows, report)
    print(f"wrote {json_path} and {csv_path}", file=sys.stderr)
    if args.plot:
        if suite.plot is None:
            print(f"suite {suite.name} has no charts", file=sys.stderr)
        else:
            import matplotlib

            matplotlib.use("Agg")
            for path in suite.plot(rows, args.out):
                print(f"wrote {path}", file=sys.stderr)
    return 0
