"""Host recoloring after flips: recolor_changed and color_groups now against their previous versions.

The previous versions (kept below as the baseline): recolor_changed in numpy Jones-Plassmann rounds over
every (changed constraint, neighbour) pair, rebuilt each call; color_groups sorting int32 colors. Now:
recolor_changed colors the changed constraints one by one in priority order on per-particle color sets
(the same colors, by the rounds' definition) and color_groups sorts the colors as uint8/uint16 (radix).

Each scene runs at its defaults (layers_slide_3d: ``--frames``) with the previous and the current versions
patched in, alternated (old, new, new, old: the machine may be shared, read the ratios), and the final
positions of the two must be equal bit for bit. Reported per scene: the remesh part's CPU ms a frame (3D:
apply_tet_remesh, the air set and its colors; 2D: model.recolor, the colors and their upload), the run's
wall ms a frame, and recolor_changed's ms per call on the calls the run made, replayed (old and new
alternated, equal results asserted). Also recolor_changed on synthetic grids of triangles, 1 % and 30 % of
them rewritten to random particles (the simulation recolors incrementally up to 30 %), and a batched 2D
sweep with the host remesher (``--sweep`` points in one batch).

    python benchmarks/bench_recolor.py [--frames 30] [--scenes layers_slide_3d mixer_2d ...] [--reps 5]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np
import warp as wp

from airmesh_warp.tools.bench import git_commit
from airmesh_warp import coloring, device_flips, incidence, model, remesh3d, replicas, run_remesh, simulation, solver
from airmesh_warp.coloring import _check_elements, _incidences, _sorted_unique, recolor_priority
from airmesh_warp.errors import InputError
from airmesh_warp.scenes import BUILTIN

HERE = os.path.dirname(os.path.abspath(__file__))
SCENES = ["layers_slide_3d", "mixer_2d", "pile_2d", "stack_compress_2d", "box_rotate_2d"]
USERS = {"recolor_changed": [coloring, model, remesh3d],
         "color_groups": [coloring, model, remesh3d, run_remesh, solver, replicas, device_flips, incidence]}


def recolor_changed_rounds(elements, colors, changed_ids, num_particles: int):
    """recolor_changed before this change (the baseline): numpy rounds over all neighbour pairs."""
    elements = _check_elements(elements, num_particles)
    k = elements.shape[0]
    colors = np.array(colors, dtype=np.int32, copy=True)
    if colors.shape != (k,):
        raise InputError(f"colors must have shape ({k},), got {colors.shape}")
    changed = np.asarray(changed_ids, dtype=np.int64).ravel()
    is_changed = np.zeros(k, bool)
    is_changed[changed] = True
    changed = np.flatnonzero(is_changed)
    if changed.size == 0:
        return colors, (int(colors.max()) + 1 if k else 0)
    touched = np.zeros(num_particles + 1, bool)
    ce = elements[changed]
    touched[ce[ce >= 0]] = True
    el = np.where(elements >= 0, elements, num_particles)
    hood = np.nonzero(touched[el].any(axis=1))[0]
    part, cid = _incidences(elements[hood])
    cid = hood[cid]
    uniq, starts, sizes = _sorted_unique(part)
    slot = np.full(num_particles, -1, np.int64)
    slot[uniq] = np.arange(uniq.size)
    a = elements.shape[1]
    ci = np.repeat(np.arange(changed.size, dtype=np.int64), a)
    cp = ce.ravel()
    keep = cp >= 0
    ci, cp = ci[keep], cp[keep]
    g = slot[cp]
    reps = sizes[g]
    src = np.repeat(ci, reps)
    off = np.arange(int(reps.sum()), dtype=np.int64) - np.repeat(np.cumsum(reps) - reps, reps)
    nbr = cid[np.repeat(starts[g], reps) + off]
    keep = nbr != changed[src]
    src, nbr = src[keep], nbr[keep]
    colors[changed] = -1
    nbr_changed = is_changed[nbr]
    prio = np.zeros(k, np.uint64)
    prio[changed] = recolor_priority(changed)
    pending = np.ones(changed.size, bool)
    src_prio = prio[changed[src]]
    while pending.any():
        blocking = nbr_changed & (colors[nbr] < 0) & (prio[nbr] < src_prio)
        blocked = np.zeros(changed.size, bool)
        blocked[src[blocking]] = True
        ready = pending & ~blocked
        rows = np.flatnonzero(ready)
        rowpos = np.full(changed.size, -1, np.int64)
        rowpos[rows] = np.arange(rows.size)
        width = int(colors.max()) + 2
        used = np.zeros((rows.size, width), bool)
        m = ready[src] & (colors[nbr] >= 0)
        used[rowpos[src[m]], colors[nbr[m]]] = True
        colors[changed[rows]] = np.argmin(used, axis=1).astype(np.int32)
        pending &= ~ready
        keep = pending[src]
        src, nbr, nbr_changed, src_prio = src[keep], nbr[keep], nbr_changed[keep], src_prio[keep]
    return colors, int(colors.max()) + 1


def color_groups_int32(colors, num_colors: int):
    """color_groups before this change (the baseline): the stable argsort of the colors as they come."""
    colors = np.asarray(colors)
    order = np.argsort(colors, kind="stable").astype(np.int32)
    counts = np.bincount(colors, minlength=num_colors) if colors.size else np.zeros(num_colors, np.int64)
    offsets = np.zeros(num_colors + 1, np.int32)
    np.cumsum(counts, out=offsets[1:])
    return order, offsets


VERSIONS = {"old": {"recolor_changed": recolor_changed_rounds, "color_groups": color_groups_int32},
            "new": {"recolor_changed": coloring.recolor_changed, "color_groups": coloring.color_groups}}


def use(version: str, record: list | None = None) -> None:
    """Patches a version's functions into every module that imported them (record: recolor_changed's calls)."""
    for name, f in VERSIONS[version].items():
        if record is not None and name == "recolor_changed":
            f = recording(f, record)
        for module in USERS[name]:
            setattr(module, name, f)


def recording(f, calls: list):
    def recorded(elements, colors, changed, num_particles):
        calls.append((np.array(elements), np.array(colors), np.array(changed), num_particles))
        return f(elements, colors, changed, num_particles)
    return recorded


class RemeshPart:
    """CPU ms spent in the simulation's recoloring step (3D: apply_tet_remesh; 2D: model.recolor)."""

    def __init__(self):
        self.ms = 0.0
        for attr in ("apply_tet_remesh", "recolor"):
            setattr(run_remesh, attr, self._timed(getattr(run_remesh, attr)))

    def _timed(self, f):
        def timed(*args, **kwargs):
            t0 = time.process_time()
            try:
                return f(*args, **kwargs)
            finally:
                self.ms += (time.process_time() - t0) * 1e3
        return timed


def run_scene(scene: str, frames: int | None, version: str, part: RemeshPart, record: list | None = None):
    use(version, record)
    sim = simulation.Simulation(BUILTIN[scene], BUILTIN[scene].resolve({} if frames is None else {"frames": frames}), device="cpu")
    n = sim.settings.frames
    part.ms = 0.0
    t0 = time.perf_counter()
    sim.run(n)
    wall = (time.perf_counter() - t0) * 1e3
    return sim.state.x.numpy().copy(), part.ms / n, wall / n, n


def replay(calls: list, reps: int) -> dict:
    """recolor_changed's ms per call on recorded calls, old and new alternated; their results must be equal."""
    for args in calls:
        a, b = recolor_changed_rounds(*args), coloring.recolor_changed(*args)
        assert a[1] == b[1] and np.array_equal(a[0], b[0]), "recolor_changed differs from the baseline"
    total = {"old": 0.0, "new": 0.0}
    for rep in range(reps):
        for version in ("old", "new") if rep % 2 == 0 else ("new", "old"):
            f = VERSIONS[version]["recolor_changed"]
            t0 = time.perf_counter()
            for args in calls:
                f(*args)
            total[version] += time.perf_counter() - t0
    return {v: total[v] / (reps * max(1, len(calls))) * 1e3 for v in total}


def sweep(points: int, reps: int) -> dict:
    """A batched 2D sweep (bench_sweep.py's: stack_compress_2d, 30 frames, one batch of ``points``, the host
    remesher): recolor_changed's ms per call and the sweep's wall s, old and new alternated; the result rows
    (every metric but times) must be equal."""
    from bench_sweep import make_spec
    from airmesh_warp.tools.sweep import load_sweep, run_sweep

    tmp = tempfile.mkdtemp()
    spec = load_sweep(make_spec(tmp, points, 30, 3, 12, "auto"))
    use("new")
    run_sweep(spec, os.path.join(tmp, "warm"), device="cpu", batch=points)
    spent = {"old": [0, 0.0], "new": [0, 0.0]}
    wall = {"old": [], "new": []}
    rows = {}
    for rep in range(reps):
        for version in ("old", "new") if rep % 2 == 0 else ("new", "old"):
            use(version)
            f = VERSIONS[version]["recolor_changed"]
            for module in USERS["recolor_changed"]:
                setattr(module, "recolor_changed", timing(f, spent[version]))
            out = os.path.join(tmp, f"{version}{rep}")
            t0 = time.perf_counter()
            run_sweep(spec, out, device="cpu", batch=points)
            wall[version].append(time.perf_counter() - t0)
            rows[out] = [{k: v for k, v in json.loads(line).items() if "ms" not in k and "wall" not in k}
                         for line in open(os.path.join(out, "results.jsonl"))]
    first = next(iter(rows.values()))
    assert all(r == first for r in rows.values()), "sweep rows differ"
    use("new")
    return {"points": points, "calls_per_sweep": spent["new"][0] // reps, "rows_equal": True,
            "recolor_changed_ms_per_call": {v: spent[v][1] / spent[v][0] * 1e3 for v in spent},
            "sweep_wall_s": {v: float(np.median(wall[v])) for v in wall}}


def timing(f, spent: list):
    def timed(*args):
        t0 = time.perf_counter()
        try:
            return f(*args)
        finally:
            spent[0] += 1
            spent[1] += time.perf_counter() - t0
    return timed


def grid_triangles(cells: int) -> tuple[np.ndarray, int]:
    idx = np.arange((cells + 1) ** 2).reshape(cells + 1, cells + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]), (cells + 1) ** 2


def synthetic(cells: int, fraction: float, reps: int) -> dict:
    """A grid's coloring after a fraction of its triangles were rewritten to random particles."""
    tris, n = grid_triangles(cells)
    colors, _ = coloring.color_constraints(tris, n, balance_ratio=None)
    rng = np.random.default_rng(cells)
    changed = rng.choice(len(tris), max(1, int(fraction * len(tris))), replace=False)
    tris = tris.copy()
    tris[changed] = rng.integers(0, n, size=(changed.size, 3))
    ms = replay([(tris, colors, changed, n)], reps)
    return {"triangles": int(len(tris)), "changed": int(changed.size), "recolor_changed_ms_per_call": ms}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=SCENES)
    ap.add_argument("--frames", type=int, default=30, help="frames of layers_slide_3d (2D scenes: their defaults)")
    ap.add_argument("--reps", type=int, default=5, help="replays of the recorded calls per version")
    ap.add_argument("--grids", type=int, nargs="*", default=[100, 300], help="cells a side of the synthetic grids")
    ap.add_argument("--sweep", type=int, default=64, help="points of the batched 2D sweep (0: skip it)")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "recolor_cpu.json"))
    a = ap.parse_args()
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    part = RemeshPart()
    rows = []
    print(f"{'scene':>18} {'calls':>6} {'changed':>8} | {'ms/call old':>11} {'new':>7} {'ratio':>6} | "
          f"{'remesh part ms/frame old':>24} {'new':>7} {'ratio':>6} | {'run ms/frame old':>16} {'new':>7}")
    for scene in a.scenes:
        frames = a.frames if BUILTIN[scene].dimension == 3 else None
        calls: list = []
        got = {"old": [], "new": []}
        run_scene(scene, 3, "new", part)  # warm-up: kernels loaded
        for i, version in enumerate(("old", "new", "new", "old")):
            got[version].append(run_scene(scene, frames, version, part, calls if i == 0 else None))
        x = [g[0] for v in got for g in got[v]]
        assert all(np.array_equal(x[0], xi) for xi in x[1:]), f"{scene}: final positions differ"
        ms = replay(calls, a.reps)
        part_ms = {v: float(np.mean([g[1] for g in got[v]])) for v in got}
        wall_ms = {v: float(np.mean([g[2] for g in got[v]])) for v in got}
        row = {"scene": scene, "frames": got["new"][0][3], "calls": len(calls),
               "changed_median": float(np.median([c[2].size for c in calls])) if calls else 0.0,
               "recolor_changed_ms_per_call": ms, "remesh_part_ms_per_frame": part_ms, "run_ms_per_frame": wall_ms,
               "final_positions_equal": True}
        rows.append(row)
        print(f"{scene:>18} {len(calls):>6} {row['changed_median']:>8.0f} | {ms['old']:>11.3f} {ms['new']:>7.3f} "
              f"{ms['old'] / ms['new']:>6.2f} | {part_ms['old']:>24.3f} {part_ms['new']:>7.3f} "
              f"{part_ms['old'] / part_ms['new']:>6.2f} | {wall_ms['old']:>16.1f} {wall_ms['new']:>7.1f}")
    grids = [synthetic(cells, fraction, a.reps) for cells in a.grids for fraction in (0.01, 0.3)]
    for g in grids:
        ms = g["recolor_changed_ms_per_call"]
        print(f"grid of {g['triangles']} triangles, {g['changed']} rewritten: recolor_changed ms old {ms['old']:.2f} "
              f"new {ms['new']:.2f} ratio {ms['old'] / ms['new']:.2f}")
    batch = sweep(a.sweep, 3) if a.sweep else None
    if batch:
        ms, w = batch["recolor_changed_ms_per_call"], batch["sweep_wall_s"]
        print(f"sweep x{a.sweep} (host remesher, {batch['calls_per_sweep']} calls a sweep): recolor_changed ms old "
              f"{ms['old']:.3f} new {ms['new']:.3f} ratio {ms['old'] / ms['new']:.2f}; sweep s old {w['old']:.2f} new {w['new']:.2f}")
    commit = git_commit()
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"device": "cpu", "commit": commit, "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                   "load_average": os.getloadavg(), "settings": vars(a), "rows": rows, "grids": grids, "sweep": batch}, f, indent=1)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
