"""The 3D garment scenes run frame by frame: intersecting pairs (the exact check) and inverted air tets at every
frame, substeps a frame and each simulated object's lowest point at the end, to set one checkout's run beside
another's (a change to the conforming air's tets, say).

    python benchmarks/garment_runs.py                                   # the cases below, each at its own frames
    PYTHONPATH=/tmp/old python benchmarks/garment_runs.py --out old.json

Cases: scenes/data/garment_on_body_3d.toml, sleeves_on_blender_arm.toml and drape_on_ball.toml, the built-in
garment_on_body_3d at default (120 frames) and fine (30). Prints one line per case and writes JSON (``--out``).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import warp as wp

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "scenes", "data")
FINE = {"around": 40, "along": 32, "inner_around": 48, "inner_rings": 36, "outer_around": 36, "outer_rings": 30}
CASES = [("garment_on_body_3d.toml", None, {}), ("sleeves_on_blender_arm.toml", None, {}), ("drape_on_ball.toml", None, {}),
         ("builtin default", "builtin", {"frames": 120}), ("builtin fine", "builtin", {**FINE, "frames": 30})]


def run_case(label: str, kind, values: dict, device: str) -> dict:
    from airmesh_warp import Simulation, load_scene
    from airmesh_warp.scenes.garment_on_body_3d import SCENE as GARMENT

    scene = GARMENT if kind == "builtin" else load_scene(os.path.join(DATA, label))
    resolved = scene.resolve(values)
    sim = Simulation(scene, resolved, device=device)
    frames = int(resolved["frames"])
    pairs, inverted, substeps = [], [], []
    t = time.perf_counter()
    for _ in range(frames):
        m = sim.step_frame()
        pairs.append(int(m.intersections))
        inverted.append(int(m.inverted))
        substeps.append(int(m.substeps))
    wall = time.perf_counter() - t
    x = sim.positions()
    lowest = {o.name: round(float(x[o.start : o.start + o.count, 1].min()), 5) for o in sim.model.objects}
    return {"case": label, "frames": frames, "air_tets": int(sim.model.air.count), "intersecting_frames": sum(p > 0 for p in pairs),
            "max_pairs": max(pairs), "inverted_frames": sum(i > 0 for i in inverted), "max_inverted": max(inverted),
            "substeps_mean": round(float(np.mean(substeps)), 2), "substeps_max": max(substeps), "lowest_y": lowest,
            "ms_per_frame": round(1000.0 * wall / frames, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", default=",".join(c[0] for c in CASES), help="comma-separated labels of CASES")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    wanted = set(args.cases.split(","))
    rows = []
    for label, kind, values in CASES:
        if label in wanted:
            rows.append(run_case(label, kind, values, args.device))
            print(rows[-1], flush=True)
    if args.out:
        from airmesh_warp.tools.bench import write_rows_json

        write_rows_json(args.out, args.device, rows)  # with the commit and the device


if __name__ == "__main__":
    main()
