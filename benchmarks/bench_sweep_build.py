"""Build ms a point of a batched 2D sweep over one non-geometric parameter, per built-in 2D scene, old code vs new.

    python benchmarks/bench_sweep_build.py [--points 64] [--rounds 5] [--processes 3] [--code OLD_TREE ...]

A batch's build of each scene's sweep (SWEEPS: 64 points differing in a density, spin or compliance only): the
points' builders the batch's way (``SceneDef.builder`` with a ``shared_build.GeometryMemo``: a scene of two stages
runs its geometry stage once and dresses a copy per point; a scene of one stage runs its build per point), then
their ``shared_build.SharedFinalize``. Main-thread CPU time (``time.thread_time``) with the collector off, the least
of ``--rounds`` in a process. With ``--code``, each listed source tree (e.g. ``git archive`` of an older commit)
and this one run in turn, one process each, ``--processes`` times, so that a shared machine's load falls on all
alike; the table gives each tree's medians and their ratio to the first tree's. Writes
benchmarks/results/sweep_build_cpu.json.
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


def measure(points: int, rounds: int) -> dict:
    """{sweep: {"builder": ms a point, "finalize": ms a point}}, the least of ``rounds`` each, in this process."""
    import warp as wp

    wp.config.quiet = True
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.shared_build import GeometryMemo, SharedFinalize

    out = {}
    for sweep, (name, lo, hi, fixed) in SWEEPS.items():
        scene = BUILTIN[sweep.split()[0]]
        values = [scene.resolve({**fixed, name: lo + (hi - lo) * k / max(points - 1, 1)}) for k in range(points)]
        best = None
        for _ in range(rounds + 1):  # the first warms the caches (Warp's, the scenes' lru_caches)
            gc.collect()
            gc.disable()
            try:
                memo, finalize = GeometryMemo(), SharedFinalize()
                t0 = time.thread_time()
                builders = [scene.builder(v, memo) for v in values]
                t1 = time.thread_time()
                for b, v in zip(builders, values):
                    finalize(b, v["min_area_fraction"])
                t2 = time.thread_time()
            finally:
                gc.enable()
            row = (1e3 * (t1 - t0) / points, 1e3 * (t2 - t1) / points)
            best = row if best is None or sum(row) < sum(best) else best
        out[sweep] = {"builder": best[0], "finalize": best[1]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--processes", type=int, default=3)
    ap.add_argument("--code", nargs="*", default=[], help="other source trees to run in alternation with this one")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        sys.meta_path.insert(0, _TreeSubpackages())
        print(json.dumps(measure(args.points, args.rounds)))
        return
    here = os.path.dirname(HERE)
    trees = [os.path.abspath(t) for t in args.code] + [here]
    runs = {t: [] for t in trees}
    for _ in range(args.processes):
        for tree in trees:
            env = dict(os.environ, PYTHONPATH=os.pathsep.join([tree, HERE]))
            cmd = [sys.executable, os.path.join(HERE, "bench_sweep_build.py"), "--child", "--points", str(args.points), "--rounds", str(args.rounds)]
            out = subprocess.run(cmd, env=env, cwd=tree, check=True, capture_output=True, text=True).stdout
            runs[tree].append(json.loads(out.strip().splitlines()[-1]))  # after what Warp prints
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


if __name__ == "__main__":
    main()
