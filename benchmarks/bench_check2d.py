"""The 2D exact check's cost: the host's numpy broad phase (find_segment_intersections) against the device
broad phase and certified filter (SegmentIntersectionChecker), on the same positions, alternated.

    python benchmarks/bench_check2d.py [--device cpu|cuda:0] [--frames 30] [--reps 5] [--batch 64]

For each built-in 2D scene (and a batch of ``--batch`` stack_compress_2d replicas) it steps ``--frames``
frames, then times both checks on the final positions (median ms of ``--reps`` calls each, alternated), checks
that they report the same pairs, prints a table and writes benchmarks/results/check2d_<device>.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING

from airmesh_warp import Simulation  # noqa: E402
from airmesh_warp.geometry.intersections import find_segment_intersections  # noqa: E402
from airmesh_warp.replicas import segment_checker  # noqa: E402
from airmesh_warp.scenes_api import load_scene  # noqa: E402
from airmesh_warp.tools.bench import git_commit  # noqa: E402

SCENES = ("stack_compress_2d", "pile_2d", "box_rotate_2d", "mixer_2d")


def _timed(fn, device) -> tuple[float, np.ndarray]:
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    out = fn()
    wp.synchronize_device(device)
    return (time.perf_counter() - t0) * 1e3, out


def measure(sim: Simulation, reps: int) -> dict:
    m = sim.model
    seg = np.asarray(m.check_segments, np.int64).reshape(-1, 2)
    checker = segment_checker(sim)
    group = checker.group if len(sim.replicas) > 1 else None
    host_ms, device_ms = [], []
    for _ in range(reps):
        ms, host = _timed(lambda: find_segment_intersections(sim.state.x.numpy(), seg, m.check_owner, m.thin_owners, group), sim.device)
        host_ms.append(ms)
        ms, dev = _timed(lambda: checker.find(sim.state.x), sim.device)
        device_ms.append(ms)
        if not np.array_equal(host, dev):
            raise SystemExit(f"error: the two checks disagree ({len(host)} against {len(dev)} pairs)")
    return dict(segments=len(seg), pairs=int(len(host)), undecided=checker.last_undecided,
                host_ms=statistics.median(host_ms), device_ms=statistics.median(device_ms))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    rows = []
    runs = [(name, 1) for name in SCENES] + ([("stack_compress_2d", args.batch)] if args.batch > 1 else [])
    for name, replicas in runs:
        scene = load_scene(name)
        values = scene.resolve({})
        sim = Simulation(scene, values if replicas == 1 else [values] * replicas, device=args.device)
        for _ in range(args.frames):
            sim.step_frame()
        row = dict(scene=name, replicas=replicas, device=wp.get_device(args.device).name, frames=args.frames, **measure(sim, args.reps))
        rows.append(row)
        print(f"{name:18s} x{replicas:<3d} {row['segments']:6d} segments  host {row['host_ms']:8.3f} ms  device {row['device_ms']:8.3f} ms"
              f"  ({row['host_ms'] / max(row['device_ms'], 1e-9):.1f}x)  pairs {row['pairs']}  undecided {row['undecided']}")
    out = args.out or os.path.join(os.path.dirname(__file__), "results", f"check2d_{args.device.replace(':', '')}.json")
    with open(out, "w") as f:
        json.dump(dict(commit=git_commit(), host=platform.node(), rows=rows), f, indent=1)
    print("wrote", out)


if __name__ == "__main__":
    main()
