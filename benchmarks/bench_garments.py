"""garment_on_body_3d by size: the conforming air mesh's build time and the simulation's ms per frame, with the
exact intersection check and the inverted-tet count at every frame.

    python benchmarks/bench_garments.py                    # default size (120 frames) and 2x finer (30 frames)
    python benchmarks/bench_garments.py --sizes default --frames 120 --device cpu

``build_s`` is the scene script (mesh checks, start-state check, conforming air), ``air_s`` the conforming air
alone (Delaunay, insertion, flips, cut), ``model_s`` the model (colorings, upload). Prints a table and writes
benchmarks/results/garments.json (one row per size, with machine, commit and date).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time

import warp as wp
from airmesh_warp.tools.bench import git_commit

SIZES = {
    "default": {},
    "fine": {"around": 40, "along": 32, "inner_around": 48, "inner_rings": 36, "outer_around": 36, "outer_rings": 30},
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
        "size": size, "particles": model.num_particles, "air_tets": model.air.count, "build_s": round(build_s, 3),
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
        frames = args.frames or (120 if size == "default" else 30)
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
