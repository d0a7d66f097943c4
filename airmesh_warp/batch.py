"""Replicas packed into one model, so that one launch advances many sweep points at once.

Points of a sweep that share the solver's scalars (substeps, iterations, mode, gravity, damping, fps,
remeshing interval) but differ in per-element numbers (compliances, the air minimum c_min, scene sizes)
are built one by one on the host, then merged: particles are concatenated, every constraint set gets
its particle ids offset, kinematic bodies, spin drivers and intersection-check owners are offset too.
The replicas share no particle, so each one's arithmetic is the same as in a run of its own:

- every constraint keeps the color it had in its own model (the union of the replicas' colorings is a
  valid coloring of the merged set: see ``validate_coloring``), and ``color_groups`` sorts by color and
  then by id, so within a replica the Gauss-Seidel sweep visits its constraints in its own order;
- remeshing picks flips greedily by gain, then edge id, among flips that share no triangle: on disjoint
  replicas that is the union of each replica's own choice; a replica's changed triangles are recolored
  from its own coloring, exactly as its own ``Simulation.remesh`` would.

So on the CPU (threads run in index order) a replica of a batch reproduces its separate run bit for bit.
Per-replica metrics come from the same kernels launched over the replica's slice of the arrays.

Example::

    batch = BatchSimulation(scene, [scene.resolve({"min_area_fraction": f}) for f in (1e-3, 1e-2)], "cpu")
    for _ in range(60):
        batch.step_frame()
    print([r.history[-1].inverted for r in batch.replicas])
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from .builder import ColliderInfo, ObjectInfo, SpinDriver
from .coloring import color_constraints, color_groups, recolor_changed
from .errors import InputError, SimulationError
from .geometry.intersections import count_segment_intersections
from .kernels import metrics as mk
from .model import INCREMENTAL_RECOLOR_LIMIT, ConstraintSet, DriverSet, KinematicSet, Model, apply_air_flips, kinematic_bodies
from .scene import SceneDef
from .simulation import FrameMetrics, particle_sizes, solver_settings, substep_bound
from .solver import Solver

# Parameters the merged solver applies to every replica alike: points that differ in one of these can
# not share a batch. Everything else (scene parameters, min_area_fraction, quality_floor,
# check_intersections) is per replica.
SHARED_PARAMS = (
    "frames", "fps", "substeps", "iterations", "solver", "air_passes", "relaxation", "gravity", "damping",
    "air_friction", "collider_friction", "contact_mass_ratio", "deterministic", "remesh_interval", "remesh_lookahead", "flip_quality", "flip_hysteresis",
    "adaptive_substeps", "max_substeps", "object_min_area",
)


def batch_key(values: dict[str, Any]) -> tuple:
    """Points with equal keys (of one scene) can run as replicas of one batch."""
    return tuple((k, values[k]) for k in SHARED_PARAMS)


# -- merging ---------------------------------------------------------------------------------------


@dataclass
class ReplicaRanges:
    """Where replica r lives in the merged model: [start, stop) of each kind of element."""

    particles: tuple[int, int]
    air: tuple[int, int]
    distances: tuple[int, int] = (0, 0)
    areas: tuple[int, int] = (0, 0)


def _ranges(counts: list[int]) -> list[tuple[int, int]]:
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    return [(int(starts[k]), int(starts[k + 1])) for k in range(len(counts))]


def _merge_set(sets: list[ConstraintSet | None], offsets: list[int], device, unilateral: bool) -> ConstraintSet | None:
    """One ConstraintSet of the replicas' sets (None where a replica has none), particle ids offset,
    each constraint keeping its replica's color."""
    present = [(cs, off) for cs, off in zip(sets, offsets) if cs is not None and cs.count > 0]
    if not present:
        return None
    elements = np.vstack([cs.elements + off for cs, off in present]).astype(np.int32)
    colors = np.concatenate([cs.colors for cs, _ in present]).astype(np.int32)
    order, group_offsets = color_groups(colors, int(colors.max()) + 1)
    vec = wp.vec2i if elements.shape[1] == 2 else wp.vec3i
    rest = np.concatenate([cs.rest.numpy() for cs, _ in present]).astype(np.float32)
    merged = ConstraintSet(
        elements=elements,
        elements_wp=wp.array(elements, dtype=vec, device=device),
        rest=wp.array(rest, dtype=wp.float32, device=device),
        compliance=None,
        lambdas=None,
        order=wp.array(order.astype(np.int32), dtype=wp.int32, device=device),
        offsets=[int(o) for o in group_offsets],
        natural=wp.array(np.arange(len(elements), dtype=np.int32), device=device),
        colors=colors,
    )
    if present[0][0].compliance is not None:
        compliance = np.concatenate([cs.compliance.numpy() for cs, _ in present]).astype(np.float32)
        merged.compliance = wp.array(compliance, dtype=wp.float32, device=device)
        merged.lambdas = wp.zeros(len(elements), dtype=wp.float32, device=device)
    if unilateral:
        # the device c_min of each replica, exactly as its own model computed it
        merged.min_fraction = np.concatenate([cs.min_fraction for cs, _ in present])
        merged.c_min = wp.array(np.concatenate([cs.c_min.numpy() for cs, _ in present]), dtype=wp.float32, device=device)
    return merged


def _offset_object(o: ObjectInfo, off: int, prefix: str) -> ObjectInfo:
    return ObjectInfo(f"{prefix}{o.name}", o.kind, o.start + off, o.count, o.faces, o.boundary + off, o.curve)


def _offset_collider(c: ColliderInfo, off: int, prefix: str) -> ColliderInfo:
    return ColliderInfo(
        f"{prefix}{c.name}", c.start + off, c.count, c.boundary + off, c.closed, c.faces, c.curve, c.motion, c.pivot, c.is_container,
        c.animation,
    )


def merge_models(models: list[Model], device=None) -> tuple[Model, list[ReplicaRanges]]:
    """One device Model holding ``models`` (built on the host, e.g. device "cpu") side by side.

    Objects and colliders are renamed ``r<k>/<name>``; the replicas' own models keep the local view.
    Raises InputError for 3D models (their air is tetrahedra: not merged yet).
    """
    if not models:
        raise InputError("a batch needs at least one replica")
    if any(m.dimension != 2 for m in models):
        raise InputError("batches of 3D scenes are not supported yet; run them one at a time (--batch 1)")
    device = wp.get_device(device)
    p_off = [r[0] for r in _ranges([m.num_particles for m in models])]
    n = sum(m.num_particles for m in models)
    prefixes = [f"r{k}/" for k in range(len(models))]

    objects = [_offset_object(o, off, pre) for m, off, pre in zip(models, p_off, prefixes) for o in m.objects]
    colliders = [_offset_collider(c, off, pre) for m, off, pre in zip(models, p_off, prefixes) for c in m.colliders]
    inv_mass = np.concatenate([m.inv_mass_np for m in models])
    air = _merge_set([m.air for m in models], p_off, device, unilateral=True)
    merged = Model(
        name=models[0].name,
        dimension=2,
        device=device,
        num_particles=n,
        rest_positions=np.vstack([m.rest_positions for m in models]),
        initial_velocities=np.vstack([m.initial_velocities for m in models]),
        inv_mass_np=inv_mass,
        inv_mass=wp.array(inv_mass.astype(np.float32), dtype=wp.float32, device=device),
        objects=objects,
        colliders=colliders,
        air=air,
        distances=_merge_set([m.distances for m in models], p_off, device, unilateral=False),
        areas=_merge_set([m.areas for m in models], p_off, device, unilateral=False),
    )

    # the independent intersection check: owners offset by the replicas before
    owner_off = [r[0] for r in _ranges([len(m.owner_names) for m in models])]
    merged.check_segments = np.vstack([m.check_segments + off for m, off in zip(models, p_off)])
    merged.check_owner = np.concatenate([m.check_owner + oo for m, oo in zip(models, owner_off)])
    merged.owner_names = [f"{pre}{name}" for m, pre in zip(models, prefixes) for name in m.owner_names]
    merged.thin_owners = [k + oo for m, oo in zip(models, owner_off) for k in m.thin_owners]
    merged.constrained_edges = np.vstack([m.constrained_edges + off for m, off in zip(models, p_off)])

    # scripted bodies: one body per moving collider, numbered across the replicas
    kin = [(m.kinematics, off) for m, off in zip(models, p_off) if m.kinematics is not None]
    if kin:
        particle, local, body, moving = [], [], [], []
        for k, off in kin:
            particle.append(k.particle.numpy() + off)
            local.append(k.local.numpy())
            body.append(k.body.numpy() + kinematic_bodies(moving))
            moving += [_offset_collider(c, off, "") for c in k.colliders]
        merged.kinematics = KinematicSet(
            particle=wp.array(np.concatenate(particle).astype(np.int32), device=device),
            local=wp.array(np.vstack(local).astype(np.float32), dtype=wp.vec3, device=device),
            body=wp.array(np.concatenate(body).astype(np.int32), device=device),
            colliders=moving,
        )
    drv = [(m.drivers, off) for m, off in zip(models, p_off) if m.drivers is not None]
    if drv:
        merged.drivers = DriverSet(
            start=wp.array(np.concatenate([d.start.numpy() + off for d, off in drv]).astype(np.int32), device=device),
            count=wp.array(np.concatenate([d.count.numpy() for d, _ in drv]).astype(np.int32), device=device),
            omega=wp.array(np.concatenate([d.omega.numpy() for d, _ in drv]).astype(np.float32), device=device),
            strength=wp.array(np.concatenate([d.strength.numpy() for d, _ in drv]).astype(np.float32), device=device),
            drivers=[SpinDriver(f"r{k}/{s.object_name}", s.omega, s.strength) for k, (d, _) in enumerate(drv) for s in d.drivers],
        )

    p_r = _ranges([m.num_particles for m in models])
    a_r = _ranges([m.air.count for m in models])
    d_r = _ranges([m.distances.count if m.distances is not None else 0 for m in models])
    t_r = _ranges([m.areas.count if m.areas is not None else 0 for m in models])
    ranges = [ReplicaRanges(p, a, d, t) for p, a, d, t in zip(p_r, a_r, d_r, t_r)]
    return merged, ranges


# -- the batched simulation -------------------------------------------------------------------------


class _ReplicaState:
    """What a frame hook reads of a replica's state: the shared time and its slices of x and v."""

    def __init__(self, batch: "BatchSimulation", r: int):
        self._batch, self._r = batch, r

    @property
    def time(self) -> float:
        return self._batch.state.time

    @property
    def x(self) -> wp.array:
        p0, p1 = self._batch.ranges[self._r].particles
        return self._batch.state.x[p0:p1]

    @property
    def v(self) -> wp.array:
        p0, p1 = self._batch.ranges[self._r].particles
        return self._batch.state.v[p0:p1]


@dataclass
class Replica:
    """One point of a batch, seen like a Simulation of its own (model, values, history, positions()),
    which is what frame hooks and the USD writer read."""

    index: int
    scene: SceneDef
    values: dict[str, Any]
    model: Model  # its own host model, local particle ids; model.air.elements follows the remeshing
    batch: "BatchSimulation"
    frame_hooks: list = field(default_factory=list)
    history: list[FrameMetrics] = field(default_factory=list)
    error: SimulationError | None = None
    topology_changed: bool = True

    @property
    def state(self) -> _ReplicaState:
        return _ReplicaState(self.batch, self.index)

    @property
    def frame(self) -> int:
        return self.batch.frame

    @property
    def alive(self) -> bool:
        return self.error is None

    @property
    def air_quality(self) -> wp.array:
        a0, a1 = self.batch.ranges[self.index].air
        return self.batch.air_quality[a0:a1]

    def positions(self) -> np.ndarray:
        p0, p1 = self.batch.ranges[self.index].particles
        return self.batch.state.x.numpy()[p0:p1]

    def count_intersections(self, positions: np.ndarray | None = None) -> int:
        m = self.model
        p = self.positions() if positions is None else positions
        return count_segment_intersections(p, m.check_segments, m.check_owner, m.thin_owners)

    def owner_of_particle(self, i: int) -> str:
        for o in list(self.model.objects) + list(self.model.colliders):
            if o.start <= i < o.start + o.count:
                return o.name
        return "?"


class BatchSimulation:
    """Replicas of ``scene`` (one per entry of ``values_list``, resolved parameters that agree on
    ``SHARED_PARAMS``) merged into one model on ``device`` and stepped together.

    ``step_frame()`` mirrors ``Simulation.step_frame`` per replica; a replica that goes non-finite gets
    its ``error`` set (the SimulationError its own run would raise) and is no longer measured, while the
    others go on. ``step_ms`` of a frame is the whole batch's time.
    """

    def __init__(self, scene: SceneDef, values_list: list[dict[str, Any]], device=None, built: list | None = None):
        """``built``: the replicas' (builder, host model) pairs when the caller built them already (to tell
        the points that fail to build from the others); by default each is built here, on the host."""
        if not values_list:
            raise InputError("a batch needs at least one replica")
        keys = {batch_key(v) for v in values_list}
        if len(keys) > 1:
            raise InputError("the replicas of a batch must agree on " + ", ".join(SHARED_PARAMS))
        self.scene = scene
        self.values = values_list[0]
        if built is None:
            builders = [scene.builder(v) for v in values_list]
            models = [b.finalize("cpu", min_area_fraction=v["min_area_fraction"]) for b, v in zip(builders, values_list)]
        else:
            builders, models = [b for b, _ in built], [m for _, m in built]
        self.model, self.ranges = merge_models(models, device)
        self.device = self.model.device
        v = self.values
        self.solver = Solver(self.model, solver_settings(v))
        self.state = self.model.state()
        self.frame = 0
        self.substeps = v["substeps"]
        self.frame_dt = 1.0 / v["fps"]
        self.dt = self.frame_dt / self.substeps
        # adaptive_substeps: one count for every replica, the largest any needs (no frame is redone in a batch)
        self.adaptive = bool(v["adaptive_substeps"])
        if self.adaptive:
            self._sizes = wp.array(particle_sizes(self.model), dtype=wp.float32, device=self.device)
            self._bound_v = wp.zeros(self.model.num_particles, dtype=wp.vec3, device=self.device)
            self._bound = wp.zeros(1, dtype=wp.int32, device=self.device)
        self.remesh_interval = v["remesh_interval"]
        self.remesh_lookahead = v["remesh_lookahead"]  # substeps
        self.replicas = [
            Replica(k, scene, vals, m, self, list(b.frame_hooks)) for k, (vals, m, b) in enumerate(zip(values_list, models, builders))
        ]
        # Remeshing at an interval runs over the merged mesh (the union of the replicas' own flips); a replica
        # remeshed only below its quality floor gets a remesher of its own, as its own run would.
        self.remesher = None
        self._own_remeshers: dict[int, Any] = {}
        from .remesh import Remesher

        if self.remesh_interval > 0:
            self.remesher = Remesher(
                self.model.air.elements, self.model.constrained_edges, self.device,
                flip_quality=v["flip_quality"], flip_hysteresis=v["flip_hysteresis"],
            )
        else:
            for r in self.replicas:
                if r.values["quality_floor"] > 0.0:
                    self._own_remeshers[r.index] = Remesher(
                        r.model.air.elements, r.model.constrained_edges, self.device,
                        flip_quality=v["flip_quality"], flip_hysteresis=v["flip_hysteresis"],
                    )
        R = len(self.replicas)
        self.air_quality = wp.zeros(self.model.air.count, dtype=wp.float32, device=self.device)
        self._fm = wp.zeros(3 * R, dtype=wp.float32, device=self.device)
        self._im = wp.zeros(3 * R, dtype=wp.int32, device=self.device)
        self.bad_particle = [int(mk.NO_PARTICLE)] * R
        first = self.measure(list(range(R)))
        for r in self.replicas:
            m = first[r.index]
            if r.values["check_intersections"]:
                m.intersections = r.count_intersections()
            r.history.append(m)

    # -- measuring (the kernels of Simulation.measure, over each replica's slice) ------------------------

    def measure(self, which: list[int]) -> dict[int, FrameMetrics]:
        """Metrics of replicas ``which`` now; ``self.bad_particle[r]`` is replica r's first non-finite particle."""
        m, dev, x, v = self.model, self.device, self.state.x, self.state.v
        for r in which:
            rg = self.ranges[r]
            fm, im = self._fm[3 * r : 3 * r + 3], self._im[3 * r : 3 * r + 3]
            a0, a1 = rg.air
            p0, p1 = rg.particles
            wp.launch(mk.reset_metrics, dim=1, inputs=[], outputs=[fm, im], device=dev)
            wp.launch(
                mk.measure_air_triangles, dim=a1 - a0,
                inputs=[m.air.elements_wp[a0:a1], m.air.rest[a0:a1], m.air.c_min[a0:a1], x],
                outputs=[self.air_quality[a0:a1], fm, im], device=dev,
            )
            d0, d1 = rg.distances
            if d1 > d0:
                wp.launch(mk.measure_distances, dim=d1 - d0, inputs=[m.distances.elements_wp[d0:d1], m.distances.rest[d0:d1], x], outputs=[fm], device=dev)
            wp.launch(mk.find_non_finite, dim=p1 - p0, inputs=[x[p0:p1], v[p0:p1]], outputs=[im], device=dev)
        fm, im = self._fm.numpy(), self._im.numpy()
        out = {}
        for r in which:
            out[r] = FrameMetrics(self.frame, int(im[3 * r]), float(fm[3 * r]), float(fm[3 * r + 1]), float(fm[3 * r + 2]), -1, 0, 0.0, 0.0)
            self.bad_particle[r] = int(im[3 * r + 1])
        return out

    # -- stepping ---------------------------------------------------------------------------------------

    def step_frame(self) -> list[FrameMetrics | None]:
        """Advances every replica one frame; returns each live replica's metrics (None for failed ones)."""
        t0 = time.perf_counter()
        R = len(self.replicas)
        flips = np.zeros(R, np.int64)
        remesh_ms = 0.0
        n = self.substeps
        if self.adaptive:
            n = substep_bound(self.model, self.solver, self.state, self.frame_dt, self._sizes, self._bound_v, self._bound,
                              self.substeps, max(self.values["max_substeps"], self.substeps))
        self.dt = self.frame_dt / n
        self.solver.set_kinematics(self.state.time, self.dt, n)
        chunk = self.remesh_interval if self.remesher is not None else n
        done = 0
        while done < n:
            k = min(chunk, n - done)
            self.solver.advance(self.state, self.dt, k, first=done)
            done += k
            if self.remesher is not None:
                f, ms = self._remesh_merged()
                flips += f
                remesh_ms += ms
        live = [r.index for r in self.replicas if r.alive]
        metrics = self.measure(live)
        low = [r for r in live if 0.0 < self.replicas[r].values["quality_floor"] and metrics[r].min_quality < self.replicas[r].values["quality_floor"]]
        if low:
            if self.remesher is not None:
                f, ms = self._remesh_merged()
            else:
                f, ms = np.zeros(R, np.int64), 0.0
                for r in low:
                    fr, msr = self._remesh_own(r)
                    f[r] += fr
                    ms += msr
            again = [r for r in live if f[r] > 0]
            if again:
                flips += f
                remesh_ms += ms
                metrics.update(self.measure(again))
        wp.synchronize_device(self.device)
        step_ms = (time.perf_counter() - t0) * 1e3
        self.frame += 1
        out: list[FrameMetrics | None] = [None] * R
        for r in live:
            rep, m = self.replicas[r], metrics[r]
            m.frame, m.flips, m.remesh_ms, m.step_ms, m.substeps = self.frame, int(flips[r]), remesh_ms / R, step_ms, n
            if self.bad_particle[r] != int(mk.NO_PARTICLE):
                i = self.bad_particle[r]
                rep.error = SimulationError(
                    f"the state became non-finite at frame {self.frame} (first bad particle {i}, of '{rep.owner_of_particle(i)}')", self.frame,
                )
                continue
            if rep.values["check_intersections"]:
                m.intersections = rep.count_intersections()
            rep.history.append(m)
            out[r] = m
        for r in live:
            rep = self.replicas[r]
            if rep.alive:
                for hook in rep.frame_hooks:
                    hook(rep)
        return out

    def run(self, frames: int, on_frame=None) -> None:
        """Steps ``frames`` frames (or until every replica failed); ``on_frame(replica, metrics)`` after each
        frame of each live replica, and once for frame 0."""
        if on_frame:
            for r in self.replicas:
                on_frame(r, r.history[0])
        for _ in range(frames):
            if not any(r.alive for r in self.replicas):
                break
            out = self.step_frame()
            if on_frame:
                for r, m in zip(self.replicas, out):
                    if m is not None:
                        on_frame(r, m)

    # -- remeshing --------------------------------------------------------------------------------------

    def _replica_of_air(self, ids: np.ndarray) -> np.ndarray:
        stops = np.array([rg.air[1] for rg in self.ranges])
        return np.searchsorted(stops, ids, side="right")

    def _remesh_merged(self) -> tuple[np.ndarray, float]:
        result = self.remesher.remesh(self.state.x, self.state.v, self.remesh_lookahead * self.dt, measure_quality=False)
        flips = np.zeros(len(self.replicas), np.int64)
        if result.flips == 0:
            return flips, result.milliseconds
        t0 = time.perf_counter()
        np.add.at(flips, self._replica_of_air(result.flip_pairs[:, 0]), 1)
        self._apply_flips(self.remesher.triangles, result.flip_pairs, result.changed_triangles)
        return flips, result.milliseconds + (time.perf_counter() - t0) * 1e3

    def _remesh_own(self, r: int) -> tuple[int, float]:
        rem = self._own_remeshers.get(r)
        if rem is None:
            return 0, 0.0
        p0, p1 = self.ranges[r].particles
        a0, _ = self.ranges[r].air
        result = rem.remesh(self.state.x[p0:p1], self.state.v[p0:p1], self.remesh_lookahead * self.dt, measure_quality=False)
        if result.flips == 0:
            return 0, result.milliseconds
        t0 = time.perf_counter()
        tris = self.model.air.elements.copy()
        tris[a0 : a0 + len(rem.triangles)] = rem.triangles + p0
        self._apply_flips(tris, result.flip_pairs + a0, result.changed_triangles + a0)
        return result.flips, result.milliseconds + (time.perf_counter() - t0) * 1e3

    def _apply_flips(self, triangles: np.ndarray, flip_pairs: np.ndarray, changed: np.ndarray) -> None:
        """Simulation.remesh's update of the air constraints, with each replica recolored on its own."""
        air = self.model.air
        apply_air_flips(air, triangles, flip_pairs, changed, self.state.x.numpy())
        tris = air.elements
        owner = self._replica_of_air(changed)
        colors = air.colors.copy()
        for r in np.unique(owner):
            rep, rg = self.replicas[r], self.ranges[r]
            a0, a1 = rg.air
            p0, p1 = rg.particles
            local = tris[a0:a1] - p0
            rep.model.air.elements = local
            rep.topology_changed = True
            colors[a0:a1] = _recolor(local, colors[a0:a1], changed[owner == r] - a0, p1 - p0)
        air.colors = colors
        order, offsets = color_groups(colors, int(colors.max()) + 1)
        air.order.assign(wp.array(order.astype(np.int32), dtype=wp.int32, device="cpu"))  # in place: graphs keep it
        air.offsets = [int(o) for o in offsets]
        self.solver.topology_changed()


def _recolor(elements: np.ndarray, colors: np.ndarray, changed: np.ndarray, num_particles: int) -> np.ndarray:
    """model.recolor's choice for one replica's air: incremental while few changed, else a full coloring."""
    if len(changed) <= INCREMENTAL_RECOLOR_LIMIT * len(elements):
        new, _ = recolor_changed(elements, colors, changed, num_particles)
    else:
        new, _ = color_constraints(elements, num_particles, balance_ratio=None)
    return np.asarray(new, dtype=np.int32)
