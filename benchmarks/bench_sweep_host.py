"""Host time of a batched sweep: ms per point of building and us per point-frame of the rest, old code vs new.

    python benchmarks/bench_sweep_host.py [--points 64] [--frames 30] [--rounds 3] [--scene mixer_2d] [--code OLD_TREE ...]
                                          [--profile]

Each point is a stack_compress_2d run of bench_sweep.py's spec (or, with ``--scene mixer_2d``, a mixer_2d run of
4 bodies, the points differing in the blade's spin) with ``remesh_on = "device"`` (what a GPU batch uses), run on
the CPU in one batch. Host time is what the GPU would pay too: the build (scene
builders and finalize) per point, and per point-frame the batch's time less the build and less the time
inside Warp's kernel calls (``invoke``, ``capture_launch``); the build counts a batch's shared finalize
(``shared_build.SharedFinalize``, where the tree has it) too, each round after a full collection (the garbage of
the runs before it, whose collection otherwise lands in some rounds and not others). These are the main thread's CPU time
(``time.thread_time``: Warp's CPU kernels run on it), which a shared machine's other jobs disturb far less
than the wall clock; points/s is wall clock; set-up is the batch's ``Simulation.__init__`` (the merge, the solver, the first frame's metrics and
check; its CPU kernels included: on the CPU they are host time). With ``--code``, each listed source tree
(a checkout of the project, e.g. ``git archive`` of an older commit) and this one are run in turn, in
alternation, one process each, so that a shared machine's load falls on all of them alike; the table
gives medians and each tree's ratio to the first. Writes benchmarks/results/sweep_host_cpu.json.

``--profile`` instead runs the batch ``--rounds`` times in this process and prints, for the frames of the round
with the least host time, the host ms a frame of the functions in ``PROFILED`` (each with what it calls, less
the time inside Warp's kernel calls): where a batch's frame spends the host time that a GPU also pays.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))

# --profile: (module of airmesh_warp, its function or Class.method), outer calls before inner ones
PROFILED = [
    ("simulation", "Simulation.run"), ("simulation", "Simulation._pull_flips"), ("device_flips", "DeviceFlips.pull"),
    ("remesh", "Remesher.adopt"), ("run_remesh", "AirRemeshing._air_rewritten"), ("solver", "Solver.topology_changed"),
    ("incidence", "Incidence.update"), ("launch_ranges", "ColorRanges.update"), ("simulation", "Simulation._start_check"),
    ("simulation", "Simulation._launch_measure"), ("simulation", "Simulation._read_measure"), ("simulation", "Simulation._record"),
    ("batch_hooks", "BatchHooks.run"), ("replicas", "record_checks"), ("simulation", "Simulation.required_substeps"),
    ("solver", "Solver.set_kinematics"), ("solver", "Solver.frame_velocities"), ("solver", "Solver._transforms"),
    ("solver", "Solver.advance"), ("device_flips", "DeviceFlips.below_floor"), ("simulation", "Simulation._floor_on_device"),
    ("simulation", "Simulation._floors"), ("simulation", "Simulation._below_floor"), ("batch_frame", "ReplicaTable.below_floor"),
    ("replicas", "intersections_of"), ("replicas", "intersection_counts"),
    ("geometry.segment_checker", "SegmentIntersectionChecker.start"), ("geometry.segment_checker", "SegmentIntersectionChecker.count_by_group"),
]


class _TreeSubpackages:
    """airmesh_warp.scenes and .kernels from the ``scenes/`` and ``kernels/`` beside the airmesh_warp that is
    imported: the editable install maps them to its own checkout (pyproject's package-dir), also where PYTHONPATH
    puts another tree's airmesh_warp first (``--code``), which would then run this checkout's scenes and kernels."""

    def __init__(self):
        origin = importlib.util.find_spec("airmesh_warp").origin  # finds it without importing it
        self.tree = os.path.dirname(os.path.dirname(origin))

    def find_spec(self, name, path=None, target=None):
        folder = os.path.join(self.tree, name.rpartition(".")[2])
        if name not in ("airmesh_warp.scenes", "airmesh_warp.kernels") or not os.path.isfile(os.path.join(folder, "__init__.py")):
            return None
        return importlib.util.spec_from_file_location(name, os.path.join(folder, "__init__.py"), submodule_search_locations=[folder])


def mixer_spec(folder: str, points: int, frames: int) -> str:
    """A sweep of mixer_2d's blade speed: scripted motions that differ per point."""
    path = os.path.join(folder, "mixer.toml")
    with open(path, "w") as f:
        f.write(f'scene = "mixer_2d"\nframes = {frames}\n[set]\nbodies = 4\n[axes]\nspin = {{ start = 1.0, stop = 4.0, num = {points} }}\n')
    return path


def _spec(tmp: str, points: int, frames: int, scene_name: str):
    from airmesh_warp.tools.sweep import load_sweep
    from bench_sweep import make_spec

    path = mixer_spec(tmp, points, frames) if scene_name == "mixer_2d" else make_spec(tmp, points, frames, 3, 12, "auto")
    with open(path) as f:
        text = f.read().replace("[set]\n", '[set]\nremesh_on = "device"\n')
    with open(path, "w") as f:
        f.write(text)
    return load_sweep(path)


def profile(points: int, frames: int, rounds: int, scene_name: str) -> None:
    """Host ms a frame of PROFILED's functions, kernels excluded (thread CPU time), the round of least host time."""
    import importlib

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from warp._src import context

    from airmesh_warp.tools.sweep import run_sweep

    kernels, spent = [0.0], {}

    def in_kernels(f):
        def call(*args, **kwargs):
            t0 = time.thread_time()
            try:
                return f(*args, **kwargs)
            finally:
                kernels[0] += time.thread_time() - t0
        return call

    def host_of(f, name):
        def call(*args, **kwargs):
            t0, k0 = time.thread_time(), kernels[0]
            try:
                return f(*args, **kwargs)
            finally:
                row = spent.setdefault(name, [0.0, 0])
                row[0] += time.thread_time() - t0 - (kernels[0] - k0)
                row[1] += 1
        return call

    context.invoke = in_kernels(context.invoke)
    wp.capture_launch = in_kernels(wp.capture_launch)
    for module_name, qualname in PROFILED:
        try:
            module = importlib.import_module(f"airmesh_warp.{module_name}")
        except ImportError:  # a module of another tree
            continue
        owner, _, name = qualname.rpartition(".")
        owner = getattr(module, owner) if owner else module
        if not hasattr(owner, name):  # a function of another tree
            continue
        setattr(owner, name, host_of(getattr(owner, name), f"{module_name}.{qualname}"))
        if owner is not module:
            continue
        for other in ("simulation", "run_remesh"):  # a function imported by name
            if getattr(importlib.import_module(f"airmesh_warp.{other}"), name, None) is not None:
                setattr(importlib.import_module(f"airmesh_warp.{other}"), name, getattr(owner, name))
    tmp = tempfile.mkdtemp(prefix="bench_sweep_host_")
    spec = _spec(tmp, points, frames, scene_name)
    run_sweep(spec, os.path.join(tmp, "warm"), device="cpu", batch=points)
    best = None
    for r in range(rounds):
        spent.clear()
        gc.collect()  # as measure does
        run_sweep(spec, os.path.join(tmp, f"r{r}"), device="cpu", batch=points)
        rows = dict(spent)
        if best is None or rows["simulation.Simulation.run"][0] < best["simulation.Simulation.run"][0]:
            best = rows
    print(f"host ms a frame (kernels excluded) of a batch of {points} x {frames} frames of {scene_name}, remesh_on=device, "
          f"the least of {rounds} rounds; each function with what it calls")
    print(f"{'function':<44}{'ms/frame':>10}{'calls':>8}")
    for name, (t, calls) in sorted(best.items(), key=lambda kv: -kv[1][0]):
        print(f"{name:<44}{1e3 * t / frames:>10.3f}{calls:>8}")


def measure(points: int, frames: int, rounds: int, scene_name: str = "stack_compress_2d", batch: int | None = None) -> list[dict]:
    """Rounds of the batch in this process (the code that ``import airmesh_warp`` finds)."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from warp._src import context

    from airmesh_warp import builder, scene, simulation
    from airmesh_warp.tools.sweep import run_sweep

    spent = {"kernels": 0.0, "build": 0.0, "setup": 0.0}
    inside = dict.fromkeys(spent, 0)  # calls of a kind under way: a call within one is counted by the outer one

    def timed(f, what):
        def call(*args, **kwargs):
            if inside[what]:
                return f(*args, **kwargs)
            inside[what] += 1
            t0 = time.thread_time()
            try:
                return f(*args, **kwargs)
            finally:
                inside[what] -= 1
                spent[what] += time.thread_time() - t0
        return call

    context.invoke = timed(context.invoke, "kernels")  # every wp.launch ends here
    wp.capture_launch = timed(wp.capture_launch, "kernels")  # the captured substeps
    scene.SceneDef.builder = timed(scene.SceneDef.builder, "build")
    builder.SceneBuilder.finalize = timed(builder.SceneBuilder.finalize, "build")
    try:  # a batch's finalize of points that share a geometry (shared_build.py; not in older trees)
        from airmesh_warp import shared_build
        shared_build.SharedFinalize.__call__ = timed(shared_build.SharedFinalize.__call__, "build")
    except ImportError:
        pass
    # the batch's set-up (the merge, the solver, the first frame's metrics and check), its kernels included
    simulation.Simulation.__init__ = timed(simulation.Simulation.__init__, "setup")
    tmp = tempfile.mkdtemp(prefix="bench_sweep_host_")
    spec = _spec(tmp, points, frames, scene_name)
    batch = batch or points
    run_sweep(spec, os.path.join(tmp, "warm"), device="cpu", batch=batch)  # compiles every kernel once
    rows = []
    for r in range(rounds):
        # the garbage of the runs before collected first: its full collection (0.1-0.3 s) landed in some rounds' set-up
        gc.collect()
        spent.update(kernels=0.0, build=0.0, setup=0.0)
        t0, c0 = time.perf_counter(), time.thread_time()
        run_sweep(spec, os.path.join(tmp, f"r{r}"), device="cpu", batch=batch)
        wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
        rest = cpu - spent["kernels"] - spent["build"]
        rows.append({"wall_s": wall, "cpu_s": cpu, "points_per_s": points / wall, "kernel_s": spent["kernels"],
                     "build_ms_per_point": 1e3 * spent["build"] / points, "setup_ms": 1e3 * spent["setup"],
                     "host_us_per_point_frame": 1e6 * rest / (points * frames)})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=64)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=3, help="alternations (one process per tree each)")
    ap.add_argument("--scene", default="stack_compress_2d", choices=["stack_compress_2d", "mixer_2d"])
    ap.add_argument("--code", nargs="*", default=[], help="other source trees to run in alternation with this one")
    ap.add_argument("--batch", type=int, default=None, help="replicas per batch (default: every point in one)")
    ap.add_argument("--profile", action="store_true", help="host ms a frame by function, this tree only")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "sweep_host_cpu.json"))
    args = ap.parse_args()
    sys.meta_path.insert(0, _TreeSubpackages())
    if args.profile:
        sys.path.insert(0, HERE)
        profile(args.points, args.frames, args.rounds, args.scene)
        return
    if args.child:  # one round of the tree on sys.path, as JSON on stdout
        print(json.dumps(measure(args.points, args.frames, 1, args.scene, args.batch)[0]))
        return
    here = os.path.dirname(HERE)
    trees = [os.path.abspath(t) for t in args.code] + [here]
    runs: dict[str, list[dict]] = {t: [] for t in trees}
    for _ in range(args.rounds):
        for tree in trees:
            env = dict(os.environ, PYTHONPATH=os.pathsep.join([tree, os.path.join(tree, "benchmarks")]))
            cmd = [sys.executable, os.path.join(HERE, "bench_sweep_host.py"), "--child", "--points", str(args.points), "--frames", str(args.frames),
                   "--scene", args.scene, "--batch", str(args.batch or args.points)]
            out = subprocess.run(cmd, env=env, cwd=tree, check=True, capture_output=True, text=True).stdout
            runs[tree].append(json.loads(out.strip().splitlines()[-1]))
    keys = ["points_per_s", "build_ms_per_point", "setup_ms", "host_us_per_point_frame", "kernel_s"]
    median = {t: {k: statistics.median(r[k] for r in rows) for k in keys} for t, rows in runs.items()}
    print(f"batched sweep host time on the CPU ({os.cpu_count()} cores): {args.points} points of {args.scene} x {args.frames} frames, batches of {args.batch or args.points}, "
          f"remesh_on=device, medians of {args.rounds} alternated rounds (ratio: to the first tree)")
    print(f"{'tree':<34}{'points/s':>10}{'build ms/pt':>13}{'set-up ms':>11}{'host us/pt-frame':>18}{'kernel s':>10}")
    first = median[trees[0]]
    for t in trees:
        m = median[t]
        print(f"{t[-34:]:<34}{m['points_per_s']:>10.2f}{m['build_ms_per_point']:>13.3f}{m['setup_ms']:>11.1f}{m['host_us_per_point_frame']:>18.1f}{m['kernel_s']:>10.3f}")
        print(f"{'  ratio':<34}{m['points_per_s'] / first['points_per_s']:>10.2f}{m['build_ms_per_point'] / first['build_ms_per_point']:>13.2f}"
              f"{m['setup_ms'] / first['setup_ms']:>11.2f}{m['host_us_per_point_frame'] / first['host_us_per_point_frame']:>18.2f}{m['kernel_s'] / first['kernel_s']:>10.2f}")
    from airmesh_warp.tools.bench import git_commit

    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"device": "cpu", "commit": git_commit(), "scene": args.scene, "points": args.points, "batch": args.batch or args.points, "frames": args.frames, "rounds": args.rounds,
                   "trees": [{"tree": t, "median": median[t], "rounds": runs[t]} for t in trees]}, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
