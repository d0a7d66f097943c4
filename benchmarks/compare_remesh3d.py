"""bench_remesh3d.py's cases (and optionally a 3D scene's frames) with the 3D remesher of another commit and of
the working tree, alternated in one process (so that both see the same load on a shared machine), and whether
both made the same flips.

The other commit's remesher modules (``airmesh_warp/remesh3d.py``, ``remesh3d_entries.py``, ``remesh3d_candidates.py``,
``remesh3d_adjacency.py``, ``remesh3d_flips.py``, ``remesh3d_round.py``, ``kernels/remesh3d.py``,
``kernels/remesh3d_adjacency.py``, ``kernels/remesh3d_round.py``; those it lacks are the tree's) are loaded beside the working
tree's package under names of their own (their imports of each other rewritten), so REF must be a commit whose
modules run against today's others.

    python benchmarks/compare_remesh3d.py --ref 834a23f [--sizes 3000 30000] [--repeats 3]
    python benchmarks/compare_remesh3d.py --ref 834a23f --sizes --scene layers_slide_3d --frames 20
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import warp as wp

import bench_remesh3d as bench
from airmesh_warp.tools.bench import git_commit
from airmesh_warp import remesh3d as current
from airmesh_warp import run_remesh, simulation
from airmesh_warp.scenes import BUILTIN

HERE = os.path.dirname(os.path.abspath(__file__))
# (path in the repository, the module's name in the package, its name when loaded from REF), in import order
REF_MODULES = [("airmesh_warp/kept_buffers.py", "airmesh_warp.kept_buffers", "airmesh_warp._kept_buffers_ref"),
               ("kernels/remesh3d.py", "airmesh_warp.kernels.remesh3d", "airmesh_warp.kernels._remesh3d_ref"),
               ("kernels/remesh3d_adjacency.py", "airmesh_warp.kernels.remesh3d_adjacency", "airmesh_warp.kernels._remesh3d_adjacency_ref"),
               ("kernels/remesh3d_round.py", "airmesh_warp.kernels.remesh3d_round", "airmesh_warp.kernels._remesh3d_round_ref"),
               ("airmesh_warp/remesh3d_entries.py", "airmesh_warp.remesh3d_entries", "airmesh_warp._remesh3d_entries_ref"),
               ("airmesh_warp/remesh3d_candidates.py", "airmesh_warp.remesh3d_candidates", "airmesh_warp._remesh3d_candidates_ref"),
               ("airmesh_warp/remesh3d_adjacency.py", "airmesh_warp.remesh3d_adjacency", "airmesh_warp._remesh3d_adjacency_ref"),
               ("airmesh_warp/remesh3d_flips.py", "airmesh_warp.remesh3d_flips", "airmesh_warp._remesh3d_flips_ref"),
               ("airmesh_warp/remesh3d_round.py", "airmesh_warp.remesh3d_round", "airmesh_warp._remesh3d_round_ref"),
               ("airmesh_warp/remesh3d.py", "airmesh_warp.remesh3d", "airmesh_warp._remesh3d_ref")]


def _import_text(module: str, name: str) -> tuple[str, str]:
    """(old, new): the import text by which the package's modules load ``module``, pointed at ``name``."""
    parent, leaf = module.rsplit(".", 1)
    new_leaf = name.rsplit(".", 1)[1]
    if parent == "airmesh_warp":
        return f"from .{leaf} import", f"from .{new_leaf} import"
    return f"from .kernels import {leaf} as", f"from .kernels import {new_leaf} as"


def module_at(ref: str):
    """The remesher modules at commit ``ref`` (REF_MODULES), imported beside the tree's; the remesh3d one."""
    tmp = tempfile.mkdtemp()
    renames: list[tuple[str, str]] = []
    module = None
    for path, name, ref_name in REF_MODULES:
        try:
            text = subprocess.check_output(["git", "show", f"{ref}:{path}"], cwd=HERE, text=True, stderr=subprocess.DEVNULL)
        except subprocess.CalledProcessError:
            continue  # not at REF: its modules import the tree's
        for old, new in renames:
            text = text.replace(old, new)
        file = os.path.join(tmp, ref_name.replace(".", "_") + ".py")
        with open(file, "w") as f:
            f.write(text)
        spec = importlib.util.spec_from_file_location(ref_name, file)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        renames.append(_import_text(name, ref_name))
    return module


def topology(module, size: int, steps: int, shift: float, device) -> list:
    """The tets after every pass of the bench's slide (two passes a step) with ``module``'s remesher."""
    pts, tets, prot, n, cell = bench.slab(size)
    rem = module.TetRemesher(tets, prot, device, flip_quality=0.3)
    rest = current.six_volumes(pts, tets)
    fraction = np.full(len(tets), 0.05)
    out = []
    for s in range(steps + 1):
        x = wp.array(bench.slid(pts, n, cell, shift, s, steps).astype(np.float32), dtype=wp.vec3, device=device)
        for _ in range(2):
            r = rem.remesh(x, rest, fraction)
            rest, fraction = r.rest, r.fraction
            out.append((r.tets.copy(), r.rest.copy()))
    return out


def lockstep(ref, size: int, steps: int, shift: float, device, repeats: int) -> dict:
    """The bench's slide with both remeshers side by side: each pass run by one then the other (the first
    taking turns) on the same positions, so that a load that comes and goes weighs on both alike. Per
    flipping pass: both times and their ratio; medians over the passes of every repeat, and whether the two
    made the same tets every pass."""
    pts, tets, prot, n, cell = bench.slab(size)
    times = {"ref": [], "new": []}
    cpu = {"ref": [], "new": []}  # this process's CPU time (less disturbed by the other sessions' load)
    idle = {"ref": [], "new": []}
    same = True
    for rep in range(repeats):
        rems = {name: m.TetRemesher(tets, prot, device, flip_quality=0.3) for name, m in (("ref", ref), ("new", current))}
        state = {name: (current.six_volumes(pts, tets), np.full(len(tets), 0.05)) for name in rems}
        turn = rep  # each pass's first remesher changes from one repeat to the next too
        for s in range(steps + 1):
            x = wp.array(bench.slid(pts, n, cell, shift, s, steps).astype(np.float32), dtype=wp.vec3, device=device)
            for _ in range(2):
                out = {}
                for name in (("ref", "new") if turn % 2 == 0 else ("new", "ref")):
                    wp.synchronize_device(device)
                    t0, c0 = time.perf_counter(), time.process_time()
                    r = rems[name].remesh(x, *state[name])
                    out[name] = (r, (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3)
                    state[name] = (r.rest, r.fraction)
                turn += 1
                same &= bool(np.array_equal(out["ref"][0].tets, out["new"][0].tets) and np.array_equal(out["ref"][0].rest, out["new"][0].rest))
                if s > 0:  # step 0: the warm-up pass
                    for name in times:
                        (times if out["new"][0].flips else idle)[name].append(out[name][1])
                        if out["new"][0].flips:
                            cpu[name].append(out[name][2])
    ratio = np.array(times["ref"]) / np.array(times["new"])
    cpu_ratio = np.array(cpu["ref"]) / np.array(cpu["new"])

    def best(values):  # each pass's fastest of the repeats (the passes come in the same order every repeat)
        return float(np.median(np.min(np.reshape(values, (repeats, -1)), axis=0)))
    bests = {f"{name}_best_{kind}": best(values[name]) for kind, values in (("ms", times), ("cpu_ms", cpu), ("idle_ms", idle))
             for name in ("ref", "new")}
    return {**bests, "air_tets": int(len(tets)), "flipping_passes": len(ratio), "ref_ms": float(np.median(times["ref"])),
            "new_ms": float(np.median(times["new"])), "ratio_median": float(np.median(ratio)),
            "ref_ms_mean": float(np.mean(times["ref"])), "new_ms_mean": float(np.mean(times["new"])),
            "ratio_of_sums": float(np.sum(times["ref"]) / np.sum(times["new"])),
            "ratio_quartiles": [float(q) for q in np.percentile(ratio, [25, 75])], "same_flips": bool(same),
            "ref_cpu_ms": float(np.median(cpu["ref"])), "new_cpu_ms": float(np.median(cpu["new"])),
            "cpu_ratio_median": float(np.median(cpu_ratio)), "cpu_ratio_of_sums": float(np.sum(cpu["ref"]) / np.sum(cpu["new"])),
            "idle_passes": len(idle["new"]), "ref_idle_ms": float(np.median(idle["ref"])), "new_idle_ms": float(np.median(idle["new"]))}


def scene_side_by_side(ref, scene: str, frames: int, device) -> dict:
    """``scene`` at its defaults run once, every remesh pass made by both remeshers one after the other (the
    first taking turns) on the same input, the branch's result used: ms of the passes that flipped, per
    remesher, and whether both made the same tets every pass."""
    log = {"ref": [], "new": [], "ref_cpu": [], "new_cpu": [], "same": True, "turn": 0}

    class Twin:
        def __init__(self, *args, **kwargs):
            self.both = {"ref": ref.TetRemesher(*args, **kwargs), "new": current.TetRemesher(*args, **kwargs)}

        def set_tets(self, tets):
            for r in self.both.values():
                r.set_tets(tets)

        def remesh(self, *args, **kwargs):
            out = {}
            for name in ("ref", "new") if log["turn"] % 2 == 0 else ("new", "ref"):
                t0, c0 = time.perf_counter(), time.process_time()
                out[name] = self.both[name].remesh(*args, **kwargs)
                out[name + "_ms"] = (time.perf_counter() - t0) * 1e3
                out[name + "_cpu"] = (time.process_time() - c0) * 1e3
            log["turn"] += 1
            log["same"] &= bool(np.array_equal(out["ref"].tets, out["new"].tets) and np.array_equal(out["ref"].rest, out["new"].rest))
            if out["new"].flips:
                for name in ("ref", "new"):
                    log[name].append(out[name + "_ms"])
                    log[name + "_cpu"].append(out[name + "_cpu"])
            return out["new"]

    run_remesh.TetRemesher = Twin  # where the simulation makes its remeshers
    try:
        sim = simulation.Simulation(BUILTIN[scene], device=device)
        sim.run(frames)
    finally:
        run_remesh.TetRemesher = current.TetRemesher
    ratio = np.array(log["ref"]) / np.array(log["new"])
    return {"scene": scene, "frames": frames, "flipping_passes": len(ratio), "ref_ms_sum": float(np.sum(log["ref"])),
            "new_ms_sum": float(np.sum(log["new"])), "ratio_of_sums": float(np.sum(log["ref"]) / np.sum(log["new"])),
            "ratio_median": float(np.median(ratio)), "ratio_quartiles": [float(q) for q in np.percentile(ratio, [25, 75])],
            "ref_cpu_ms_sum": float(np.sum(log["ref_cpu"])), "new_cpu_ms_sum": float(np.sum(log["new_cpu"])),
            "cpu_ratio_of_sums": float(np.sum(log["ref_cpu"]) / np.sum(log["new_cpu"])),
            "cpu_ratio_median": float(np.median(np.array(log["ref_cpu"]) / np.array(log["new_cpu"]))), "same_flips": bool(log["same"])}


def scene_run(module, scene: str, frames: int, device) -> dict:
    """``scene`` at its defaults for ``frames`` frames with ``module``'s remesher: ms of remeshing and of the
    whole step a frame, the checks, and the end state (to compare)."""
    simulation.TetRemesher = module.TetRemesher
    try:
        sim = simulation.Simulation(BUILTIN[scene], device=device)
        sim.run(frames)
    finally:
        simulation.TetRemesher = current.TetRemesher
    h = sim.history[1:]
    air = sim.model.air
    return {"remesh_ms_per_frame": float(np.mean([m.remesh_ms for m in h])), "step_ms_per_frame": float(np.mean([m.step_ms for m in h])),
            "flips": int(sum(m.flips for m in h)), "max_inverted": int(max(m.inverted for m in h)),
            "intersections": int(sum(m.intersections for m in h)), "min_quality": float(min(m.min_quality for m in h)),
            "state": (sim.positions(), air.elements.copy(), air.colors.copy())}


def _alternated(ref, rep: int):
    """(name, module) of REF and the tree, the first one taking turns (a load that drifts favours neither)."""
    both = (("ref", ref), ("new", current))
    return both if rep % 2 == 0 else both[::-1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", required=True, help="the commit to compare with (its remesher modules)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--scene", help="also a 3D scene at its defaults (for example layers_slide_3d)")
    ap.add_argument("--frames", type=int, default=20, help="--scene: frames to run")
    ap.add_argument("--adjacency", choices=current.TetRemesher.ADJACENCIES, default=current.TetRemesher.default_adjacency,
                    help="the tree's remesher's adjacency on the CPU (TetRemesher.default_adjacency)")
    bench.add_case_arguments(ap, [3000, 30000], "compare_remesh3d.json")
    a = ap.parse_args()
    current.TetRemesher.default_adjacency = a.adjacency
    wp.config.quiet = True
    wp.init()
    dev = wp.get_device(a.device)
    ref = module_at(a.ref)
    rows = []
    if a.sizes:
        print(f"{'air tets':>9} {'run':>4} {'ref flipping':>13} {'new flipping':>13} {'ratio':>6} {'ref cpu':>8} {'new cpu':>8} {'ratio':>6} "
              f"{'ref idle':>9} {'new idle':>9} {'same flips':>11}")
    for size in a.sizes:
        ta, tb = topology(ref, size, a.steps, a.shift, dev), topology(current, size, a.steps, a.shift, dev)
        same = all(np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) for x, y in zip(ta, tb))
        for rep in range(a.repeats):
            row = {"air_tets": size, "run": rep, "same_flips": bool(same)}
            for name, module in _alternated(ref, rep):
                bench.TetRemesher = module.TetRemesher
                r = bench.run(size, dev, a.shift, a.steps, 0.3)
                row[name] = r
            f0, f1 = row["ref"]["ms_per_pass_flipping"], row["new"]["ms_per_pass_flipping"]
            c0, c1 = row["ref"]["cpu_ms_per_pass_flipping"], row["new"]["cpu_ms_per_pass_flipping"]
            rows.append(row)
            print(f"{row['ref']['air_tets']:>9} {rep:>4} {f0:>13.2f} {f1:>13.2f} {f0 / f1:>6.2f} {c0:>8.2f} {c1:>8.2f} {c0 / c1:>6.2f} "
                  f"{row['ref']['ms_per_pass_idle']:>9.2f} "
                  f"{row['new']['ms_per_pass_idle']:>9.2f} {str(same):>11}", flush=True)
    steps = []
    if a.sizes:
        print(f"side by side, pass by pass ({a.repeats} runs): {'air tets':>9} {'passes':>7} {'ref ms':>8} {'new ms':>8} "
              f"{'ratio (median, quartiles)':>26} {'same flips':>11} {'idle ref':>9} {'idle new':>9} {'mean ref':>9} {'mean new':>9} {'ratio of sums':>13}")
    for size in a.sizes:
        row = lockstep(ref, size, a.steps, a.shift, dev, a.repeats)
        steps.append(row)
        q0, q1 = row["ratio_quartiles"]
        print(f"{'':>{len('side by side, pass by pass') + len(str(a.repeats)) + 9}} {row['air_tets']:>9} {row['flipping_passes']:>7} "
              f"{row['ref_ms']:>8.2f} {row['new_ms']:>8.2f} {row['ratio_median']:>8.2f} ({q0:.2f}-{q1:.2f}){'':>5} {str(row['same_flips']):>11} "
              f"{row['ref_idle_ms']:>9.2f} {row['new_idle_ms']:>9.2f} {row['ref_ms_mean']:>9.2f} {row['new_ms_mean']:>9.2f} {row['ratio_of_sums']:>13.2f}", flush=True)
        print(f"{'':>{len('side by side, pass by pass') + len(str(a.repeats)) + 9}} CPU time: ref {row['ref_cpu_ms']:.2f} ms, new {row['new_cpu_ms']:.2f} "
              f"(median ratio {row['cpu_ratio_median']:.2f}, ratio of sums {row['cpu_ratio_of_sums']:.2f})", flush=True)
        print(f"{'':>{len('side by side, pass by pass') + len(str(a.repeats)) + 9}} each pass's best of the {a.repeats} runs (median): flipping "
              f"ref {row['ref_best_ms']:.2f} ms, new {row['new_best_ms']:.2f} (CPU {row['ref_best_cpu_ms']:.2f} / {row['new_best_cpu_ms']:.2f}); "
              f"nothing to flip ref {row['ref_best_idle_ms']:.2f}, new {row['new_best_idle_ms']:.2f}", flush=True)
    scenes = []
    if a.scene:
        print(f"{a.scene} ({a.frames} frames): {'run':>4} {'ref remesh ms/frame':>20} {'new':>8} {'ratio':>6} {'ref step ms/frame':>18} {'new':>8} "
              f"{'flips ref/new':>14} {'inverted':>9} {'intersections':>14} {'same end':>9}")
        for rep in range(a.repeats):
            row = {"scene": a.scene, "frames": a.frames, "run": rep}
            for name, module in _alternated(ref, rep):
                row[name] = scene_run(module, a.scene, a.frames, dev)
            sa, sb = row["ref"].pop("state"), row["new"].pop("state")
            row["same_end"] = all(np.array_equal(u, v) for u, v in zip(sa, sb))
            scenes.append(row)
            o, n = row["ref"], row["new"]
            print(f"{'':>{len(a.scene) + 14}} {rep:>4} {o['remesh_ms_per_frame']:>20.2f} {n['remesh_ms_per_frame']:>8.2f} "
                  f"{o['remesh_ms_per_frame'] / n['remesh_ms_per_frame']:>6.2f} {o['step_ms_per_frame']:>18.2f} {n['step_ms_per_frame']:>8.2f} "
                  f"{o['flips']:>6}/{n['flips']:<7} {o['max_inverted']:>4}/{n['max_inverted']:<4} {o['intersections']:>7}/{n['intersections']:<6} "
                  f"{str(row['same_end']):>9}", flush=True)
    twins = []
    if a.scene:
        row = scene_side_by_side(ref, a.scene, a.frames, dev)
        twins.append(row)
        q0, q1 = row["ratio_quartiles"]
        print(f"{a.scene}, side by side, pass by pass: {row['flipping_passes']} flipping passes, ref {row['ref_ms_sum']:.1f} ms, "
              f"new {row['new_ms_sum']:.1f} ms ({row['ratio_of_sums']:.2f}x; per pass median {row['ratio_median']:.2f}, "
              f"quartiles {q0:.2f}-{q1:.2f}), same flips {row['same_flips']}; CPU time ref {row['ref_cpu_ms_sum']:.1f} ms, new {row['new_cpu_ms_sum']:.1f} "
              f"({row['cpu_ratio_of_sums']:.2f}x, per pass median {row['cpu_ratio_median']:.2f})", flush=True)
    commit = git_commit()
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"device": str(dev), "ref": a.ref, "commit": commit, "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                   "load_average": os.getloadavg(), "settings": vars(a), "rows": rows, "side_by_side": steps, "scenes": scenes, "scene_side_by_side": twins}, f, indent=1)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
