"""The quality floor's host work on the device-flips path: per 2D scene at its defaults with remesh_on=device (as
CUDA runs), the frames that end below quality_floor, the frames whose floor called the host remesher (and how
many of those flipped), the floor's device rounds run again after a read-back, and the host's reads of device
arrays and uploads a frame (each a wait on CUDA).

    python benchmarks/bench_floor.py [--device cpu] [--scenes a,b] [--hard] [--label L] [--out benchmarks/results/floor_<L>.json]

``--hard`` also runs the 2D hard-case catalogue (quick size, airmesh_warp.tools.hard_cases) with remesh_on=device.

Counts, not times (ms/frame: bench_scenes.py --set remesh_on=device). Reads and uploads are counted as
profile_frame.py --reads counts them: reads are ``wp.array.numpy`` and ``Readback.result`` calls outside
readback.py and transfer.py (an upload's write into its staging buffer is no read); uploads are
``transfer.upload`` / ``upload_rows`` and ``transfer.Packed.write`` calls (several arrays in one copy). The host remesher's calls are
counted at ``Simulation._remesh_whole`` / ``_remesh_own``, which the device-flips path calls only below the floor.
"""

import argparse
import json
import os
import platform
import sys
import time
import traceback
from collections import Counter

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING

from airmesh_warp import Simulation, readback, transfer  # noqa: E402
from airmesh_warp.scenes_api import load_scene  # noqa: E402

SCENES = ["stack_compress_2d", "pile_2d", "box_rotate_2d", "mixer_2d"]


def counted_run(scene_name: str, device) -> dict:
    scene = load_scene(scene_name)
    values = scene.resolve({"remesh_on": "device"})
    sim = Simulation(scene, values, device=device)
    counts = Counter()

    def count(name, original, skip_file=None):
        def wrapped(*args, **kwargs):
            if skip_file is None or traceback.extract_stack(limit=2)[0].filename.rsplit("/", 1)[-1] not in skip_file:
                counts[name] += 1
            return original(*args, **kwargs)
        return wrapped

    def host_remesh(original):
        def wrapped(self, *args):
            flips, ms = original(self, *args)
            counts["host_calls"] += 1
            counts["host_flipping"] += int(np.sum(flips) > 0)
            return flips, ms
        return wrapped

    saved = [(wp.array, "numpy"), (readback.Readback, "result"), (Simulation, "_remesh_whole"), (Simulation, "_remesh_own")]
    retried = hasattr(Simulation, "_pull_flips")  # code with the floor on the device: its second read-backs
    saved = [(owner, name, getattr(owner, name)) for owner, name in saved + ([(Simulation, "_pull_flips")] if retried else [])]
    if retried:
        pull = Simulation._pull_flips

        def pull_counted(self, measure, check):
            counts["device_retries"] += int(not check)
            return pull(self, measure, check)

        Simulation._pull_flips = pull_counted
    packed = getattr(transfer, "Packed", None)  # code before it: no packed uploads
    if packed is not None:
        saved.append((packed, "write", packed.write))
        packed.write = count("uploads", packed.write)
    wp.array.numpy = count("reads", wp.array.numpy, ("readback.py", "transfer.py"))
    readback.Readback.result = count("reads", readback.Readback.result, ("readback.py",))
    Simulation._remesh_whole = host_remesh(Simulation._remesh_whole)
    Simulation._remesh_own = host_remesh(Simulation._remesh_own)
    functions = {name: getattr(transfer, name) for name in ("upload", "upload_rows") if hasattr(transfer, name)}
    uploads = [(module, name, f) for mod_name, module in list(sys.modules.items()) if mod_name.startswith("airmesh_warp")
               for name, f in functions.items() if getattr(module, name, None) is f]  # every module's binding of them
    for module, name, f in uploads:  # upload's own call of upload_rows is no second upload
        setattr(module, name, count("uploads", f, ("transfer.py",)))
    try:
        for _ in range(values["frames"]):
            sim.step_frame()
    finally:
        for owner, name, original in saved:
            setattr(owner, name, original)
        for module, name, f in uploads:
            setattr(module, name, f)
    frames = values["frames"]
    h = sim.history[1:]
    floor = values["quality_floor"]
    return dict(scene=scene_name, frames=frames, quality_floor=floor,
                frames_below_floor=int(sum(m.min_quality < floor for m in h)),
                host_remesher_frames=counts["host_calls"], host_remesher_frames_flipping=counts["host_flipping"],
                device_floor_retries=counts["device_retries"],
                reads_per_frame=round(counts["reads"] / frames, 2), uploads_per_frame=round(counts["uploads"] / frames, 2),
                flips=int(sum(m.flips for m in sim.history)), max_inverted=int(max(m.inverted for m in sim.history)),
                intersections=int(sum(max(m.intersections, 0) for m in sim.history)),
                frames_checked=int(sum(m.intersections >= 0 for m in sim.history)))


def hard_rows(device) -> list[dict]:
    """The 2D hard cases (quick) with remesh_on=device on top of each case's settings; a case refused: its error."""
    from airmesh_warp.tools.hard_cases import CASES
    from airmesh_warp.tools.hard_runs import settings_applied

    rows = []
    with settings_applied({"remesh_on": "device"}):
        for name, case in CASES.items():
            if name.startswith("3d_"):
                continue
            first = len(rows)
            try:
                for row in case(str(device), "quick"):
                    rows.append(dict(case=row["case"], ok=bool(row["ok"]), max_inverted=row.get("max_inverted"),
                                     intersections=row.get("intersections"), detail=row.get("detail", "")))
            except Exception as exc:  # noqa: BLE001 - a refused setting is a row of its own
                rows.append(dict(case=name, ok=False, error=f"{type(exc).__name__}: {exc}"))
            print(f"hard {name}: " + ", ".join(f"{r['case']} {'ok' if r['ok'] else 'FAIL'}" for r in rows[first:]), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--label", default="run", help="names the JSON file (e.g. the code measured: old, new)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--hard", action="store_true", help="also the 2D hard cases (quick) with remesh_on=device")
    args = ap.parse_args()
    device = wp.get_device(args.device)
    rows = [counted_run(name, device) for name in args.scenes.split(",") if name]
    keys = ["scene", "frames", "frames_below_floor", "host_remesher_frames", "host_remesher_frames_flipping", "device_floor_retries",
            "reads_per_frame", "uploads_per_frame", "flips", "max_inverted", "intersections", "frames_checked"]
    print(" ".join(f"{k:>14}" if k != "scene" else f"{k:<18}" for k in keys))
    for r in rows:
        print(" ".join(f"{r[k]:>14}" if k != "scene" else f"{r[k]:<18}" for k in keys), flush=True)
    from airmesh_warp.tools.bench import git_commit

    meta = dict(device=str(device), device_name=getattr(device, "name", str(device)), warp=wp.config.version, commit=git_commit(),
                label=args.label, date=time.strftime("%Y-%m-%d"), host=platform.node(), cpu_count=os.cpu_count())
    hard = hard_rows(device) if args.hard else []
    out = args.out or os.path.join("benchmarks", "results", f"floor_{args.label}.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump(dict(meta=meta, rows=rows, hard=hard), f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
