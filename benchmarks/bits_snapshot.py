"""Bit-identity of a change: record five scenes' CPU results, then compare two records.

    python benchmarks/bits_snapshot.py record OUT.npz [--set remesh_on=device]
    python benchmarks/bits_snapshot.py compare OLD.npz NEW.npz

A record holds, per scene, every frame's inverted, intersecting, order-violation and flip counts,
substeps and retries, and the final positions (float32). `compare` says which arrays differ (compare_build.diff)
and exits 1 when any does, so a refactor that claims "same numerics" can be checked exactly.
Run `record` once in a checkout of the old commit (for example a `git worktree`) and once here.
Compare records made on one machine: the same code on another CPU can round differently (Warp compiles its
CPU kernels for the host, and numpy's vector loops differ by instruction set).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

# (scene, frames, parameters): 2D flipping, 2D piles, 3D layers, 3D flips, a garment
SCENES = [
    ("stack_compress_2d", 30, {}),
    ("pile_2d", 30, {}),
    ("mixer_2d", 30, {}),
    ("layers_drop_3d", 12, {}),
    ("layers_slide_3d", 20, {"resolution": 8}),
]


def record(out: str, extra: dict) -> None:
    from airmesh_warp.scenes_api import load_scene
    from airmesh_warp.simulation import Simulation

    arrays = {}
    for name, frames, values in SCENES:
        scene = load_scene(name)
        sim = Simulation(scene, scene.resolve({**values, **extra, "frames": frames}), device="cpu")
        sim.run(frames)
        rows = [(m.inverted, m.intersections, m.order_violations, m.flips, m.substeps, m.retries) for m in sim.history]
        arrays[f"{name}/frames"] = np.asarray(rows, dtype=np.int64)
        arrays[f"{name}/positions"] = np.ascontiguousarray(sim.positions(), dtype=np.float32)
        print(f"{name}: {frames} frames, {sum(r[3] for r in rows)} flips, max inverted {max(r[0] for r in rows)}")
    np.savez(out, **arrays)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    c = sub.add_parser("compare")
    c.add_argument("old")
    c.add_argument("new")
    args = p.parse_args()
    if args.cmd == "compare":
        from compare_build import diff  # benchmarks/compare_build.py: the same array-by-array diff of two .npz

        return diff(args.old, args.new)
    extra = dict(kv.split("=", 1) for kv in args.set)
    record(args.out, extra)
    return 0


if __name__ == "__main__":
    sys.exit(main())
