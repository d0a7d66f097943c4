"""The 2D gs substeps as one block launch against one launch per color (gs_launch), over scene sizes.

    python benchmarks/bench_block.py [--device cuda:0] [--frames 30] [--bodies 20,80,320,1280] [--out F]

pile_2d with more bodies in a wider container (the width grows with the square root of the count, so the
pile keeps its height). Per size, both launch modes run the same frames, alternated ``--reps`` times; a row
gives the median step time per frame (solver, remesh, metrics; the exact check is left out of the step and
run on the last frame), the largest color (what the block strides over), the block's threads, and
max |block - colors| of the final positions (0 where the two are bit-identical).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING

from airmesh_warp import Simulation  # noqa: E402
from airmesh_warp.block_solver import largest_color  # noqa: E402
from airmesh_warp.scenes_api import load_scene  # noqa: E402
from airmesh_warp.tools.bench import git_commit  # noqa: E402


def run(bodies: int, mode: str, frames: int, device) -> dict:
    scene = load_scene("pile_2d")
    width = 2.0 * math.sqrt(bodies / 20.0)
    values = scene.resolve({"bodies": bodies, "width": width, "gs_launch": mode, "frames": frames, "check_intersections": False})
    sim = Simulation(scene, values, device=device)
    for _ in range(frames):
        sim.step_frame()
    steps = np.array([m.step_ms for m in sim.history[2:]])  # frames 0-1 compile and capture
    block = sim.solver.block
    return dict(bodies=bodies, gs_launch=mode, particles=sim.model.num_particles, air=sim.model.air.count,
                largest_color=largest_color(sim.model), block_dim=block.block_dim if block is not None else None,
                launches_per_substep=sim.solver.launches_per_substep(), ms_per_frame_median=round(float(np.median(steps)), 3),
                ms_per_frame=round(float(steps.mean()), 3), substeps_mean=round(float(np.mean([m.substeps for m in sim.history[1:]])), 2),
                max_inverted=int(max(m.inverted for m in sim.history)), intersections=int(sim.count_intersections()),
                flips=int(sum(m.flips for m in sim.history)), positions=sim.positions())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--bodies", default="20,80,320,1280")
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    device = wp.get_device(args.device)
    rows = []
    print(f"{'bodies':>6} {'air':>7} {'color':>6} {'mode':>7} {'threads':>7} {'ms/frame':>9} {'inv':>4} {'isect':>5} {'flips':>6} {'|block-colors|':>14}")
    for bodies in (int(b) for b in args.bodies.split(",")):
        for rep in range(args.reps):
            pair = {}
            for mode in ("colors", "block"):
                r = pair[mode] = run(bodies, mode, args.frames, device)
                r["rep"] = rep
            diff = float(np.abs(pair["block"].pop("positions") - pair["colors"].pop("positions")).max())
            for mode in ("colors", "block"):
                r = pair[mode]
                r["max_abs_block_colors"] = diff
                rows.append(r)
                print(f"{bodies:6d} {r['air']:7d} {r['largest_color']:6d} {mode:>7} {str(r['block_dim']):>7} {r['ms_per_frame_median']:9.3f} "
                      f"{r['max_inverted']:4d} {r['intersections']:5d} {r['flips']:6d} {diff:14.3e}", flush=True)
    out = args.out or os.path.join("benchmarks", "results", f"block_{str(device).replace(':', '')}.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    meta = dict(device=str(device), device_name=getattr(device, "name", str(device)), warp=wp.config.version, commit=git_commit(),
                date=time.strftime("%Y-%m-%d"), frames=args.frames)
    with open(out, "w") as f:
        json.dump(dict(meta=meta, rows=rows), f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
