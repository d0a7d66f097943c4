"""Compile every Warp module of the project for CUDA on a machine without a GPU.

    python benchmarks/cuda_compile.py [--arch 90] [--out benchmarks/results/cuda_compile.json]

Warp's wheel carries NVRTC, so `wp.compile_aot_module` builds CUDA binaries (sm_90: H100 and H200) with no
driver. Short CPU runs first instantiate the generic kernels' overloads (the friction and particle passes are
generic over element kinds), covering 2D and 3D, gs (per color and block) and jacobi (scatter and gather),
the device flips, 3D flips and a batch of two. A module that fails to compile is printed with its error and
the script exits 1: a kernel edited since the last GPU run is compiled for the card before device time is
spent on it. What it cannot catch: kernels only a CUDA run instantiates, and anything that fails at launch.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time

import warp as wp

RUNS = [  # (scene, frames, parameters): what instantiates the generic kernels on the CPU
    ("stack_compress_2d", 3, {}),
    ("stack_compress_2d", 3, {"gs_launch": "colors", "remesh_on": "device"}),
    ("pile_2d", 3, {"solver": "jacobi"}),
    ("pile_2d", 3, {"solver": "jacobi", "jacobi_gather": True}),
    ("pile_2d", 3, {"solver": "jacobi", "deterministic": True}),
    ("layers_drop_3d", 2, {"resolution": 8}),
    ("layers_drop_3d", 2, {"resolution": 8, "solver": "jacobi", "jacobi_gather": True}),
    ("layers_drop_3d", 2, {"resolution": 8, "solver": "vgs"}),
    ("layers_slide_3d", 3, {"resolution": 8}),
    ("cloth_on_moving_body_3d", 2, {}),
]


def instantiate() -> None:
    from airmesh_warp.scenes_api import load_scene
    from airmesh_warp.simulation import Simulation

    for name, frames, values in RUNS:
        scene = load_scene(name)
        sim = Simulation(scene, scene.resolve({**values, "frames": frames}), device="cpu")  # a mistyped key raises
        sim.run(frames)
    scene = load_scene("stack_compress_2d")
    batch = Simulation(scene, [scene.resolve({"frames": 2}), scene.resolve({"frames": 2, "density": 2.0})], device="cpu")
    batch.run(2)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arch", type=int, action="append", help="CUDA architectures (default 90)")
    p.add_argument("--out", default="benchmarks/results/cuda_compile.json")
    args = p.parse_args()
    arch = args.arch or [90]
    wp.config.quiet = True
    wp.init()
    instantiate()
    from warp._src.context import user_modules

    rows, failed = [], 0
    with tempfile.TemporaryDirectory() as tmp:
        for name, module in sorted(user_modules.items()):
            if not name.startswith("airmesh_warp"):
                continue
            t0 = time.perf_counter()
            try:
                wp.compile_aot_module(module, arch=arch, module_dir=tmp)
                status = "ok"
            except RuntimeError as exc:
                status = "no kernels" if "No compilable kernels" in str(exc) else f"error: {exc}"
            except Exception as exc:  # the compiler's own errors come as several types
                status = f"error: {type(exc).__name__}: {exc}"
            failed += status.startswith("error")
            rows.append({"module": name, "status": status, "s": round(time.perf_counter() - t0, 2)})
            print(f"{name:45s} {rows[-1]['s']:6.1f} s  {status[:2000]}", flush=True)
    from airmesh_warp.tools.bench import git_commit

    commit = git_commit()
    with open(args.out, "w") as f:
        json.dump({"warp": wp.__version__, "arch": arch, "commit": commit, "modules": rows}, f, indent=1)
    print(f"{len(rows)} modules, {failed} failed to compile for sm_{'/'.join(map(str, arch))}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
