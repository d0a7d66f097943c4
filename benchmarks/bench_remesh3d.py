"""ms per 3D remesh pass (airmesh_warp.remesh3d.TetRemesher) against the number of air tets.

The mesh: two sheets of one grid a gap apart, layered into prisms (three tets each), the top sheet slid
along x by ``--shift`` cells in ``--steps`` equal steps with one pass per step (the remesher's state
carried, as in a run); reported per size: the median ms of the passes that flipped, of those that found
nothing (the common case in a run: one marking pass and its read-back), flips per pass, and that the mesh
stayed valid (every tet positive by the exact orient3d, every sheet triangle an air face).

    python benchmarks/bench_remesh3d.py [--sizes 3000 30000 300000] [--device cpu]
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
from airmesh_warp.shapes import square_sheet
from airmesh_warp.geometry.tetrahedralize import check_conforming, layered_tets, nonpositive_tets
from airmesh_warp.remesh3d import TetRemesher

HERE = os.path.dirname(os.path.abspath(__file__))


def slab(tets_wanted: int):
    """Two sheets of res x res vertices, 6 (res-1)^2 tets, with res chosen for about tets_wanted."""
    res = max(3, int(round(np.sqrt(tets_wanted / 6.0))) + 1)
    flat, tris = square_sheet((0.0, 0.0, 0.0), 1.0, res)
    n = res * res
    cell = 1.0 / (res - 1)
    pts = np.vstack([flat, flat + np.array([0.0, 0.25 * cell, 0.0])])
    tets = layered_tets([np.arange(n), n + np.arange(n)], tris, pts).astype(np.int64)
    return pts, tets, np.vstack([tris, tris + n]), n, cell


def slid(pts: np.ndarray, n: int, cell: float, shift: float, s: int, steps: int) -> np.ndarray:
    """The slab's positions at step ``s`` of ``steps``: the top sheet moved ``shift`` cells along x (and 0.4 of
    that along z) by the end."""
    p = pts.copy()
    p[n:, 0] += shift * cell * s / steps
    p[n:, 2] += 0.4 * shift * cell * s / steps
    return p


def run(size: int, device, shift: float, steps: int, flip_quality: float) -> dict:
    pts, tets, prot, n, cell = slab(size)
    rem = TetRemesher(tets, prot, device, flip_quality=flip_quality)
    rest = np.einsum("ij,ij->i", np.cross(pts[tets[:, 1]] - pts[tets[:, 0]], pts[tets[:, 2]] - pts[tets[:, 0]]),
                     pts[tets[:, 3]] - pts[tets[:, 0]])
    fraction = np.full(len(tets), 0.05)
    flipped_ms, flipped_cpu_ms, idle_ms, flips = [], [], [], []
    p = pts.copy()
    x = wp.array(p.astype(np.float32), dtype=wp.vec3, device=device)
    rem.remesh(x, rest, fraction)  # warm-up: kernels loaded
    for s in range(1, steps + 1):
        p = slid(pts, n, cell, shift, s, steps)
        x = wp.array(p.astype(np.float32), dtype=wp.vec3, device=device)
        wp.synchronize_device(device)
        t0, c0 = time.perf_counter(), time.process_time()
        r = rem.remesh(x, rest, fraction)
        ms, cpu_ms = (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3
        rest, fraction = r.rest, r.fraction
        (flipped_ms if r.flips else idle_ms).append(ms)
        if r.flips:
            flipped_cpu_ms.append(cpu_ms)
        flips.append(r.flips)
        # one more pass at the same positions finds nothing: the cost of a pass with no flip
        t0 = time.perf_counter()
        r2 = rem.remesh(x, rest, fraction)
        idle_ms.append((time.perf_counter() - t0) * 1e3)
        rest, fraction = r2.rest, r2.fraction
    final = rem.tets
    valid = len(nonpositive_tets(p, final)) == 0 and len(check_conforming(final, prot)) == 0
    return {"air_tets": int(len(tets)), "air_tets_after": int(len(final)), "passes": 2 * steps,
            "ms_per_pass_flipping": float(np.median(flipped_ms)) if flipped_ms else None,
            # this process's CPU time (on a shared machine less disturbed by the others than the wall clock)
            "cpu_ms_per_pass_flipping": float(np.median(flipped_cpu_ms)) if flipped_cpu_ms else None,
            "ms_per_pass_idle": float(np.median(idle_ms)), "flips_per_flipping_pass": float(np.mean([f for f in flips if f] or [0])),
            "flips_total": int(sum(flips)), "valid": bool(valid)}


def add_case_arguments(ap, sizes: list[int], out: str) -> None:
    """The slide's arguments (also compare_remesh3d.py's)."""
    ap.add_argument("--sizes", type=int, nargs="*", default=sizes)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--shift", type=float, default=2.0, help="cells the top sheet slides over the run")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--out", default=os.path.join(HERE, "results", out))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_case_arguments(ap, [3000, 30000, 300000], "remesh3d.json")
    ap.add_argument("--flip-quality", type=float, default=0.3)
    a = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    dev = wp.get_device(a.device)
    rows = []
    print(f"{'air tets':>9} {'after':>9} {'ms/pass flipping':>17} {'ms/pass idle':>13} {'flips/pass':>11} {'valid':>6}")
    for size in a.sizes:
        r = run(size, dev, a.shift, a.steps, a.flip_quality)
        rows.append(r)
        fl = "-" if r["ms_per_pass_flipping"] is None else f"{r['ms_per_pass_flipping']:.2f}"
        print(f"{r['air_tets']:>9} {r['air_tets_after']:>9} {fl:>17} {r['ms_per_pass_idle']:>13.2f} {r['flips_per_flipping_pass']:>11.1f} {str(r['valid']):>6}", flush=True)
    commit = git_commit()
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"device": str(dev), "device_name": dev.name, "warp": wp.config.version, "commit": commit,
                   "host": platform.node(), "date": time.strftime("%Y-%m-%d %H:%M:%S"), "settings": vars(a), "rows": rows}, f, indent=1)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
