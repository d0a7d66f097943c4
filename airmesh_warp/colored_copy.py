"""A constraint set's elements and per-element parameters copied in color order, for ``gs``'s per-color launches
of a set that is never recolored (3D air without flips, the object distances).

A per-color launch is a chain of dependent loads: the launch's order entry, the element, its particles. With
the elements stored in launch order the first link goes (kernels/constraints.py, ``project_launch`` with an
empty order); a color is then ``[first, stop)`` of the copy itself. The XPBD multipliers live in the copy
(zeroed every substep, read nowhere else); everything else that reads the set per element (friction, metrics,
the checks) keeps reading the set in id order.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .model import ConstraintSet
from .transfer import new_array


class ColoredCopy:
    def __init__(self, cs: ConstraintSet):
        order = np.asarray(cs.order_host, dtype=np.int64)
        dev = cs.elements_wp.device

        def copy(a):
            return None if a is None else new_array(a.numpy()[order], a.dtype, dev)

        self.elements_wp = new_array(np.asarray(cs.elements)[order], cs.elements_wp.dtype, dev)
        self.rest = copy(cs.rest)
        self.compliance = copy(cs.compliance)
        self.c_min = copy(cs.c_min)
        self.lambdas = None if cs.lambdas is None else wp.zeros(cs.count, dtype=wp.float32, device=dev)
        self.order = wp.zeros(0, dtype=wp.int32, device=dev)  # empty: the launches' direct mode
