"""A solver's frames from one state, reset before each repetition: the cost of its sweeps on equal work, for
comparing two checkouts of a solver whose trajectories differ (a gs run's state, the same in every checkout that
leaves gs alone; remeshing, adaptive substeps and the exact check off; CPU process time, so that a shared
machine's waits do not count).

    python benchmarks/bench_solver_state.py [--solver vgs] [--set KEY=VALUE ...] [--label L]

Run it from each checkout's directory (its own ``airmesh_warp``), alternately; writes
benchmarks/results/solver_state_<label>.json (per scene: min and median ms/frame of the repetitions).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import warp as wp

wp.config.log_level = wp.LOG_WARNING

SCENES = [("pile_2d", {}, 40), ("layers_slide_3d", {"resolution": 8}, 10), ("layers_drop_3d", {"layers": 2, "resolution": 8}, 6)]


def main() -> int:
    from airmesh_warp.scenes_api import load_scene
    from airmesh_warp.simulation import Simulation

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solver", default="vgs")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--label", default="run")
    ap.add_argument("--reps", type=int, default=15)
    args = ap.parse_args()
    extra = dict(kv.split("=", 1) for kv in args.set)
    out = {}
    for name, values, frames in SCENES:
        scene = load_scene(name)
        common = {**values, "adaptive_substeps": False, "remesh_interval": 0, "quality_floor": 0.0, "check_intersections": False}
        ref = Simulation(scene, scene.resolve({**common, "solver": "gs"}), device="cpu")
        for _ in range(frames):
            ref.step_frame()
        sim = Simulation(scene, scene.resolve({**common, **extra, "solver": args.solver}), device="cpu")
        x, v = ref.state.x.numpy(), ref.state.v.numpy()
        reps = []
        for k in range(25 + args.reps):  # the first 25: compiling and the CPU graph's capture (capture_after 24)
            sim.state.x.assign(x)
            sim.state.v.assign(v)
            t0 = time.process_time()
            sim.step_frame()
            if k >= 25:
                reps.append((time.process_time() - t0) * 1000.0)
        out[name] = {"min": round(min(reps), 3), "median": round(statistics.median(reps), 3)}
    print(json.dumps(out))
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", f"solver_state_{args.label}.json")
    with open(path, "w") as f:
        json.dump({"solver": args.solver, "set": extra, "cwd": os.getcwd(), "scenes": out}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
