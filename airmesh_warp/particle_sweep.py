"""What the particle-colored solver (``vgs``, kernels/particles.py) reads, built once per run by the Solver."""

from __future__ import annotations

import numpy as np
import warp as wp

from .incidence import Incidence, color_particles
from .kernel_args import rows_of, xpbd_of
from .launch_ranges import ColorRanges
from .model import Model


class ParticleSweep:
    """What the particle-colored solver (``vgs``) reads: each particle's constraints (incidence rows; per row entry
    the part of the constraint's XPBD multiplier, the set's own ``lambdas``, that the particle has moved by) and
    the coloring of the moving particles (kernels/particles.py)."""

    def __init__(self, model: Model, air: Incidence):
        dev, n = model.device, model.num_particles
        self.model, self.air = model, air
        empty_f = wp.zeros(0, dtype=wp.float32, device=dev)
        self.sets = []
        for cs, vec in ((model.distances, wp.vec2i), (model.areas, wp.vec3i)):
            if cs is None:
                rows = Incidence(np.zeros((0, 1), np.int32), n, dev)
                self.sets.append((rows, wp.zeros(0, dtype=vec, device=dev), empty_f, empty_f, empty_f, empty_f))
            else:
                rows = Incidence(cs.elements, n, dev)
                lambdas = wp.zeros(rows.codes.shape[0], dtype=wp.float32, device=dev)
                self.sets.append((rows, cs.elements_wp, cs.rest, cs.compliance, lambdas, cs.lambdas))
        # XPBD constraints to catch up on after the iterations (kernels/particles.py, CATCH_UP)
        self.catches_up = model.distances is not None or model.areas is not None
        self._moving = model.inv_mass_np > 0.0
        order, offsets = self._coloring()
        self.count = len(order)
        self.order = wp.array(order, dtype=wp.int32, device=dev)
        self.ranges = ColorRanges(offsets, self.count, dev, recolored=model.dimension == 2)

    def _coloring(self):
        return color_particles([r.host for r, *_ in self.sets] + [self.air.host], self._moving)

    @property
    def num_colors(self) -> int:
        pairs = self.ranges.ranges.numpy().reshape(-1, 2)
        return int(np.count_nonzero(pairs[:, 1] > pairs[:, 0]))

    def recolor(self) -> bool:
        """After remeshing (the air's rows changed): the particles colored anew, in place. False when the
        launch capacity had to grow."""
        order, offsets = self._coloring()
        self.order.assign(wp.array(order, dtype=wp.int32, device="cpu"))
        return self.ranges.update(offsets)

    def zero_lambdas(self) -> None:
        for *_, lambdas, _shared in self.sets:
            if lambdas.shape[0]:
                lambdas.zero_()

    def inputs(self, inv_dt_sq: float, part: int, unilateral, air_scale: float) -> list:
        """solve_particles' inputs after its launch and before its moves."""
        (d, pairs, d_rest, d_comp, d_lam, d_shared), (a, soft, s_rest, s_comp, s_lam, s_shared) = self.sets
        air = self.model.air
        distances, areas = xpbd_of(d_rest, d_comp, d_lam, inv_dt_sq), xpbd_of(s_rest, s_comp, s_lam, inv_dt_sq)
        return [part, rows_of(d), pairs, distances, d_shared, rows_of(a), soft, areas, s_shared, rows_of(self.air), air.elements_wp, unilateral, air_scale]
