"""What the scene files' air margin costs: air tets, build seconds and ms per frame (with the exact intersection
check and the inverted-tet count every frame) of a 3D scene file at its default margin (none given: out to the
farthest collider vertex, air_coverage.default_margin) against explicit ones, alternated over rounds.

    python benchmarks/bench_air_margin.py                                  # drape_on_ball and garment_on_body_3d
    python benchmarks/bench_air_margin.py --scene drape_on_ball --margins default,0.08,10 --rounds 3

Prints a table (medians and best over the rounds) and writes benchmarks/results/air_margin.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import statistics
import time

import numpy as np
from airmesh_warp.tools.bench import git_commit

SCENES = {"drape_on_ball": 60, "garment_on_body_3d": 120}


def _scene_file(name: str, margin: str) -> str:
    """A copy of scenes/data/NAME.toml next to it with [air] margin replaced (``default``: removed)."""
    import airmesh_warp.scenes as scenes

    path = os.path.join(os.path.dirname(scenes.__file__), "data", f"{name}.toml")
    text = re.sub(r"\[air\]\s*\nmargin\s*=\s*\S+\s*\n", "", open(path).read())
    if margin != "default":
        text = text.replace("[parameters]", f"[air]\nmargin = {float(margin)!r}\n\n[parameters]")
    out = os.path.join(os.path.dirname(path), f".bench_margin_{os.getpid()}.toml")
    with open(out, "w") as f:
        f.write(text)
    return out


def measure(name: str, margin: str, frames: int, device: str) -> dict:
    from airmesh_warp import Simulation, load_scene
    from airmesh_warp.params import air_minimum

    path = _scene_file(name, margin)
    try:
        scene = load_scene(path)
        values = scene.resolve({"frames": frames})
        t = time.perf_counter()
        builder = scene.builder(values)
        build_s = time.perf_counter() - t
    finally:
        os.remove(path)
    sim = Simulation(scene, values, device=device, model=builder.finalize(device, **air_minimum(values)))
    run = run_checked(sim, frames)
    cloth = sim.positions()[sim.model.objects[0].indices]
    return {"scene": name, "margin": margin, "margin_m": round(builder.air_margin, 4), "air_tets": sim.model.air.count, "build_s": round(build_s, 3),
            **run, "cloth_y_min": round(float(cloth[:, 1].min()), 4)}


def run_checked(sim, frames: int) -> dict:
    """Steps ``frames`` frames (the exact check and inverted count as the settings say: every frame by default):
    ms per frame, the most inverted tets in a frame, intersecting pairs summed over frames, frames with either."""
    inverted = pairs = bad = 0
    t = time.perf_counter()
    for _ in range(frames):
        m = sim.step_frame()
        inverted, pairs, bad = max(inverted, m.inverted), pairs + m.intersections, bad + bool(m.inverted or m.intersections)
    wall = time.perf_counter() - t
    return {"ms_per_frame": round(1000.0 * wall / frames, 1), "frames": frames, "max_inverted": inverted, "intersections": pairs,
            "frames_failing": bad}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default=",".join(SCENES))
    parser.add_argument("--margins", default="default,0.08,10", help="comma-separated: default or metres (the file's own is run too)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "air_margin.json"))
    args = parser.parse_args()
    from airmesh_warp.quiet import init_warp_quietly

    init_warp_quietly()
    configs = [(s, m) for s in args.scene.split(",") for m in args.margins.split(",")]
    if "garment_on_body_3d" in args.scene:
        configs.insert(configs.index(("garment_on_body_3d", args.margins.split(",")[0])), ("garment_on_body_3d", "0.06"))  # its file's
    runs = {c: [] for c in configs}
    for _ in range(args.rounds):  # alternated: the machine is shared, each round runs every configuration once
        for c in configs:
            runs[c].append(measure(*c, SCENES[c[0]], args.device))
            print(json.dumps(runs[c][-1]), flush=True)
    rows = []
    for c, rs in runs.items():
        row = dict(rs[-1])
        for key in ("build_s", "ms_per_frame"):
            v = [r[key] for r in rs]
            row[key] = round(statistics.median(v), 3)
            row[key + "_best"] = min(v)
        row["intersections"] = max(r["intersections"] for r in rs)
        row["max_inverted"] = max(r["max_inverted"] for r in rs)
        rows.append(row)
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |\n|" + " --- |" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")
    result = {"benchmark": "air_margin", "commit": git_commit(), "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
              "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(), "device": args.device,
              "rounds": args.rounds, "rows": rows, "runs": [r for rs in runs.values() for r in rs]}
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1, default=lambda o: o.item() if isinstance(o, np.generic) else str(o))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
