"""Whole substeps of the 2D ``gs`` solver in one thread block: one launch where the colored solver issues
one per color (kernels/constraints.py), for scenes small enough that a block covers a color.

A small 2D scene's colors hold tens to hundreds of constraints, so on a GPU each per-color launch is a few
microseconds of launch latency around well under one of work, and a substep is a hundred or more launches.
Here the block's threads stride over a color's constraints and then meet at a block barrier
(``block_sync``) before the next color, so the colors stay ordered as the launches order them, and every
constraint runs the same @wp.func as in its own kernel. The result is the per-color launches' arithmetic:
within a color no two constraints share a particle, so the threads' order inside a color does not matter.

On the CPU (``block_dim`` 1 unless ``wp.config.enable_cpu_blocks``) the one thread walks the colors in
order, exactly the single ordered launch of the CPU path.
"""

from typing import Any

import warp as wp

from . import constraints as ck
from . import flips as kf
from . import friction as fk
from . import integrate as ik
from .particle_state import Particles

# no adjoint: nothing differentiates through the solver, and the fused kernel's backward would double its compile
wp.set_module_options({"enable_backward": False})


@wp.func_native("WP_TILE_SYNC();")
def block_sync():
    """A barrier of the thread block (``__syncthreads`` on CUDA; the CPU's cooperative fibers): every
    thread's writes before it are seen by every thread of the block after it."""
    ...


@wp.func
def color_span(layout: ck.Layout, c: int, b: int):
    """Color c's part of block b's replica: order[start:end]."""
    u = c
    if layout.groups > 1:
        u = c * layout.groups + b
    return layout.ranges[2 * u], layout.ranges[2 * u + 1]


@wp.struct
class Spans:
    """Where each block's replica lives: block b has [start[b], start[b + 1]) of each kind (one block: all)."""

    particles: wp.array(dtype=wp.int32)
    kinematic: wp.array(dtype=wp.int32)  # scripted particles (Kinematics' entries)
    drivers: wp.array(dtype=wp.int32)
    distances: wp.array(dtype=wp.int32)
    areas: wp.array(dtype=wp.int32)
    air: wp.array(dtype=wp.int32)


@wp.struct
class Distances:
    layout: ck.Layout
    pairs: wp.array(dtype=wp.vec2i)
    xpbd: ck.Xpbd


@wp.struct
class Areas:
    layout: ck.Layout
    tris: wp.array(dtype=wp.vec3i)
    xpbd: ck.Xpbd
    minimum: ck.Unilateral  # the unilateral minimum (object_min_area); c_min empty when off


@wp.struct
class Air:
    layout: ck.Layout
    tris: wp.array(dtype=wp.vec3i)
    unilateral: ck.Unilateral


@wp.struct
class Step:
    gravity: wp.vec3
    damping: float
    dt: float
    inv_dt: float  # 1 / dt from the host (in double, as the per-color launches get it; 1 / dt^2: ck.Xpbd)
    iterations: int
    air_passes: int


@wp.struct
class Flips:
    """The device flips (device_flips.py, kernels/flips.py) after every ``every`` substeps and after the last,
    ``rounds`` rounds each; ``on`` 0: none."""

    on: int
    every: int
    rounds: int
    candidates: wp.array(dtype=wp.int32)
    spans: wp.array(dtype=wp.int32)  # block b's replica's candidates: [spans[b], spans[b + 1])
    keys: wp.array(dtype=wp.int64)
    claims: wp.array(dtype=wp.int64)
    ahead: wp.array(dtype=wp.vec3)  # where the particles will be (lookahead > 0), else the positions themselves
    lookahead: float
    quality: float
    hysteresis: float
    mesh: kf.FlipMesh
    air: kf.FlipAir


@wp.func
def flip_pass(b: int, lane: int, stride: int, sp: Spans, fl: Flips, p: Particles):
    """One remesh: device_flips.DeviceFlips.launch's rounds of claims zeroed, mark_flips, apply_flips."""
    p0, p1 = sp.particles[b], sp.particles[b + 1]
    k0, k1 = fl.spans[b], fl.spans[b + 1]
    if fl.lookahead > 0.0:
        for i in range(p0 + lane, p1, stride):
            fl.ahead[i] = p.x[i] + p.v[i] * fl.lookahead
    for _round in range(fl.rounds):
        for i in range(p0 + lane, p1, stride):
            fl.claims[i] = wp.int64(0)
        block_sync()
        for i in range(k0 + lane, k1, stride):
            kf.mark_flip(i, fl.candidates, fl.mesh, p.x, fl.ahead, fl.quality, fl.hysteresis, fl.keys, fl.claims)
        block_sync()
        for i in range(k0 + lane, k1, stride):
            kf.apply_flip(i, fl.candidates, fl.keys, fl.claims, p.x, fl.mesh, fl.air)
        block_sync()


@wp.func
def sweep(b: int, lane: int, stride: int, layout: ck.Layout, elements: wp.array(dtype=Any), params: Any, p: Particles):
    """A colored set's constraints (ck.project of their kind and parameters), color by color: the distances,
    the object triangles' areas, the air, or the object triangles' minimum."""
    for c in range(layout.colors):
        start, end = color_span(layout, c, b)
        for k in range(start + lane, end, stride):
            e = layout.order[k]
            if e >= 0:
                ck.project(e, ck.GS, elements, params, p)
        block_sync()


@wp.func
def friction_pass(b: int, lane: int, stride: int, sp: Spans, f: fk.Friction, air: Air, p: Particles):
    """The substep's contact friction (solver.py: air_contact_targets, damp_air_contacts, apply_jacobi_deltas)."""
    p0, p1 = sp.particles[b], sp.particles[b + 1]
    for e in range(sp.air[b] + lane, sp.air[b + 1], stride):
        fk.mark_contact(e, air.tris, air.unilateral.c_min, f, p)
    block_sync()
    for i in range(p0 + lane, p1, stride):
        fk.damp_particle(i, air.tris, f, p)
    block_sync()
    for i in range(p0 + lane, p1, stride):
        ik.apply_delta(i, p.delta, p.count, 1.0, p.v)
        if f.mu_inv_dt > 0.0 or f.mu_objects_inv_dt > 0.0:
            ik.apply_delta(i, p.dv_coulomb, p.count_coulomb, 1.0, p.v)
    block_sync()


@wp.kernel
def solve_substeps(
    sp: Spans, p: Particles, d: Distances, a: Areas, air: Air, kin: ik.Kinematics, drv: ik.Drivers, f: fk.Friction, fl: Flips, s: Step,
    first: int, substeps: int,
):
    """Substeps first .. first + substeps - 1 (kinematic transforms ``kin.xforms[first + k]``) of solver.py's
    Solver.substep, with the device flips where ``fl.on``: block b runs replica b (``sp``) of a batch."""
    b, lane = wp.tid()
    stride = wp.block_dim()
    p0, p1 = sp.particles[b], sp.particles[b + 1]
    has_push = p.push.shape[0] > 0
    for k in range(substeps):
        for j in range(sp.drivers[b] + lane, sp.drivers[b + 1], stride):
            ik.drive_body(j, drv, p.x, p.v)
        block_sync()
        for i in range(p0 + lane, p1, stride):
            ik.predict_particle(i, p, s.gravity, s.damping, s.dt)
        block_sync()
        for j in range(sp.kinematic[b] + lane, sp.kinematic[b + 1], stride):
            ik.place_kinematic(j, kin, first + k, p.x)
        for e in range(sp.distances[b] + lane, sp.distances[b + 1], stride):
            d.xpbd.lambdas[e] = 0.0
        for e in range(sp.areas[b] + lane, sp.areas[b + 1], stride):
            a.xpbd.lambdas[e] = 0.0
        if has_push:
            for i in range(p0 + lane, p1, stride):
                p.push[i] = wp.vec3(0.0)
                if p.net_push.shape[0] > 0:
                    p.net_push[i] = wp.vec3(0.0)
        block_sync()
        for _it in range(s.iterations):
            sweep(b, lane, stride, d.layout, d.pairs, d.xpbd, p)
            sweep(b, lane, stride, a.layout, a.tris, a.xpbd, p)
            sweep(b, lane, stride, air.layout, air.tris, air.unilateral, p)
        for _pass in range(s.air_passes):
            sweep(b, lane, stride, air.layout, air.tris, air.unilateral, p)
        if a.minimum.c_min.shape[0] > 0:
            sweep(b, lane, stride, a.layout, a.tris, a.minimum, p)
        for i in range(p0 + lane, p1, stride):
            ik.update_velocity(i, p, s.inv_dt)
        block_sync()
        if f.on != 0:
            friction_pass(b, lane, stride, sp, f, air, p)
        if fl.on != 0 and ((k + 1) % fl.every == 0 or k == substeps - 1):  # as Solver.advance's chunks: the last one too
            flip_pass(b, lane, stride, sp, fl, p)
