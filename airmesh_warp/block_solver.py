"""The 2D ``gs`` substeps as one block launch (kernels/block.py): where the solver would issue a launch per
color, per iteration, per substep, the block runs a whole chunk of substeps.

Which scenes: 2D ``gs``, whose largest color a block of at most ``MAX_BLOCK`` threads covers in a few
strides (``gs_launch`` = auto picks it on CUDA up to ``AUTO_MAX_COLOR`` constraints in a color, and always on
the CPU, where the block is one thread, which walks the colors in order: the per-color arithmetic exactly). A batch runs
a block per replica, each over its replica's part of every color.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import InputError
from .kernel_args import drivers_of, fill, friction_of, kinematics_of, particles_of, unilateral_of, xpbd_params
from .kernels import block as kb
from .kernels import constraints as ck
from .kernels import integrate as ik

MAX_BLOCK = 256  # 1024 threads of the fused kernel ask for more registers than an SM has (CUDA error 701 on an H200)
# Past this many constraints in one color auto keeps the per-color launches (4 strides of 256 threads): on an
# H200 the block won at 611 and lost at 2,418 (benchmarks/bench_block.py, BENCHMARKS.md).
AUTO_MAX_COLOR = 1024


def block_dim_for(largest_color: int, device) -> int:
    """Threads per block: the largest color's size rounded up to a power of two in [64, MAX_BLOCK] on CUDA (few
    distinct sizes, each a compiled variant), 1 on the CPU unless Warp's cooperative CPU blocks are on."""
    if device.is_cpu and not wp.config.enable_cpu_blocks:
        return 1
    size = 64
    while size < min(largest_color, MAX_BLOCK):
        size *= 2
    return size


def wanted(settings, model) -> bool:
    """Whether the solver runs its substeps as block launches (``gs_launch``); gs_launch=block where the block
    does not apply (3D, a solver other than gs) is an InputError."""
    if settings.gs_launch == "colors":
        return False
    if settings.mode != "gs" or model.dimension != 2:
        if settings.gs_launch == "block":
            why = f"solver {settings.mode}" if settings.mode != "gs" else "a 3D scene"
            raise InputError(f"gs_launch=block needs solver gs and a 2D scene, not {why}")
        return False
    if settings.gs_launch == "block":
        return True
    # on the CPU the block is one thread walking the colored order, the per-color path's arithmetic at one launch
    # a chunk of substeps (a lower mean ms/frame on every 2D scene there, BENCHMARKS.md), whatever the size
    return model.device.is_cpu or largest_color(model) <= AUTO_MAX_COLOR


def largest_color(model) -> int:
    """The most constraints of one color a block strides over: of the model, or of a batch's replica."""
    if model.replica_models:
        return max(largest_color(own) for own in model.replica_models)
    sets = [cs for cs in (model.distances, model.areas, model.air) if cs is not None]
    # the offsets are a few Python ints a set: compared as they are (np.diff's arrays cost more, once a replica)
    return max(max([0] + [b - a for a, b in zip(cs.offsets, cs.offsets[1:])]) for cs in sets)


class BlockSubsteps:
    """Launches kernels/block.py's solve_substeps for ``solver`` (its buffers, layouts and settings): one block per
    replica of a batch, each on its replica's particles and constraints."""

    def __init__(self, solver, contact_factor: float):
        self.solver, self.contact_factor = solver, contact_factor
        m, dev = solver.model, solver.model.device
        self.device = dev
        self.block_dim = block_dim_for(largest_color(m), dev)
        self.replicas = m.num_replicas
        reps = m.replicas()
        self._spans_of = {id(cs): [rng_of(r) for _, r in reps] for cs, rng_of in
                          ((m.distances, lambda r: r.distances), (m.areas, lambda r: r.areas), (m.air, lambda r: r.air)) if cs is not None}
        kinematic = [0 if own.kinematics is None else own.kinematics.particle.shape[0] for own, _ in reps]
        drivers = [0 if own.drivers is None else len(own.drivers.drivers) for own, _ in reps]
        starts = lambda spans: wp.array(np.array([lo for lo, _ in spans] + [spans[-1][1]], np.int32), dtype=wp.int32, device=dev)  # noqa: E731
        counted = lambda counts: wp.array(np.concatenate(([0], np.cumsum(counts))).astype(np.int32), dtype=wp.int32, device=dev)  # noqa: E731
        self.spans = fill(kb.Spans(), particles=starts([r.particles for _, r in reps]), kinematic=counted(kinematic), drivers=counted(drivers),
                          distances=starts([r.distances for _, r in reps]), areas=starts([r.areas for _, r in reps]), air=starts([r.air for _, r in reps]))
        self._replica_ranges: dict = {}
        self._args: dict = {}  # the launches' struct arguments by (state, transforms, dt, flips)

    def _layout(self, cs) -> ck.Layout:
        r = self.solver._ranges[id(cs)]
        layout = fill(ck.Layout(), order=r.slots if r.slotted else cs.order, ranges=r.ranges, colors=r.launches, groups=r.groups)
        if self.replicas > 1 and r.groups == 1:
            assert not r.slotted, "a batch's device flips lay their slots out per replica for the block solver"
            layout.ranges, layout.groups = self._per_replica(cs, r), self.replicas
        return layout

    def _per_replica(self, cs, r) -> wp.array:
        """Each color's part of each replica in cs.order, pairs color * replicas + replica: a color lists its
        ids ascending, and a replica's ids are contiguous."""
        if id(cs) not in self._replica_ranges:
            order, offsets = cs.order_host[: cs.count], list(cs.offsets)
            lo = np.array([a for a, _ in self._spans_of[id(cs)]])
            hi = np.array([b for _, b in self._spans_of[id(cs)]])
            pairs = np.full((r.launches, self.replicas, 2), cs.count, np.int32)
            for c in range(len(offsets) - 1):
                ids = order[offsets[c] : offsets[c + 1]]
                pairs[c, :, 0] = offsets[c] + np.searchsorted(ids, lo)
                pairs[c, :, 1] = offsets[c] + np.searchsorted(ids, hi)
            self._replica_ranges[id(cs)] = wp.array(pairs.ravel(), dtype=wp.int32, device=self.device)
        return self._replica_ranges[id(cs)]

    def topology_changed(self) -> None:
        """The air was recolored on the host: its per-replica ranges are computed again (in place, so that
        captured launches stay valid, unless its colors outgrew the layout)."""
        air = self.solver.model.air
        old = self._replica_ranges.pop(id(air), None)
        if old is not None:
            new = self._per_replica(air, self.solver._ranges[id(air)])
            if new.shape == old.shape:
                wp.copy(old, new)
                self._replica_ranges[id(air)] = old

    def forget(self) -> None:
        """Drops the launches' struct arguments (Solver.invalidate_graphs: some array they hold was replaced)."""
        self._args.clear()

    def launch(self, state, dt: float, first: int, substeps: int, control, flips: kb.Flips | None = None) -> None:
        """Substeps first .. first + substeps - 1 of ``control``'s kinematic transforms; ``flips``: the device flips
        inside the launch (DeviceFlips.block_flips)."""
        key = (id(state), id(control.kinematic_xforms), dt, id(flips))
        args = self._args.get(key)
        if args is None:
            if len(self._args) >= 64:
                self._args.clear()
            args = self._args[key] = (state, control.kinematic_xforms, flips, self._structs(state, dt, control, flips))
        wp.launch_tiled(kb.solve_substeps, dim=[self.replicas], inputs=[*args[3], first, substeps], block_dim=self.block_dim, device=self.device)

    def _structs(self, state, dt: float, control, flips) -> list:
        """The kernel's struct arguments (a part the scene lacks stays an empty struct: arrays of shape 0); they
        hold arrays by pointer, so they stay valid until one of those is replaced (``forget``)."""
        sv, m, s = self.solver, self.solver.model, self.solver.settings
        p = particles_of(sv, state)
        d, a, kin, drv = kb.Distances(), kb.Areas(), ik.Kinematics(), ik.Drivers()
        if m.distances is not None:
            cs = m.distances
            fill(d, layout=self._layout(cs), pairs=cs.elements_wp, xpbd=xpbd_params(cs, 1.0 / (dt * dt)))
        if m.areas is not None:
            cs = m.areas
            fill(a, layout=self._layout(cs), tris=cs.elements_wp, xpbd=xpbd_params(cs, 1.0 / (dt * dt)))
            if sv._object_min is not None:
                a.minimum = unilateral_of(sv._object_min, 0.0, sv._no_push)
        unilateral = unilateral_of(m.air.c_min, sv.mass_ratio, sv._air_push())
        air = fill(kb.Air(), layout=self._layout(m.air), tris=m.air.elements_wp, unilateral=unilateral)
        if m.kinematics is not None:
            kin = kinematics_of(m.kinematics, control.kinematic_xforms)
        if m.drivers is not None:
            drv = drivers_of(m.drivers)
        f = friction_of(sv, self.contact_factor, dt)
        st = fill(kb.Step(), gravity=wp.vec3(0.0, s.gravity, 0.0), damping=s.damping, dt=dt, inv_dt=1.0 / dt,
                  iterations=s.iterations, air_passes=s.air_passes)
        return [self.spans, p, d, a, air, kin, drv, f, flips or kb.Flips(), st]
