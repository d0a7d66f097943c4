"""garment_on_body_3d by size: the conforming air mesh's build time, phase by phase, and the simulation's ms per
frame, with the exact intersection check and the inverted-tet count at every frame.

    python benchmarks/bench_garments.py                    # default (120 frames), fine (30), fine_x2 and fine_x4 (build only)
    python benchmarks/bench_garments.py --sizes default --frames 120 --device cpu
    python benchmarks/bench_garments.py --sizes fine,fine_x2,fine_x4 --frames 0   # builds only
    python benchmarks/bench_garments.py --sizes "" --scene-file scenes/data/drape_on_ball.toml --frames 0 --rounds 3

Sizes: ``default``; ``fine`` (every resolution doubled: 4,370 particles); ``fine_x2`` and ``fine_x4`` (about 2x and
4x the fine size's particles: a real garment on a character has 10k-50k vertices). ``--frames 0`` builds only.
``--scene-file`` (repeatable) adds a 3D scene file's build at its own settings (its row's ``size`` is the file's
name); ``--rounds N`` builds every row N times (one process: the first build loads the modules).

``build_s`` is the scene script (mesh checks, start-state check, conforming air), ``air_s`` the conforming air in it,
split into phases (timed by wrapping conforming_air.py's functions, so the same script times an older checkout):
``delaunay_s`` (the first surface's Delaunay mesh), ``insertion_s`` (the other surfaces' vertices inserted),
``recovery_s`` (their triangles recovered by flips, lookahead included), ``caps_s``, ``slivers_s`` (step 3's
flips), ``margin_s`` (the margin distances), ``rest_s`` (the rest: meshes' set-up, checks, the cut). ``model_s`` is
the model (colorings, upload). Prints a table and writes benchmarks/results/garments.json (or ``--out``).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import platform
import time

import warp as wp
from airmesh_warp.tools.bench import git_commit
try:
    from airmesh_warp.params import air_minimum
except ImportError:  # an older checkout on PYTHONPATH (before air_min_height)
    def air_minimum(values):
        return {"min_area_fraction": values["min_area_fraction"]}

SIZES = {
    "default": {},
    "fine": {"around": 40, "along": 32, "inner_around": 48, "inner_rings": 36, "outer_around": 36, "outer_rings": 30},
    "fine_x2": {"around": 56, "along": 45, "inner_around": 68, "inner_rings": 51, "outer_around": 51, "outer_rings": 42},
    "fine_x4": {"around": 80, "along": 64, "inner_around": 96, "inner_rings": 72, "outer_around": 72, "outer_rings": 60},
}
FRAMES = {"default": 120, "fine": 30}  # larger sizes: build only


def _phases():
    """(phase, owner, attribute): conforming_air.py's steps, and the conforming air as the scene script calls it."""
    from airmesh_warp import garments
    from airmesh_warp.geometry import conforming_air as ca

    return [("delaunay", ca, "delaunay_tets"), ("insertion", ca._InsertionMesh, "insert"), ("recovery", ca, "conform_partially"),
            ("recovery", ca, "_recover_rest"), ("caps", ca, "_flip_caps_away"), ("slivers", ca, "_flip_slivers"),
            ("margin", ca, "_distances"), ("air", garments, "conforming_air")]


@contextlib.contextmanager
def phase_times():
    """Seconds per phase (_phases) of the builds inside the block, by wrapping each function; restored after."""
    phases = _phases()
    seconds = dict.fromkeys([name for name, _, _ in phases], 0.0)
    saved = []

    def timed(name, f):
        def call(*args, **kwargs):
            t = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                seconds[name] += time.perf_counter() - t

        return call

    for name, owner, attr in phases:
        saved.append((owner, attr, getattr(owner, attr)))
        setattr(owner, attr, timed(name, getattr(owner, attr)))
    try:
        yield seconds
    finally:
        for owner, attr, f in reversed(saved):
            setattr(owner, attr, f)


def measure(size: str, frames: int, device: str, scene_file: str | None = None) -> dict:
    """One row: the built-in garment at ``size``, or the scene file ``scene_file`` (``size`` names it)."""
    from airmesh_warp import Simulation, load_scene
    from airmesh_warp.kernels import distance3d
    from airmesh_warp.scenes.garment_on_body_3d import SCENE as GARMENT

    wp.load_module(distance3d, device=wp.get_device())  # the margin kernel loaded before the clock runs
    SCENE = load_scene(scene_file) if scene_file else GARMENT
    values = SCENE.resolve({**SIZES.get(size, {}), "frames": max(frames, 1)})
    t = time.perf_counter()
    with phase_times() as seconds:
        builder = SCENE.builder(values)
    build_s = time.perf_counter() - t
    steps = {f"{name}_s": round(s, 3) for name, s in seconds.items() if name != "air"}
    row = {"size": size, "particles": len(builder.arrays()[0]), "air_tets": sum(len(t) for t in builder.air_tets),
           "build_s": round(build_s, 3), "air_s": round(seconds["air"], 3), **steps,
           "rest_s": round(seconds["air"] - sum(s for name, s in seconds.items() if name != "air"), 3)}
    if frames == 0:
        return row
    t = time.perf_counter()
    model = builder.finalize(device, **air_minimum(values))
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
    return {**row, "air_tets": model.air.count, "model_s": round(model_s, 3), "frames": frames,
            "ms_per_frame": round(1000.0 * wall / frames, 1), "substeps_mean": round(substeps / frames, 1),
            "max_inverted": inverted, "intersections": intersections}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default=",".join(SIZES))
    parser.add_argument("--frames", type=int, default=None, help="frames per size (default: 120, fine: 30, larger: 0 = build only)")
    parser.add_argument("--scene-file", action="append", default=[], help="a 3D scene file to build too (repeatable)")
    parser.add_argument("--rounds", type=int, default=1, help="build (and run) every row this many times")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "garments.json"))
    args = parser.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    rows = []
    cases = [(size, None) for size in args.sizes.split(",") if size] + [(os.path.basename(f), f) for f in args.scene_file]
    for _ in range(args.rounds):
        for size, scene_file in cases:
            frames = args.frames if args.frames is not None else FRAMES.get(size, 0)
            rows.append(measure(size, frames, args.device, scene_file))
            print(rows[-1], flush=True)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    print("| " + " | ".join(keys) + " |\n|" + " --- |" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r.get(k, "")) for k in keys) + " |")
    out = {"machine": platform.machine(), "cpus": os.cpu_count(), "device": args.device, "commit": git_commit(),
           "date": datetime.date.today().isoformat(), "rows": rows}
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
