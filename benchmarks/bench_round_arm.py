"""The conforming air of garment_on_body_3d's arm exactly round (``jitter`` 0), its quads split as the scene
splits them (alternating) and all one way (from their first corner, as Blender's arrive), against the scene's
default (2 % jitter): build time of the conforming air alone, which build made it (exact signs, or ties broken
after the exact one left triangles), tets, minimum quality (paper eq. 4). Alternated, best of ``--repeat``.

    python benchmarks/bench_round_arm.py [--sizes small default] [--repeat 3]

Prints a table and writes benchmarks/results/round_arm.json (machine, commit, date).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time

import numpy as np
from airmesh_warp.tools.bench import git_commit

SIZES = {  # small: the tests' (tests/test_garments.py SMALL)
    "small": {"around": 10, "along": 6, "inner_around": 12, "inner_rings": 8, "outer_around": 10, "outer_rings": 7, "margin": 0.045},
    "default": {},
}
CASES = {"jittered (default)": (0.02, False), "round, alternating": (0.0, False), "round, one way": (0.0, True)}


def surfaces_of(p, one_way: bool):
    from airmesh_warp.geometry.conforming_air import Surface
    from airmesh_warp.scenes.garment_on_body_3d import garment_meshes
    from airmesh_warp.shapes import capsule_surface

    arm, arm_tris, sleeves = garment_meshes(p)
    if one_way:
        arm_tris = capsule_surface((0.0, 0.0, 0.0), p["radius"], p["half_length"], p["around"], p["along"], 4, one_way=True)[1]
    parts = [("arm", arm, arm_tris, False)] + [(name, pts, tris, True) for name, pts, tris in sleeves]
    points, surfaces, start = [], [], 0
    for name, pts, tris, free in parts:
        surfaces.append(Surface(name, start, len(pts), tris + start, free))
        points.append(pts)
        start += len(pts)
    return np.vstack(points), surfaces


def main(argv=None) -> int:
    from airmesh_warp.geometry.conforming_air import conforming_air
    from airmesh_warp.geometry.measures import tet_qualities
    from airmesh_warp.scenes.garment_on_body_3d import SCENE

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=os.path.join(os.path.dirname(__file__), "results", "round_arm.json"))
    args = ap.parse_args(argv)
    rows = []
    for size in args.sizes:
        inputs = {}
        for case, (jitter, one_way) in CASES.items():
            p = SCENE.resolve({**SIZES[size], "jitter": jitter})
            inputs[case] = (p, *surfaces_of(p, one_way))
        best, built = {case: float("inf") for case in CASES}, {}
        for _ in range(args.repeat):  # alternated: the machine's load falls on every case alike
            for case, (p, points, surfaces) in inputs.items():
                t = time.perf_counter()
                built[case] = conforming_air(points, surfaces, p["margin"])
                best[case] = min(best[case], time.perf_counter() - t)
        for case, (p, points, surfaces) in inputs.items():
            air = built[case]
            rows.append({"size": size, "case": case, "air_s": round(best[case], 3), "tie_broken": air.tie_broken,
                         "air_tets": len(air.tets), "min_quality": round(float(tet_qualities(points, air.tets).min()), 4)})
    print(f"{'size':8} {'case':22} {'air_s':>7} {'build':>11} {'air tets':>9} {'min q':>7}")
    for r in rows:
        print(f"{r['size']:8} {r['case']:22} {r['air_s']:7.2f} {'ties broken' if r['tie_broken'] else 'exact':>11} {r['air_tets']:9d} {r['min_quality']:7.3f}")
    commit = git_commit()
    os.makedirs(os.path.dirname(args.json), exist_ok=True)
    with open(args.json, "w", encoding="utf-8") as f:
        json.dump({"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(), "commit": commit,
                   "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
