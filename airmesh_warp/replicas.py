"""Replicas: finalized models side by side in one Model, so that one launch advances them all.

A batch is a property of the model: ``merge_models`` puts the replicas' host models (each finalized on
its own, so each keeps its own air mesh and colorings) into one device Model, with particle ids offset,
and records in ``Model.replica_ranges`` where each one lives and in ``Model.replica_models`` each one's
own (local) view. How each Model field merges is declared once, in ``MERGE_RULES``.

The replicas share no particle, so each one's arithmetic is the one of a run of its own:

- every constraint keeps the color it had in its own model (the union of the replicas' colorings is a
  valid coloring of the merged set), and ``color_groups`` sorts by color and then by id, so within a
  replica the Gauss-Seidel sweep visits its constraints in its own order;
- remeshing picks flips greedily by gain, then edge id, among flips that share no triangle: on disjoint
  replicas that is the union of each replica's own choice; a replica's changed triangles are recolored
  from its own coloring, exactly as its own run would;
- 3D flips (and rescue flips) run on a remesher per replica, on its own tets (batch_remesh3d.py).

So on the CPU (threads run in index order) a replica of a batch reproduces its separate run bit for bit,
unless ``adaptive_substeps`` made them differ (a batch takes the largest substep count any replica needs,
and redoes a frame for all when any replica's frame must be redone).
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import warp as wp

from .parts import ColliderInfo, LayerCheck, ObjectInfo, SpinDriver
from .coloring import color_groups
from .errors import InputError
from .checks3d import BatchChecks3D, FrameChecks3D
from .geometry.intersections import count_segment_intersections
from .geometry.segment_checker import SegmentIntersectionChecker
from .geometry.predicates import orient2d_many, orient3d_np
from .model import ConstraintSet, DriverSet, KinematicSet, Model, ReplicaRange, kinematic_bodies
from .model3d import layer_order_violations_3d
from .shared_build import SharedFinalize, share_topology, tiled, tiled_kinematics, tiled_set


def _starts(counts: list[int]) -> list[int]:
    return [int(s) for s in np.concatenate([[0], np.cumsum(counts)])[:-1]]


def _spans(counts: list[int]) -> list[tuple[int, int]]:
    return [(s, s + int(c)) for s, c in zip(_starts(counts), counts)]


def _host(array: wp.array) -> np.ndarray:
    """A replica's array as numpy: a view of it on the CPU, where the replicas are built (numpy() gives the same
    view, at three times the cost: a batch reads thousands)."""
    return np.asarray(array) if array.device.is_cpu else array.numpy()


def _set_count(cs: ConstraintSet | None) -> int:
    return 0 if cs is None else cs.count


def _merge_set(sets: list[ConstraintSet | None], offsets: list[int], device) -> ConstraintSet | None:
    """One ConstraintSet of the replicas' sets (None where a replica has none), particle ids offset, each
    constraint keeping its replica's color (and, for unilateral ones, its c_min)."""
    present = [(cs, off) for cs, off in zip(sets, offsets) if cs is not None and cs.count > 0]
    if not present:
        return None
    elements = np.vstack([cs.elements + off for cs, off in present]).astype(np.int32)
    colors = np.concatenate([cs.colors for cs, _ in present]).astype(np.int32)
    order, group_offsets = color_groups(colors, int(colors.max()) + 1)
    vec = {2: wp.vec2i, 3: wp.vec3i, 4: wp.vec4i}[elements.shape[1]]

    def joined(name):
        return np.concatenate([_host(getattr(cs, name)) for cs, _ in present]).astype(np.float32)

    first = present[0][0]
    merged = ConstraintSet(
        elements=elements,
        elements_wp=wp.array(elements, dtype=vec, device=device),
        rest=wp.array(joined("rest"), dtype=wp.float32, device=device),
        compliance=None if first.compliance is None else wp.array(joined("compliance"), dtype=wp.float32, device=device),
        lambdas=None if first.lambdas is None else wp.zeros(len(elements), dtype=wp.float32, device=device),
        order=wp.array(order.astype(np.int32), dtype=wp.int32, device=device),
        offsets=[int(o) for o in group_offsets],
        natural=wp.array(np.arange(len(elements), dtype=np.int32), device=device),
        colors=colors,
        order_host=order.astype(np.int32),
    )
    if first.c_min is not None:
        merged.min_fraction = np.concatenate([cs.min_fraction for cs, _ in present])
        merged.c_min = wp.array(joined("c_min"), dtype=wp.float32, device=device)
    return merged


def _prefixed(r: int, name: str) -> str:
    return f"r{r}/{name}"


def _objects(models, p_off, device):
    return [ObjectInfo(_prefixed(r, o.name), o.kind, o.start + off, o.count, o.faces, o.boundary + off, o.curve)
            for r, (m, off) in enumerate(zip(models, p_off)) for o in m.objects]


def _offset_collider(c: ColliderInfo, off: int, name: str) -> ColliderInfo:
    """dataclasses.replace(c, name=name, start=c.start + off, boundary=c.boundary + off), without its checks (a
    batch offsets thousands)."""
    moved = object.__new__(ColliderInfo)
    moved.__dict__.update(c.__dict__, name=name, start=c.start + off, boundary=c.boundary + off)
    return moved


def _colliders(models, p_off, device):
    return [_offset_collider(c, off, _prefixed(r, c.name)) for r, (m, off) in enumerate(zip(models, p_off)) for c in m.colliders]


def _kinematics(models, p_off, device):
    """The moving colliders' bodies, numbered across the replicas; each keeps its own motion or animation."""
    kin = [(m.kinematics, off) for m, off in zip(models, p_off) if m.kinematics is not None]
    if not kin:
        return None
    particle, local, body, moving = [], [], [], []
    bodies = 0  # kinematic_bodies(moving), kept as the replicas are added (not summed again for each)
    for k, off in kin:
        particle.append(_host(k.particle) + off)
        local.append(_host(k.local))
        body.append(_host(k.body) + bodies)  # an animated collider has a body per vertex
        moved = [_offset_collider(c, off, c.name) for c in k.colliders]
        moving += moved
        bodies += kinematic_bodies(moved)
    return KinematicSet(
        particle=wp.array(np.concatenate(particle).astype(np.int32), device=device),
        local=wp.array(np.vstack(local).astype(np.float32), dtype=wp.vec3, device=device),
        body=wp.array(np.concatenate(body).astype(np.int32), device=device),
        colliders=moving,
    )


def _drivers(models, p_off, device):
    drv = [(r, m.drivers, off) for r, (m, off) in enumerate(zip(models, p_off)) if m.drivers is not None]
    if not drv:
        return None

    def joined(name, shift=False):
        return np.concatenate([_host(getattr(d, name)) + (off if shift else 0) for _, d, off in drv])

    return DriverSet(
        start=wp.array(joined("start", shift=True).astype(np.int32), device=device),
        count=wp.array(joined("count").astype(np.int32), device=device),
        omega=wp.array(joined("omega").astype(np.float32), device=device),
        strength=wp.array(joined("strength").astype(np.float32), device=device),
        drivers=[SpinDriver(_prefixed(r, s.object_name), s.omega, s.strength) for r, d, _ in drv for s in d.drivers],
    )


def _owners(m: Model) -> int:
    return len(m.objects) + len(m.colliders)


def _particle_ids(name):
    return lambda models, p_off, device: np.concatenate([getattr(m, name) + off for m, off in zip(models, p_off)])


def _owner_ids(name):
    def merge(models, p_off, device):
        o_off = _starts([_owners(m) for m in models])
        return np.concatenate([np.asarray(getattr(m, name)) + oo for m, oo in zip(models, o_off)]).astype(np.int64)
    return merge


def _stacked(name):
    return lambda models, p_off, device: np.concatenate([getattr(m, name) for m in models])


def _layer_checks(models, p_off, device):
    return [LayerCheck(_prefixed(r, c.name), c.kind, [ids + off for ids in c.layers], c.triangles)
            for r, (m, off) in enumerate(zip(models, p_off)) for c in m.layer_checks]


def _inv_mass(models, p_off, device):
    return wp.array(np.concatenate([m.inv_mass_np for m in models]).astype(np.float32), dtype=wp.float32, device=device)


def _ranges(models, p_off, device):
    counts = {
        "particles": [m.num_particles for m in models],
        "air": [m.air.count for m in models],
        "distances": [_set_count(m.distances) for m in models],
        "areas": [_set_count(m.areas) for m in models],
        "owners": [_owners(m) for m in models],
    }
    spans = {k: _spans(v) for k, v in counts.items()}
    return [ReplicaRange(**{k: spans[k][r] for k in spans}) for r in range(len(models))]


# How each Model field of a batch comes from its replicas' fields: (models, particle offsets, device) -> value.
MERGE_RULES = {
    "name": lambda models, p_off, device: models[0].name,
    "dimension": lambda models, p_off, device: models[0].dimension,
    "device": lambda models, p_off, device: device,
    "num_particles": lambda models, p_off, device: sum(m.num_particles for m in models),
    "rest_positions": _stacked("rest_positions"),
    "initial_velocities": _stacked("initial_velocities"),
    "inv_mass_np": _stacked("inv_mass_np"),
    "inv_mass": _inv_mass,
    "objects": _objects,
    "colliders": _colliders,
    "air": lambda models, p_off, device: _merge_set([m.air for m in models], p_off, device),
    "distances": lambda models, p_off, device: _merge_set([m.distances for m in models], p_off, device),
    "areas": lambda models, p_off, device: _merge_set([m.areas for m in models], p_off, device),
    "kinematics": _kinematics,
    "drivers": _drivers,
    "check_segments": _particle_ids("check_segments"),
    "check_owner": _owner_ids("check_owner"),
    "owner_names": lambda models, p_off, device: [_prefixed(r, n) for r, m in enumerate(models) for n in m.owner_names],
    "thin_owners": lambda models, p_off, device: [int(k) for k in _owner_ids("thin_owners")(models, p_off, device)],
    "constrained_edges": _particle_ids("constrained_edges"),
    "check_triangles": _particle_ids("check_triangles"),
    "check_triangle_owner": _owner_ids("check_triangle_owner"),
    "layer_checks": _layer_checks,
    "replica_models": lambda models, p_off, device: list(models),
    "replica_ranges": _ranges,
}


def _tiled_ids(name, step, dtype=None):
    """_particle_ids / _owner_ids of replicas that share ``name``: the first one's ids tiled, ``step(model)`` apart."""
    def merge(models, p_off, device):
        ids = tiled(np.asarray(getattr(models[0], name)), len(models), step(models[0]))
        return ids if dtype is None else ids.astype(dtype)
    return merge


def _offset_moving(colliders, off):
    return [_offset_collider(c, off, c.name) for c in colliders]


# MERGE_RULES' forms for replicas that share one topology (shared_build.py: the same arrays in each): the first
# replica's arrays tiled, the same values as the rules above give.
TILED_RULES = {
    "air": lambda models, p_off, device: tiled_set([m.air for m in models], models[0].num_particles, device),
    "distances": lambda models, p_off, device: tiled_set([m.distances for m in models], models[0].num_particles, device),
    "areas": lambda models, p_off, device: tiled_set([m.areas for m in models], models[0].num_particles, device),
    "kinematics": lambda models, p_off, device: tiled_kinematics(models, _offset_moving, device),
    "check_segments": _tiled_ids("check_segments", lambda m: m.num_particles),
    "constrained_edges": _tiled_ids("constrained_edges", lambda m: m.num_particles),
    "check_triangles": _tiled_ids("check_triangles", lambda m: m.num_particles),
    "check_owner": _tiled_ids("check_owner", _owners, np.int64),
    "check_triangle_owner": _tiled_ids("check_triangle_owner", _owners, np.int64),
    "thin_owners": lambda models, p_off, device: _tiled_ids("thin_owners", _owners, np.int64)(models, p_off, device).tolist(),
}


def merge_models(models: list[Model], device=None) -> Model:
    """One device Model holding ``models`` (finalized on the host, e.g. device "cpu") side by side.

    Objects and colliders are renamed ``r<k>/<name>``; ``replica_models`` keeps each replica's local view
    (its own ids and names, for its USD stage and its intersection check). Replicas of one topology
    (shared_build.py) are merged by tiling it.
    """
    if not models:
        raise InputError("a batch needs at least one replica")
    if len({m.dimension for m in models}) > 1:
        raise InputError("the replicas of a batch must all be 2D or all 3D")
    device = wp.get_device(device)
    p_off = _starts([m.num_particles for m in models])
    rules = {**MERGE_RULES, **TILED_RULES} if share_topology(models) else MERGE_RULES
    return Model(**{f.name: rules[f.name](models, p_off, device) for f in fields(Model)})


def finalize_batch(builders: list, minima: list[dict], device=None) -> Model:
    """The batch of ``builders``' scenes: each finalized on the host (its own air mesh and colorings; builders of
    one geometry share one: shared_build.py), then merged into one Model on ``device``. ``minima``: each one's
    ``params.air_minimum``."""
    finalize = SharedFinalize()
    return merge_models([finalize(b, **m) for b, m in zip(builders, minima)], device)


class _ReplicaState:
    """What a frame hook reads of a replica's state: the shared time and its slices of x and v."""

    def __init__(self, state, span: tuple[int, int]):
        self._state, self._span = state, span

    @property
    def time(self) -> float:
        return self._state.time

    @property
    def x(self) -> wp.array:
        return self._state.x[self._span[0] : self._span[1]]

    @property
    def v(self) -> wp.array:
        return self._state.v[self._span[0] : self._span[1]]


class Replica:
    """One run of a Simulation (all of it, or one replica of a batch) seen as a run of its own: its values,
    settings, own model (local particle ids; ``model.air.elements`` follows the remeshing), history and
    positions, which is what frame hooks of a batch, the USD writer and the sweep read."""

    def __init__(self, sim, index: int, values: dict, settings, model: Model, span: ReplicaRange, frame_hooks: list):
        self.sim, self.index, self.values, self.settings = sim, index, values, settings
        self.scene = sim.scene
        self.model, self.span = model, span
        self.frame_hooks = frame_hooks
        self.history: list = []
        self.error = None  # the SimulationError of a replica that went non-finite (the others go on)
        self.topology_changed = True  # its air topology changed since the writer last wrote it
        self._x_view = None  # (the state's positions, the span, this replica's view of them): device_positions

    @property
    def alive(self) -> bool:
        return self.error is None

    @property
    def frame(self) -> int:
        return self.sim.frame

    @property
    def device(self):
        return self.sim.device

    @property
    def _single(self) -> bool:
        return self.sim.model.num_replicas == 1

    @property
    def state(self):
        return self.sim.state if self._single else _ReplicaState(self.sim.state, self.span.particles)

    def _slice(self, array: wp.array, span: tuple[int, int]) -> wp.array:
        return array if self._single else array[span[0] : span[1]]

    @property
    def air_quality(self) -> wp.array:
        return self._slice(self.sim.air_quality, self.span.air)

    def positions(self) -> np.ndarray:
        """(n, 3) positions [m] of this replica's particles: a host copy (in a batch's frame hooks, of the
        frame's end: the positions before any hook of that frame ran)."""
        p0, p1 = self.span.particles
        x = self.sim._hook_positions
        return (self.sim.state.x.numpy() if x is None else x)[p0:p1].copy()

    def device_positions(self) -> wp.array:
        """The state's positions of this replica's particles (in a batch a view, the same object while the state's
        array is: the checks' recorded launches replay)."""
        x, span = self.sim.state.x, self.span.particles
        if self._x_view is None or self._x_view[0] is not x or self._x_view[1] != span:
            self._x_view = (x, span, self._slice(x, span))
        return self._x_view[2]

    def exact_inverted(self, positions: np.ndarray | None = None) -> int:
        """Air elements whose exact signed area / volume is <= 0 (geometry/predicates.py: a float64
        filter, exact arithmetic where it cannot decide) at the current float32 positions (or ``positions``)."""
        p = (self.positions() if positions is None else positions).astype(np.float64)
        e = self.model.air.elements
        if self.model.dimension == 3:
            signs = orient3d_np(p[e[:, 0]], p[e[:, 1]], p[e[:, 2]], p[e[:, 3]])
        else:
            signs = orient2d_many(p[e[:, 0], :2], p[e[:, 1], :2], p[e[:, 2], :2])
        return int(np.count_nonzero(signs <= 0))

    def count_intersections(self, positions=None) -> int:
        """Intersecting boundary-segment (2D) or triangle (3D) pairs by the exact check that ignores the air."""
        m = self.model
        if m.dimension == 3:  # the solver's device positions by default
            return self.checks3d().checker.count_intersections(self.device_positions() if positions is None else positions)
        if positions is None:  # the state's own positions: broad phase and filter on the device
            return int(segment_checker(self.sim).count_by_group(self.sim.state.x, [self.index])[self.index])
        return count_segment_intersections(positions, m.check_segments, m.check_owner, m.thin_owners)

    def checks3d(self) -> FrameChecks3D:
        """The 3D exact checks, built once (device buffers, BVH and layer meshes refitted per call)."""
        return batch_checks3d(self.sim).checks[self.index]

    def exact_checks(self) -> tuple[int, int]:
        """(intersecting pairs, vertices out of layer order) at the state's positions: 3D, issued together and
        read back at once (FrameChecks3D); 2D, the segment check and no order."""
        if self.model.dimension != 3:
            return self.count_intersections(), 0
        if self.sim._hook_positions is not None:  # a batch's hooks keep the frame's end on the host
            return self.count_intersections(), self.count_order_violations()
        return self.checks3d().run(self.device_positions())

    def count_order_violations(self, positions: np.ndarray | None = None) -> int:
        """3D: vertices out of layer order over the scene's layer checks (0 in 2D, where there are none)."""
        if self.model.dimension != 3 or not self.model.layer_checks:
            return 0
        if positions is None:  # the state's own positions stay on the device (a batch's hooks keep the frame's end on the host)
            positions = self.device_positions() if self.sim._hook_positions is None else self.positions()
        return layer_order_violations_3d(self.model, positions)

    def owner_of_particle(self, i: int) -> str:
        for o in list(self.model.objects) + list(self.model.colliders):
            if o.start <= i < o.start + o.count:
                return o.name
        return "?"


def segment_checker(sim) -> SegmentIntersectionChecker:
    """The 2D exact check of ``sim``'s merged model, built at its first use: every replica's boundary segments,
    grouped by replica (pairs only within one), with its broad phase and certified filter on the device."""
    if sim._segment_checker is None:
        model = sim.model
        seg = np.asarray(model.check_segments, np.int64).reshape(-1, 2)
        stops = np.array([rep.span.particles[1] for rep in sim.replicas])
        group = np.searchsorted(stops, seg[:, 0], side="right")
        sim._segment_checker = SegmentIntersectionChecker(seg, model.check_owner, model.thin_owners, group, len(sim.replicas), sim.device)
    return sim._segment_checker


def batch_checks3d(sim) -> BatchChecks3D:
    """The 3D exact checks of ``sim``'s replicas (each its own triangles and layer meshes, their counts in one
    array), built at the first check and again where a replica's check triangles changed."""
    if sim._checks3d is None or not sim._checks3d.current(sim.replicas):
        sim._checks3d = BatchChecks3D(sim.replicas, sim.device)
    return sim._checks3d


def intersection_counts(sim, which: list[int]) -> list[int]:
    """The exact check's count for each of replicas ``which`` of ``sim``. A 2D batch is checked in one pass over
    the merged model's boundary segments, grouped by replica (pairs only within one; the same counts as replica
    by replica, since the predicates are exact, at one pass's cost instead of one per replica)."""
    if sim.model.dimension == 3 or not len(which):
        return [sim.replicas[r].count_intersections() for r in which]
    checker = segment_checker(sim)  # a query Simulation issued with the frame's metrics is read, not issued again
    counts = checker.count_by_group(None if checker.pending else sim.state.x, which)
    return counts[np.asarray(which, np.intp)].tolist()


def record_checks(sim, which: list[int], metrics: dict) -> None:
    """The exact checks of those of replicas ``which`` that check, into ``metrics[r]`` (intersecting pairs, and
    the 3D layer-order violations)."""
    which = sim._table.checked(which).tolist()
    checked = list(map(metrics.__getitem__, which))
    if sim.model.dimension == 3:  # both checks of every replica in one read
        if not which:
            return
        if sim._hook_positions is None:
            found = batch_checks3d(sim).run({r: sim.replicas[r].device_positions() for r in which})
        else:  # a batch's hooks keep the frame's end on the host
            found = {r: sim.replicas[r].exact_checks() for r in which}
        for r, m in zip(which, checked):
            m.intersections, m.order_violations = found[r]
        return
    for m, count in zip(checked, intersection_counts(sim, which)):  # no order check in 2D
        m.intersections, m.order_violations = count, 0
