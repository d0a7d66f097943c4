"""A 3D run's exact checks of a frame issued together: the intersecting triangle pairs and the layer order.

Both count into one device array, [undecided pairs, non-finite flag, then each kept layer check's count a layer
pair], zeroed once and read once a frame (on CUDA through pinned buffers: one copy and one wait for both checks,
where each check zeroed and read its own counts before); the undecided pairs and the positions come back only
where the certified filter left some (geometry/intersections3d.TriangleIntersectionChecker).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .geometry.intersections3d import TriangleIntersectionChecker, layer_order_violations
from .model3d import count_slots, layer_meshes
from .readback import Readback


class FrameChecks3D:
    """The exact checks of one model (a replica's) on ``device``, for positions given as a device array of vec3."""

    def __init__(self, model, device):
        self.model, self.device = model, wp.get_device(device)
        kept = [c for c in model.layer_checks if c.kind != "stack"]
        slots = [count_slots(c) for c in kept]
        starts = np.concatenate(([2], 2 + np.cumsum(slots, dtype=np.int64))).tolist()  # Python ints: a view's pointer
        self.counts = wp.zeros(starts[-1], dtype=wp.int32, device=self.device)
        self.meshes = [layer_meshes(model, c, self.counts[a : a + n]) for c, a, n in zip(kept, starts[:-1], slots)]
        self.stacks = [c for c in model.layer_checks if c.kind == "stack"]
        self.triangles = model.check_triangles
        self.checker = TriangleIntersectionChecker(model.check_triangles, model.check_triangle_owner, device=self.device,
                                                   count=self.counts[0:2])
        self._read = Readback([self.counts], self.device)

    def run(self, x: wp.array) -> tuple[int, int]:
        """(intersecting triangle pairs, vertices out of layer order) at positions ``x``."""
        self._read.before_write()
        self.counts.zero_()
        for meshes in self.meshes:
            meshes.launch(x)
        self.checker.start(x, zeroed=True)
        self._read.start()
        counts = self._read.result()[0]
        pairs = len(self.checker.finish(counts[:2]))
        order = int(counts[2:].sum())
        if self.stacks:  # flat stacks' vertical probes, on the host
            host = x.numpy()
            order += sum(len(layer_order_violations(host, c.layers)) for c in self.stacks)
        return pairs, order
