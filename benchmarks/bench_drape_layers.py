"""How far a cloth hangs over the ball of scenes/data/drape_on_ball.toml alone and under a second cloth, and what
holds the two up: the scene files' defaults against less contact friction, no friction between the cloths, Coulomb
friction between them (object_friction) instead of the viscous air_friction, and 3D flips once a frame or every substep. Exact intersection check and inverted-tet count every frame; configurations
alternated over rounds (ms per frame: medians and best).

    python benchmarks/bench_drape_layers.py                      # 90 frames, 3 rounds
    python benchmarks/bench_drape_layers.py --frames 120 --rounds 1 --configs default,flips_frame
    python benchmarks/bench_drape_layers.py --interleave --configs default,object_0.3_air_0.3 --out /tmp/cost.json

The two-cloth drape: the shipped 16 x 16 cloth (0.6 m, y = 0.15 m) under a 13 x 13 one (0.5 m, y = 0.18 m) turned
by --turns radians about +Y. Per run: the under cloth's lowest point, its edge's mean height (the hem: steadier
than the lowest point, which depends on which corner swings down), the highest point of each cloth, and how far
the over cloth's centre drifted across (sliding off the ball). Writes benchmarks/results/drape_layers.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import tempfile

import numpy as np
from airmesh_warp.tools.bench import git_commit
from bench_air_margin import run_checked

FLIPS = {"quality_floor": 0.02, "flip_quality": 0.3}
CONFIGS = {
    "default": {},
    "air_friction_0.1": {"air_friction": 0.1},
    "air_friction_0": {"air_friction": 0.0},
    "object_friction_0.3": {"air_friction": 0.0, "object_friction": 0.3},  # Coulomb between the cloths instead of viscous
    "object_friction_0.5": {"air_friction": 0.0, "object_friction": 0.5},
    "object_0.5_air_0.1": {"air_friction": 0.1, "object_friction": 0.5},
    "object_0.3_air_0.3": {"object_friction": 0.3},  # the default's viscous pull as well: what the Coulomb part costs
    "no_layer_friction": {},  # the default, the cloths' air counted as one object's by the friction (below)
    "flips_frame": {"remesh_interval": 8, **FLIPS},  # 8 substeps: once a frame
    "flips_substep": {"remesh_interval": 1, **FLIPS},
}


def _data(name: str) -> str:
    import airmesh_warp.scenes as scenes

    return os.path.join(os.path.dirname(scenes.__file__), "data", name)


def two_cloth_file(directory: str, turn: float) -> str:
    """A scene file of the shipped cloth and ball with a smaller cloth above, turned ``turn`` rad (no margin)."""
    import meshio

    n = 13
    xs = np.linspace(-0.25, 0.25, n)
    gx, gz = np.meshgrid(xs, xs)
    c, s = np.cos(turn), np.sin(turn)
    points = np.c_[c * gx.ravel() - s * gz.ravel(), np.full(n * n, 0.18), s * gx.ravel() + c * gz.ravel()]
    a = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    meshio.write_points_cells(os.path.join(directory, f"over_{turn}.obj"), points, [("triangle", np.concatenate([np.c_[a, a + 1, a + n], np.c_[a + 1, a + n + 1, a + n]]))])
    path = os.path.join(directory, f"two_cloths_{turn}.toml")
    with open(path, "w") as f:
        f.write(f'name = "two_cloths"\ndimension = 3\n[[cloth]]\nname = "under"\nmesh = "{_data("drape_cloth.obj")}"\n'
                f'[[cloth]]\nname = "over"\nmesh = "over_{turn}.obj"\n[[collider]]\nname = "ball"\nmesh = "{_data("drape_ball.obj")}"\n')
    return path


def _hem(n: int) -> np.ndarray:
    g = np.arange(n * n).reshape(n, n)
    return np.unique(np.r_[g[0], g[-1], g[:, 0], g[:, -1]])


def measure(scene_name: str, path: str, config: str, frames: int, device: str) -> dict:
    from airmesh_warp import Simulation, load_scene

    scene = load_scene(path)
    sim = Simulation(scene, scene.resolve({"frames": frames, **CONFIGS[config]}), device=device)
    if config == "no_layer_friction":  # the friction (kernels/friction.py) skips air of one owner: the cloths as one
        owner = sim.solver._owner.numpy()
        owner[owner < len(sim.model.objects)] = 0
        sim.solver._owner.assign(owner)
    run = run_checked(sim, frames)
    x = sim.positions()
    objects = sim.model.objects
    under = x[objects[0].indices]
    row = {"scene": scene_name, "config": config, **run,
           "under_lowest": round(float(under[:, 1].min()), 3), "under_hem": round(float(under[_hem(16), 1].mean()), 3),
           "top": [round(float(x[o.indices, 1].max()), 3) for o in objects]}
    if len(objects) > 1:
        row["over_drift"] = round(float(np.linalg.norm(x[objects[1].indices][:, [0, 2]].mean(axis=0))), 3)
    return row


def interleaved(path: str, configs: list[str], frames: int, device: str) -> dict:
    """ms per frame of each config, their frames stepped in turn in one process (A B C A B C ...: a shared
    machine's load then falls on all alike): median and quartiles of the frames' times, the exact check included."""
    import time

    from airmesh_warp import Simulation, load_scene

    scene = load_scene(path)
    sims = {c: Simulation(scene, scene.resolve({"frames": frames, **CONFIGS[c]}), device=device) for c in configs}
    times = {c: [] for c in configs}
    for _ in range(frames):
        for c, sim in sims.items():
            t = time.perf_counter()
            m = sim.step_frame()
            times[c].append(1000.0 * (time.perf_counter() - t))
            assert m.intersections == 0 and m.inverted == 0, (c, m.intersections, m.inverted)
    return {c: [round(float(q), 1) for q in np.percentile(v, [25, 50, 75])] for c, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=90)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--turns", default="0.4,0.6", help="comma-separated: the over cloth's turns [rad]")
    parser.add_argument("--configs", default=",".join(CONFIGS))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "drape_layers.json"))
    parser.add_argument("--interleave", action="store_true", help="only time the configs on the first turn's drape, frames in turn")
    args = parser.parse_args()
    from airmesh_warp.quiet import init_warp_quietly

    init_warp_quietly()
    configs = args.configs.split(",")
    if args.interleave:
        with tempfile.TemporaryDirectory() as tmp:
            turn = args.turns.split(",")[0]
            quartiles = interleaved(two_cloth_file(tmp, float(turn)), configs, args.frames, args.device)
        print(f"two, turned {turn}: ms/frame, frames stepped in turn (25 %, median, 75 %)")
        for c, q in quartiles.items():
            print(f"| {c} | {q[1]} | {q[0]}-{q[2]} |")
        with open(args.out, "w") as f:
            json.dump({"benchmark": "drape_layers interleaved", "commit": git_commit(), "turn": float(turn), "frames": args.frames,
                       "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(), "ms_per_frame_quartiles": quartiles}, f, indent=1)
        print(f"wrote {args.out}")
        return
    with tempfile.TemporaryDirectory() as tmp:
        scenes = {"one cloth": _data("drape_on_ball.toml")}
        for turn in args.turns.split(","):
            scenes[f"two, turned {turn}"] = two_cloth_file(tmp, float(turn))
        cases = [(s, c) for s in scenes for c in configs if not (s == "one cloth" and c == "no_layer_friction")]
        runs = {case: [] for case in cases}
        for _ in range(args.rounds):  # alternated: the machine is shared, each round runs every case once
            for s, c in cases:
                runs[s, c].append(measure(s, scenes[s], c, args.frames, args.device))
                print(json.dumps(runs[s, c][-1]), flush=True)
    rows = []
    for rs in runs.values():
        row = dict(rs[-1])  # the motion is the same every round (CPU): the last one's positions
        v = [r["ms_per_frame"] for r in rs]
        row["ms_per_frame"], row["ms_per_frame_best"] = statistics.median(v), min(v)
        row["intersections"], row["max_inverted"] = max(r["intersections"] for r in rs), max(r["max_inverted"] for r in rs)
        rows.append(row)
    keys = ["scene", "config", "ms_per_frame", "ms_per_frame_best", "max_inverted", "intersections", "under_lowest", "under_hem", "top", "over_drift"]
    print("| " + " | ".join(keys) + " |\n|" + " --- |" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r.get(k, "")) for k in keys) + " |")
    result = {"benchmark": "drape_layers", "commit": git_commit(), "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
              "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(), "device": args.device,
              "frames": args.frames, "rounds": args.rounds, "rows": rows, "runs": [r for rs in runs.values() for r in rs]}
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
