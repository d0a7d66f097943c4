"""The order a sweep's threads take the constraints in: Jacobi by each element's lowest particle (its default,
``Solver._locality_order``) against the color-sorted order; gs's colors with their elements by id (the default)
against by lowest particle; and gs's per-color launches from copies in color order (colored_copy.py, the default
on a GPU) against through the order, on one scene.

    python benchmarks/bench_sweep_order.py --device cuda:0 --catwalk --frames 120
    python benchmarks/bench_sweep_order.py --frames 20 --set layers=6 --set resolution=16      # a small CPU run

Each variant is its own simulation (gs's reordered colors on a model of its own); they step in alternating
chunks of frames, so that all see the same machine load, and each frame is timed to the device's end. Every
``--check-every`` frames and at the last, each is checked with the exact intersection and layer-order checks.
At each one's final state one air sweep and one distance sweep (the launches and their apply) are timed alone,
``--sweeps`` times (the positions they move are put back after). Jacobi runs 8 substeps x 16 iterations + 8 air
passes, gs the scene's defaults. Within a gs color no two elements share a particle, so the order inside a
color changes no result: each gs row says whether its final positions equal those of "gs colors by id" bit for bit. Prints a table; writes ``--out`` (JSON, the
device in every row). A scene the remesher changes is refused (the reordered colors would be rewritten).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import warp as wp

from airmesh_warp.tools.bench import write_rows_json

CATWALK = {"layers": 28, "resolution": 44}
JACOBI = {"solver": "jacobi", "substeps": 8, "iterations": 16, "air_passes": 8}
VARIANTS = {  # name: (solver overrides, Jacobi in color order, gs colors by lowest particle, gs through the order)
    "jacobi locality": (JACOBI, False, False, False),
    "jacobi colors": (JACOBI, True, False, False),
    "gs colors by id": ({"solver": "gs"}, False, False, False),
    "gs colors by particle": ({"solver": "gs"}, False, True, False),
    "gs through order": ({"solver": "gs"}, False, False, True),
}


def timed(device, fn) -> float:
    """Seconds fn() takes to its end on the device."""
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    fn()
    wp.synchronize_device(device)
    return time.perf_counter() - t0


def colors_by_particle(cs) -> None:
    """Reorders each color of ``cs`` by its elements' lowest particle, on the host copy and the device."""
    from airmesh_warp.solver import locality_order
    from airmesh_warp.transfer import upload

    order = cs.order_host.copy()
    for c in range(len(cs.offsets) - 1):
        part = order[cs.offsets[c] : cs.offsets[c + 1]]
        order[cs.offsets[c] : cs.offsets[c + 1]] = part[locality_order(np.asarray(cs.elements)[part])]
    cs.order_host = order
    upload(cs.order, order)


def sweep_ms(sim, kind: str, sweeps: int) -> float:
    """Milliseconds of one sweep of ``kind`` (air or distances) at sim's state, launched alone; the state is put back."""
    from airmesh_warp.kernel_args import particles_of, xpbd_of
    from airmesh_warp.kernels import constraints as ck

    solver, state = sim.solver, sim.state
    saved = wp.clone(state.x)
    p = particles_of(solver, state)
    d = sim.model.distances
    dt = 1.0 / (sim.settings.fps * sim.settings.substeps)

    def one():
        if kind == "air":
            solver._project_air(p)
        else:
            solver._project(ck.solve_distances, d, solver._structs(xpbd_of, d.rest, d.compliance, d.lambdas, 1.0 / (dt * dt)), p)
            solver._apply_jacobi(p.x)

    one()  # compiled and warm
    seconds = timed(sim.device, lambda: [one() for _ in range(sweeps)])
    wp.copy(state.x, saved)
    return seconds * 1e3 / sweeps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--scene", default="layers_drop_3d")
    ap.add_argument("--catwalk", action="store_true", help="layers_drop_3d at the Cat Walk size (28 sheets of 44 x 44)")
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"some of: {', '.join(VARIANTS)}")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--chunk", type=int, default=10, help="frames each simulation steps before the next one's turn")
    ap.add_argument("--check-every", type=int, default=10)
    ap.add_argument("--sweeps", type=int, default=50)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "sweep_order.json"))
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    from airmesh_warp.params import parse_set_options
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.simulation import Simulation

    names = args.variants.split(",")
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        sys.exit(f"error: unknown variant {unknown[0]!r} (known: {', '.join(VARIANTS)})")
    scene = BUILTIN[args.scene]
    base = {**(CATWALK if args.catwalk else {}), **parse_set_options(args.set), "check_intersections": False}
    sims, models, build = {}, {}, {}
    for name in names:
        solver, color_order, by_particle, indirect = VARIANTS[name]
        values = scene.resolve({**base, **solver})
        key = (values["solver"], by_particle)  # jacobi's two share a model; the reordered gs colors have their own
        t0 = time.perf_counter()
        sim = sims[name] = Simulation(scene, values, device=args.device, model=models.get(key))
        build[name] = time.perf_counter() - t0
        if sim.remesher is not None:
            sys.exit(f"error: scene '{args.scene}' remeshes; its colors would be rewritten")
        if key not in models and by_particle:
            for cs in (sim.model.air, sim.model.distances):
                colors_by_particle(cs)
        models[key] = sim.model
        sim.solver.jacobi_color_order = color_order
        sim.solver.colored_copies = not indirect
    stats = {n: {"ms": [], "inverted": 0, "intersections": 0, "order_violations": 0, "checks": 0} for n in names}
    for sim in sims.values():
        sim.step_frame()  # compiles, captures
    done = 0
    while done < args.frames:
        n = min(args.chunk, args.frames - done)
        for name in names:
            sim, st = sims[name], stats[name]
            for k in range(n):
                metrics = []
                st["ms"].append(timed(sim.device, lambda: metrics.append(sim.step_frame())) * 1e3)
                st["inverted"] = max(st["inverted"], metrics[0].inverted)
                frame = done + k + 1
                if frame % args.check_every == 0 or frame == args.frames:
                    st["intersections"] += sim.count_intersections()
                    st["order_violations"] += sim.count_order_violations()
                    st["checks"] += 1
        done += n
    rows = []
    reference = sims["gs colors by id"].positions() if "gs colors by id" in sims else None
    for name in names:
        st, sim = stats[name], sims[name]
        same = None if reference is None or sim.settings.mode != "gs" else bool(np.array_equal(sim.positions(), reference))
        s = sim.settings
        rows.append({
            "variant": name, "device": str(sim.device), "scene": args.scene, "overrides": {k: v for k, v in base.items() if k != "check_intersections"},
            "solver": s.mode, "substeps": s.substeps, "iterations": s.iterations, "air_passes": s.air_passes,
            "particles": sim.model.num_particles, "air_tets": sim.model.air.count, "frames": args.frames, "build_s": round(build[name], 3),
            "ms_per_frame": round(float(np.mean(st["ms"])), 3), "ms_per_frame_median": round(float(np.median(st["ms"])), 3),
            "ms_last_20_frames": round(float(np.mean(st["ms"][-20:])), 3),
            "air_sweep_ms": round(sweep_ms(sim, "air", args.sweeps), 4), "distance_sweep_ms": round(sweep_ms(sim, "distances", args.sweeps), 4),
            "same_positions_as_gs_by_id": same, "max_inverted": st["inverted"], "intersections": st["intersections"], "order_violations": st["order_violations"], "checks": st["checks"],
        })
    print(f"{'variant':22} {'setting':10} {'ms/frame':>9} {'median':>8} {'last 20':>8} {'air sweep':>10} {'dist sweep':>11} {'inv':>5} {'pairs':>6} {'order':>6} {'same':>5}")
    for r in rows:
        setting = f"{r['substeps']}x{r['iterations']}+{r['air_passes']}"
        print(f"{r['variant']:22} {setting:10} {r['ms_per_frame']:9.2f} {r['ms_per_frame_median']:8.2f} {r['ms_last_20_frames']:8.2f} {r['air_sweep_ms']:10.4f} "
              f"{r['distance_sweep_ms']:11.4f} {r['max_inverted']:5d} {r['intersections']:6d} {r['order_violations']:6d} {str(r['same_positions_as_gs_by_id']):>5}")
    by = {r["variant"]: r for r in rows}
    for new, old in (("jacobi locality", "jacobi colors"), ("gs colors by particle", "gs colors by id"), ("gs colors by id", "gs through order")):
        if new in by and old in by:
            a, b = by[new], by[old]
            print(f"{new} / {old}: ms/frame {a['ms_per_frame'] / b['ms_per_frame']:.3f}, air sweep {a['air_sweep_ms'] / b['air_sweep_ms']:.3f}, "
                  f"distance sweep {a['distance_sweep_ms'] / b['distance_sweep_ms']:.3f}")
    write_rows_json(args.out, args.device, rows)


if __name__ == "__main__":
    main()
