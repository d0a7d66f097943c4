"""Sweep throughput: points per second one at a time, batched (replicas in one model) and in processes.

    python benchmarks/bench_sweep.py [--device cpu|cuda:0] [--points 16] [--frames 30] [--layers 3] [--jobs 2]
                                     [--scene stack_compress_2d|layers_slide_3d] [--resolution 8] [--set KEY=VALUE ...]

The points are stack_compress_2d runs that differ in per-element numbers only (min_area_fraction and the
strips' compliance), so that all of them fit one batch; or (``--scene layers_slide_3d``) runs of the 3D slide,
remeshed by flips of the air tets, over min_area_fraction and quality_floor (the settings a batch may mix);
``--set`` adds settings to every point (e.g. ``remesh_on=device``: the flips on the device, what CUDA runs by
default, on the CPU). Prints a table and writes benchmarks/results/sweep_<device>.json (3D:
sweep3d_<device>.json). Timings are wall clock of run_sweep (the median of ``--rounds``), after a warm-up that
compiles the kernels; nothing here asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import tempfile
import time


def make_spec(folder: str, points: int, frames: int, layers: int, segments: int, gs_launch: str, extra: list[str] = (),
              scene: str = "stack_compress_2d", resolution: int = 8) -> str:
    """The sweep's TOML file; ``extra``: more ``[set]`` lines (KEY=VALUE, a string value quoted)."""
    half = max(1, points // 2)
    path = os.path.join(folder, "bench.toml")
    sets = "".join(f'{k.strip()} = {_toml_value(v.strip())}\n' for k, v in (e.split("=", 1) for e in extra))
    with open(path, "w") as f:
        if scene == "layers_slide_3d":
            f.write(f'scene = "layers_slide_3d"\nframes = {frames}\ncombine = "grid"\n[set]\nresolution = {resolution}\n{sets}'
                    f"[axes]\nmin_area_fraction = {{ start = 0.03, stop = 0.06, num = {half} }}\n"
                    f"quality_floor = [{', '.join(['0.02', '0.05'][: max(1, points // half)])}]\n")
            return path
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
    ap.add_argument("--scene", default="stack_compress_2d", choices=("stack_compress_2d", "layers_slide_3d"))
    ap.add_argument("--resolution", type=int, default=8, help="layers_slide_3d: vertices along a sheet's side")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes for the process rows (0: skip them)")
    ap.add_argument("--gs-launch", default="auto", help="gs_launch of every point (auto, colors, block)")
    ap.add_argument("--rounds", type=int, default=1, help="runs of each mode, in turn; the median wall time is reported")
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
        spec = load_sweep(make_spec(tmp, args.points, args.frames, args.layers, args.segments, args.gs_launch, args.set,
                                   args.scene, args.resolution))
        n = len(spec.points)
        three = args.scene == "layers_slide_3d"
        run_sweep(spec, os.path.join(tmp, "warm"), device=args.device, batch=n)  # compile every kernel once
        run_sweep(spec, os.path.join(tmp, "warm1"), device=args.device, batch=1)
        modes = [("one at a time", dict(batch=1)), ("batched x4", dict(batch=4)), (f"batched x{n}", dict(batch=n))]
        if args.jobs > 1:
            modes += [(f"{args.jobs} processes", dict(batch=1, jobs=args.jobs)), (f"{args.jobs} processes, batched", dict(batch=n, jobs=args.jobs))]
        walls: dict[int, list[float]] = {k: [] for k in range(len(modes))}
        results = {}
        for round_ in range(args.rounds):  # the modes in turn, round after round: a shared machine's load hits each alike
            for k, (name, kw) in enumerate(modes):
                t0 = time.perf_counter()
                results[k] = run_sweep(spec, os.path.join(tmp, f"m{k}_{round_}"), device=args.device, **kw)
                walls[k].append(time.perf_counter() - t0)
        rows = []
        for k, (name, kw) in enumerate(modes):
            res, wall = results[k], statistics.median(walls[k])
            ok = sum(1 for r in res.rows if r["status"] == "ok")
            ms = [r["ms_per_frame"] for r in res.rows if r.get("ms_per_frame") is not None]
            rows.append({"mode": name, "points": n, "ok": ok, "wall_s": wall, "walls_s": walls[k], "points_per_s": n / wall,
                         "ms_per_point_frame": sum(ms) / len(ms) if ms else None, "flips": sum(r.get("flips") or 0 for r in res.rows),
                         "intersections": sum(r.get("intersections") or 0 for r in res.rows),
                         "max_inverted": max((r.get("max_inverted") or 0 for r in res.rows), default=0), **kw})
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    base = rows[0]["points_per_s"]
    print(f"sweep throughput on {args.device} ({platform.processor() or platform.machine()}, {os.cpu_count()} cores): "
          + (f"{n} points of layers_slide_3d, resolution={args.resolution}" if three else
             f"{n} points of stack_compress_2d, layers={args.layers}, segments={args.segments}")
          + f", {args.frames} frames, gs_launch={args.gs_launch}" + "".join(f", {e}" for e in args.set))
    print(f"{'mode':<28}{'wall_s':>9}{'points/s':>10}{'speedup':>9}{'ms/frame/pt':>13}{'flips':>8}{'pairs':>7}{'max_inv':>9}")
    for r in rows:
        r["speedup"] = r["points_per_s"] / base
        print(f"{r['mode']:<28}{r['wall_s']:>9.2f}{r['points_per_s']:>10.2f}{r['speedup']:>9.2f}{r['ms_per_point_frame']:>13.2f}"
              f"{r['flips']:>8}{r['intersections']:>7}{r['max_inverted']:>9}")
    name = f"sweep{'3d' if three else ''}_{args.device.replace(':', '')}.json"
    out = args.out or os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", name)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump({"device": args.device, "commit": git_commit(), "cpu_count": os.cpu_count(), "warp": wp.__version__, "settings": vars(args), "rows": rows}, f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
