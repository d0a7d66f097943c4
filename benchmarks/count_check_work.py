"""What a checked 3D frame asks of Warp: launches, array allocations, copies, uploads, reads and syncs of the exact
check (intersecting triangle pairs and layer order: ``record_checks``) and of the per-frame metrics (inverted air,
quality, non-finite particles: ``Simulation._measure``), with ms a check; this tree against another (``--ref-path``:
an unpacked older tree, as gpu_fastpath.sh's .baseline), alternated in rounds, on the same frames, and each frame's
counts and pairs compared, also on the frame's positions with some vertices moved through their neighbours (the
script stops when they differ).

    python benchmarks/count_check_work.py --ref-path /tmp/old/site [--cases layers_drop_3d,catwalk] [--frames 4] [--rounds 2]
                                          [--device cuda:0]

Counted by wrapping Warp's Python entry points in the worker process: ``wp.launch`` (packed) and ``Launch.launch``
(recorded, replayed), the allocators (device or host memory a Warp array takes), ``wp.copy``, uploads (a Warp array
made from host data, ``assign``), memsets (``zero_`` / ``fill_``), reads (``wp.array.numpy`` outside Readback, and
``Readback.result``: on CUDA each is one wait for the device), explicit syncs (``wp.synchronize*``), ``wp.Bvh`` /
``wp.Mesh`` builds and refits (what their C++ code launches inside is not seen). On the CPU these cost little, but
each is what a CUDA frame issues or waits for. Writes benchmarks/results/count_check_work.json.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from collections import Counter

import numpy as np

CASES = {
    "layers_drop_3d": ("layers_drop_3d", {}),
    "catwalk": ("layers_drop_3d", {"layers": 28, "resolution": 44}),
    "small": ("layers_drop_3d", {"layers": 2, "resolution": 4}),  # where the host work is most of a check
    "cloth_on_moving_body_3d": ("cloth_on_moving_body_3d", {}),
    "garment_on_body_3d": ("garment_on_body_3d", {}),
}
KINDS = ["launch", "replay", "alloc", "copy", "upload", "memset", "read", "sync", "build", "refit"]


class Tally:
    """Counts by section: the first named section entered gets what runs inside it (``other``: outside any)."""

    def __init__(self):
        self.section = None
        self.counts: dict[str, Counter] = {}
        self.ms: Counter = Counter()

    def add(self, kind: str) -> None:
        self.counts.setdefault(self.section or "other", Counter())[kind] += 1

    def wrap(self, owner, name: str, kind: str | None = None, section: str | None = None, when=None) -> None:
        original = getattr(owner, name)
        tally = self

        def wrapped(*args, **kwargs):
            if kind is not None and (when is None or when(*args, **kwargs)):
                tally.add(kind)
            if section is None or tally.section is not None:
                return original(*args, **kwargs)
            tally.section, t0 = section, time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                tally.ms[section] += (time.perf_counter() - t0) * 1e3
                tally.section = None

        setattr(owner, name, wrapped)


def instrument(tally: Tally) -> None:
    import warp as wp
    from warp._src import context, types

    from airmesh_warp import readback, replicas, simulation

    in_readback = [0]  # numpy() inside Readback.result is its own read, counted once there

    def counted_result(original):
        def result(self):
            tally.add("read")
            in_readback[0] += 1
            try:
                return original(self)
            finally:
                in_readback[0] -= 1
        return result

    readback.Readback.result = counted_result(readback.Readback.result)
    tally.wrap(wp.array, "numpy", "read", when=lambda *a, **k: not in_readback[0])
    tally.wrap(wp, "launch", "launch")
    tally.wrap(wp.Launch, "launch", "replay")
    tally.wrap(wp, "copy", "copy")
    for name in ("synchronize", "synchronize_device", "synchronize_stream", "synchronize_event"):  # Readback.result's own wait: its read
        tally.wrap(wp, name, "sync", when=lambda *a, **k: not in_readback[0])
    tally.wrap(wp.array, "zero_", "memset")
    tally.wrap(wp.array, "fill_", "memset")
    tally.wrap(wp.array, "assign", "upload")
    tally.wrap(types.array, "_init_from_data", "upload")
    tally.wrap(wp.Bvh, "__init__", "build")
    tally.wrap(wp.Mesh, "__init__", "build")
    tally.wrap(wp.Bvh, "refit", "refit")
    tally.wrap(wp.Mesh, "refit", "refit")
    for cls in ("CpuDefaultAllocator", "CpuPinnedAllocator", "CudaDefaultAllocator", "CudaMempoolAllocator"):
        if hasattr(context, cls):
            tally.wrap(getattr(context, cls), "allocate", "alloc")
    tally.wrap(simulation, "record_checks", section="check")
    for name in ("_measure", "_launch_measure", "_read_measure"):
        tally.wrap(simulation.Simulation, name, section="metrics")
    assert replicas.record_checks  # the simulation calls it through its own module's name (wrapped above)


def worker(case: str, frames: int, warmup: int, device: str, repeat: int = 0) -> dict:
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from airmesh_warp.geometry import intersections3d
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.simulation import Simulation

    found = {}  # the pairs the simulation's own checker returned last

    def keep(name):
        original = getattr(intersections3d.TriangleIntersectionChecker, name)

        def kept(self, *args, **kwargs):
            pairs = original(self, *args, **kwargs)
            found["pairs"] = pairs
            return pairs
        setattr(intersections3d.TriangleIntersectionChecker, name, kept)

    for name in ("find", "finish"):
        if hasattr(intersections3d.TriangleIntersectionChecker, name):
            keep(name)
    tally = Tally()
    instrument(tally)
    scene_name, size = CASES[case]
    scene = BUILTIN[scene_name]
    sim = Simulation(scene, scene.resolve({**size, "check_intersections": True}), device=device)
    rows = []
    for k in range(warmup + frames):
        tally.counts, tally.ms = {}, Counter()
        found.pop("pairs", None)
        m = sim.step_frame()
        if k < warmup:
            continue
        pairs = found.get("pairs", np.zeros((0, 2), np.int64))
        tangled = tangled_check(sim, found)
        rows.append({"frame": m.frame, "step_ms": round(m.step_ms, 2), "check_ms": round(tally.ms["check"], 3),
                     "metrics_ms": round(tally.ms["metrics"], 3), "intersections": m.intersections,
                     "order_violations": m.order_violations, "inverted": m.inverted, "pairs": np.asarray(pairs).tolist(),
                     "tangled": tangled, "counts": {s: dict(c) for s, c in tally.counts.items()}})
    both = getattr(sim, "exact_checks", None) or (lambda: (sim.count_intersections(), sim.count_order_violations()))
    times = []
    for _ in range(repeat):  # the last frame's state checked again and again: ms a check without the frames between
        t0 = time.perf_counter()
        both()
        times.append((time.perf_counter() - t0) * 1e3)
    repeated = {"median": float(np.median(times)), "min": float(np.min(times))} if times else None
    return {"case": case, "particles": sim.model.num_particles, "check_triangles": len(sim.model.check_triangles), "rows": rows,
            "repeated_ms": repeated}


def tangled_check(sim, found: dict) -> dict:
    """The frame's checks as a checked frame runs them, on its positions with every 53rd check-triangle vertex
    moved down by 2 % of the scene's size (pairs and order violations to find); the state is put back after."""
    from airmesh_warp.error_metrics import scene_size

    x = sim.state.x.numpy().copy()
    moved = x.copy()
    moved[np.unique(sim.model.check_triangles)[::53], 1] -= 0.02 * scene_size(sim.model)
    sim.state.x.assign(moved)
    try:
        found.pop("pairs", None)
        both = getattr(sim, "exact_checks", None)  # a tree before this one: the two checks one after the other
        pairs, order = both() if both else (sim.count_intersections(), sim.count_order_violations())
    finally:
        sim.state.x.assign(x)
    return {"intersections": int(pairs), "order_violations": int(order), "pairs": np.asarray(found.get("pairs", [])).tolist()}


def run_worker(path: str | None, case: str, frames: int, warmup: int, device: str, repeat: int) -> dict:
    env = dict(os.environ)
    here = os.path.dirname(os.path.abspath(__file__))
    if path:
        env["PYTHONPATH"] = path + os.pathsep + env.get("PYTHONPATH", "")
        env["PYTHONSAFEPATH"] = "1"
    cmd = [sys.executable, os.path.join(here, "count_check_work.py"), "--worker", case, "--frames", str(frames), "--warmup", str(warmup),
           "--device", device, "--repeat", str(repeat)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd="/" if path else None)
    if out.returncode:
        raise SystemExit(f"worker {case} ({path or 'this tree'}) failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _digest(pairs: list) -> dict:
    """A pair list as written into the JSON: its length and a hash (the lists are compared before)."""
    return {"pairs": len(pairs), "sha1": hashlib.sha1(json.dumps(pairs).encode()).hexdigest()}


def _stripped(run: dict) -> dict:
    rows = [{**row, "pairs": _digest(row["pairs"]), "tangled": {**row["tangled"], "pairs": _digest(row["tangled"]["pairs"])}}
            for row in run["rows"]]
    return {**run, "rows": rows}


def _commit() -> str:
    from airmesh_warp.tools.bench import git_commit

    return git_commit()


def per_frame(run: dict, section: str) -> dict:
    rows = run["rows"]
    return {k: sum(r["counts"].get(section, {}).get(k, 0) for r in rows) / len(rows) for k in KINDS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref-path", default=None, help="PYTHONPATH of the tree to compare with (none: this tree alone)")
    ap.add_argument("--cases", default="layers_drop_3d,cloth_on_moving_body_3d,garment_on_body_3d,catwalk")
    ap.add_argument("--frames", type=int, default=4, help="checked frames measured (after --warmup)")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeat", type=int, default=0, help="then the checks this often on the last frame's state (ms a check)")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "count_check_work.json"))
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.frames, args.warmup, args.device, args.repeat)))
        return
    trees = [("new", None)] + ([("old", args.ref_path)] if args.ref_path else [])
    results = []
    for case in args.cases.split(","):
        runs = {label: [] for label, _ in trees}
        for r in range(args.rounds):
            for label, path in (trees if r % 2 == 0 else trees[::-1]):  # alternated: old first in every other round
                runs[label].append(run_worker(path, case, args.frames, args.warmup, args.device, args.repeat))
        base = runs[trees[-1][0]][0]
        for label, got in runs.items():
            for run in got:
                for a, b in zip(run["rows"], base["rows"]):
                    same = all(a[k] == b[k] for k in ("frame", "intersections", "order_violations", "inverted", "pairs", "tangled"))
                    if not same:
                        raise SystemExit(f"{case}: {label} differs at frame {a['frame']}: {a} against {b}")
        print(f"\n{case}: {base['particles']} particles, {base['check_triangles']} check triangles, {args.frames} frames x "
              f"{args.rounds} rounds; counts and pairs identical "
              f"(intersections {[r['intersections'] for r in base['rows']]}, order {[r['order_violations'] for r in base['rows']]}; "
              f"moved positions: intersections {[r['tangled']['intersections'] for r in base['rows']]}, "
              f"order {[r['tangled']['order_violations'] for r in base['rows']]})")
        print(f"{'tree':5} {'section':8} {'ms':>8} " + " ".join(f"{k:>7}" for k in KINDS))
        entry = {"case": case, "particles": base["particles"], "check_triangles": base["check_triangles"], "trees": {}}
        for label, got in runs.items():
            tree = entry["trees"][label] = {"rounds": [_stripped(run) for run in got]}
            for section, key in (("check", "check_ms"), ("metrics", "metrics_ms")):
                ms = [float(np.median([row[key] for row in run["rows"]])) for run in got]
                counts = per_frame(got[0], section)
                tree[section] = {"median_ms_by_round": ms, "per_frame": counts}
                print(f"{label:5} {section:8} {'/'.join(f'{v:.2f}' for v in ms):>8} " + " ".join(f"{counts[k]:7.1f}" for k in KINDS))
            step = [float(np.median([row["step_ms"] for row in run["rows"]])) for run in got]
            tree["step_ms_by_round"] = step
            print(f"{label:5} {'step':8} {'/'.join(f'{v:.0f}' for v in step):>8}")
            if args.repeat:
                again = [run["repeated_ms"]["median"] for run in got]
                tree["repeated_check_ms_by_round"] = again
                print(f"{label:5} {'again':8} {'/'.join(f'{v:.3f}' for v in again):>8}  (median of {args.repeat} checks of the last state)")
        results.append(entry)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"machine": {"cpu_count": os.cpu_count()}, "device": args.device, "commit": _commit(), "ref_path": args.ref_path, "frames": args.frames,
                   "rounds": args.rounds, "results": results}, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
