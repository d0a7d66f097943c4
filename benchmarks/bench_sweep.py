"""Sweep throughput: points per second one at a time, batched (replicas in one model) and in processes.

    python benchmarks/bench_sweep.py [--device cpu|cuda:0] [--points 16] [--frames 30] [--layers 3] [--jobs 2]
                                     [--set KEY=VALUE ...]

The points are stack_compress_2d runs that differ in per-element numbers only (min_area_fraction and the
strips' compliance), so that all of them fit one batch; ``--set`` adds settings to every point (e.g.
``remesh_on=device``: the flips on the device, what CUDA runs by default, on the CPU). Prints a table and writes
benchmarks/results/sweep_<device>.json. Timings are wall clock of run_sweep, after a warm-up that
compiles the kernels; nothing here asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time


def make_spec(folder: str, points: int, frames: int, layers: int, segments: int, gs_launch: str, extra: list[str] = ()) -> str:
    """The sweep's TOML file; ``extra``: more ``[set]`` lines (KEY=VALUE, a string value quoted)."""
    half = max(1, points // 2)
    path = os.path.join(folder, "bench.toml")
    sets = "".join(f'{k.strip()} = {_toml_value(v.strip())}\n' for k, v in (e.split("=", 1) for e in extra))
    with open(path, "w") as f:
        f.write(
            f'scene = "stack_compress_2d"\nframes = {frames}\ncombine = "grid"\n'
            f'[set]\nlayers = {layers}\nsegments = {segments}\ngs_launch = "{gs_launch}"\n{sets}'
            f"[axes]\nmin_area_fraction = {{ start = 1e-4, stop = 1e-2, num = {half}, log = true }}\n"
            f"compliance = [{', '.join(['2e-5', '1e-4'][: max(1, points // half)])}]\n"
        )
    return path


def _toml_value(text: str) -> str:
    """A number or true/false as it is, anything else as a TOML string."""
    try:
        float(text)
        return text
    except ValueError:
        return text if text in ("true", "false") else json.dumps(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--layers", type=int, default=3)
    ap.add_argument("--segments", type=int, default=12)
    ap.add_argument("--jobs", type=int, default=2, help="worker processes for the process rows (0: skip them)")
    ap.add_argument("--gs-launch", default="auto", help="gs_launch of every point (auto, colors, block)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a setting of every point (repeatable)")
    ap.add_argument("--out", default=None, help="result JSON (default benchmarks/results/sweep_<device>.json)")
    args = ap.parse_args()

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from airmesh_warp.tools.bench import git_commit
    from airmesh_warp.tools.sweep import load_sweep, run_sweep

    tmp = tempfile.mkdtemp(prefix="bench_sweep_")
    try:
        if any("=" not in e for e in args.set):
            ap.error("--set takes KEY=VALUE")
        spec = load_sweep(make_spec(tmp, args.points, args.frames, args.layers, args.segments, args.gs_launch, args.set))
        n = len(spec.points)
        run_sweep(spec, os.path.join(tmp, "warm"), device=args.device, batch=n)  # compile every kernel once
        run_sweep(spec, os.path.join(tmp, "warm1"), device=args.device, batch=1)
        modes = [("one at a time", dict(batch=1)), ("batched x4", dict(batch=4)), (f"batched x{n}", dict(batch=n))]
        if args.jobs > 1:
            modes += [(f"{args.jobs} processes", dict(batch=1, jobs=args.jobs)), (f"{args.jobs} processes, batched", dict(batch=n, jobs=args.jobs))]
        rows = []
        for k, (name, kw) in enumerate(modes):
            t0 = time.perf_counter()
            res = run_sweep(spec, os.path.join(tmp, f"m{k}"), device=args.device, **kw)
            wall = time.perf_counter() - t0
            ok = sum(1 for r in res.rows if r["status"] == "ok")
            ms = [r["ms_per_frame"] for r in res.rows if r.get("ms_per_frame") is not None]
            rows.append({"mode": name, "points": n, "ok": ok, "wall_s": wall, "points_per_s": n / wall,
                         "ms_per_point_frame": sum(ms) / len(ms) if ms else None, **kw})
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    base = rows[0]["points_per_s"]
    print(f"sweep throughput on {args.device} ({platform.processor() or platform.machine()}, {os.cpu_count()} cores): "
          f"{n} points of stack_compress_2d, layers={args.layers}, segments={args.segments}, {args.frames} frames, gs_launch={args.gs_launch}"
          + "".join(f", {e}" for e in args.set))
    print(f"{'mode':<28}{'wall_s':>9}{'points/s':>10}{'speedup':>9}{'ms/frame/pt':>13}")
    for r in rows:
        r["speedup"] = r["points_per_s"] / base
        print(f"{r['mode']:<28}{r['wall_s']:>9.2f}{r['points_per_s']:>10.2f}{r['speedup']:>9.2f}{r['ms_per_point_frame']:>13.2f}")
    out = args.out or os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", f"sweep_{args.device.replace(':', '')}.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump({"device": args.device, "commit": git_commit(), "cpu_count": os.cpu_count(), "warp": wp.__version__, "settings": vars(args), "rows": rows}, f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
