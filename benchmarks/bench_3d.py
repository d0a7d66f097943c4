"""Milliseconds per frame of the 3D scenes (solve + metrics + the independent intersection and layer
checks, reported separately), at their default size or at a "catwalk" size. The checks stop at the first
frame with an intersecting pair or a vertex out of layer order (the setting is not robust; the row says when).

    python benchmarks/bench_3d.py                       # every 3D scene at its defaults, on the CPU
    python benchmarks/bench_3d.py --catwalk --device cuda:0 --variants gs,jacobi,jacobi:4x4
    python benchmarks/bench_3d.py --frames 20 --scenes layers_drop_3d
    python benchmarks/bench_3d.py --scenes layers_drop_3d --variants jacobi:8x8+4,jacobi:8x8+4:chebyshev_rho=0.95:chebyshev_start=2

--catwalk: the paper's largest 3D example had about 110k cloth triangles and 320k air tets; here
layers_drop_3d with 28 layers of 44 x 44 (about 104k sheet triangles, 311k tets) stands in for it.
--dancer: the paper's CPU example (47k cloth triangles, 165k air tets, 2 frames/s on one thread): 13 layers
of 45 x 45.
Prints a table and writes benchmarks/results/bench_3d.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import warp as wp

from airmesh_warp.tools.bench import git_commit

CATWALK = {"layers_drop_3d": {"layers": 28, "resolution": 44}}
DANCER = {"layers_drop_3d": {"layers": 13, "resolution": 45}}  # the paper's CPU example: ~47k cloth triangles, ~165k tets


def bench(name: str, overrides: dict, variants: list[dict], frames: int, device: str, check: bool) -> list[dict]:
    """One row per solver variant (solver, substeps, iterations overrides) of one scene, built once."""
    from airmesh_warp.errors import SimulationError
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.simulation import Simulation

    scene = BUILTIN[name]
    rows, model = [], None
    for variant in variants:
        values = scene.resolve({**overrides, **variant, "frames": frames, "check_intersections": False})
        t0 = time.perf_counter()
        sim = Simulation(scene, values, device=device, model=model)
        build_s = time.perf_counter() - t0
        model = sim.model
        sim.step_frame()  # compiles, warms up
        if check:
            sim.exact_checks()  # the first builds the checks' BVH and layer meshes (kept for the run)
        steps, checks, inverted, hits, order, first_bad, substeps_run, diverged = [], [], 0, 0, 0, None, [], None
        for _ in range(frames):
            try:
                m = sim.step_frame()
            except SimulationError:  # non-finite positions: the row says from which frame, and the next variant runs
                diverged = first_bad = sim.frame + 1
                break
            steps.append(m.step_ms)
            substeps_run.append(m.substeps * (2.0 - 0.5**m.retries))  # a retry reruns the frame at twice the substeps
            inverted = max(inverted, m.inverted)
            if check and first_bad is None:  # a tangled state makes the check slow, and one bad frame decides
                t1 = time.perf_counter()  # both checks as a checked frame runs them (record_checks): one read of their counts
                pairs, off = sim.exact_checks()
                hits, order = hits + pairs, order + off
                checks.append((time.perf_counter() - t1) * 1e3)
                if hits or order:
                    first_bad = sim.frame
        sheets = sum(len(o.faces) for o in sim.model.objects if o.faces is not None)
        rows.append({
            "scene": name, "overrides": overrides, "device": str(sim.device), "frames": frames, "solver": values["solver"],
            "particles": sim.model.num_particles, "sheet_triangles": sheets, "air_tets": sim.model.air.count,
            "air_colors": sim.model.air.num_colors, "launches_per_frame": sim.solver.launches_per_substep() * values["substeps"],
            "particle_colors": sim.solver.particle_colors, "substeps": values["substeps"], "iterations": values["iterations"],
            "air_passes": values["air_passes"], "relaxation": values["relaxation"], "build_s": round(build_s, 3),
            "chebyshev": {k: values[k] for k in ("chebyshev_rho", "chebyshev_start", "chebyshev_air")} if values["chebyshev_rho"] > 0.0 else None,
            # the work a frame pays (its retries included): substeps run, air sweeps and object (distance) sweeps
            "substeps_run_per_frame": round(float(np.mean(substeps_run)), 2),
            "air_sweeps_per_frame": round(float(np.mean(substeps_run)) * (values["iterations"] + values["air_passes"]), 1),
            "object_sweeps_per_frame": round(float(np.mean(substeps_run)) * values["iterations"], 1),
            "ms_per_frame": round(float(np.mean(steps)), 3), "ms_per_frame_median": round(float(np.median(steps)), 3),
            "check_ms_per_frame": round(float(np.mean(checks)), 3) if checks else None,
            "max_inverted": inverted, "intersections": hits if check else None, "order_violations": order if check else None,
            "first_bad_frame": first_bad, "diverged_frame": diverged,  # the check stops there: intersections and order count that frame and before
        })
        r = rows[-1]
        r["flips"] = sum(m.flips for m in sim.history)
        if r["flips"] or diverged is not None:  # rescue flips remeshed it, or it is a tangle: the next variant builds its own
            model = None
        print(f"  {name} {label(r)}: {r['ms_per_frame']:.2f} ms/frame, {r['air_sweeps_per_frame']:g} air sweeps "
              f"({r['launches_per_frame']} launches) "
              f"(median {r['ms_per_frame_median']:.2f}), inverted {inverted}, intersections {r['intersections']}, "
              f"first bad frame {first_bad}" + ("" if diverged is None else f", non-finite at frame {diverged}"), flush=True)
    return rows


def label(row: dict) -> str:
    """'jacobi 8x8+4' (with Chebyshev: ' c0.95/2/plain', its rho, start and air passes; ' r1' another relaxation)"""
    c = row["chebyshev"]
    tail = "" if c is None else f" c{c['chebyshev_rho']:g}/{c['chebyshev_start']}/{c['chebyshev_air']}"
    if row.get("relaxation", 1.5) != 1.5:
        tail += f" r{row['relaxation']:g}"
    return f"{row['solver']} {row['substeps']}x{row['iterations']}+{row['air_passes']}{tail}"


def parse_variants(text: str) -> list[dict]:
    """'gs,jacobi:4x4' -> [{"solver": "gs"}, {"solver": "jacobi", "substeps": 4, "iterations": 4}]; 'jacobi:8x8+4'
    also sets air_passes, and further ':KEY=VALUE' parts any parameter ('jacobi:8x8+4:chebyshev_rho=0.9')."""
    out = []
    for item in text.split(","):
        solver, *parts = item.split(":")
        v = {"solver": solver}
        if parts and "=" not in parts[0]:
            steps, _, passes = parts.pop(0).partition("+")
            sub, it = steps.split("x")
            v.update(substeps=int(sub), iterations=int(it))
            if passes:
                v["air_passes"] = int(passes)
        v.update(part.split("=", 1) for part in parts)
        out.append(v)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--catwalk", action="store_true", help="the large size (layers_drop_3d, ~100k triangles, ~300k tets)")
    ap.add_argument("--scenes", default="layers_drop_3d,layers_squeeze_3d,cloth_on_moving_body_3d")
    ap.add_argument("--dancer", action="store_true", help="the paper's CPU size (layers_drop_3d, ~47k triangles)")
    ap.add_argument("--variants", default="gs", help="solver[:SUBSTEPSxITERATIONS],... each on the same built scene")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a scene or solver parameter for every variant")
    ap.add_argument("--no-check", action="store_true", help="skip the per-frame intersection and layer checks")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "bench_3d.json"))
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    preset = CATWALK if args.catwalk else DANCER if args.dancer else {}
    names = list(preset) or args.scenes.split(",")
    variants = parse_variants(args.variants)
    from airmesh_warp.params import parse_set_options

    extra = parse_set_options(args.set)
    rows = [r for n in names for r in bench(n, {**preset.get(n, {}), **extra}, variants, args.frames, args.device, not args.no_check)]
    head = (f"{'scene':26} {'setting':32} {'particles':>9} {'triangles':>9} {'tets':>8} {'ms/frame':>9} {'check ms':>9} {'air sw':>7} "
            f"{'inv':>4} {'isect':>6} {'order':>6}")
    print(head)
    for r in rows:
        chk = "-" if r["check_ms_per_frame"] is None else f"{r['check_ms_per_frame']:.1f}"
        print(f"{r['scene']:26} {label(r):32} {r['particles']:9d} {r['sheet_triangles']:9d} {r['air_tets']:8d} {r['ms_per_frame']:9.1f} {chk:>9} "
              f"{r['air_sweeps_per_frame']:7g} "
              f"{r['max_inverted']:4d} {str(r['intersections']):>6} {str(r['order_violations']):>6}")
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    result = {"machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "processor": platform.processor()},
              "warp": wp.config.version, "commit": git_commit(),
              "device_name": wp.get_device(args.device).name, "catwalk": args.catwalk, "dancer": args.dancer, "rows": rows}
    if os.path.exists(args.out):
        with open(args.out) as f:
            old = json.load(f)
        runs = old.get("runs", []) if isinstance(old, dict) else []
    else:
        runs = []
    runs = [r for r in runs if not (r["catwalk"] == args.catwalk and r.get("dancer", False) == args.dancer and r["rows"] and r["rows"][0]["device"] == rows[0]["device"])]
    runs.append(result)
    with open(args.out, "w") as f:
        json.dump({"runs": runs}, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
