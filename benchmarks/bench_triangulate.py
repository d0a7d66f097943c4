"""Benchmark of the host-side air triangulation (``triangulate_air``).

Two scene families, each at about 1k / 10k / 100k points:

* ``random``: random points in a unit container with a few hundred constrained segments
  (non-overlapping solid boxes with subdivided sides, plus strands);
* ``grid``: a regular grid (every grid square co-circular, every row collinear) with the container on
  the outer grid lines and rectangular solid holes along grid lines.

Run ``python benchmarks/bench_triangulate.py [--sizes 1000 10000 100000] [--repeat 1]``; prints a table
and writes ``benchmarks/results/triangulate.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from airmesh_warp.geometry.triangulate import triangulate_air


class SceneBuilder:
    """Accumulates points and owned segments."""

    def __init__(self):
        self.points: list[tuple[float, float]] = []
        self.segments: list[tuple[int, int]] = []
        self.owner: list[int] = []
        self.names: list[str] = []
        self.closed: list[int] = []

    def add_owner(self, name: str, closed: bool) -> int:
        self.names.append(name)
        if closed:
            self.closed.append(len(self.names) - 1)
        return len(self.names) - 1

    def add_loop(self, pts, name: str) -> None:
        o = self.add_owner(name, True)
        b = len(self.points)
        self.points.extend(map(tuple, pts))
        k = len(pts)
        self.segments.extend((b + i, b + (i + 1) % k) for i in range(k))
        self.owner.extend([o] * k)

    def add_polyline(self, pts, name: str) -> None:
        o = self.add_owner(name, False)
        b = len(self.points)
        self.points.extend(map(tuple, pts))
        self.segments.extend((b + i, b + i + 1) for i in range(len(pts) - 1))
        self.owner.extend([o] * (len(pts) - 1))

    def args(self):
        return (
            np.asarray(self.points, dtype=np.float64),
            np.asarray(self.segments, dtype=np.int64).reshape(-1, 2),
            np.asarray(self.owner, dtype=np.int64),
            self.names,
            self.closed,
        )


def box_loop(x0, y0, x1, y1, per_side=1):
    """Counter-clockwise box outline with each side split into ``per_side`` segments."""
    t = np.arange(per_side) / per_side
    sides = [
        np.stack([x0 + (x1 - x0) * t, np.full(per_side, y0)], 1),
        np.stack([np.full(per_side, x1), y0 + (y1 - y0) * t], 1),
        np.stack([x1 - (x1 - x0) * t, np.full(per_side, y1)], 1),
        np.stack([np.full(per_side, x0), y1 - (y1 - y0) * t], 1),
    ]
    return np.concatenate(sides)


def random_scene(n: int, seed: int = 0, boxes: int = 64, strands: int = 16):
    """Random points in [0, 1]^2 with ``boxes`` solid boxes (8 segments each) and strands."""
    rng = np.random.default_rng(seed)
    sb = SceneBuilder()
    sb.add_loop(box_loop(0.0, 0.0, 1.0, 1.0, 4), "container")
    cells = int(np.ceil(np.sqrt(boxes + strands)))
    h = 1.0 / cells
    solids = []
    for k in range(boxes + strands):
        i, j = divmod(k, cells)
        cx, cy = (i + 0.5) * h, (j + 0.5) * h
        if k < boxes:
            w, v = rng.uniform(0.15, 0.35, 2) * h
            solids.append((cx - w, cy - v, cx + w, cy + v))
            sb.add_loop(box_loop(*solids[-1], 2), f"box_{k}")
        else:
            xs = cx + np.linspace(-0.35, 0.35, 9) * h
            ys = cy + 0.1 * h * np.sin(np.linspace(0, 6, 9))
            sb.add_polyline(np.stack([xs, ys], 1), f"strand_{k}")
    need = max(n - len(sb.points), 0)
    free = []
    while sum(len(f) for f in free) < need:
        p = rng.uniform(0.0, 1.0, (need * 2 + 16, 2))
        inside = np.zeros(len(p), dtype=bool)
        for x0, y0, x1, y1 in solids:
            inside |= (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
        free.append(p[~inside & (p > 0).all(1) & (p < 1).all(1)])
    sb.points.extend(map(tuple, np.concatenate(free)[:need]))
    return sb.args()


def grid_scene(n: int, holes: int = 9):
    """About ``n`` points on a regular grid of spacing 0.1 with rectangular holes on grid lines."""
    side = max(int(round(np.sqrt(n))), 12)
    sb = SceneBuilder()
    g = 0.1  # not a power of two, so many predicates need the exact fallback
    pts = lambda idx: [(i * g, j * g) for i, j in idx]  # noqa: E731
    last = side - 1
    ring = [(i, 0) for i in range(last)] + [(last, j) for j in range(last)]
    ring += [(last - i, last) for i in range(last)] + [(0, last - j) for j in range(last)]
    sb.add_loop(pts(ring), "container")
    removed = set(ring)
    k = int(np.sqrt(holes))
    cell = side // (k + 1)
    for a in range(k):
        for b in range(k):
            i0, j0 = (a + 1) * cell - cell // 4, (b + 1) * cell - cell // 4
            i1, j1 = i0 + max(cell // 3, 2), j0 + max(cell // 4, 2)
            loop = [(i, j0) for i in range(i0, i1)] + [(i1, j) for j in range(j0, j1)]
            loop += [(i, j1) for i in range(i1, i0, -1)] + [(i0, j) for j in range(j1, j0, -1)]
            sb.add_loop(pts(loop), f"hole_{a}_{b}")
            removed.update((i, j) for i in range(i0, i1 + 1) for j in range(j0, j1 + 1))
    sb.points.extend(pts([(i, j) for i in range(side) for j in range(side) if (i, j) not in removed]))
    return sb.args()


def run(sizes, repeat: int):
    rows = []
    for family, make in (("random", random_scene), ("grid", grid_scene)):
        for n in sizes:
            args = make(n)
            best = float("inf")
            for _ in range(repeat):
                t0 = time.perf_counter()
                tri = triangulate_air(*args)
                best = min(best, time.perf_counter() - t0)
            rows.append(
                {
                    "scene": family,
                    "points": int(len(args[0])),
                    "segments": int(len(args[1])),
                    "air_triangles": int(len(tri.triangles)),
                    "seconds": round(best, 4),
                    "points_per_second": int(len(args[0]) / best),
                }
            )
            r = rows[-1]
            print(
                f"{r['scene']:>7} {r['points']:>8} {r['segments']:>6} {r['air_triangles']:>9} "
                f"{r['seconds']:>9.3f} {r['points_per_second']:>10}",
                flush=True,
            )
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "triangulate.json"))
    a = ap.parse_args()
    print(f"{'scene':>7} {'points':>8} {'segs':>6} {'air tris':>9} {'seconds':>9} {'points/s':>10}")
    rows = run(a.sizes, a.repeat)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"python": platform.python_version(), "machine": platform.machine(), "processor": platform.processor()}
    out.write_text(json.dumps({"meta": meta, "results": rows}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
