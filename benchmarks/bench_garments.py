"""garment_on_body_3d by size: the conforming air mesh's build time and the simulation's ms per frame, with the
exact intersection check and the inverted-tet count at every frame.

    python benchmarks/bench_garments.py                    # default size (120 frames) and 2x finer (30 frames)
    python benchmarks/bench_garments.py --sizes default --frames 120 --device cpu
    python benchmarks/bench_garments.py --sizes default,thin_bend --frames 120

``build_s`` is the scene script (mesh checks, start-state check, the shell outside the outer garment, conforming
air), ``air_s`` the conforming air alone (Delaunay, insertion, flips, cut), ``model_s`` the model (colorings, upload). Prints a table and writes
benchmarks/results/garments.json (one row per size, with machine, commit and date).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time

import numpy as np
import warp as wp
from airmesh_warp.tools.bench import git_commit

SIZES = {
    "default": {},
    "fine": {"around": 40, "along": 32, "inner_around": 48, "inner_rings": 36, "outer_around": 36, "outer_rings": 30},
    # the default size at 2 / 2 mm gaps and the 60-degree bend: the outer sleeve folds onto itself in the elbow's
    # crease, outside the outermost garment (clean only with the shell of air there: docs/LIMITS.md)
    "thin_bend": {"gap": 0.002, "outer_gap": 0.002, "bend": 60.0, "period": 1.0},
}


def measure(size: str, frames: int, device: str) -> dict:
    from airmesh_warp import Simulation
    from airmesh_warp.geometry.conforming_air import Surface, conforming_air
    from airmesh_warp.scenes.garment_on_body_3d import SCENE

    values = SCENE.resolve({**SIZES[size], "frames": frames})
    t = time.perf_counter()
    builder = SCENE.builder(values)
    build_s = time.perf_counter() - t
    # the conforming air alone, again on the builder's surfaces
    surfaces = [Surface(o.name, o.start, o.count, o.start + o.faces.astype("int64"), o in builder.objects)
                for o in list(builder.objects) + list(builder.colliders)]
    surfaces += [Surface("shell", int(ids[0]), len(ids), np.zeros((0, 3), np.int64), True, air_only=True) for ids, _ in builder.air_points]
    t = time.perf_counter()
    conforming_air(builder.arrays()[0], surfaces, values["margin"])
    air_s = time.perf_counter() - t
    t = time.perf_counter()
    model = builder.finalize(device, min_area_fraction=values["min_area_fraction"])
    model_s = time.perf_counter() - t
    sim = Simulation(SCENE, values, device=device, model=model)
    inverted = intersections = substeps = 0
    t = time.perf_counter()
    for _ in range(frames):
        m = sim.step_frame()
        inverted = max(inverted, m.inverted)
        intersections += m.intersections
        substeps += m.substeps
    wall = time.perf_counter() - t
    return {
        "size": size, "particles": model.num_particles, "shell_points": len(model.air_points), "air_tets": model.air.count, "build_s": round(build_s, 3),
        "air_s": round(air_s, 3), "model_s": round(model_s, 3), "frames": frames,
        "ms_per_frame": round(1000.0 * wall / frames, 1), "substeps_mean": round(substeps / frames, 1),
        "max_inverted": inverted, "intersections": intersections,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="default,fine")
    parser.add_argument("--frames", type=int, default=None, help="frames per size (default: 120, fine: 30)")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    rows = []
    for size in args.sizes.split(","):
        frames = args.frames or (30 if size == "fine" else 120)
        rows.append(measure(size, frames, args.device))
        print(rows[-1], flush=True)
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |\n|" + " --- |" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")
    commit = git_commit()
    out = {"machine": platform.machine(), "cpus": os.cpu_count(), "device": args.device, "commit": commit,
           "date": datetime.date.today().isoformat(), "rows": rows}
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "garments.json")
    with open(path, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
