"""The 2D scenes on this CPU with the flips on the host (remesh_on=host, the CPU's default) and in kernels
(remesh_on=device, CUDA's default), alternated three times in one process: process CPU time per frame over 40
frames after 10, median. Prints a row per scene and writes benchmarks/results/device_flips_cpu.json.

    python benchmarks/bench_device_flips_cpu.py
"""

import json
import os
import time

import numpy as np
import warp as wp

wp.config.quiet = True

from airmesh_warp import Simulation  # noqa: E402
from airmesh_warp.scenes_api import load_scene  # noqa: E402
from airmesh_warp.tools.bench import git_commit  # noqa: E402

SCENES = ("stack_compress_2d", "pile_2d", "box_rotate_2d", "mixer_2d")


def per_frame_ms(scene, where: str) -> tuple[float, dict]:
    """ms per frame, and the run's flips, max inverted and intersecting pairs (the exact check every frame)."""
    sim = Simulation(scene, scene.resolve({"remesh_on": where}), device="cpu")
    for _ in range(10):
        sim.step_frame()
    start = time.process_time()
    for _ in range(40):
        sim.step_frame()
    ms = (time.process_time() - start) / 40 * 1e3
    h = sim.history
    return ms, dict(flips=sum(m.flips for m in h), max_inverted=max(m.inverted for m in h), intersections=sum(max(m.intersections, 0) for m in h))


def main() -> None:
    rows = []
    for name in SCENES:
        scene = load_scene(name)
        times, runs = {"host": [], "device": []}, {}
        for _ in range(3):
            for where in times:
                ms, runs[where] = per_frame_ms(scene, where)
                times[where].append(ms)
        host, device = float(np.median(times["host"])), float(np.median(times["device"]))
        rows.append(dict(scene=name, device="cpu", frames=50, host_ms=round(host, 2), device_ms=round(device, 2), ratio=round(device / host, 2),
                         host_run=runs["host"], device_run=runs["device"]))
        print(rows[-1], flush=True)
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "device_flips_cpu.json")
    with open(out, "w") as f:
        json.dump(dict(commit=git_commit(), cpu_count=os.cpu_count(), rows=rows), f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
