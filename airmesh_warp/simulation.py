"""A scene run end to end: build, tessellate, then per frame solve, remesh, measure, record.

One loop for one run and for a batch: a batch is a model of several replicas (replicas.py), stepped by
the same ``step_frame``; each replica is measured, checked and recorded on its own.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np
import warp as wp

from .batch_frame import ReplicaTable, column, last_inverted, live_replicas, metrics_of
from .batch_hooks import BatchHooks
from .device_flips import FLOOR_RETRIES, DeviceFlips
from .errors import InputError, SimulationError
from .frame_metrics import FrameMetrics, RunSummary
from .kernels import metrics as mk
from .measure import FrameMeasure
from .model import Model
from .params import SolverSettings, air_minimum
from .readback import Readback
from .run_remesh import AirRemeshing
from .replicas import Replica, finalize_batch, merge_models, record_checks, segment_checker
from .scene import SceneDef
from .shared_build import GeometryMemo
from .solver import Solver
from .substeps import CARRY_FRAMES, BoundAhead, bound_ahead, clamped, next_frame_end, particle_sizes, substep_bound

__all__ = ["FrameMetrics", "RunSummary", "Simulation"]


class Simulation(AirRemeshing):
    """Builds ``scene`` with ``values`` (resolved parameters; default: the scene's defaults, which are
    ``airmesh run``'s) on ``device`` and steps it frame by frame.

    ``values`` may also be a list of resolved parameters that agree on ``params.BATCH_KEY``: a batch, whose
    replicas are built one by one on the host, merged into one model (replicas.py) and stepped together;
    ``sim.replicas[r]`` is replica r seen as a run of its own. The settings are read when it is made (change
    ``substeps`` through its property). Example::

        sim = Simulation(load_scene("pile_2d"), device="cpu")
        for _ in range(10):
            sim.step_frame()
        print(sim.positions()[:3], sim.history[-1])
    """

    def __init__(self, scene: SceneDef, values: dict[str, Any] | list[dict[str, Any]] | None = None, device=None,
                 model: Model | None = None, built: list | None = None):
        """``model``: one built before from the same scene and scene parameters (benchmarks reuse one across
        solver settings, since building is the slow part); it is used as it is, so it must not be remeshed.
        ``built``: a batch's (builder, host model) pairs when the caller built them already (to tell the
        points that fail to build from the others)."""
        values_list = [scene.resolve({})] if values is None else [values] if isinstance(values, dict) else list(values)
        if not values_list:
            raise InputError("a batch needs at least one replica")
        settings = [SolverSettings.from_values(v) for v in values_list]
        if len({s.batch_key() for s in settings}) > 1:
            raise InputError("the replicas of a batch must agree on " + ", ".join(name for name, _ in settings[0].batch_key()))
        self.scene = scene
        self.values, self.settings = values_list[0], settings[0]
        s = self.settings
        if built is not None:
            builders, models = [b for b, _ in built], [m for _, m in built]
        else:
            geometry = GeometryMemo() if len(values_list) > 1 else None  # a batch's points of one geometry built once
            builders = [scene.builder(v, geometry) for v in values_list]
            models = None
        if len(values_list) == 1:
            self.model: Model = model or (models[0] if models else builders[0].finalize(device, **air_minimum(values_list[0])))
        elif models is None:
            self.model = finalize_batch(builders, [air_minimum(v) for v in values_list], device)
        else:
            self.model = merge_models(models, device)
        self.device = self.model.device
        R = self.model.num_replicas
        self.replicas = [
            Replica(self, r, v, st, own, span, list(b.frame_hooks))
            for r, (v, st, (own, span), b) in enumerate(zip(values_list, settings, self.model.replicas(), builders))
        ]
        self._table = ReplicaTable(self.replicas)  # their settings that a frame reads, as arrays
        self.solver = Solver(self.model, s)
        self.state = self.model.state()
        self.control = self.model.control()  # the scripted colliders' targets per substep: the step's input
        self.frame = 0
        self.frame_dt = 1.0 / s.fps
        self.max_substeps = max(s.max_substeps, s.substeps)
        self.dt = self.frame_dt / s.substeps  # the last frame's substep
        self._make_remeshers([st.remesh_interval > 0 or st.quality_floor > 0.0 for st in settings])
        self.device_flips = DeviceFlips.wanted(self.settings, self.model, self.remesher, self.solver, scene.name,
                                               self._replica_of_air(np.arange(self.model.air.count)), R)
        self._overflowed = False  # the device flips filled a color block this frame: it is run again
        self._floors_wp = None  # the replicas' quality floors on the device: _floors
        self.floor_remeshes_on_host = 0  # frames whose quality floor called a host remesher (benchmarks, tests)
        self.air_quality = wp.zeros(self.model.air.count, dtype=wp.float32, device=self.device)
        self._fm = wp.zeros(3 * R, dtype=wp.float32, device=self.device)
        # 3 ints a replica, then the coming frame's substep bound (adaptive_substeps: _launch_measure)
        self._im = wp.zeros(3 * R + 1, dtype=wp.int32, device=self.device)
        self._bound_slot = self._im[3 * R :]
        self._ahead = BoundAhead()  # the bound _launch_measure launches and _read_measure reads: required_substeps
        self._readback = Readback([self._fm, self._im], self.device)
        self._measure_kernels = FrameMeasure(self.model, self.device)
        self._readback_x, self._x_copy = None, None  # a deferred frame's positions, read with its metrics
        self._segment_checker = None  # the 2D exact check on the device (replicas.segment_checker), built at its first use
        self._checks3d = None  # the 3D exact checks of every replica (replicas.batch_checks3d), built at their first use
        self._hook_positions = None  # while a batch's frame hooks run: the frame's end positions on the host
        self._batch_hooks = BatchHooks()
        self._air_offsets = None  # each air element's replica's first particle (AirRemeshing._air_particle_offsets)
        self._air_views = None  # each replica's air set and span (AirRemeshing._replica_air_views)
        self._pending = None  # a frame whose metrics are still being read back (run on CUDA)
        # run() reads metrics a frame late where it can: on CUDA, where the device then runs on while the host
        # reads; on the CPU there is nothing to overlap (tests set it there to check the same results)
        self.read_late = self.device.is_cuda
        self._bad = np.full(R, int(mk.NO_PARTICLE), np.int64)
        if s.adaptive_substeps or self.device_flips is not None:
            self._saved = (wp.empty_like(self.state.x), wp.empty_like(self.state.v))  # the frame's start, for a redo
        if s.adaptive_substeps:
            self._sizes = wp.array(particle_sizes(self.model), dtype=wp.float32, device=self.device)
            self._bound_v = wp.zeros(self.model.num_particles, dtype=wp.vec3, device=self.device)
            self._bound = wp.zeros(1, dtype=wp.int32, device=self.device)
        self._start_air = None  # the air before this frame's first flip (to redo the frame)
        self._carry, self._calm = 0, 0  # substeps lent by the last redone frame (CARRY_FRAMES)
        first = self._measure([r.index for r in self.replicas], np.zeros(R, np.int64), 0.0)
        for rep in self.replicas:
            first[rep.index].step_ms = 0.0
            rep.history.append(first[rep.index])
        record_checks(self, list(range(R)), first)

    # -- one run's view (a batch: replica 0's) -------------------------------------------------------

    @property
    def history(self) -> list[FrameMetrics]:
        return self.replicas[0].history

    @history.setter
    def history(self, frames: list[FrameMetrics]) -> None:
        self.replicas[0].history = frames

    @property
    def topology_changed(self) -> bool:
        return self.replicas[0].topology_changed

    @topology_changed.setter
    def topology_changed(self, changed: bool) -> None:
        self.replicas[0].topology_changed = changed

    @property
    def frame_hooks(self) -> list:
        return self.replicas[0].frame_hooks

    @property
    def substeps(self) -> int:
        """The fewest substeps a frame takes (all of them while adaptive_substeps is off); may be changed between frames."""
        return self.settings.substeps

    @substeps.setter
    def substeps(self, n: int) -> None:
        self.settings.substeps = n
        self.max_substeps = max(self.settings.max_substeps, n)

    def positions(self) -> np.ndarray:
        """(n, 3) particle positions [m] in solver order: a host copy (on the CPU ``numpy()`` is a view that
        the next step would overwrite)."""
        return self.state.x.numpy().copy()

    def count_intersections(self, positions=None) -> int:
        return self.replicas[0].count_intersections(positions)

    def count_order_violations(self, positions: np.ndarray | None = None) -> int:
        return self.replicas[0].count_order_violations(positions)

    def exact_checks(self) -> tuple[int, int]:
        """(count_intersections(), count_order_violations()) of the state, in 3D issued together and read at once."""
        return self.replicas[0].exact_checks()

    def exact_inverted(self) -> int:
        return self.replicas[0].exact_inverted()

    def owner_of_particle(self, i: int) -> str:
        return self.replicas[0].owner_of_particle(i)

    def checks_frame(self, frame: int) -> bool:
        """Whether the exact intersection check runs on ``frame`` (measure_every: 0, N, 2N, ... and the last)."""
        every = self.settings.measure_every
        return frame % every == 0 or frame == self.settings.frames

    # -- stepping --------------------------------------------------------------------------------

    def step_frame(self) -> FrameMetrics | list[FrameMetrics | None]:
        """Advances one frame, measures it and returns its metrics (a batch: each replica's, None for those
        that failed).

        With ``adaptive_substeps`` the frame takes the substeps its motion needs (``required_substeps``: a
        batch the most any replica needs), and a frame that ends with more inverted air elements than it began
        with (exact signs) is redone from its start at twice the substeps, up to ``max_substeps`` (a batch is
        redone as a whole when any replica's frame must be); one still inverted there is kept and marked
        ``unresolved``. Raises SimulationError when the state went non-finite (the state is then not
        recorded); in a batch that replica gets its ``error`` set and the others go on.
        """
        self.flush()
        finished = self._step(defer=False)
        out = [None] * len(self.replicas)
        for rep, m in finished:
            out[rep.index] = m
        return out[0] if len(self.replicas) == 1 else out

    def flush(self) -> list[tuple[Replica, FrameMetrics]]:
        """Reads back the frame whose metrics are still in flight (see ``run``) and records it; returns the
        (replica, metrics) it recorded."""
        if self._pending is None:
            return []
        live, flips, remesh_ms, n, t0, frame = self._pending
        self._pending = None
        metrics = self._read_measure(live, flips, remesh_ms, frame, positions=self._readback_x.result()[0])
        return self._record(metrics, live, n, 0, (time.perf_counter() - t0) * 1e3, frame)

    def _defers(self, frame: int) -> bool:
        """Whether ``frame``'s metrics may be read a frame late: with ``read_late`` (CUDA), when nothing decides
        on them at once (adaptive substeps, a quality floor, remeshing, frame hooks) and the exact check skips
        the frame."""
        if not self.read_late or self.settings.adaptive_substeps or self.remesher is not None or self._own_remeshers:
            return False
        live = np.asarray(live_replicas(self.replicas), np.intp)
        if (self._table.quality_floor[live] > 0.0).any() or (self.checks_frame(frame) and self._table.checks[live].any()):
            return False
        return not any(self.replicas[r].frame_hooks for r in live.tolist())

    def _step(self, defer: bool) -> list[tuple[Replica, FrameMetrics]]:
        """One frame; ``defer``: leave its metrics in flight where ``_defers`` allows (read by the next call or
        ``flush``). Returns the (replica, metrics) recorded by this call, in frame order."""
        t0 = time.perf_counter()
        if defer and self._defers(self.frame + 1):
            n = self.settings.substeps
            flips, remesh_ms = self._substeps(n)
            finished = self.flush()  # the frame before: its copies finished while this one was being issued
            live = live_replicas(self.replicas)
            if self._readback_x is None:
                self._x_copy = wp.empty_like(self.state.x)
                self._readback_x = Readback([self._x_copy], self.device)
            self._launch_measure(live)
            self._readback_x.before_write()
            wp.copy(self._x_copy, self.state.x)
            self._readback.start()
            self._readback_x.start()
            self.frame += 1
            self._pending = (live, flips, remesh_ms, n, t0, self.frame)
            return finished
        finished = self.flush()  # a frame in flight is recorded first: this one reuses its buffers and its history
        live = live_replicas(self.replicas)
        n = self.settings.substeps
        start = None
        adaptive = self.settings.adaptive_substeps
        if adaptive or self.device_flips is not None:
            if adaptive:
                n = max(self.required_substeps(), min(self._carry, self.max_substeps))
            saved_x, saved_v = self._saved
            wp.copy(saved_x, self.state.x)
            wp.copy(saved_v, self.state.v)
            start = (saved_x, saved_v, self.state.time, last_inverted(self.replicas, live))
            self._start_air = None
            if self.device_flips is not None:  # any substep may flip: the air as it is now, for a redo
                air = self.model.air
                self._start_air = (air.elements, self.device_flips.rest, air.min_fraction, air.colors, list(air.offsets))
        retries, rescued, unrescued = 0, {}, None  # rescued: flips per replica; unrescued: the frame's end before (frame_end)
        while True:
            metrics = self._advance_frame(n, live)
            if self._overflowed:  # a color block of the device flips filled up: the frame again, with more room
                self._overflowed = False
                self._restore(start)
                self.solver.grow_air_layout()
                continue
            if not adaptive:
                break
            lv = np.asarray(live, np.intp)
            worse = lv[(column(metrics, live, "inverted", np.int64) > start[3][lv]) & (self._bad[lv] == int(mk.NO_PARTICLE))].tolist()
            # the rescue's run of the frame (not a retry: the same substeps; its flips count in the frame's) is kept only
            # where it ends finite, with fewer inverted tets and no more intersecting pairs; else the run goes on as without it
            # (a batch: replica by replica; the others' run of the frame is the same again)
            if rescued:
                failed = self.failed_rescues(rescued, metrics, unrescued)
                if failed:
                    metrics = self.back_to(unrescued, failed, metrics)
                    worse = sorted({*worse, *failed})
                for r in worse:
                    metrics[r].unresolved = True
                break
            if not worse:
                break
            if n >= self.max_substeps:
                which = self.rescuable(worse)  # once: the locked air re-split at the frame's start, run again
                if which:
                    unrescued = self.frame_end(metrics, which)
                    rescued = self.rescue(start[0], start[1], which)
                    if rescued:
                        self._restore(start)
                        continue
                for r in worse:
                    metrics[r].unresolved = True
                break
            self._restore(start)
            n, retries = min(2 * n, self.max_substeps), retries + 1
        self._start_air = None
        for r, flips in rescued.items():
            metrics[r].flips += flips
        if retries:
            self._carry, self._calm = n, 0
        elif self._carry:
            self._calm += 1
            if self._calm >= CARRY_FRAMES:
                self._carry, self._calm = self._carry // 2, 0
        wp.synchronize_device(self.device)
        self.frame += 1
        return finished + self._record(metrics, live, n, retries, (time.perf_counter() - t0) * 1e3, self.frame)

    def _record(self, metrics: dict[int, FrameMetrics], live: list[int], n: int, retries: int, step_ms: float, frame: int) -> list:
        """Completes and records frame ``frame`` of replicas ``live``: non-finite replicas fail (a run of one
        raises SimulationError), the exact checks run on the frames measure_every selects, frame hooks run."""
        single = len(self.replicas) == 1
        for m in map(metrics.__getitem__, live):
            m.step_ms, m.substeps, m.retries, m.frame = step_ms, n, retries, frame
        lv = np.asarray(live, np.intp)
        finite = self._bad[lv] == int(mk.NO_PARTICLE)
        for r in lv[~finite].tolist():
            rep, i = self.replicas[r], int(self._bad[r])
            error = SimulationError(f"the state became non-finite at frame {frame} (first bad particle {i}, of '{rep.owner_of_particle(i)}')", frame)
            if single:
                raise error
            rep.error = error
        kept = lv[finite].tolist()
        finished = list(zip(map(self.replicas.__getitem__, kept), map(metrics.__getitem__, kept)))
        for rep, m in finished:
            rep.history.append(m)
        if self.checks_frame(frame):
            record_checks(self, kept, metrics)
        hooked = [rep for rep, _ in finished if rep.frame_hooks]
        if single:
            for hook in self.frame_hooks if hooked else ():
                hook(self)
            return finished
        # a batch's hooks read their replicas' positions from one host copy of the frame's end, not one
        # synchronizing copy of the whole state each; hooks of one BatchedHook class run for all at once
        self._hook_positions = self.state.x.numpy() if hooked else None
        try:
            if hooked:
                self._batch_hooks.run(hooked, self._hook_positions)
        finally:
            self._hook_positions = None
            if hooked:  # a hook may change the state or a collider's motion: the next bound is computed afresh
                self._ahead.forget()
                self.solver.motion_changed()
        return finished

    def required_substeps(self) -> int:
        """The substeps the coming frame needs (``substep_bound``), between ``substeps`` and ``max_substeps``: the
        bound read back with the last frame's metrics where it is of the state as it is now (no read of its own,
        a wait on CUDA), else computed and read now."""
        low, high = self.settings.substeps, self.max_substeps
        known = self._ahead.take(self.state)
        if known is not None:
            return clamped(known, low, high)
        # the frame's substeps where the bound asks for no more than its floor (_step): their transforms come with the bound's
        likely = max(low, min(self._carry, high))
        return substep_bound(self.model, self.solver, self.state, self.frame_dt, self._sizes, self._bound_v, self._bound, low, high, likely)

    def state_edited(self) -> None:
        """To be called after writing ``state`` (positions, velocities, time) between frames: the coming frame's
        substep bound, which the last frame's metrics brought back, is of the state before the edit."""
        self._ahead.forget()
        self.solver.motion_changed()

    def _substeps(self, n: int, measure: list[int] | None = None) -> tuple[np.ndarray, float]:
        """n substeps, remeshing every remesh_interval of them; the flips per replica and the remesh time [ms].
        ``measure``: with the device flips, the metric kernels of those replicas issued too (read them with
        ``_read_measure``); otherwise ignored."""
        self.dt = self.frame_dt / n
        interval = self.settings.remesh_interval
        flips, remesh_ms = np.zeros(len(self.replicas), np.int64), 0.0
        self.solver.set_kinematics(self.state.time, self.dt, n, self.control, frame_end=next_frame_end(self, n, interval))
        if self.device_flips is not None:
            return self._substeps_flipping_on_device(n, interval, measure)
        chunk = interval if self.remesher is not None and interval > 0 else n
        done = 0
        while done < n:
            k = min(chunk, n - done)
            self.solver.advance(self.state, self.dt, k, first=done, control=self.control)
            done += k
            if self.remesher is not None and interval > 0:
                f, ms = self._remesh_whole()
                flips += f
                remesh_ms += ms
        return flips, remesh_ms

    def _substeps_flipping_on_device(self, n: int, interval: int, measure: list[int] | None = None) -> tuple[np.ndarray, float]:
        """n substeps with the device flips every ``interval`` of them, in one graph; then the frame's flips
        are read back once (``measure``: the metric kernels of those replicas are issued before that read, so
        that they run while the host waits for it and takes the flips in). The remesh time returned is that
        read-back and the host's new layout: the flip kernels run inside the step's graph and count in the
        step's time."""
        s, flips = self.settings, self.device_flips
        lookahead = s.remesh_lookahead * self.dt
        # with the block solver, the flips run inside its launch: one launch a frame
        fused = flips.block_flips(self.state.x, interval, lookahead, s.flip_quality, s.flip_hysteresis) if self.solver.block is not None else None
        remesh = None if fused is not None else lambda: flips.launch(self.state.x, self.state.v, lookahead, s.flip_quality, s.flip_hysteresis)
        self.solver.advance(self.state, self.dt, n, control=self.control, after=remesh, every=interval, block_flips=fused)
        return self._pull_flips(measure, check=True)

    def _pull_flips(self, measure: list[int] | None, check: bool) -> tuple[np.ndarray, float]:
        """The quality floor's rounds on the device (where a replica has a floor), then the flips read back once
        (``measure``: the metric kernels of those replicas, and with ``check`` the frame's 2D check, issued before
        that read); the flips per replica and the read-back's and the new layout's time [ms]."""
        s, flips = self.settings, self.device_flips
        floors = self._floors()
        if floors is not None:
            flips.below_floor(self.state.x, self.state.v, s.remesh_lookahead * self.dt, s.flip_quality, s.flip_hysteresis, floors,
                              graph=self.solver.settings.use_graph)
        flips.start_pull()
        if measure is not None:  # they read the device's topology, not the host's copies the pull rewrites
            self._launch_measure(measure)
            self._readback.start()
            if check:
                self._start_check(measure)
        t0 = time.perf_counter()
        done, overflowed = flips.pull()
        self._overflowed |= overflowed
        if done.sum():
            self._air_rewritten(self.model.air.elements, np.flatnonzero(done))
        return done, (time.perf_counter() - t0) * 1e3

    def _floors(self) -> wp.array | None:
        """The replicas' quality floors on the device (uploaded once: ReplicaTable), or None without any."""
        if not self._table.floored:
            return None
        if self._floors_wp is None:
            self._floors_wp = wp.array(self._table.quality_floor.astype(np.float32), dtype=wp.float32, device=self.device)
        return self._floors_wp

    def _advance_frame(self, n: int, live: list[int]) -> dict[int, FrameMetrics]:
        """n substeps (remeshing as configured), then the metrics of replicas ``live`` (step_ms, frame not set).
        Below a replica's quality floor the host remesher flips; with the device flips only what their floor
        rounds could not (``_floor_on_device``)."""
        flips, remesh_ms = self._substeps(n, measure=live)
        if self.device_flips is not None:  # measured already, while the flips were read back
            metrics = self._read_measure(live, flips, remesh_ms, self.frame)
            flips, remesh_ms, low = self._floor_on_device(live, metrics, flips, remesh_ms)
        else:
            metrics = self._measure(live, flips, remesh_ms)
            low = self._table.below_floor(live, metrics)
        if low:
            self.floor_remeshes_on_host += 1
            if self._tet_batch is not None:  # those below their floor alone, as their runs
                f, ms = self._tet_batch.remesh(low, self.settings.remesh_lookahead * self.dt)
            elif self.remesher is not None:
                f, ms = self._remesh_whole()
            else:
                f, ms = np.zeros(len(self.replicas), np.int64), 0.0
                for r in low:
                    fr, msr = self._remesh_own(r)
                    f[r] += fr
                    ms += msr
            again = [r for r in live if f[r] > 0]
            if again:
                flips += f
                remesh_ms += ms
                metrics.update(self._measure(again, flips, remesh_ms))
        return metrics

    def _floor_on_device(self, live: list[int], metrics: dict[int, FrameMetrics], flips: np.ndarray, remesh_ms: float):
        """The replicas below their floor where the device flips' floor rounds (DeviceFlips.below_floor, run before
        the frame's read-back) left flips that the host remesher's rule allows. Those rounds may find a vertex's
        incidence row full (ROW_ROOM flips a frame) or a cascade longer than FLOOR_ROUNDS: they run again on the
        frame's new layout, up to FLOOR_RETRIES times while they flip, each one more read-back; what is left then
        (a flip that needs a color beyond the launch layout's) goes to the host remesher. Returns (flips,
        remesh_ms, the replicas for the host); ``metrics`` is updated in place."""
        done = None
        for retry in range(FLOOR_RETRIES + 1):
            if self._overflowed:  # the frame is run again
                return flips, remesh_ms, []
            left = self.device_flips.flippable_below_floor
            low = [r for r in self._table.below_floor(live, metrics) if left[r] > 0]
            if not low or retry == FLOOR_RETRIES or (done is not None and not done[low].any()):
                break
            done, ms = self._pull_flips(live, check=False)
            flips, remesh_ms = flips + done, remesh_ms + ms
            metrics.update(self._read_measure(live, flips, remesh_ms, self.frame))
        return flips, remesh_ms, low

    # -- measuring -------------------------------------------------------------------------------

    def measure(self, flips: int = 0, remesh_ms: float = 0.0, step_ms: float = 0.0) -> FrameMetrics:
        """The metrics of the current state (a batch: replica 0's), without stepping."""
        self.flush()
        m = self._measure([0], np.array([flips]), remesh_ms)[0]
        m.step_ms = step_ms
        return m

    def _measure(self, which: list[int], flips: np.ndarray, remesh_ms: float) -> dict[int, FrameMetrics]:
        """Metrics of replicas ``which`` now; ``self._bad[r]``: replica r's first non-finite particle."""
        self._launch_measure(which)
        self._readback.start()
        return self._read_measure(which, flips, remesh_ms, self.frame)

    def _launch_measure(self, which: list[int]) -> None:
        """The kernels of kernels/metrics.py over every replica (``which`` are read), into _fm / _im (once the
        copies of the frame before have read them)."""
        self._readback.before_write()
        self._measure_kernels.launch(self.state.x, self.state.v, self.air_quality, self._fm, self._im)
        if bound_ahead(self):  # the next frame's substep bound, read back with these metrics (BoundAhead)
            self._ahead.launch(self.model, self.solver, self.state, self.frame_dt, self._sizes, self._bound_v, self._bound_slot)
        else:
            self._ahead.skip()

    def _start_check(self, which: list[int]) -> None:
        """Issues the coming frame's 2D exact check on the device (read by record_checks, unless a redo of the
        frame restores the state first) for those of ``which`` that check."""
        reps = self._table.checked(which)
        if self.model.dimension == 2 and reps.size and self.checks_frame(self.frame + 1):
            segment_checker(self).start(self.state.x, reps)

    def _read_measure(self, which: list[int], flips: np.ndarray, remesh_ms: float, frame: int, positions=None) -> dict[int, FrameMetrics]:
        """The metrics _launch_measure left, read back through pinned buffers (``positions``: the frame's host
        positions when they are no longer the state's, for the exact sign of undecided elements)."""
        fm, im = self._readback.result()
        self._ahead.read(im[-1])  # the slot after the replicas' (the next frame's substep bound)
        w = np.asarray(which, np.intp)
        ints = im[: fm.size].reshape(-1, 3)[w]  # per replica: inverted, first bad particle, undecided elements
        self._bad[w] = ints[:, 1]
        inverted = ints[:, 0].tolist()
        for k in np.flatnonzero((ints[:, 2] > 0) & (ints[:, 1] == int(mk.NO_PARTICLE))).tolist():  # their exact signs
            rep = self.replicas[which[k]]
            p0, p1 = rep.span.particles
            inverted[k] = rep.exact_inverted(None if positions is None else positions[p0:p1])
        return metrics_of(frame, which, inverted, fm.reshape(-1, 3)[w], np.asarray(flips)[w], remesh_ms / len(self.replicas))

    # -- the whole run ---------------------------------------------------------------------------

    def run(self, frames: int, on_frame: Callable[[Any, FrameMetrics], None] | None = None) -> RunSummary:
        """Steps ``frames`` frames (a batch: until every replica failed), calling ``on_frame(run, metrics)``
        after each frame of each live replica (and once for frame 0); returns replica 0's summary. Without
        ``on_frame`` (which may read the state of its frame) a frame's metrics may be read a frame late
        (``read_late``, CUDA: see ``_defers``), so that the device does not wait for the host."""
        t0 = time.perf_counter()
        single = len(self.replicas) == 1

        def deliver(finished) -> None:
            if on_frame:
                for rep, m in finished:
                    on_frame(self if single else rep, m)

        if on_frame:
            deliver([(rep, rep.history[0]) for rep in self.replicas])
        for _ in range(frames):
            if not live_replicas(self.replicas):
                break
            deliver(self._step(defer=on_frame is None))
        deliver(self.flush())
        return self.summary(time.perf_counter() - t0)

    def summary(self, wall_s: float, out: str | None = None, status: str = "ok", replica: int = 0) -> RunSummary:
        rep = self.replicas[replica]
        history = rep.history
        h = history[1:] or history
        steps = [m.step_ms for m in h]
        return RunSummary(
            scene=self.scene.name,
            device=str(self.device),
            solver=rep.settings.solver,
            frames=len(history) - 1,
            wall_s=wall_s,
            ms_per_frame=float(np.mean(steps)) if steps else 0.0,
            max_inverted=max(m.inverted for m in history),
            intersections=sum(max(m.intersections, 0) for m in history),
            flips=sum(m.flips for m in history),
            min_quality=min(m.min_quality for m in history),
            remesh_ms_per_frame=float(np.mean([m.remesh_ms for m in h])) if h else 0.0,
            out=out,
            status=status,
            order_violations=sum(max(m.order_violations, 0) for m in history),
            substeps_mean=float(np.mean([m.substeps for m in h])) if h else 0.0,
            substeps_max=max(m.substeps for m in h) if h else 0,
            retries=sum(m.retries for m in history),
            unresolved_frames=sum(m.unresolved for m in history),
            measure_every=rep.settings.measure_every,
            frames_checked=sum(m.intersections >= 0 for m in history),
            frames_intersecting=sum(m.intersections > 0 for m in history),
        )

