"""Timings of the 3D air-mesh construction.

    python benchmarks/bench_tetrahedralize.py [--quick]

Layered construction (prism split + exact orientation) for 5 layers x 32^2 vertices and for a
Cat-Walk-sized stack (32 layers x 42^2 vertices: ~108k cloth triangles, ~313k tets); Delaunay
(pure Python Bowyer-Watson, exact predicates) for 1k / 5k / 20k random points. Prints a table and
writes benchmarks/results/tetrahedralize.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from airmesh_warp.geometry.tetrahedralize import check_conforming, delaunay_tets, layered_tets, mesh_report


def grid_stack(n, layers, h, gap):
    x, z = np.meshgrid(np.arange(n) * h, np.arange(n) * h, indexing="ij")
    sheet = np.stack([x.ravel(), np.zeros(n * n), z.ravel()], 1)
    q = np.arange(n * n).reshape(n, n)[:-1, :-1].ravel()
    tris = np.concatenate([np.stack([q, q + n, q + 1], 1), np.stack([q + 1, q + n, q + n + 1], 1)])
    P = np.concatenate([sheet + [0.0, gap * k, 0.0] for k in range(layers)])
    ids = [np.arange(n * n) + n * n * k for k in range(layers)]
    return P, ids, tris


def best_of(fn, repeat):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="skip the 20k-point Delaunay")
    args = ap.parse_args()
    rows = []
    for name, n, layers in (("layered 5 x 32^2", 32, 5), ("layered Cat-Walk 32 x 42^2", 42, 32)):
        P, ids, tris = grid_stack(n, layers, 0.01, 0.004)
        sec, T = best_of(lambda: layered_tets(ids, tris, P), 3)
        all_tris = np.concatenate([ids[k][tris] for k in range(layers)])
        t0 = time.perf_counter()
        ok = mesh_report(P, T)["ok"] and len(check_conforming(T, all_tris)) == 0
        check_s = time.perf_counter() - t0
        rows.append(dict(case=name, points=len(P), cloth_triangles=len(all_tris), tets=len(T), seconds=sec,
                         validate_seconds=check_s, valid=bool(ok)))
    rng = np.random.default_rng(0)
    for npts in (1000, 5000) + (() if args.quick else (20000,)):
        X = rng.random((npts, 3))
        sec, T = best_of(lambda: delaunay_tets(X), 1)
        rows.append(dict(case=f"delaunay {npts // 1000}k random", points=npts, cloth_triangles=0, tets=len(T),
                         seconds=sec, validate_seconds=None, valid=bool(mesh_report(X, T)["ok"])))
    g = np.stack(np.meshgrid(*[np.arange(16.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    sec, T = best_of(lambda: delaunay_tets(g), 1)
    rows.append(dict(case="delaunay 16^3 grid (co-spherical)", points=len(g), cloth_triangles=0, tets=len(T),
                     seconds=sec, validate_seconds=None, valid=bool(mesh_report(g, T)["ok"])))
    print(f"{'case':36s} {'points':>8s} {'cloth tris':>10s} {'tets':>8s} {'seconds':>9s} valid")
    for r in rows:
        print(f"{r['case']:36s} {r['points']:8d} {r['cloth_triangles']:10d} {r['tets']:8d} {r['seconds']:9.3f} {r['valid']}")
    out = Path(__file__).resolve().parent / "results" / "tetrahedralize.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(machine=platform.processor() or platform.machine(), python=platform.python_version(),
                                   rows=rows), indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
