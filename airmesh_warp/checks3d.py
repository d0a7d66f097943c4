"""A 3D run's exact checks of a frame issued together: the intersecting triangle pairs and the layer order.

Both count into one device array, [undecided pairs, non-finite flag, then each kept layer check's count a layer
pair], zeroed once and read once a frame (on CUDA through pinned buffers: one copy and one wait for both checks,
where each check zeroed and read its own counts before); the undecided pairs and the positions come back only
where the certified filter left some (geometry/intersections3d.TriangleIntersectionChecker). A batch's replicas
count into consecutive parts of one such array (:class:`BatchChecks3D`): one memset and one read a checked frame
for all of them.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .geometry.intersections3d import TriangleIntersectionChecker, layer_order_violations
from .model3d import count_slots, layer_meshes
from .readback import Readback


def _starts(first: int, sizes: list[int]) -> list[int]:
    """Python ints (a Warp view's pointer must be one): first, first + sizes[0], ..."""
    return np.concatenate(([first], first + np.cumsum(sizes, dtype=np.int64))).tolist()


class FrameChecks3D:
    """The exact checks of one model (a replica's) on ``device``, for positions given as a device array of vec3.
    ``counts``: where to count (``slots(model)`` int32 slots, e.g. a view of a batch's array); default its own."""

    def __init__(self, model, device, counts: wp.array | None = None):
        self.model, self.device = model, wp.get_device(device)
        kept = [c for c in model.layer_checks if c.kind != "stack"]
        slots = [count_slots(c) for c in kept]
        starts = _starts(2, slots)
        self.counts = wp.zeros(starts[-1], dtype=wp.int32, device=self.device) if counts is None else counts
        self.meshes = [layer_meshes(model, c, self.counts[a : a + n]) for c, a, n in zip(kept, starts[:-1], slots)]
        self.stacks = [c for c in model.layer_checks if c.kind == "stack"]
        self.triangles = model.check_triangles
        self.checker = TriangleIntersectionChecker(model.check_triangles, model.check_triangle_owner, device=self.device,
                                                   count=self.counts[0:2])
        self._read = None  # Readback of counts for run (made at its first use: a batch reads its own array instead)

    @staticmethod
    def slots(model) -> int:
        """The int32 counts a model's checks take."""
        return 2 + sum(count_slots(c) for c in model.layer_checks if c.kind != "stack")

    def run(self, x: wp.array) -> tuple[int, int]:
        """(intersecting triangle pairs, vertices out of layer order) at positions ``x``."""
        if self._read is None:
            self._read = Readback([self.counts], self.device)
        self._read.before_write()
        self.counts.zero_()
        self.launch(x)
        self._read.start()
        return self.finish(self._read.result()[0], x)

    def launch(self, x: wp.array) -> None:
        """Issues both checks at ``x`` into ``counts``, which the caller zeroed."""
        for meshes in self.meshes:
            meshes.launch(x)
        self.checker.start(x, zeroed=True)

    def finish(self, counts: np.ndarray, x: wp.array) -> tuple[int, int]:
        """The checks ``launch`` issued, from ``counts`` (the values of ``self.counts`` read back after it)."""
        pairs = len(self.checker.finish(counts[:2]))
        order = int(counts[2:].sum())
        if self.stacks:  # flat stacks' vertical probes, on the host
            host = x.numpy()
            order += sum(len(layer_order_violations(host, c.layers)) for c in self.stacks)
        return pairs, order


class BatchChecks3D:
    """Every replica's FrameChecks3D, counting into consecutive parts of one array: ``run`` zeroes and reads it
    once for the replicas it checks."""

    def __init__(self, replicas, device):
        self.device = wp.get_device(device)
        sizes = [FrameChecks3D.slots(rep.model) for rep in replicas]
        self.starts = _starts(0, sizes)
        self.counts = wp.zeros(self.starts[-1], dtype=wp.int32, device=self.device)
        self.checks = [FrameChecks3D(rep.model, device, self.counts[a : a + n]) for rep, a, n in zip(replicas, self.starts, sizes)]
        self._read = Readback([self.counts], self.device)

    def current(self, replicas) -> bool:
        """Whether these checks are of the replicas' check triangles (else they must be made anew)."""
        return all(c.triangles is rep.model.check_triangles for c, rep in zip(self.checks, replicas))

    def run(self, positions: dict) -> dict:
        """{replica: (intersecting pairs, vertices out of layer order)} for ``positions`` {replica: device vec3 array}."""
        self._read.before_write()
        self.counts.zero_()
        for r, x in positions.items():
            self.checks[r].launch(x)
        self._read.start()
        counts = self._read.result()[0]
        return {r: self.checks[r].finish(counts[self.starts[r] : self.starts[r + 1]], x) for r, x in positions.items()}
