"""Where a 3D remesh pass's time goes, phase by phase: the CPU time of each part of TetRemesher.remesh in the
bench's slide (bench_remesh3d.py, the passes that flip) and, with ``--scene``, in a scene's run.

Each phase is timed by wrapping its method (process CPU time, about a microsecond a call): marking all
candidates, marking the new ones, the adjacency update, building the new tets, the exact check, the
selection, applying the flips; "other" is the rest of the pass. For a scene, also the simulation's part of
remeshing (apply_tet_remesh: the air set and its colors; the solver's rewiring).

With ``--pass-best R``: the slide run R times, and per flipping pass (the same passes every run) each phase's
best and the pass's best of the R runs: the figures of one pass at its quietest moments.

    python benchmarks/profile_remesh3d.py [--sizes 3000 30000] [--scene layers_slide_3d --frames 20] [--adjacency sorted]
    python benchmarks/profile_remesh3d.py --sizes 3000 --pass-best 30
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import defaultdict

import numpy as np
import warp as wp

import bench_remesh3d as bench
from airmesh_warp.tools.bench import git_commit
from airmesh_warp import remesh3d, run_remesh, simulation
from airmesh_warp.remesh3d_adjacency import TetAdjacency
from airmesh_warp.remesh3d_hash import HashedAdjacency
from airmesh_warp.remesh3d_switching import SwitchingAdjacency
from airmesh_warp.scenes import BUILTIN

HERE = os.path.dirname(os.path.abspath(__file__))
PHASES = [("mark all", remesh3d.TetRemesher, "_mark_all"), ("mark new", remesh3d.TetRemesher, "_mark_new"),
          ("adjacency", TetAdjacency, "update"), ("adjacency", HashedAdjacency, "update"), ("adjacency", SwitchingAdjacency, "update"),
          ("build", remesh3d, "build_flips"),
          ("exact check", remesh3d, "positive"), ("select", remesh3d, "select"),
          ("apply", remesh3d.TetRemesher, "_apply"), ("marked lists", remesh3d.TetRemesher, "_marked")]
SIMULATION = [("apply_tet_remesh", run_remesh, "apply_tet_remesh"), ("solver rewiring", simulation.Simulation, "_air_rewritten")]


class Phases:
    """CPU ms per phase, summed while ``on`` (the wrapped methods of PHASES and SIMULATION)."""

    def __init__(self, phases):
        self.ms = defaultdict(float)
        self.on = False
        self.depth = defaultdict(int)  # a phase's calls in progress: one wrapped method calling another counts once
        for name, owner, attr in phases:
            setattr(owner, attr, self._timed(name, getattr(owner, attr)))

    def _timed(self, name, f):
        def timed(*args, **kwargs):
            t0 = time.process_time()
            self.depth[name] += 1
            try:
                return f(*args, **kwargs)
            finally:
                self.depth[name] -= 1
                if self.on and self.depth[name] == 0:
                    self.ms[name] += (time.process_time() - t0) * 1e3
        return timed


def slide(phases: Phases, size: int, steps: int, shift: float, device) -> dict:
    """The phases of the slide's passes that flip: their mean per pass (chains of many small rounds included), the
    rounds, the pass's total."""
    pts, tets, prot, n, cell = bench.slab(size)
    rem = remesh3d.TetRemesher(tets, prot, device, flip_quality=0.3)
    rest, fraction = remesh3d.six_volumes(pts, tets), np.full(len(tets), 0.05)
    totals, rounds, passes, pass_ms = defaultdict(float), [], 0, []
    for s in range(steps + 1):
        x = wp.array(bench.slid(pts, n, cell, shift, s, steps).astype(np.float32), dtype=wp.vec3, device=device)
        for _ in range(2):
            phases.ms.clear()
            phases.on = s > 0  # step 0: the warm-up pass
            t0 = time.process_time()
            r = rem.remesh(x, rest, fraction)
            total = (time.process_time() - t0) * 1e3
            phases.on = False
            rest, fraction = r.rest, r.fraction
            if s > 0 and r.flips:
                passes += 1
                rounds.append(r.rounds)
                pass_ms.append(total)
                totals["pass"] += total
                for name, ms in phases.ms.items():
                    totals[name] += ms
    per_pass = {name: ms / passes for name, ms in totals.items()}
    per_pass["other"] = per_pass["pass"] - sum(v for k, v in per_pass.items() if k != "pass")
    return {"air_tets": int(len(tets)), "flipping_passes": passes, "rounds_mean": float(np.mean(rounds)), "ms_per_pass": per_pass,
            "ms_per_flipping_pass_median": float(np.median(pass_ms))}


def passes_best(phases: Phases, size: int, steps: int, shift: float, device, runs: int) -> list[dict]:
    """Per flipping pass of the slide: its flips and rounds, and each phase's and the whole pass's best CPU ms of
    ``runs`` runs of the slide."""
    pts, tets, prot, n, cell = bench.slab(size)
    xs = [wp.array(bench.slid(pts, n, cell, shift, s, steps).astype(np.float32), dtype=wp.vec3, device=device) for s in range(steps + 1)]
    best: dict = {}
    for _ in range(runs):
        rem = remesh3d.TetRemesher(tets, prot, device, flip_quality=0.3)
        rest, fraction = remesh3d.six_volumes(pts, tets), np.full(len(tets), 0.05)
        for s in range(steps + 1):
            for k in range(2):
                phases.ms.clear()
                phases.on = s > 0
                t0 = time.process_time()
                r = rem.remesh(xs[s], rest, fraction)
                total = (time.process_time() - t0) * 1e3
                phases.on = False
                rest, fraction = r.rest, r.fraction
                if s > 0 and r.flips:
                    row = best.setdefault((s, k), {"step": s, "pass": k, "flips": r.flips, "rounds": r.rounds, "ms": {}})
                    for name, ms in [*phases.ms.items(), ("pass", total)]:
                        row["ms"][name] = min(row["ms"].get(name, np.inf), ms)
    return [best[key] for key in sorted(best)]


def scene_run(phases: Phases, scene: str, frames: int, device) -> dict:
    """The phases of a scene's remeshing at its defaults, per frame (after two warm-up frames)."""
    sim = simulation.Simulation(BUILTIN[scene], device=device)
    sim.run(2)
    phases.ms.clear()
    wrapped = sim.remesher.remesh
    total, passes = [0.0], []  # passes: (CPU ms, flips) of each pass

    def timed(*args, **kwargs):
        t0 = time.process_time()
        flips = 0
        try:
            result = wrapped(*args, **kwargs)
            flips = result.flips
            return result
        finally:
            ms = (time.process_time() - t0) * 1e3
            total[0] += ms
            passes.append((ms, flips))
    sim.remesher.remesh = timed
    phases.on = True
    sim.run(frames)
    phases.on = False
    per_frame = {name: ms / frames for name, ms in phases.ms.items()}
    per_frame["pass"] = total[0] / frames
    inside = list(dict.fromkeys(name for name, _, _ in PHASES))
    per_frame["other"] = per_frame["pass"] - sum(per_frame.get(k, 0.0) for k in inside)
    h = sim.history[-frames:]
    ms, flips = np.array([p[0] for p in passes]), np.array([p[1] for p in passes])
    flipped = ms[flips > 0]
    return {"scene": scene, "frames": frames, "remesh_ms_per_frame": float(np.mean([m.remesh_ms for m in h])),
            "cpu_ms_per_frame": per_frame, "air_tets": int(sim.model.air.count), "passes": int(len(ms)),
            "flipping_passes": int(len(flipped)), "flips_per_flipping_pass": float(np.mean(flips[flips > 0])) if len(flipped) else 0.0,
            "ms_per_pass_median": float(np.median(ms)) if len(ms) else 0.0,
            "ms_per_flipping_pass_median": float(np.median(flipped)) if len(flipped) else 0.0,
            "ms_per_flipping_pass_quartiles": [float(q) for q in np.percentile(flipped, [25, 75])] if len(flipped) else []}


def show(title: str, ms: dict) -> None:
    print(title)
    for name in list(dict.fromkeys(n for n, _, _ in PHASES + SIMULATION)) + ["other", "pass"]:
        if name in ms:
            print(f"  {name:>18} {ms[name]:8.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    bench.add_case_arguments(ap, [3000, 30000], "remesh3d_phases.json")
    ap.add_argument("--scene", help="also a 3D scene at its defaults (for example layers_slide_3d)")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--pass-best", type=int, default=0, metavar="R",
                    help="also each flipping pass's best of R runs of the slide, phase by phase")
    ap.add_argument("--adjacency", choices=remesh3d.TetRemesher.ADJACENCIES, default=remesh3d.TetRemesher.default_adjacency,
                    help="the remesher's adjacency on the CPU (TetRemesher.default_adjacency)")
    a = ap.parse_args()
    remesh3d.TetRemesher.default_adjacency = a.adjacency
    wp.config.quiet = True
    wp.init()
    dev = wp.get_device(a.device)
    phases = Phases(PHASES + SIMULATION)
    rows = [slide(phases, size, a.steps, a.shift, dev) for size in a.sizes]
    for r in rows:
        show(f"{r['air_tets']} air tets: CPU ms a flipping pass, mean ({r['flipping_passes']} passes, {r['rounds_mean']:.1f} rounds each)", r["ms_per_pass"])
    best = {size: passes_best(phases, size, a.steps, a.shift, dev, a.pass_best) for size in a.sizes} if a.pass_best else {}
    names = list(dict.fromkeys(n for n, _, _ in PHASES)) + ["pass"]
    for size, rows in best.items():
        print(f"{size} tets, each flipping pass's best of {a.pass_best} runs, CPU ms: " + " ".join(f"{n:>12}" for n in ["step", "flips", "rounds", *names]))
        for r in rows:
            print(" " * 40 + " ".join(f"{v:>12}" for v in [r["step"], r["flips"], r["rounds"]]) + " "
                  + " ".join(f"{r['ms'].get(n, 0.0):12.3f}" for n in names))
    scenes = [scene_run(phases, a.scene, a.frames, dev)] if a.scene else []
    for r in scenes:
        show(f"{r['scene']} ({r['frames']} frames): CPU ms a frame (remesh_ms a frame: {r['remesh_ms_per_frame']:.1f})", r["cpu_ms_per_frame"])
        print(f"  {r['air_tets']} air tets, {r['passes']} passes, {r['flipping_passes']} of them flipping ({r['flips_per_flipping_pass']:.0f} flips each):"
              f" CPU ms a flipping pass, median {r['ms_per_flipping_pass_median']:.2f} (quartiles {', '.join(f'{q:.2f}' for q in r['ms_per_flipping_pass_quartiles'])}),"
              f" a pass {r['ms_per_pass_median']:.2f}")
    for r in rows:
        print(f"  the slide at {r['air_tets']} air tets: CPU ms a flipping pass, median {r['ms_per_flipping_pass_median']:.2f}")
    commit = git_commit()
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"device": str(dev), "commit": commit, "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                   "load_average": os.getloadavg(), "settings": vars(a), "slide": rows, "scenes": scenes,
                   "passes_best": {str(size): r for size, r in best.items()}}, f, indent=1)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
