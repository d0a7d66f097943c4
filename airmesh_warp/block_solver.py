"""The 2D ``gs`` substeps as one block launch (kernels/block.py): where the solver would issue a launch per
color, per iteration, per substep, the block runs a whole chunk of substeps.

Which scenes: 2D ``gs``, whose largest color a block of at most ``MAX_BLOCK`` threads covers in a few
strides (``gs_launch`` = auto picks it on CUDA up to ``AUTO_MAX_CONSTRAINTS`` air elements; on the CPU the
block is one thread, which walks the colors in order, the CPU path's arithmetic exactly).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import InputError
from .kernels import block as kb

MAX_BLOCK = 1024  # CUDA's most threads a block
# Past this many constraints in one color, a block takes more strides per color than a launch per color costs
# (benchmarks/bench_block.py); auto then keeps the per-color launches.
AUTO_MAX_COLOR = 4096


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
    return model.device.is_cuda and largest_color(model) <= AUTO_MAX_COLOR


def largest_color(model) -> int:
    sets = [cs for cs in (model.distances, model.areas, model.air) if cs is not None]
    return max(int(np.diff(np.asarray(cs.offsets)).max(initial=0)) for cs in sets)


class BlockSubsteps:
    """Launches kernels/block.py's solve_substeps for ``solver`` (its buffers, layouts and settings)."""

    def __init__(self, solver, contact_factor: float):
        self.solver, self.contact_factor = solver, contact_factor
        m, dev = solver.model, solver.model.device
        self.device = dev
        self.block_dim = block_dim_for(largest_color(m), dev)
        e_i, e_f, e_v = (wp.zeros(0, dtype=t, device=dev) for t in (wp.int32, wp.float32, wp.vec3))
        self._empty = {"i": e_i, "f": e_f, "v": e_v, "pairs": wp.zeros(0, dtype=wp.vec2i, device=dev),
                       "tris": wp.zeros(0, dtype=wp.vec3i, device=dev), "xforms": wp.zeros((0, 0), dtype=wp.transform, device=dev)}
        self._no_flips = kb.Flips()
        self._no_flips.on = 0

    def _layout(self, cs) -> kb.Layout:
        r = self.solver._ranges[id(cs)]
        layout = kb.Layout()
        layout.order = r.slots if r.slotted else cs.order
        layout.ranges = r.ranges
        layout.colors = len(r.capacity)
        return layout

    def _empty_layout(self) -> kb.Layout:
        layout = kb.Layout()
        layout.order, layout.ranges, layout.colors = self._empty["i"], self._empty["i"], 0
        return layout

    def launch(self, state, dt: float, first: int, substeps: int, control, flips: kb.Flips | None = None) -> None:
        """Substeps first .. first + substeps - 1 of ``control``'s kinematic transforms; ``flips``: the device flips
        inside the launch (DeviceFlips.block_flips)."""
        sv, m, s, e = self.solver, self.solver.model, self.solver.settings, self._empty
        p = kb.Particles()
        p.x, p.v, p.x_prev, p.inv_mass = state.x, state.v, state.x_prev, m.inv_mass
        p.push, p.no_push = sv._air_push(), sv._no_push
        p.delta, p.count, p.dv_coulomb, p.count_coulomb = sv._delta, sv._count, sv._dv_coulomb, sv._count_coulomb

        d = kb.Distances()
        if m.distances is not None:
            cs = m.distances
            d.layout, d.pairs, d.rest, d.compliance, d.lambdas = self._layout(cs), cs.elements_wp, cs.rest, cs.compliance, cs.lambdas
        else:
            d.layout, d.pairs, d.rest, d.compliance, d.lambdas = self._empty_layout(), e["pairs"], e["f"], e["f"], e["f"]

        a = kb.Areas()
        if m.areas is not None:
            cs = m.areas
            a.layout, a.tris, a.rest, a.compliance, a.lambdas = self._layout(cs), cs.elements_wp, cs.rest, cs.compliance, cs.lambdas
            a.c_min = sv._object_min if sv._object_min is not None else e["f"]
        else:
            a.layout, a.tris, a.rest, a.compliance, a.lambdas, a.c_min = self._empty_layout(), e["tris"], e["f"], e["f"], e["f"], e["f"]

        air = kb.Air()
        air.layout, air.tris, air.c_min, air.mass_ratio = self._layout(m.air), m.air.elements_wp, m.air.c_min, sv.mass_ratio

        kin = kb.Kinematics()
        if m.kinematics is not None:
            k = m.kinematics
            kin.particle, kin.local, kin.body, kin.xforms = k.particle, k.local, k.body, control.kinematic_xforms
        else:
            kin.particle, kin.local, kin.body, kin.xforms = e["i"], e["v"], e["i"], e["xforms"]

        drv = kb.Drivers()
        if m.drivers is not None:
            dr = m.drivers
            drv.start, drv.count, drv.omega, drv.strength = dr.start, dr.count, dr.omega, dr.strength
        else:
            drv.start, drv.count, drv.omega, drv.strength = e["i"], e["i"], e["f"], e["f"]

        f = kb.Friction()
        f.on = int(s.air_friction > 0.0 or s.collider_friction > 0.0)
        f.owner, f.start, f.codes = sv._owner, sv.air_incidence.start, sv.air_incidence.codes
        f.target, f.contact = sv._contact_target, sv._contact
        f.factor, f.strength, f.mu_inv_dt = self.contact_factor, s.air_friction, s.collider_friction / dt

        st = kb.Step()
        st.gravity, st.damping, st.dt = wp.vec3(0.0, s.gravity, 0.0), s.damping, dt
        st.inv_dt, st.inv_dt_sq = 1.0 / dt, 1.0 / (dt * dt)
        st.iterations, st.air_passes = s.iterations, s.air_passes

        if flips is None:
            flips = self._no_flips
        wp.launch_tiled(kb.solve_substeps, dim=[1], inputs=[p, d, a, air, kin, drv, f, flips, st, first, substeps],
                        block_dim=self.block_dim, device=self.device)
