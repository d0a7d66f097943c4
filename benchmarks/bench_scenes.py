"""ms per frame of every built-in scene at its defaults, on one device.

    python benchmarks/bench_scenes.py [--device cuda:0] [--frames N] [--scenes a,b] [--out benchmarks/results/scenes_<device>.json]

The step time counts the solver, the remesher and the per-frame metrics (what a frame costs the
simulation); the independent intersection check is timed separately (check_ms), since a production run
could skip it.
"""

import argparse
import json
import os
import platform
import time

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING

from airmesh_warp import Simulation, list_scenes  # noqa: E402
from airmesh_warp.params import parse_set_options  # noqa: E402


def commit() -> str:
    from airmesh_warp.tools.bench import git_commit

    return git_commit()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--scenes", default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a scene or solver parameter for every scene")
    args = ap.parse_args()
    extra = parse_set_options(args.set)
    device = wp.get_device(args.device)
    wanted = args.scenes.split(",") if args.scenes else None
    rows = []
    for scene in list_scenes():
        if wanted and scene.name not in wanted:
            continue
        # the check is timed here, outside the step (check_ms)
        values = scene.resolve({**extra, "check_intersections": False, **({"frames": args.frames} if args.frames else {})})
        t0 = time.perf_counter()
        sim = Simulation(scene, values, device=device)
        build_s = time.perf_counter() - t0
        check_ms = []
        intersections = 0
        for _ in range(values["frames"]):
            sim.step_frame()
            t1 = time.perf_counter()
            intersections += sim.count_intersections()
            check_ms.append((time.perf_counter() - t1) * 1e3)
        steps = np.array([m.step_ms for m in sim.history[1:]])
        rows.append(
            dict(
                scene=scene.name, particles=sim.model.num_particles, air_elements=sim.model.air.count, frames=values["frames"],
                substeps=values["substeps"], iterations=values["iterations"], solver=values["solver"],
                build_s=round(build_s, 3), ms_per_frame=round(float(steps.mean()), 3), ms_per_frame_median=round(float(np.median(steps)), 3),
                remesh_ms_per_frame=round(float(np.mean([m.remesh_ms for m in sim.history[1:]])), 3),
                check_ms=round(float(np.mean(check_ms)), 3), flips=int(sum(m.flips for m in sim.history)),
                max_inverted=int(max(m.inverted for m in sim.history)), intersections=int(intersections),
                substeps_mean=round(float(np.mean([m.substeps for m in sim.history[1:]])), 2),
                retries=int(sum(m.retries for m in sim.history)),
                settings=extra, flips_on_device=sim.device_flips is not None,
            )
        )
        r = rows[-1]
        print(f"{r['scene']:<26} n={r['particles']:>6} air={r['air_elements']:>7} ms/frame={r['ms_per_frame']:>8.3f} "
              f"(median {r['ms_per_frame_median']:.3f}, remesh {r['remesh_ms_per_frame']:.3f}) check={r['check_ms']:.3f} ms "
              f"flips={r['flips']} inverted={r['max_inverted']} intersections={r['intersections']} "
              f"substeps={r['substeps_mean']} retries={r['retries']}", flush=True)
    meta = dict(device=str(device), device_name=getattr(device, "name", str(device)), warp=wp.config.version, commit=commit(),
                date=time.strftime("%Y-%m-%d"), host=platform.node(), cpu_count=os.cpu_count())
    out = args.out or os.path.join("benchmarks", "results", f"scenes_{str(device).replace(':', '')}.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump(dict(meta=meta, rows=rows), f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
