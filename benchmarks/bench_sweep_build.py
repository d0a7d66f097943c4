"""Build ms a point of a batched sweep over one non-geometric parameter, per built-in scene, old code vs new.

    python benchmarks/bench_sweep_build.py [--points 64] [--rounds 5] [--processes 3] [--code OLD_TREE ...]
    python benchmarks/bench_sweep_build.py --3d [--rounds 2] [--processes 3] [--code OLD_TREE ...]

A batch's build of each scene's sweep (SWEEPS: 64 points differing in a density, spin or compliance only): the
points' builders the batch's way (``SceneDef.builder`` with a ``shared_build.GeometryMemo``: a scene of two stages
runs its geometry stage once and dresses a copy per point; a scene of one stage runs its build per point), then
their ``shared_build.SharedFinalize``. Main-thread CPU time (``time.thread_time``) with the collector off, the least
of ``--rounds`` in a process. With ``--code``, each listed source tree (e.g. ``git archive`` of an older commit)
and this one run in turn, one process each, ``--processes`` times, so that a shared machine's load falls on all
alike; the table gives each tree's medians and their ratio to the first tree's. Writes
benchmarks/results/sweep_build_cpu.json.

``--3d``: the 3D sweeps of SWEEPS3D (each its own number of points), timed as above but in the process's CPU time
(``time.process_time``: a big 3D finalize colors in a second thread) and with a third part, the batch's set-up
(``Simulation(scene, values, built=...)``: the merge, the solver, the first frame's checks); and SWEEP_RUNS, whole
small sweeps (``tools.sweep.run_sweep`` in this process, one round) whose points differ in a solver scalar, so
that each runs alone: points/s. Writes benchmarks/results/sweep_build3d_cpu.json.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import subprocess
import sys
import time

from bench_sweep_host import _TreeSubpackages

HERE = os.path.dirname(os.path.abspath(__file__))

# scene: (the swept parameter, its first and last value, the other values set)
SWEEPS = {
    "pile_2d": ("density", 50.0, 150.0, {}),
    "mixer_2d": ("spin", 1.0, 4.0, {}),
    "box_rotate_2d": ("spin", 1.0, 4.0, {}),
    "stack_compress_2d": ("density", 30.0, 80.0, {}),
    "stack_compress_2d compliance": ("compliance", 1e-5, 1e-4, {}),
}


# scene: (the swept parameter, its first and last value, the other values set, points)
SWEEPS3D = {
    "garment_on_body_3d": ("density", 0.1, 0.4, {}, 8),
    "layers_drop_3d": ("density", 0.1, 0.4, {"resolution": 16}, 32),
    "cloth_on_moving_body_3d": ("min_area_fraction", 0.02, 0.08, {}, 32),
    "layers_slide_3d": ("stretch_compliance", 1e-6, 1e-5, {"resolution": 8}, 64),
}
# whole sweeps of points that run apart (a solver scalar swept): scene, parameter, first, last, points, frames
SWEEP_RUNS = {"garment_on_body_3d collider_friction": ("collider_friction", 0.0, 0.7, 8, 30)}


def measure3d(rounds: int) -> dict:
    """{sweep: {"builder", "finalize", "setup": ms a point}}, the least of ``rounds`` each (process CPU time), and
    {run: {"points_per_s"}} of SWEEP_RUNS (wall time, one round), in this process."""
    import tempfile

    import warp as wp

    wp.config.quiet = True
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.simulation import Simulation
    from airmesh_warp.tools.sweep import load_sweep, run_sweep

    def set_up(scene, values, builders, models):
        Simulation(scene, values, device="cpu", built=list(zip(builders, models)))

    out = {}
    for sweep, (name, lo, hi, fixed, points) in SWEEPS3D.items():
        scene = BUILTIN[sweep.split()[0]]
        values = [scene.resolve({**fixed, name: lo + (hi - lo) * k / max(points - 1, 1)}) for k in range(points)]
        out[sweep] = dict(zip(("builder", "finalize", "setup"), least_build(scene, values, rounds, time.process_time, set_up)))
    for run, (name, lo, hi, points, frames) in SWEEP_RUNS.items():
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "sweep.toml")
            with open(path, "w") as f:
                f.write(f'scene = "{run.split()[0]}"\nframes = {frames}\n[axes]\n{name} = {{ start = {lo}, stop = {hi}, num = {points} }}\n')
            t0 = time.perf_counter()
            run_sweep(load_sweep(path), os.path.join(tmp, "out"), device="cpu")
            out[run] = {"points_per_s": points / (time.perf_counter() - t0)}
    return out


def measure(points: int, rounds: int) -> dict:
    """{sweep: {"builder": ms a point, "finalize": ms a point}}, the least of ``rounds`` each, in this process."""
    import warp as wp

    wp.config.quiet = True
    from airmesh_warp.scenes import BUILTIN

    out = {}
    for sweep, (name, lo, hi, fixed) in SWEEPS.items():
        scene = BUILTIN[sweep.split()[0]]
        values = [scene.resolve({**fixed, name: lo + (hi - lo) * k / max(points - 1, 1)}) for k in range(points)]
        out[sweep] = dict(zip(("builder", "finalize"), least_build(scene, values, rounds, time.thread_time)))
    return out


def least_build(scene, values: list, rounds: int, clock, set_up=None) -> tuple:
    """ms a point of the points' builders the batch's way, their SharedFinalize and (``set_up(scene, values, builders,
    models)``, where given) the batch's set-up, by ``clock`` with the collector off: the least of ``rounds`` rounds."""
    from airmesh_warp.shared_build import GeometryMemo, SharedFinalize

    best = None
    for _ in range(rounds + 1):  # the first warms the caches (Warp's, the scenes' lru_caches)
        gc.collect()
        gc.disable()
        try:
            memo, finalize = GeometryMemo(), SharedFinalize()
            t = [clock()]
            builders = [scene.builder(v, memo) for v in values]
            t.append(clock())
            models = [finalize(b, v["min_area_fraction"]) for b, v in zip(builders, values)]
            t.append(clock())
            if set_up is not None:
                set_up(scene, values, builders, models)
                t.append(clock())
        finally:
            gc.enable()
        row = tuple(1e3 * (b - a) / len(values) for a, b in zip(t[:-1], t[1:]))
        best = row if best is None or sum(row) < sum(best) else best
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--processes", type=int, default=3)
    ap.add_argument("--code", nargs="*", default=[], help="other source trees to run in alternation with this one")
    ap.add_argument("--3d", dest="three", action="store_true", help="the 3D sweeps (SWEEPS3D, SWEEP_RUNS)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        sys.meta_path.insert(0, _TreeSubpackages())
        print(json.dumps(measure3d(args.rounds) if args.three else measure(args.points, args.rounds)))
        return
    here = os.path.dirname(HERE)
    trees = [os.path.abspath(t) for t in args.code] + [here]
    runs = {t: [] for t in trees}
    for _ in range(args.processes):
        for tree in trees:
            env = dict(os.environ, PYTHONPATH=os.pathsep.join([tree, HERE]))
            cmd = [sys.executable, os.path.join(HERE, "bench_sweep_build.py"), "--child", "--points", str(args.points), "--rounds", str(args.rounds)]
            out = subprocess.run(cmd + ["--3d"] * args.three, env=env, cwd=tree, check=True, capture_output=True, text=True).stdout
            runs[tree].append(json.loads(out.strip().splitlines()[-1]))  # after what Warp prints
    if args.three:
        report3d(args, trees, runs)
        return
    first = trees[0]
    med = {t: {s: {k: statistics.median(r[s][k] for r in runs[t]) for k in ("builder", "finalize")} for s in SWEEPS} for t in trees}
    print(f"build ms a point, {args.points} points, medians of {args.processes} processes (least of {args.rounds} rounds each)")
    print("| sweep | tree | builder | finalize | both | both / first tree's |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for s in SWEEPS:
        base = sum(med[first][s].values())
        for t in trees:
            m = med[t][s]
            both = m["builder"] + m["finalize"]
            print(f"| {s} | {os.path.basename(t)} | {m['builder']:.3f} | {m['finalize']:.3f} | {both:.3f} | {both / base:.2f} |")
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "sweep_build_cpu.json"), "w") as f:
        json.dump({"points": args.points, "rounds": args.rounds, "trees": trees, "runs": runs, "medians": med}, f, indent=1)


def report3d(args, trees: list[str], runs: dict) -> None:
    first = trees[0]
    parts = ("builder", "finalize", "setup")
    med = {t: {s: {k: statistics.median(r[s][k] for r in runs[t]) for k in r0} for s, r0 in runs[t][0].items()} for t in trees}
    print(f"3D sweeps: build and set-up ms a point, medians of {args.processes} processes (least of {args.rounds} rounds each)")
    print("| sweep | points | tree | builder | finalize | setup | all | all / first tree's |")
    print("| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |")
    for s, (*_, points) in SWEEPS3D.items():
        base = sum(med[first][s][k] for k in parts)
        for t in trees:
            m = med[t][s]
            total = sum(m[k] for k in parts)
            print(f"| {s} | {points} | {os.path.basename(t)} | {m['builder']:.1f} | {m['finalize']:.1f} | {m['setup']:.1f} | {total:.1f} | {total / base:.2f} |")
    print("\nwhole sweeps (points run apart), points/s, medians")
    print("| sweep | points | frames | tree | points/s | / first tree's |")
    print("| --- | ---: | ---: | --- | ---: | ---: |")
    for s, (_, _, _, points, frames) in SWEEP_RUNS.items():
        for t in trees:
            v = med[t][s]["points_per_s"]
            print(f"| {s} | {points} | {frames} | {os.path.basename(t)} | {v:.3f} | {v / med[first][s]['points_per_s']:.2f} |")
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "sweep_build3d_cpu.json"), "w") as f:
        json.dump({"rounds": args.rounds, "trees": trees, "runs": runs, "medians": med}, f, indent=1)


if __name__ == "__main__":
    main()
