"""Milliseconds per frame of the exact 3D intersection check: the reference path (device broad phase,
every box-overlapping pair decided on the host) against the prefiltered one (certainly-apart pairs
dropped on the device), on positions of layers_drop_3d frames, with the simulation's own ms/frame.

    python benchmarks/bench_check3d.py --catwalk --device cuda:0       # 28 layers of 44 x 44 (~104k triangles)
    python benchmarks/bench_check3d.py --layers 8 --resolution 30      # a smaller stack (the CPU default)

Columns: ``reference`` = find_triangle_intersections(prefilter=False); ``function`` = the default
(prefiltered) call, building its buffers and BVH per call; ``checker`` = a cached
TriangleIntersectionChecker given host positions; ``checker_dev`` = the same given the solver's
device array (what Simulation.count_intersections does); ``checks_dev`` = a checked frame's two checks as the
simulation runs them (checks3d.FrameChecks3D: the triangle pairs and the layer order, one read of their counts),
against the simulation's ms a frame. All report the same pairs (and ``checks_dev`` the order count of
Simulation.count_order_violations).
Prints a table and writes benchmarks/results/bench_check3d.json (one run per device and size).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import warp as wp


def _commit() -> str:
    from airmesh_warp.tools.bench import git_commit

    return git_commit()


def _timed(fn, sync_device):
    wp.synchronize_device(sync_device)
    t0 = time.perf_counter()
    out = fn()
    wp.synchronize_device(sync_device)
    return out, (time.perf_counter() - t0) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--catwalk", action="store_true", help="28 layers of 44 x 44 (the paper's Cat Walk size)")
    ap.add_argument("--layers", type=int, default=8)
    ap.add_argument("--resolution", type=int, default=30)
    ap.add_argument("--frames", type=int, default=4, help="frames measured (each after --every simulated frames)")
    ap.add_argument("--every", type=int, default=10, help="simulated frames between measurements")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "bench_check3d.json"))
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    from airmesh_warp.checks3d import FrameChecks3D
    from airmesh_warp.geometry.intersections3d import TriangleIntersectionChecker, find_triangle_intersections
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.simulation import Simulation

    size = {"layers": 28, "resolution": 44} if args.catwalk else {"layers": args.layers, "resolution": args.resolution}
    scene = BUILTIN["layers_drop_3d"]
    values = scene.resolve({**size, "check_intersections": False})
    t0 = time.perf_counter()
    sim = Simulation(scene, values, device=args.device)
    build_s = time.perf_counter() - t0
    m = sim.model
    tris, owner, dev = m.check_triangles, m.check_triangle_owner, sim.device
    checker = TriangleIntersectionChecker(tris, owner, device=dev)
    checker_dev = TriangleIntersectionChecker(tris, owner, device=dev)
    find_triangle_intersections(sim.positions(), tris, owner, device=dev, prefilter=False)  # compiles
    checker.find(sim.positions())
    checks = FrameChecks3D(m, dev)
    rows = []
    for k in range(args.frames + 1):
        steps = []
        for _ in range(args.every if k else 1):
            steps.append(sim.step_frame().step_ms)
        p = sim.positions()
        ref, t_ref = _timed(lambda: find_triangle_intersections(p, tris, owner, device=dev, prefilter=False), dev)
        fun, t_fun = _timed(lambda: find_triangle_intersections(p, tris, owner, device=dev), dev)
        chk, t_chk = _timed(lambda: checker.find(p), dev)
        chd, t_chd = _timed(lambda: checker_dev.find(sim.state.x), dev)
        (both, order), t_both = _timed(lambda: checks.run(sim.state.x), dev)
        if not all(np.array_equal(ref, x) for x in (fun, chk, chd)) or both != len(ref) or order != sim.count_order_violations():
            raise SystemExit(f"frame {sim.frame}: the paths disagree ({len(ref)}, {len(fun)}, {len(chk)}, {len(chd)}, {both} pairs)")
        if k == 0:
            continue  # the first calls of the cached checkers build their buffers and BVH
        rows.append({"frame": sim.frame, "sim_ms_per_frame": round(float(np.mean(steps)), 2), "reference_ms": round(t_ref, 2),
                     "function_ms": round(t_fun, 2), "checker_ms": round(t_chk, 2), "checker_dev_ms": round(t_chd, 2),
                     "checks_dev_ms": round(t_both, 2), "order_violations": order, "intersections": int(len(ref)), "undecided_pairs": checker_dev.last_undecided})
    print(f"layers_drop_3d {size}: {m.num_particles} particles, {len(tris)} check triangles, device {dev}, build {build_s:.1f} s")
    cols = ["frame", "sim_ms_per_frame", "reference_ms", "function_ms", "checker_ms", "checker_dev_ms", "checks_dev_ms", "intersections",
            "undecided_pairs", "order_violations"]
    print(" ".join(f"{c:>16}" for c in cols))
    for r in rows:
        print(" ".join(f"{r[c]:>16}" for c in cols))
    mean = {c: round(float(np.mean([r[c] for r in rows])), 2) for c in cols[1:7]}
    print("mean", mean)
    result = {"device": str(dev), "device_name": wp.get_device(dev).name, "commit": _commit(), "warp": wp.config.version,
              "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform()}, "size": size,
              "particles": m.num_particles, "check_triangles": len(tris), "build_s": round(build_s, 2), "rows": rows, "mean": mean}
    runs = []
    if os.path.exists(args.out):
        with open(args.out) as f:
            runs = json.load(f).get("runs", [])
    runs = [r for r in runs if not (r["device"] == result["device"] and r["size"] == size)] + [result]
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"runs": runs}, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
