"""Benchmark of the geometry core: the exact predicates in their vectorized forms, the triangulation, the
Delaunay tetrahedralization, both intersection checks, and a few frames of a 2D and a 3D scene.

Runs on the tree it imports, so the same script measures an older checkout too (then the 3D predicates
come from its ``predicates3d.py``): ``PYTHONPATH=/path/to/old/tree python benchmarks/bench_geometry_core.py
--out old.json`` against ``python benchmarks/bench_geometry_core.py``; alternate the two runs a few times on
a shared machine and compare the fastest of each (the process CPU time is the steadier). Prints a table
(fastest of ``--repeat`` calls, wall and process CPU time) and writes
JSON (default ``benchmarks/results/geometry_core.json``). Measures, asserts nothing.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import time
from pathlib import Path

import numpy as np
import warp as wp

from airmesh_warp import Simulation, load_scene
from airmesh_warp.geometry import predicates
from airmesh_warp.geometry.intersections import count_segment_intersections
from airmesh_warp.geometry.intersections3d import _decide_pairs
from airmesh_warp.geometry.tetrahedralize import delaunay_tets
from airmesh_warp.geometry.triangulate import triangulate_air

try:  # a tree from before the one predicate module
    from airmesh_warp.geometry import predicates3d as _predicates3d
except ImportError:
    _predicates3d = predicates

_spec = importlib.util.spec_from_file_location("bench_triangulate", Path(__file__).parent / "bench_triangulate.py")
bench_triangulate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench_triangulate)


def fastest(fn, repeat: int) -> tuple[float, float]:
    """The fastest of ``repeat`` calls: wall seconds, and process CPU seconds (steadier on a shared machine)."""
    wall = cpu = float("inf")
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return wall, cpu


def cases(rng):
    """(name, what is counted, thunk) for every measurement."""
    n = 200_000
    a, b, c, d, e = (rng.uniform(0.0, 1.0, (n, 3)) for _ in range(5))
    out = [
        ("orient2d_many", f"{n} rows", lambda: predicates.orient2d_many(a[:, :2], b[:, :2], c[:, :2])),
        ("incircle_many", f"{n} rows", lambda: predicates.incircle_many(a[:, :2], b[:, :2], c[:, :2], d[:, :2])),
        ("orient3d_np", f"{n} rows", lambda: _predicates3d.orient3d_np(a, b, c, d)),
        ("insphere_np", f"{n} rows", lambda: _predicates3d.insphere_np(a, b, c, d, e)),
    ]
    for family in ("random", "grid"):
        args = getattr(bench_triangulate, f"{family}_scene")(10_000)
        out.append((f"triangulate_{family}", "10k points", lambda args=args: triangulate_air(*args)))
    cloud = rng.uniform(0.0, 1.0, (3000, 3))
    out.append(("delaunay_tets", "3000 points", lambda: delaunay_tets(cloud)))
    q = rng.uniform(0.0, 1.0, (20_000, 2))
    pts = np.concatenate([q, q + rng.uniform(-0.01, 0.01, q.shape)])
    segs = np.stack([np.arange(20_000), np.arange(20_000) + 20_000], axis=1)
    out.append(("segment_check_2d", "20k segments", lambda: count_segment_intersections(pts, segs, np.arange(20_000))))
    tri_pts = rng.uniform(0.0, 0.3, (60_000, 3))
    tris = np.arange(60_000).reshape(-1, 3)
    ia, ib = rng.integers(0, 20_000, 40_000), rng.integers(0, 20_000, 40_000)
    out.append(("triangle_pairs_3d", "40k pairs", lambda: _decide_pairs(tri_pts, tris, ia, ib)))
    for name, frames in (("pile_2d", 30), ("layers_drop_3d", 10)):
        scene = load_scene(name)
        sim = Simulation(scene, scene.resolve({}), device="cpu")
        sim.step_frame()  # compiles and loads the kernels

        def run(sim=sim, frames=frames):
            for _ in range(frames):
                sim.step_frame()

        out.append((name, f"{frames} frames", run))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "geometry_core.json"))
    args = ap.parse_args()
    wp.config.quiet = True
    rows = []
    print(f"{'case':>20} {'size':>14} {'wall ms':>9} {'cpu ms':>9}")
    for name, size, fn in cases(np.random.default_rng(0)):
        wall, cpu = fastest(fn, args.repeat)
        rows.append({"case": name, "size": size, "ms": round(wall * 1e3, 2), "cpu_ms": round(cpu * 1e3, 2)})
        print(f"{name:>20} {size:>14} {wall * 1e3:9.1f} {cpu * 1e3:9.1f}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"python": platform.python_version(), "machine": platform.machine(), "warp": wp.config.version,
            "tree": str(Path(predicates.__file__).resolve().parents[2])}
    out.write_text(json.dumps({"meta": meta, "results": rows}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
