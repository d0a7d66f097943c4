"""Where one Jacobi sweep of the 3D air goes: the solver's sweep against diagnostic kernels that each leave
out one part of it, at a contact state of the Cat Walk size.

    python benchmarks/bench_air_sweep.py --device cuda:0 --catwalk --frames 60
    python benchmarks/bench_air_sweep.py --set layers=6 --set resolution=16 --frames 20      # a small CPU run

The scene runs ``--frames`` frames of jacobi 16x8+8 first (the layers land and press their air), then, at that
state, each kernel is launched ``--sweeps`` times over all air tets and timed to the device's end (the
positions put back after the solver's sweep). Kernels:

- ``solver``: the solver's air sweep and its apply (``Solver._project_air``, locality order);
- ``solver, color order``: the same in the color-sorted order;
- ``solver, gather``: the solver's gather form of the sweep (``jacobi_gather``, kernels/air_gather.py: one thread a
  particle over its incidence row, mass ratios and the friction push as the scatter) and its apply;
- ``read``: the tets and positions read and each tet's C evaluated, nothing written (the sweep's loads);
- ``read + step``: also the masses and the step of the violated tets, nothing written;
- ``scatter vec3``: the violated tets' corrections summed atomically into a vec3 per particle, no count;
- ``scatter vec3 + count``: what the solver's kernel does (without its apply);
- ``gather + apply``: one thread a particle over its incidence row (no atomics, the same sum on every run):
  each incident tet's C, and where violated its step, evaluated again per corner, the particle's mean
  correction applied into a second position buffer (the apply and the zeroing of the sums fused in).

The diagnostic kernels run in locality order. Also prints the share of tets violated at the state. Writes
``--out`` (JSON, the device in every row).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import warp as wp

from airmesh_warp.kernels.constraints3d import air_tet_grad, air_tet_grad1, air_tet_grad2, air_tet_grad3, air_tet_grad4, air_tet_step, det3
from airmesh_warp.tools.bench import write_rows_json

CATWALK = {"layers": 28, "resolution": 44}
READ, STEP, SCATTER, SCATTER_COUNT = 0, 1, 2, 3
KERNELS = {"read": READ, "read + step": STEP, "scatter vec3": SCATTER, "scatter vec3 + count": SCATTER_COUNT}


@wp.kernel
def air_sweep_part(order: wp.array(dtype=wp.int32), tets: wp.array(dtype=wp.vec4i), c_min: wp.array(dtype=wp.float32),
                   x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=wp.float32), part: int,
                   delta: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), sink: wp.array(dtype=wp.float32)):
    e = order[wp.tid()]
    t = tets[e]
    p1 = x[t[0]]
    p2 = x[t[1]]
    p3 = x[t[2]]
    p4 = x[t[3]]
    c = det3(p2 - p1, p3 - p1, p4 - p1)
    if c >= c_min[e]:
        return
    if part == READ:
        sink[0] = c  # violated tets only: too few to cost; keeps the loads from being optimized away
        return
    w1 = inv_mass[t[0]]
    w2 = inv_mass[t[1]]
    w3 = inv_mass[t[2]]
    w4 = inv_mass[t[3]]
    s = air_tet_step(p1, p2, p3, p4, w1, w2, w3, w4, c_min[e])
    if part == STEP:
        sink[0] = s
        return
    wp.atomic_add(delta, t[0], air_tet_grad1(p1, p2, p3, p4) * (s * w1))
    wp.atomic_add(delta, t[1], air_tet_grad2(p1, p2, p3, p4) * (s * w2))
    wp.atomic_add(delta, t[2], air_tet_grad3(p1, p2, p3, p4) * (s * w3))
    wp.atomic_add(delta, t[3], air_tet_grad4(p1, p2, p3, p4) * (s * w4))
    if part == SCATTER_COUNT:
        for k in range(4):
            wp.atomic_add(count, t[k], 1)


@wp.kernel
def air_gather_apply(start: wp.array(dtype=wp.int32), codes: wp.array(dtype=wp.int32), tets: wp.array(dtype=wp.vec4i),
                     c_min: wp.array(dtype=wp.float32), x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=wp.float32),
                     x_out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    d = wp.vec3()
    n = int(0)
    for k in range(start[i], start[i + 1]):
        code = codes[k]
        e = code // 4
        slot = code - 4 * e
        t = tets[e]
        p1 = x[t[0]]
        p2 = x[t[1]]
        p3 = x[t[2]]
        p4 = x[t[3]]
        if det3(p2 - p1, p3 - p1, p4 - p1) < c_min[e]:
            w1 = inv_mass[t[0]]
            w2 = inv_mass[t[1]]
            w3 = inv_mass[t[2]]
            w4 = inv_mass[t[3]]
            s = air_tet_step(p1, p2, p3, p4, w1, w2, w3, w4, c_min[e])
            if s > 0.0:
                d += air_tet_grad(slot, p1, p2, p3, p4) * (s * inv_mass[i])
                n += 1
    if n > 0:
        x_out[i] = x[i] + d / float(n)
    else:
        x_out[i] = x[i]


def timed_ms(device, fn, sweeps: int) -> float:
    fn()  # compiled and warm
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(sweeps):
        fn()
    wp.synchronize_device(device)
    return (time.perf_counter() - t0) * 1e3 / sweeps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--catwalk", action="store_true", help="layers_drop_3d at the Cat Walk size (28 sheets of 44 x 44)")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--sweeps", type=int, default=100)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "air_sweep.json"))
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    from airmesh_warp.kernel_args import particles_of
    from airmesh_warp.params import parse_set_options
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.simulation import Simulation

    scene = BUILTIN["layers_drop_3d"]
    values = scene.resolve({"solver": "jacobi", "substeps": 8, "iterations": 16, "air_passes": 8, **(CATWALK if args.catwalk else {}),
                            **parse_set_options(args.set), "check_intersections": False})
    sim = Simulation(scene, values, device=args.device)
    for _ in range(args.frames):
        sim.step_frame()
    solver, state, air, dev = sim.solver, sim.state, sim.model.air, sim.device
    x = state.x
    tets = air.elements.astype(np.int64)
    p = x.numpy().astype(np.float64)[tets]
    c = np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]))
    violated = int(np.count_nonzero(c < air.c_min.numpy()))
    saved = wp.clone(x)
    parts = particles_of(solver, state)
    delta = wp.zeros(sim.model.num_particles, dtype=wp.vec3, device=dev)
    count = wp.zeros(sim.model.num_particles, dtype=wp.int32, device=dev)
    sink = wp.zeros(1, dtype=wp.float32, device=dev)
    locality = solver._locality_order(air)
    rows = []

    def solver_sweep(color_order: bool, gather: bool = False):
        def run():
            solver.jacobi_color_order, solver.gathers_air = color_order, gather
            solver._project_air(parts)
            wp.copy(x, saved)  # every sweep from the same state
        return run

    for name, fn in (("solver", solver_sweep(False)), ("solver, color order", solver_sweep(True)), ("solver, gather", solver_sweep(False, True))):
        rows.append({"kernel": name, "ms": timed_ms(dev, fn, args.sweeps)})
    # the solver's gather against its scatter, one sweep each from the state (the same corrections, summed in another order)
    swept = {}
    for gather in (False, True):
        solver.jacobi_color_order, solver.gathers_air = False, gather
        solver._project_air(parts)
        swept[gather] = x.numpy().copy()
        wp.copy(x, saved)
    solver_gather_error = float(np.abs(swept[True] - swept[False]).max())
    copy_ms = timed_ms(dev, lambda: wp.copy(x, saved), args.sweeps)
    for row in rows:
        row["ms"] -= copy_ms  # the put-back copy is not the sweep's
    for name, part in KERNELS.items():
        def run(part=part):
            wp.launch(air_sweep_part, dim=air.count, inputs=[locality, air.elements_wp, air.c_min, x, sim.model.inv_mass, part, delta, count, sink], device=dev)
        rows.append({"kernel": name, "ms": timed_ms(dev, run, args.sweeps)})
    rows_wp = solver.air_incidence
    x_out = wp.empty_like(x)

    def gather():
        wp.launch(air_gather_apply, dim=sim.model.num_particles, inputs=[rows_wp.start, rows_wp.codes, air.elements_wp, air.c_min, x,
                                                                       sim.model.inv_mass, x_out], device=dev)
    rows.append({"kernel": "gather + apply", "ms": timed_ms(dev, gather, args.sweeps)})
    # the gather's positions against the scatter's sums applied on the host: the same step, summed in another order
    delta.zero_()
    count.zero_()
    wp.launch(air_sweep_part, dim=air.count, inputs=[locality, air.elements_wp, air.c_min, x, sim.model.inv_mass, SCATTER_COUNT, delta, count, sink], device=dev)
    n = np.maximum(count.numpy(), 1)[:, None]
    expected = x.numpy() + delta.numpy() / n
    gather_error = float(np.abs(x_out.numpy() - expected).max())
    for row in rows:
        row.update(device=str(dev), air_tets=air.count, violated=violated, frames=args.frames, ms=round(row["ms"], 4), gather_error=gather_error,
                   solver_gather_error=solver_gather_error)
    print(f"{air.count} air tets, {violated} violated ({100.0 * violated / air.count:.1f} %) after {args.frames} frames; put-back copy {copy_ms:.4f} ms")
    print(f"gather + apply against scatter + count applied: max |dx| {gather_error:.3g} m")
    print(f"solver, gather against solver (one sweep each): max |dx| {solver_gather_error:.3g} m")
    print(f"{'kernel':24} {'ms a sweep':>10}")
    for row in rows:
        print(f"{row['kernel']:24} {row['ms']:10.4f}")
    write_rows_json(args.out, args.device, rows)


if __name__ == "__main__":
    main()
