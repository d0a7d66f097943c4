"""CUDA against the CPU, and CUDA against itself: correctness and determinism of every built-in scene.

    python benchmarks/cuda_check.py --write-cpu-reference   # on a machine with Warp's CPU backend
    python benchmarks/cuda_check.py --device cuda:0         # reads that reference where it exists

(The GPU machines' staged Warp has no CPU compiler, so the CPU half is run here and carried there.)

For each scene and solver (gs, jacobi; in 2D gs also with the device flips, remesh_on=device, in the block launch
that CUDA picks and with gs_launch=colors) it runs the same frames on the CPU and twice on the GPU, and once
more on the GPU with graphs off. Reported per row: max |cpu - gpu| over all particles, whether two GPU
runs are bit-identical, whether the graph and no-graph GPU runs are, the max inverted air elements, the
intersections at the last frame (the independent check) and the flips. Prints a table, writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import warp as wp

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
SMALL_3D = {"layers_drop_3d": {"resolution": 12}, "layers_squeeze_3d": {"resolution": 12}, "cloth_on_moving_body_3d": {"around": 16, "along": 8}}


def run(scene, overrides: dict, frames: int, device: str, use_graph: bool = True):
    from airmesh_warp.simulation import Simulation

    values = scene.resolve({**overrides, "frames": frames, "check_intersections": False})
    sim = Simulation(scene, values, device=device)
    sim.solver.settings.use_graph = use_graph
    inverted, flips = 0, 0
    t0 = time.perf_counter()
    for _ in range(frames):
        m = sim.step_frame()
        inverted, flips = max(inverted, m.inverted), flips + m.flips
    ms = (time.perf_counter() - t0) * 1e3 / frames
    return sim.positions(), {"frames": frames, "ms_per_frame": round(ms, 3), "max_inverted": inverted, "flips": flips,
                             "intersections": sim.count_intersections()}


def main() -> None:
    from airmesh_warp import list_scenes

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--frames-3d", type=int, default=20)
    ap.add_argument("--cpu-reference", default=os.path.join(RESULTS, "cuda_check_cpu.npz"))
    ap.add_argument("--write-cpu-reference", action="store_true", help="run the CPU half only and write it to --cpu-reference")
    ap.add_argument("--out", default=os.path.join(RESULTS, "cuda_check.json"))
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    reference = {}
    if not args.write_cpu_reference and os.path.exists(args.cpu_reference):
        with np.load(args.cpu_reference) as f:
            reference = {k: f[k] for k in f.files}
        cpu_metrics = json.loads(str(reference.pop("metrics")))
    rows, written, written_metrics = [], {}, {}
    print(f"{'scene':26} {'solver':16} {'max|cpu-gpu|':>12} {'gpu=gpu':>8} {'graph=no':>8} {'cpu ms':>8} {'gpu ms':>8} {'inv':>4} {'isect':>5} {'flips':>6}", flush=True)
    for scene in list_scenes():
        overrides = SMALL_3D.get(scene.name, {})
        frames = args.frames_3d if scene.dimension == 3 else args.frames
        # 2D gs twice: the host remesher (the CPU's default) and the device flips (CUDA's), each against the CPU run of the same
        variants = [("gs", {"solver": "gs", "remesh_on": "host"})]
        if scene.dimension == 2:
            variants.append(("gs_device_flips", {"solver": "gs", "remesh_on": "device"}))
            # CUDA's default 2D launch is the block (gs_launch=auto); the per-color launches against the same CPU
            # run (on the CPU the two are bit-identical: tests/test_block_solver.py)
            variants.append(("gs_device_flips/colors", {"solver": "gs", "remesh_on": "device", "gs_launch": "colors"}))
        variants.append(("jacobi", {"solver": "jacobi"}))
        for solver, extra in variants:  # solver: the row's label
            o = {**overrides, **extra}
            if args.write_cpu_reference and "/" in solver:
                continue  # its CPU run is the row before the slash
            key = f"{scene.name}/{solver.split('/')[0]}"
            if key in reference and cpu_metrics[key]["frames"] == frames:
                cpu, cpu_m = reference[key], cpu_metrics[key]
            else:
                cpu, cpu_m = run(scene, o, frames, "cpu")
            if args.write_cpu_reference:
                written[key], written_metrics[key] = cpu, cpu_m
                print(f"{key}: {cpu_m}", flush=True)
                continue
            gpu, gpu_m = run(scene, o, frames, args.device)
            again, _ = run(scene, o, frames, args.device)
            plain, _ = run(scene, o, frames, args.device, use_graph=False)
            row = {
                "scene": scene.name, "solver": solver, "frames": frames, "overrides": overrides,
                "max_abs_cpu_gpu": float(np.abs(cpu - gpu).max()),
                "gpu_runs_identical": bool(np.array_equal(gpu, again)), "max_abs_gpu_runs": float(np.abs(gpu - again).max()),
                "graph_equals_no_graph": bool(np.array_equal(gpu, plain)), "max_abs_graph_no_graph": float(np.abs(gpu - plain).max()),
                "cpu": cpu_m, "gpu": gpu_m,
            }
            rows.append(row)
            print(f"{scene.name:26} {solver:16} {row['max_abs_cpu_gpu']:12.3e} {str(row['gpu_runs_identical']):>8} "
                  f"{str(row['graph_equals_no_graph']):>8} {cpu_m['ms_per_frame']:8.2f} {gpu_m['ms_per_frame']:8.2f} "
                  f"{gpu_m['max_inverted']:4d} {gpu_m['intersections']:5d} {gpu_m['flips']:6d}", flush=True)
    if args.write_cpu_reference:
        np.savez_compressed(args.cpu_reference, metrics=json.dumps(written_metrics), **written)
        print(f"wrote {args.cpu_reference}")
        return
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"device": wp.get_device(args.device).name, "warp": wp.config.version, "rows": rows}, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
