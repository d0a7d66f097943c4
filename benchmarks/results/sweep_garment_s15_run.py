"""A garment_on_body_3d sweep over collider_friction (points run apart: a batch key) in TREE: points/s (wall clock).

    python benchmarks/results/sweep_garment_s15_run.py TREE POINTS FRAMES
"""
import os, sys, tempfile, time
tree, points, frames = os.path.abspath(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
sys.path[:0] = [tree, os.path.join(tree, "benchmarks")]
from bench_sweep_host import _TreeSubpackages
sys.meta_path.insert(0, _TreeSubpackages())
import warp as wp
wp.config.quiet = True
import airmesh_warp
assert airmesh_warp.__file__.startswith(tree), airmesh_warp.__file__
from airmesh_warp.tools.sweep import load_sweep, run_sweep
with tempfile.TemporaryDirectory() as tmp:
    path = os.path.join(tmp, "sweep.toml")
    with open(path, "w") as f:
        f.write(f'scene = "garment_on_body_3d"\nframes = {frames}\n[axes]\ncollider_friction = {{ start = 0.0, stop = 0.7, num = {points} }}\n')
    t0 = time.perf_counter()
    result = run_sweep(load_sweep(path), os.path.join(tmp, "out"), device="cpu")
    wall = time.perf_counter() - t0
rows = result.rows if hasattr(result, "rows") else result
print(f"{os.path.basename(tree)} {points} points x {frames} frames: {points / wall:.4f} points/s ({wall:.1f} s), statuses {sorted({r['status'] for r in rows})}")
