"""The air active set: a substep sweeps only the air elements that could become violated in it.

Most air elements are far from any contact, and every sweep over them only finds C >= c_min and skips
them; on the CPU those checks are most of a frame. So each substep, after the prediction:

1. ``select``: remember the positions x_ref; mark every element whose C could fall below c_min if each of
   its vertices moved by up to the largest ``reach`` of the four (air_*_reach_bound, a strict bound);
   compact the marked ones.
2. The iterations and the extra air passes walk the compacted list only.
3. ``finish``: measure each particle's displacement |x - x_ref|. Where all stayed within their reach (the
   normal case), every unmarked element still has C >= c_min at the end of the substep: skipping it
   changed nothing at the end. Otherwise (an *overflow*, e.g. the first substep of an impact) one repair
   sweep over all elements follows. A particle's next reach is ``SAFETY`` times its displacement, shrinking
   by at most ``DECAY`` per substep, and at least a floor.

Every launch has a fixed size and reads the counts on the device, so a captured graph stays valid.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import active_set as ak
from .model import Model
from .params import ACTIVE_SET_CHOICES  # noqa: F401  (re-exported for the solver)

SAFETY = 2.0  # a particle's next reach = SAFETY x its displacement in this substep ...
DECAY = 0.9  # ... or DECAY x its reach in this substep, whichever is larger
FLOOR_FRACTION = 1e-5  # smallest reach, relative to the scene's extent (well above float32 position rounding)


def active_set_enabled(choice: str, device) -> bool:
    """auto: on for the CPU, where it is measured to pay; off on CUDA until measured there (BENCHMARKS.md)."""
    if choice == "auto":
        return not wp.get_device(device).is_cuda
    return choice == "on"


class ActiveAir:
    """The buffers and launches of the active set of ``model.air`` for one solver mode.

    The elements are walked in ``regions`` of ``order``: one per color for ``gs`` on CUDA (a launch each),
    one for all otherwise. ``list_and_limit(repair)`` gives the air kernels their order, limit array and
    launch shape.
    """

    def __init__(self, model: Model, mode: str):
        self.model = model
        self.mode = mode
        dev = model.device
        air = model.air
        self.per_color = mode == "gs" and dev.is_cuda
        self.order = air.natural if mode == "serial" else air.order
        self.flags = wp.zeros(air.count, dtype=wp.int32, device=dev)
        self.active = wp.zeros(air.count, dtype=wp.int32, device=dev)
        self.x_ref = wp.zeros(model.num_particles, dtype=wp.vec3, device=dev)
        self.overflow = wp.zeros(1, dtype=wp.int32, device=dev)
        p = model.rest_positions
        extent = float(np.max(p.max(axis=0) - p.min(axis=0))) if len(p) else 1.0
        self.floor = FLOOR_FRACTION * max(extent, 1e-6)
        self.reach = wp.full(model.num_particles, self.floor, dtype=wp.float32, device=dev)
        self.stats = wp.zeros(3, dtype=wp.float64, device=dev)
        self.mark_kernel = ak.mark_active_air_tets if model.dimension == 3 else ak.mark_active_air_triangles
        self.regions_changed()

    def regions_changed(self) -> None:
        """(Re)builds the regions from the coloring (after remeshing recolored the air)."""
        air, dev = self.model.air, self.model.device
        if self.per_color:
            self.regions = [(air.offsets[c], air.offsets[c + 1] - air.offsets[c]) for c in range(air.num_colors)]
        else:
            self.regions = [(0, air.count)]
        self.region_size = wp.array([n for _, n in self.regions], dtype=wp.int32, device=dev)
        self.active_count = wp.zeros(len(self.regions), dtype=wp.int32, device=dev)
        self.repair_limit = wp.zeros(len(self.regions), dtype=wp.int32, device=dev)

    def launches(self, repair: bool):
        """(order, limit, slot, offset, dim, serial_count) per launch of one air sweep over the active list
        (or, for the repair sweep, over all elements, limited to zero unless the substep overflowed)."""
        order, limit = (self.order, self.repair_limit) if repair else (self.active, self.active_count)
        if self.per_color:
            return [(order, limit, c, offset, n, 0) for c, (offset, n) in enumerate(self.regions) if n > 0]
        if self.mode == "jacobi" and self.model.device.is_cuda:
            return [(order, limit, 0, 0, self.model.air.count, 0)]
        # one thread walks the list: the serial reference, and every mode on the CPU (whose threads run in order)
        return [(order, limit, 0, 0, 1, self.model.air.count)]

    def select(self, x: wp.array) -> None:
        m, dev = self.model, self.model.device
        wp.launch(ak.snapshot_positions, dim=m.num_particles, inputs=[x], outputs=[self.x_ref, self.overflow], device=dev)
        wp.launch(self.mark_kernel, dim=m.air.count, inputs=[m.air.elements_wp, m.air.c_min, x, self.reach], outputs=[self.flags], device=dev)
        self.active_count.zero_()
        for _, _, slot, offset, dim, serial in self.launches(repair=False):
            wp.launch(
                ak.compact_active, dim=dim, inputs=[self.order, offset, serial, slot, self.flags],
                outputs=[self.active, self.active_count], device=dev,
            )

    def finish(self, x: wp.array) -> None:
        m, dev = self.model, self.model.device
        wp.launch(
            ak.check_displacements, dim=m.num_particles, inputs=[x, self.x_ref, self.floor, SAFETY, DECAY],
            outputs=[self.reach, self.overflow], device=dev,
        )
        wp.launch(
            ak.finish_substep, dim=1, inputs=[self.overflow, self.region_size, self.active_count],
            outputs=[self.repair_limit, self.stats], device=dev,
        )

    def summary(self) -> dict:
        """Substeps run, how many overflowed, and the mean fraction of air elements swept, since the start."""
        substeps, overflows, active = (float(v) for v in self.stats.numpy())
        mean = active / (substeps * self.model.air.count) if substeps else 0.0
        return {"substeps": int(substeps), "overflows": int(overflows), "active_fraction": mean}
