"""How fast plain and Chebyshev-accelerated Jacobi (chebyshev_rho) restore the air, sweep by sweep, from one state.

    python benchmarks/bench_chebyshev_sweeps.py [--layers 6 --resolution 16 --frames 20]

layers_drop_3d is run with the defaults (gs) for --frames frames; from the state it ends in (sheets resting on
each other), each setting runs one substep of length 1/fps / --split (2 by default: a quarter of
the scene's 8 substeps, so that the prediction presses the air) with 1..32 iterations and no air passes, and the air tets are counted after it:
violated (C < c_min, the unilateral constraint), inverted (C < 0), and the summed violation sum(c_min - C) / sum(c_min).
The same from a jittered state (moving particles displaced by 0.3 x the median air edge, seed 3), where most
tets start violated. Prints a table and writes benchmarks/results/chebyshev_sweeps.json.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
import warp as wp

from airmesh_warp.tools.bench import git_commit

SETTINGS = {  # label: solver parameters over the plain jacobi's
    "plain": {},
    "c0.9/2": {"chebyshev_rho": 0.9, "chebyshev_start": 2},
    "c0.95/2": {"chebyshev_rho": 0.95, "chebyshev_start": 2},
    "c0.99/2": {"chebyshev_rho": 0.99, "chebyshev_start": 2},
    "c0.95/1": {"chebyshev_rho": 0.95, "chebyshev_start": 1},
    "relaxation 1": {"relaxation": 1.0},
    "c0.95/2 relaxation 1": {"chebyshev_rho": 0.95, "chebyshev_start": 2, "relaxation": 1.0},
}
ITERATIONS = (1, 2, 4, 8, 16, 32)


def air_violation(x: np.ndarray, tets: np.ndarray, c_min: np.ndarray) -> tuple[int, int, float]:
    """(violated, inverted, summed violation / summed c_min) of the air tets at positions x, C = 6V in float64."""
    p = x.astype(np.float64)[tets]
    c = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])
    short = np.maximum(c_min - c, 0.0)
    return int((c < c_min).sum()), int((c < 0.0).sum()), float(short.sum() / c_min.sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layers", type=int, default=6)
    ap.add_argument("--resolution", type=int, default=16)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--split", type=int, default=2, help="the substep is 1/fps / this (the default scene's: 8)")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "chebyshev_sweeps.json"))
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.simulation import Simulation

    scene = BUILTIN["layers_drop_3d"]
    size = {"layers": args.layers, "resolution": args.resolution, "check_intersections": False}
    sim = Simulation(scene, scene.resolve({**size, "frames": args.frames}), device="cpu")
    sim.run(args.frames)
    model = sim.model
    tets, c_min = model.air.elements, model.air.c_min.numpy().astype(np.float64)
    resting = (sim.state.x.numpy().copy(), sim.state.v.numpy().copy())
    rng = np.random.default_rng(3)
    x = resting[0].copy()
    moving = model.inv_mass_np > 0.0
    edge = float(np.median(np.linalg.norm(x[tets[:, 1]] - x[tets[:, 0]], axis=1)))
    x[moving] += rng.normal(0.0, 0.3 * edge, (int(moving.sum()), 3))
    starts = {"resting": resting, "jittered": (x.astype(np.float32), np.zeros_like(resting[1]))}
    dt = sim.frame_dt / args.split
    rows = []
    for start, (x0, v0) in starts.items():
        print(f"{start}: before the substep {air_violation(x0, tets, c_min)} (violated, inverted, violation)")
        for label, extra in SETTINGS.items():
            cells = []
            for k in ITERATIONS:
                values = scene.resolve({**size, "solver": "jacobi", "iterations": k, "air_passes": 0, **extra})
                run = Simulation(scene, values, device="cpu", model=model)
                run.state.x.assign(x0)
                run.state.v.assign(v0)
                run.solver.substep(run.state, dt)
                xk = run.state.x.numpy()
                violated, inverted, short = air_violation(xk, tets, c_min) if np.isfinite(xk).all() else (-1, -1, float("nan"))
                cells.append({"iterations": k, "violated": violated, "inverted": inverted, "violation": short})
            rows.append({"start": start, "setting": label, "parameters": extra, "after": cells})
            print(f"  {label:22} " + "  ".join(f"{c['iterations']:2d}: {c['violated']:5d}/{c['inverted']:4d}/{c['violation']:.2e}" for c in cells), flush=True)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"commit": git_commit(), "layers": args.layers, "resolution": args.resolution, "frames": args.frames,
                   "air_tets": int(model.air.count), "dt": dt, "rows": rows}, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
