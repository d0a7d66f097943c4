"""Seconds to build scenes (scene script + ``finalize``: air mesh, checks, colorings, upload) by size.

    python benchmarks/bench_build.py                      # small, dancer, catwalk
    python benchmarks/bench_build.py --sizes all          # also the 1M-element scaling scenes (2D and 3D)
    python benchmarks/bench_build.py --sizes catwalk,scaling_3d_1m --label after

Sizes: ``small`` (layers_drop_3d and pile_2d at their defaults), ``dancer`` and ``catwalk`` (bench_3d's
settings), ``scaling_3d_1m`` (``airmesh bench scaling_3d``'s 1M-tet sheets) and ``scaling_2d_1m`` (``airmesh
bench scaling``'s grid of bodies at 1M air triangles; ``scaling_2d``: the same at 50k, 100k and 200k). ``scene_s`` is the scene script, ``finalize_s`` the
model (the part ``Simulation`` adds is the solver set-up, ``sim_s``: a Simulation given that model, which
runs the scene script again). Each case is built ``--repeat`` times; the table shows the fastest build and the
first. A 2D geometry of up to 200k air triangles built again reuses its triangulation and colorings (array_memo.py):
time those with ``--repeat 1``. Prints a table and adds a run (machine, commit, date) to
benchmarks/results/bench_build.json, replacing an earlier run of the same commit, label and device.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time

import warp as wp

SIZES = ("small", "dancer", "catwalk", "scaling_3d_1m", "scaling_2d", "scaling_2d_1m")


def cases(size: str) -> list[tuple[str, object, dict]]:
    """(label, SceneDef, overrides) of one size."""
    from airmesh_warp.tools import bench_suites as bs
    from airmesh_warp.tools.bench_scaling import AIR_TRIANGLES_PER_BODY
    from airmesh_warp.scenes import BUILTIN

    drop = BUILTIN["layers_drop_3d"]
    if size == "small":
        return [("layers_drop_3d", drop, {}), ("pile_2d", BUILTIN["pile_2d"], {})]
    if size in ("dancer", "catwalk"):
        from bench_3d import CATWALK, DANCER

        return [(f"layers_drop_3d {size}", drop, (DANCER if size == "dancer" else CATWALK)["layers_drop_3d"])]
    if size == "scaling_3d_1m":
        layers, res = bs.SHEET_GRIDS[1_000_000]
        return [("layers_drop_3d 1M tets", drop, {"layers": layers, "resolution": res})]
    if size == "scaling_2d_1m":
        return [("bench_grid_2d 1M tris", bs.BODY_GRID, {"bodies": round(1_000_000 / AIR_TRIANGLES_PER_BODY)})]
    if size == "scaling_2d":
        return [(f"bench_grid_2d {t // 1000}k tris", bs.BODY_GRID, {"bodies": round(t / AIR_TRIANGLES_PER_BODY)})
                for t in (50_000, 100_000, 200_000)]
    raise SystemExit(f"unknown size '{size}' (one of {', '.join(SIZES)})")


def bench(label: str, scene, overrides: dict, device: str, repeat: int) -> dict:
    """Times of the fastest of ``repeat`` builds (the first one also pays for the process's first touch of
    its memory, which on a fresh VM can be a second or more: ``first_build_s``)."""
    from airmesh_warp.params import air_minimum
    from airmesh_warp.simulation import Simulation

    values = scene.resolve({**overrides, "check_intersections": False})
    runs = []
    for _ in range(repeat):
        model = None  # let the previous model go first
        t0 = time.perf_counter()
        builder = scene.build(values)
        t1 = time.perf_counter()
        model = builder.finalize(device, **air_minimum(values))
        t2 = time.perf_counter()
        Simulation(scene, values, device=device, model=model)
        t3 = time.perf_counter()
        runs.append((t1 - t0, t2 - t1, t3 - t2))
    scene_s, finalize_s, sim_s = min(runs, key=lambda r: r[0] + r[1])
    dist = model.distances
    row = {
        "case": label, "scene": scene.name, "overrides": overrides, "device": str(model.device),
        "particles": model.num_particles, "air_elements": model.air.count, "air_colors": model.air.num_colors,
        "distances": dist.count if dist is not None else 0, "distance_colors": dist.num_colors if dist is not None else 0,
        "scene_s": round(scene_s, 3), "finalize_s": round(finalize_s, 3), "build_s": round(scene_s + finalize_s, 3),
        "sim_s": round(sim_s, 3), "repeat": repeat, "first_build_s": round(runs[0][0] + runs[0][1], 3),
    }
    print(f"  {label}: build {row['build_s']:.2f} s (scene {row['scene_s']:.2f}, finalize {row['finalize_s']:.2f}; "
          f"first of {repeat}: {row['first_build_s']:.2f}), Simulation {row['sim_s']:.2f} s", flush=True)
    return row


def main() -> None:
    from airmesh_warp.tools.bench import git_commit

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="small,dancer,catwalk", help=f"comma separated, or 'all': {', '.join(SIZES)}")
    ap.add_argument("--repeat", type=int, default=3, help="builds per case; the table shows the fastest")
    ap.add_argument("--label", default="", help="a name for this run in the JSON (e.g. before / after)")
    ap.add_argument("--commit", default=None, help="the commit measured, when not this checkout's (default: git rev-parse)")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "bench_build.json"))
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    sizes = SIZES if args.sizes == "all" else args.sizes.split(",")
    rows = []
    for size in sizes:
        for label, scene, overrides in cases(size):
            rows.append({"size": size, **bench(label, scene, overrides, args.device, args.repeat)})
    print(f"{'case':28} {'particles':>9} {'air':>9} {'colors':>6} {'distances':>9} {'scene s':>8} {'finalize s':>10} {'build s':>8} {'first s':>8} {'sim s':>6}")
    for r in rows:
        print(f"{r['case']:28} {r['particles']:9d} {r['air_elements']:9d} {r['air_colors']:6d} {r['distances']:9d} "
              f"{r['scene_s']:8.2f} {r['finalize_s']:10.2f} {r['build_s']:8.2f} {r['first_build_s']:8.2f} {r['sim_s']:6.2f}")
    run = {
        "label": args.label, "commit": args.commit or git_commit(), "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "device": rows[0]["device"] if rows else args.device,
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "processor": platform.processor()},
        "warp": wp.config.version, "rows": rows,
    }
    runs = []
    if os.path.exists(args.out):
        with open(args.out) as f:
            runs = json.load(f).get("runs", [])
    runs = [r for r in runs if (r["commit"], r["label"], r["device"]) != (run["commit"], run["label"], run["device"])]
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"runs": runs + [run]}, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
