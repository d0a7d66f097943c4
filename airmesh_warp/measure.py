"""The frame's metric kernels (kernels/metrics.py) over a model: four launches whatever the number of replicas.

Each air element, distance and particle writes into its replica's slots of the metric arrays (3 floats and 3
ints a replica), so a batch is measured by the same four launches as one run, not four per replica over host
slices (what that cost: BENCHMARKS.md).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kept_buffers import RecordedLaunches
from .kernels import metrics as mk


class FrameMeasure:
    def __init__(self, model, device):
        self.model, self.device = model, device
        self._launches = RecordedLaunches(device)  # the same four launches every frame: replayed
        reps = model.replicas()
        self.replicas = len(reps)
        self._air_replica = None
        empty = wp.zeros(0, dtype=wp.int32, device=device)
        if self.replicas == 1:  # the kernels' single-run form (empty replica arrays)
            self.particle_replica = self.distance_replica = self.first = self._air_replica = empty
            return
        self.particle_replica = self._replica_of([r.particles for _, r in reps])
        self.distance_replica = self._replica_of([r.distances for _, r in reps]) if model.distances is not None else empty
        self.first = wp.array(np.array([r.particles[0] for _, r in reps], np.int32), dtype=wp.int32, device=device)

    def _replica_of(self, spans) -> wp.array:
        counts = [hi - lo for lo, hi in spans]
        return wp.array(np.repeat(np.arange(len(spans), dtype=np.int32), counts), dtype=wp.int32, device=self.device)

    def air_replica(self) -> wp.array:
        """Each air element's replica (recomputed when 3D flips changed the air's size)."""
        if self.replicas > 1 and (self._air_replica is None or self._air_replica.shape[0] != self.model.air.count):
            self._air_replica = self._replica_of([r.air for _, r in self.model.replicas()])
        return self._air_replica

    def air_moved(self) -> None:
        """The replicas' spans of the air changed (a 3D batch's flips): each tet's replica is found again."""
        if self.replicas > 1:  # a single run's air has no replica array
            self._air_replica = None

    def launch(self, x: wp.array, v: wp.array, quality: wp.array, fm: wp.array, im: wp.array) -> None:
        """Every replica's metrics into fm / im (replica r at 3r), the air's quality into ``quality``."""
        m, run = self.model, self._launches.launch
        run(mk.reset_metrics, self.replicas, [], [fm, im])
        run(mk.measure_air_tets if m.dimension == 3 else mk.measure_air_triangles, m.air.count,
            [m.air.elements_wp, m.air.rest, m.air.c_min, x, self.air_replica()], [quality, fm, im])
        if m.distances is not None:
            run(mk.measure_distances, m.distances.count, [m.distances.elements_wp, m.distances.rest, x, self.distance_replica], [fm])
        run(mk.find_non_finite, m.num_particles, [x, v, self.particle_replica, self.first], [im])
