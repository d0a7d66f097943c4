"""bench_remesh3d.py's cases with the 3D remesher of another commit and of the working tree, alternated in one
process (so that both see the same load on a shared machine), and whether both made the same flips.

The other commit's ``airmesh_warp/remesh3d.py`` is loaded on top of the working tree's package (its
relative imports resolve there), so REF must be a commit whose remesh3d.py runs against today's modules.

    python benchmarks/compare_remesh3d.py --ref abdb11b [--sizes 3000 30000] [--repeats 2]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import warp as wp

import bench_remesh3d as bench
from airmesh_warp import remesh3d as current

HERE = os.path.dirname(os.path.abspath(__file__))


def module_at(ref: str):
    """airmesh_warp/remesh3d.py at commit ``ref``, imported as a module of the package."""
    text = subprocess.check_output(["git", "show", f"{ref}:airmesh_warp/remesh3d.py"], cwd=HERE, text=True)
    path = os.path.join(tempfile.mkdtemp(), "remesh3d_ref.py")
    with open(path, "w") as f:
        f.write(text)
    spec = importlib.util.spec_from_file_location("airmesh_warp._remesh3d_ref", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def topology(module, size: int, steps: int, shift: float, device) -> list:
    """The tets after every pass of the bench's slide (two passes a step) with ``module``'s remesher."""
    pts, tets, prot, n, cell = bench.slab(size)
    rem = module.TetRemesher(tets, prot, device, flip_quality=0.3)
    rest = current.six_volumes(pts, tets)
    fraction = np.full(len(tets), 0.05)
    out = []
    for s in range(steps + 1):
        p = pts.copy()
        p[n:, 0] += shift * cell * s / steps
        p[n:, 2] += 0.4 * shift * cell * s / steps
        x = wp.array(p.astype(np.float32), dtype=wp.vec3, device=device)
        for _ in range(2):
            r = rem.remesh(x, rest, fraction)
            rest, fraction = r.rest, r.fraction
            out.append((r.tets.copy(), r.rest.copy()))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", required=True, help="the commit to compare with (its remesh3d.py)")
    ap.add_argument("--repeats", type=int, default=2)
    bench.add_case_arguments(ap, [3000, 30000], "compare_remesh3d.json")
    a = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    dev = wp.get_device(a.device)
    ref = module_at(a.ref)
    rows = []
    print(f"{'air tets':>9} {'run':>4} {'ref flipping':>13} {'new flipping':>13} {'ratio':>6} {'ref idle':>9} {'new idle':>9} {'same flips':>11}")
    for size in a.sizes:
        ta, tb = topology(ref, size, a.steps, a.shift, dev), topology(current, size, a.steps, a.shift, dev)
        same = all(np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) for x, y in zip(ta, tb))
        for rep in range(a.repeats):
            row = {"air_tets": size, "run": rep, "same_flips": bool(same)}
            for name, module in (("ref", ref), ("new", current)):
                bench.TetRemesher = module.TetRemesher
                r = bench.run(size, dev, a.shift, a.steps, 0.3)
                row[name] = r
            f0, f1 = row["ref"]["ms_per_pass_flipping"], row["new"]["ms_per_pass_flipping"]
            rows.append(row)
            print(f"{row['ref']['air_tets']:>9} {rep:>4} {f0:>13.2f} {f1:>13.2f} {f0 / f1:>6.2f} {row['ref']['ms_per_pass_idle']:>9.2f} "
                  f"{row['new']['ms_per_pass_idle']:>9.2f} {str(same):>11}", flush=True)
    commit = subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, text=True).strip()
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"device": str(dev), "ref": a.ref, "commit": commit, "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                   "load_average": os.getloadavg(), "settings": vars(a), "rows": rows}, f, indent=1)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
