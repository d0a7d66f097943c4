"""The adaptive substep bound (adaptive_substeps): how many substeps the coming frame needs."""

from __future__ import annotations

from operator import attrgetter

import numpy as np
import warp as wp

from .kept_buffers import RecordedLaunches
from .kernels import metrics as mk
from .model import Model
from .solver import AIR_CONTACT_FACTOR, Solver


# The substep bound (adaptive_substeps, kernels/metrics.py substeps_for): in one substep an air element may
# close by at most this fraction of the largest of its height now, its height at rest and its objects' size,
# and its vertices' relative speed may carry them at most this fraction of their objects' size.
SUBSTEP_TRAVEL = 1.0
# A frame that had to be redone lends its final substeps to the next frames as their minimum, halved after
# every this many frames in a row that needed no redo (a held press would otherwise redo every frame).
CARRY_FRAMES = 8
# the size of a collider's particles in that bound: no limit from it (the objects' own sizes count)
NO_SIZE = 1.0e30


def particle_sizes(model: Model) -> np.ndarray:
    """Per particle, the size of its object for the substep bound: a 2D solid's 2 * area / perimeter (its
    half-thickness: a box's half side, a strip's thickness), a 3D closed solid's 3 * volume / area, 0 for
    strands and sheets (only the air between them counts), NO_SIZE for colliders."""
    x = model.rest_positions
    size = np.full(model.num_particles, NO_SIZE, np.float32)
    loops: dict[int, list] = {}  # 2D solids by the length of their boundary loop: each length in one pass
    for o in model.objects:
        s = 0.0
        if o.kind == "solid" and model.dimension == 2 and len(o.boundary):
            loops.setdefault(len(o.boundary), []).append(o)
            continue
        if o.kind == "solid" and o.faces is not None and len(o.faces):
            f = x[o.start + np.asarray(o.faces)]
            cross = np.cross(f[:, 1] - f[:, 0], f[:, 2] - f[:, 0])
            volume = abs(np.einsum("ij,ij->i", f[:, 0], cross).sum()) / 6.0
            s = 3.0 * volume / max(0.5 * np.linalg.norm(cross, axis=1).sum(), 1e-30)
        size[o.start : o.start + o.count] = s
    for objects in loops.values():
        # a row per solid: the sums along a row are those of its own loop (numpy's pairwise sum of that row)
        segments = np.stack([o.boundary for o in objects])
        a, b = x[segments[..., 0], :2], x[segments[..., 1], :2]
        area = 0.5 * np.abs(np.sum(a[..., 0] * b[..., 1] - b[..., 0] * a[..., 1], axis=1))
        sizes = 2.0 * area / np.maximum(np.linalg.norm(b - a, axis=2).sum(axis=1), 1e-30)
        for o, s in zip(objects, sizes):
            size[o.start : o.start + o.count] = s
    return size


def launch_substep_bound(model: Model, solver: Solver, state, frame_dt: float, sizes, bound_v, bound, substeps_likely: int | None = None,
                         launches: RecordedLaunches | None = None) -> None:
    """The substeps the coming frame needs, into ``bound[0]``, unclamped and not read back: the largest over
    the air elements of kernels/metrics.py ``substeps_for`` (how fast the element closes against the largest
    of its height, its height at rest and its objects' size, unless it is pressed; its vertices' relative speed
    against its objects' size), scripted colliders at their mean speed over the frame (one kernel, an atomic
    max). ``sizes``: particle_sizes on the device; ``bound_v`` (n vec3), ``bound`` (1 int): scratch;
    ``substeps_likely``: Solver.frame_velocities'; ``launches``: replays the launch, and ``bound`` was zeroed (by
    the metrics' reset_metrics, BoundAhead)."""
    v = solver.frame_velocities(state, frame_dt, bound_v, substeps_likely)
    air = model.air
    inputs = [air.elements_wp, air.rest, air.c_min, AIR_CONTACT_FACTOR, state.x, v, sizes, frame_dt, SUBSTEP_TRAVEL]
    kernel = mk.required_substeps_tets if model.dimension == 3 else mk.required_substeps_triangles
    if launches is not None:
        launches.launch(kernel, air.count, inputs, [bound])
        return
    bound.zero_()
    wp.launch(kernel, dim=air.count, inputs=inputs, outputs=[bound], device=model.device)


def clamped(bound: int, low: int, high: int) -> int:
    return int(min(max(int(bound), low), high))


def substep_bound(model: Model, solver: Solver, state, frame_dt: float, sizes, bound_v, bound, low: int, high: int,
                  substeps_likely: int | None = None) -> int:
    """launch_substep_bound, its one int read back, between low and high."""
    launch_substep_bound(model, solver, state, frame_dt, sizes, bound_v, bound, substeps_likely)
    return clamped(bound.numpy()[0], low, high)


def bound_ahead(sim) -> bool:
    """Whether a Simulation's metrics launch the next frame's substep bound (BoundAhead): with adaptive_substeps,
    where no frame hook runs (a hook may change the state or a collider's motion after the frame's last measure,
    which is otherwise of the state the next frame starts from; code between frames calls state_edited)."""
    return sim.settings.adaptive_substeps and not any(map(attrgetter("frame_hooks"), sim.replicas))


def next_frame_end(sim, n: int, interval: int) -> float | None:
    """Where the substep bound of the frame after a Simulation's coming one (of n substeps, remeshed every
    ``interval``) looks: that frame's start (the time Solver.advance will have summed, chunk by chunk) plus
    frame_dt, for its colliders' transforms to go up with this frame's; None where the metrics launch no bound.
    frame_velocities checks the time it is given."""
    if not bound_ahead(sim):
        return None
    chunk = n if sim.device_flips is not None or sim.remesher is None or interval <= 0 else interval
    return frame_end_time(sim.state.time, sim.dt, n, chunk) + sim.frame_dt


class BoundAhead:
    """The next frame's substep bound, launched with a frame's last metrics and read back with them (no read of
    its own), with the state it is of: its time and its position and velocity arrays."""

    def __init__(self):
        self.launched_for = None  # the state of the last launch (None: the last metrics launched none)
        self.known = None  # (that state, the bound read back)
        self._launches = None  # RecordedLaunches on the model's device, made at the first launch

    @staticmethod
    def key(state) -> tuple:
        return (state.time, id(state.x), id(state.v))

    def launch(self, model: Model, solver: Solver, state, frame_dt: float, sizes, bound_v, slot) -> None:
        """``slot``: the metrics' int array's last slot, which their reset_metrics zeroed."""
        if self._launches is None:
            self._launches = RecordedLaunches(model.device)
        launch_substep_bound(model, solver, state, frame_dt, sizes, bound_v, slot, launches=self._launches)
        self.launched_for = self.key(state)

    def skip(self) -> None:
        self.launched_for = None

    def read(self, bound: int) -> None:
        """The metrics came back with ``bound`` (what the last launch wrote into its slot)."""
        if self.launched_for is not None:
            self.known = (self.launched_for, int(bound))

    def take(self, state) -> int | None:
        """The unclamped bound where it is of ``state`` as it is now, else None; forgotten either way."""
        known, self.known = self.known, None
        return known[1] if known is not None and known[0] == self.key(state) else None

    def forget(self) -> None:
        self.known = None


def frame_end_time(t0: float, dt: float, n: int, chunk: int) -> float:
    """The time after n substeps of dt from t0 advanced ``chunk`` at a time, summed as Solver.advance sums it."""
    t = t0
    for done in range(0, n, chunk):
        t += dt * min(chunk, n - done)
    return t
