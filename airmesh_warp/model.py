"""The immutable device model (topology, masses, rest data, colorings) and the mutable state."""

from __future__ import annotations

from typing import TYPE_CHECKING

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .parts import ColliderInfo, ObjectInfo, SpinDriver
from .coloring import color_constraints, color_groups, recolor_changed
from .errors import InputError
from .held import moving_parts
from .geometry.triangulate import air_triangles
from .transfer import new_array, upload
from .kernels import friction as fk

if TYPE_CHECKING:  # annotations only: the builder imports this module
    from .builder import SceneBuilder
    from .transfer import Packed


@dataclass
class ConstraintSet:
    """One kind of constraint on the device, with its Gauss-Seidel coloring.

    ``order`` lists the constraint ids color by color; color c is ``order[offsets[c]:offsets[c+1]]``.
    """

    elements: np.ndarray  # (k, a) particle ids, host copy
    elements_wp: wp.array
    rest: wp.array
    compliance: wp.array | None
    lambdas: wp.array | None
    order: wp.array
    offsets: list[int]
    natural: wp.array | None = None  # 0..k-1: the serial reference walks constraints in id order
    colors: np.ndarray | None = None  # (k,) color of each constraint, host copy
    c_min: wp.array | None = None  # unilateral constraints: the minimum value of C (air: a fraction of rest)
    min_fraction: np.ndarray | None = None  # unilateral constraints: c_min / rest per element, host copy
    order_host: np.ndarray | None = None  # ``order``'s host copy (set_order), so that no one reads the device's back
    packed: Packed | None = None  # 3D air under flips: its device arrays as views of one buffer (remesh3d.pack_air)

    @property
    def count(self) -> int:
        return len(self.elements)

    def take_views(self) -> None:
        """The device arrays that are parts of ``packed`` (named as the fields) set to its views now (after a
        write that may have moved the buffer)."""
        for name, view in self.packed.views.items():
            if name in self.__dataclass_fields__:
                setattr(self, name, view)

    def write_packed(self, *sharing) -> None:
        """``packed`` (3D flips: remesh3d.pack_air; nothing without it) uploaded in one copy, with what ``sharing``
        (the solver's incidence rows and color ranges, moved into it by their ``share`` once) put there; every
        array taken again (a part that outgrew its room moved them all)."""
        if self.packed is None:
            return
        for part in sharing:
            part.share(self.packed)
        self.packed.write()
        for part in (self, *sharing):
            part.take_views()

    @property
    def num_colors(self) -> int:
        return len(self.offsets) - 1


@dataclass
class KinematicSet:
    """Scripted particles: particle ``particle[k]`` sits at ``transform[body[k]] * local[k]``."""

    particle: wp.array
    local: wp.array
    body: wp.array
    colliders: list[ColliderInfo]

    @property
    def num_bodies(self) -> int:
        return kinematic_bodies(self.colliders)


def kinematic_bodies(colliders) -> int:
    """Transforms the scripted colliders need: one per rigid motion, one per vertex of an animated one
    (its vertices are bodies of their own, at the origin, moved by the translation alone)."""
    return sum(c.count if c.animation is not None else 1 for c in colliders)


@dataclass
class DriverSet:
    start: wp.array
    count: wp.array
    omega: wp.array
    strength: wp.array
    drivers: list[SpinDriver]


@dataclass(frozen=True)
class ReplicaRange:
    """Where one replica lives in a model: [start, stop) of each kind of element."""

    particles: tuple[int, int]
    air: tuple[int, int]
    distances: tuple[int, int]
    areas: tuple[int, int]
    owners: tuple[int, int]  # objects then colliders


def _count(cs: "ConstraintSet | None") -> int:
    return 0 if cs is None else cs.count


@dataclass
class Model:
    """Everything that does not change while stepping (except the air topology, which only the
    remesher rewrites, in place)."""

    name: str
    dimension: int
    device: wp.context.Device
    num_particles: int
    rest_positions: np.ndarray  # (n, 3) float64, the builder's positions
    initial_velocities: np.ndarray
    inv_mass_np: np.ndarray
    inv_mass: wp.array
    objects: list[ObjectInfo]
    colliders: list[ColliderInfo]
    air: ConstraintSet
    distances: ConstraintSet | None = None
    areas: ConstraintSet | None = None
    kinematics: KinematicSet | None = None
    drivers: DriverSet | None = None
    # the independent intersection check: every boundary segment, its owner, the strands among owners
    check_segments: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    check_owner: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    owner_names: list[str] = field(default_factory=list)
    thin_owners: list[int] = field(default_factory=list)
    constrained_edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    # 3D: every sheet and collider triangle (global ids) and its owner for the independent triangle check,
    # and the layers whose order is checked (builder.LayerCheck)
    check_triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int64))
    check_triangle_owner: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    layer_checks: list = field(default_factory=list)
    # a batch (replicas.merge_models): each replica's own host model (local ids) and where it lives here;
    # empty for a model of one run
    replica_models: list["Model"] = field(default_factory=list)
    replica_ranges: list["ReplicaRange"] = field(default_factory=list)

    @property
    def num_replicas(self) -> int:
        return max(1, len(self.replica_ranges))

    def replicas(self) -> list[tuple["Model", "ReplicaRange"]]:
        """(own model, range) of each replica; a model of one run is its own single replica."""
        if self.replica_ranges:
            return list(zip(self.replica_models, self.replica_ranges))
        whole = ReplicaRange((0, self.num_particles), (0, self.air.count), (0, _count(self.distances)), (0, _count(self.areas)),
                             (0, len(self.objects) + len(self.colliders)))
        return [(self, whole)]

    def control(self) -> "Control":
        """Fresh inputs of a step (the scripted colliders' transforms, written by Solver.set_kinematics)."""
        return Control()

    def state(self) -> "State":
        """A fresh state at the builder's initial positions and velocities."""
        return State(
            x=wp.array(self.rest_positions.astype(np.float32), dtype=wp.vec3, device=self.device),
            v=wp.array(self.initial_velocities.astype(np.float32), dtype=wp.vec3, device=self.device),
            x_prev=wp.zeros(self.num_particles, dtype=wp.vec3, device=self.device),
        )


@dataclass
class State:
    """What changes while stepping: positions [m] and velocities [m/s] of every particle."""

    x: wp.array
    v: wp.array
    x_prev: wp.array
    time: float = 0.0


@dataclass
class Control:
    """The inputs of a step, not state: per substep, the scripted colliders' transforms (substeps, bodies)."""

    kinematic_xforms: wp.array | None = None


def _constraint_set(elements, rest, compliance, num_particles, device, with_lambdas, coloring=None) -> ConstraintSet:
    """``coloring``: (colors, num_colors) when computed already, else color_constraints' of ``elements``."""
    elements = np.asarray(elements, dtype=np.int32)
    colors, num_colors = coloring or color_constraints(elements, num_particles)
    order, offsets = color_groups(colors, num_colors)
    vec = {2: wp.vec2i, 3: wp.vec3i, 4: wp.vec4i}[elements.shape[1]]
    return ConstraintSet(
        elements=elements,
        elements_wp=new_array(elements, vec, device),
        rest=new_array(np.asarray(rest, dtype=np.float32), wp.float32, device),
        compliance=None if compliance is None else new_array(np.asarray(compliance, np.float32), wp.float32, device),
        lambdas=wp.zeros(len(elements), dtype=wp.float32, device=device) if with_lambdas else None,
        order=new_array(np.asarray(order, dtype=np.int32), wp.int32, device),
        offsets=[int(o) for o in offsets],
        natural=new_array(np.arange(len(elements), dtype=np.int32), wp.int32, device),
        colors=np.asarray(colors),
        order_host=np.asarray(order, dtype=np.int32),
    )


def set_order(cs: ConstraintSet, order: np.ndarray) -> None:
    """The color-sorted ids written into ``cs.order`` in place (launches captured in a graph keep pointing at
    it), and kept on the host (``cs.order_host``): the solver's layouts read that, not the device's."""
    cs.order_host = np.asarray(order, dtype=np.int32)
    upload(cs.order, cs.order_host)


# Measured (benchmarks/bench_remesh.py): recoloring only the changed constraints wins while few change;
# past about a third of them a full (unbalanced) coloring is faster and balances better.
INCREMENTAL_RECOLOR_LIMIT = 0.3


def recolor(cs: ConstraintSet, num_particles: int, device, changed: np.ndarray | None = None) -> None:
    """Rebuilds the coloring of a constraint set from its host elements (after remeshing): only the
    ``changed`` constraints where few changed, all of them otherwise."""
    if changed is not None and cs.colors is not None:
        colors = recolored(cs.elements, cs.colors, changed, num_particles)
    else:
        colors = np.asarray(color_constraints(cs.elements, num_particles, balance_ratio=None)[0], dtype=np.int32)
    cs.colors = colors
    order, offsets = color_groups(colors, int(colors.max()) + 1 if len(colors) else 0)
    set_order(cs, order)
    cs.offsets = [int(o) for o in offsets]


def recolored(elements: np.ndarray, colors: np.ndarray, changed: np.ndarray, num_particles: int) -> np.ndarray:
    """New colors after the constraints ``changed`` changed: incremental while few changed, else a full coloring."""
    if len(changed) <= INCREMENTAL_RECOLOR_LIMIT * len(elements):
        new, _ = recolor_changed(elements, colors, changed, num_particles)
    else:
        new, _ = color_constraints(elements, num_particles, balance_ratio=None)
    return np.asarray(new, dtype=np.int32)


def restore_air(air: ConstraintSet, elements: np.ndarray, rest: np.ndarray, min_fraction: np.ndarray, colors: np.ndarray,
                offsets: list[int]) -> None:
    """Puts back an earlier state of the air constraints (host copies taken before remeshing), in place."""
    air.elements = elements
    upload(air.elements_wp, elements)
    upload(air.rest, rest)
    set_air_minimum(air, min_fraction, rest)
    air.colors = colors
    set_order(air, color_groups(colors, len(offsets) - 1)[0])
    air.offsets = list(offsets)


def particle_owners(parts: list, n: int) -> np.ndarray:
    """Which part (objects first, then colliders) each of n particles is of; -1: none."""
    owner = np.full(n, -1, dtype=np.int32)
    for k, part in enumerate(parts):
        owner[part.start : part.start + part.count] = k
    return owner


def air_min_fractions(x: np.ndarray, elements: np.ndarray, owner: np.ndarray, fraction: float, min_height: float) -> np.ndarray:
    """c_min / C_rest per air element: ``fraction``, or less for an element between two parts where that would
    hold them farther apart than ``min_height`` (their gap at rest, friction.owners_gap: a vertex to the other's
    face, or edge to edge), so that what comes to rest on an object lies within ``min_height`` of it, not at
    ``fraction`` of its starting distance (a cloth dropped 0.3 m at 0.1: 3 cm). One part's own air keeps
    ``fraction``. ``min_height`` 0: no cap."""
    fractions = np.full(len(elements), float(fraction))
    if min_height <= 0.0 or len(elements) == 0:
        return fractions
    elements = np.asarray(elements, np.int32)
    vec = wp.vec4i if elements.shape[1] == 4 else wp.vec3i
    gaps = wp.zeros(len(elements), dtype=float, device="cpu")
    wp.launch(fk.owners_gaps, len(elements), inputs=[wp.array(elements, dtype=vec, device="cpu"), wp.array(owner, dtype=wp.int32, device="cpu"),
                                                     wp.array(np.asarray(x, np.float32), dtype=wp.vec3, device="cpu")], outputs=[gaps], device="cpu")
    gap = gaps.numpy().astype(np.float64)
    apart = gap > 0.0
    fractions[apart] = np.minimum(fraction, min_height / gap[apart])
    return fractions


def set_air_minimum(air: ConstraintSet, min_fraction: np.ndarray, rest: np.ndarray | None = None) -> None:
    """c_min = min_fraction * rest per air element (rest: host values, default the device copy)."""
    rest = air.rest.numpy() if rest is None else rest
    air.min_fraction = np.asarray(min_fraction, dtype=np.float64)
    c_min = (air.min_fraction * rest).astype(np.float32)
    if air.c_min is None:
        air.c_min = new_array(c_min, wp.float32, air.rest.device)
    else:
        upload(air.c_min, c_min)


def apply_air_flips(air: ConstraintSet, triangles: np.ndarray, flip_pairs: np.ndarray, changed: np.ndarray, x: np.ndarray) -> None:
    """Rewrites the air constraints after edge flips, in place (host and device copies).

    A flip replaces two triangles by two others over the same quad: both new ones get the pair's mean rest
    value and minimum fraction, so that the minimum areas stay on the scale of the original air elements.
    But never a minimum above half of what the new triangle has now (``x``: positions at flip time): next
    to a body smaller than the averaged rest scale, that minimum would tear the body apart.
    """
    tris = np.asarray(triangles, dtype=np.int32)
    rest = air.rest.numpy().copy()
    fraction = air.min_fraction.copy()
    for a, b in flip_pairs:
        rest[a] = rest[b] = 0.5 * (rest[a] + rest[b])
        fraction[a] = fraction[b] = 0.5 * (fraction[a] + fraction[b])
    if len(changed):
        now = _signed_double_area(np.asarray(x, dtype=np.float64), tris[changed])
        with np.errstate(divide="ignore", invalid="ignore"):
            cap = np.where(fraction[changed] > 0.0, 0.5 * now / fraction[changed], np.inf)
        rest[changed] = np.minimum(rest[changed], cap)
    air.elements = tris
    upload(air.elements_wp, tris)
    upload(air.rest, rest)
    set_air_minimum(air, fraction, rest)


def _signed_double_area(p: np.ndarray, tris: np.ndarray) -> np.ndarray:
    a, b, c = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def distance_set(builder: SceneBuilder, x: np.ndarray, device, coloring=None) -> ConstraintSet | None:
    """The builder's XPBD distance constraints, rest lengths from the positions x, colored."""
    pairs, compliance = builder.constraint_arrays("distances")
    if len(pairs) == 0:
        return None
    pairs = pairs.astype(np.int32)
    rest = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    if np.any(rest <= 0.0):
        raise InputError(f"scene '{builder.name}': a distance constraint has zero rest length")
    return _constraint_set(pairs, rest, compliance, len(x), device, with_lambdas=True, coloring=coloring)


def kinematic_set(builder: SceneBuilder, x: np.ndarray, device) -> KinematicSet | None:
    """The scripted colliders' particles (and the pinned vertices they carry: held.py) with their positions about
    each collider's pivot."""
    moving = moving_parts(builder, x)
    if not moving:
        return None
    particle, local, body = [], [], []
    b = 0
    for c, ids, places in moving:
        particle.append(ids)
        local.append(places)
        if c.animation is not None:
            body.append(b + np.arange(len(ids)))
            b += len(ids)
        else:
            body.append(np.full(len(ids), b))
            b += 1
    return KinematicSet(
        particle=new_array(np.concatenate(particle).astype(np.int32), wp.int32, device),
        local=new_array(np.vstack(local).astype(np.float32), wp.vec3, device),
        body=new_array(np.concatenate(body).astype(np.int32), wp.int32, device),
        colliders=[c for c, _, _ in moving],
    )


# the number of air and distance constraints from which the two colorings run side by side
PARALLEL_COLORING = 50_000


def assemble_model(
    builder: SceneBuilder, device, air_elements: np.ndarray, air_rest: np.ndarray, min_area_fraction: float, air_coloring=None,
    air_min_height: float = 0.0,
) -> Model:
    """What 2D and 3D models share: particles, the air constraints with their minimum, object distances and
    the scripted colliders (the dimension's own parts are added by build_model / build_model3d).
    ``air_coloring``: a Future of ``color_constraints(air_elements, n)`` that the caller started."""
    x, v, inv_mass = builder.arrays()
    n = len(x)
    # The two big colorings run side by side (Warp's coloring and numpy's sorts release the GIL): 0.2-0.4 s
    # less at the Cat Walk and 10^6-tet sizes on 2 cores. Each coloring is the same as when run alone.
    pairs = builder.constraint_arrays("distances")[0]
    air32 = np.asarray(air_elements, dtype=np.int32)
    if air_coloring is not None:
        distance_coloring = color_constraints(pairs, n) if len(pairs) else None
        air_coloring = air_coloring.result()
    elif len(pairs) + len(air32) < PARALLEL_COLORING:  # a thread costs more than it saves (a sweep's small scenes)
        air_coloring = color_constraints(air32, n)
        distance_coloring = color_constraints(pairs, n) if len(pairs) else None
    else:
        with ThreadPoolExecutor(1) as pool:
            pending = pool.submit(color_constraints, pairs, n) if len(pairs) else None
            air_coloring = color_constraints(air32, n)
            distance_coloring = pending.result() if pending else None
    model = Model(
        name=builder.name,
        dimension=builder.dimension,
        device=device,
        num_particles=n,
        rest_positions=x,
        initial_velocities=v,
        inv_mass_np=inv_mass,
        inv_mass=new_array(inv_mass.astype(np.float32), wp.float32, device),
        objects=builder.objects,
        colliders=builder.colliders,
        air=_constraint_set(air_elements, air_rest, None, n, device, with_lambdas=False, coloring=air_coloring),
    )
    owner = particle_owners(list(builder.objects) + list(builder.colliders), n)
    set_air_minimum(model.air, air_min_fractions(x, air_elements, owner, min_area_fraction, air_min_height))
    model.distances = distance_set(builder, x, device, coloring=distance_coloring)
    model.kinematics = kinematic_set(builder, x, device)
    return model


def build_model(builder: SceneBuilder, device=None, min_area_fraction: float = 1e-3, air_min_height: float = 0.0) -> Model:
    """The 2D Model of a builder (SceneBuilder.finalize; model3d.build_model3d for 3D)."""
    device = wp.get_device(device)
    x, v, inv_mass = builder.arrays()
    n = len(x)
    if not any(c.is_container for c in builder.colliders):
        raise InputError(f"scene '{builder.name}': it has no container")

    # Owners for the triangulation and the intersection check: objects first, then colliders.
    owners = [(o.name, o.boundary, o.kind != "strand") for o in builder.objects]
    owners += [(c.name, c.boundary, c.closed) for c in builder.colliders]
    seg_list, owner_list = [], []
    for k, (_, boundary, _) in enumerate(owners):
        seg_list.append(boundary)
        owner_list.append(np.full(len(boundary), k))
    segments = np.vstack(seg_list).astype(np.int64)
    segment_owner = np.concatenate(owner_list).astype(np.int64)
    owner_names = [name for name, _, _ in owners]
    closed_owners = [k for k, (_, _, closed) in enumerate(owners) if closed]
    thin_owners = [k for k, (_, _, closed) in enumerate(owners) if not closed]

    # Only boundary vertices take part in the air mesh: interior particles of a body (a blob's centre) lie
    # inside a solid, where there is no air.
    used = np.unique(segments)
    local = np.full(n, -1, dtype=np.int64)
    local[used] = np.arange(len(used))
    container_owner = len(builder.objects) + next(k for k, c in enumerate(builder.colliders) if c.is_container)
    air_tris = used[air_triangles(x[used, :2], local[segments], segment_owner, owner_names, closed_owners, container_owner=container_owner)]
    rest_c = _signed_double_area(x, air_tris)
    if len(air_tris) == 0 or np.any(rest_c <= 0.0):
        raise InputError(f"scene '{builder.name}': the air mesh has degenerate triangles")

    model = assemble_model(builder, device, air_tris, rest_c, min_area_fraction, air_min_height=air_min_height)
    model.check_segments = segments
    model.check_owner = segment_owner
    model.owner_names = owner_names
    model.thin_owners = thin_owners
    model.constrained_edges = segments
    tris, compliance = builder.constraint_arrays("areas")
    if len(tris):
        tris = tris.astype(np.int32)
        rest = 0.5 * _signed_double_area(x, tris)
        if np.any(rest <= 0.0):
            raise InputError(f"scene '{builder.name}': an object triangle has zero or negative area")
        model.areas = _constraint_set(tris, rest, compliance, n, device, with_lambdas=True)

    if builder.spin_drivers:
        by_name = {o.name: o for o in builder.objects}
        drv = builder.spin_drivers
        model.drivers = DriverSet(
            start=wp.array(np.array([by_name[d.object_name].start for d in drv], np.int32), device=device),
            count=wp.array(np.array([by_name[d.object_name].count for d in drv], np.int32), device=device),
            omega=wp.array(np.array([d.omega for d in drv], np.float32), device=device),
            strength=wp.array(np.array([d.strength for d in drv], np.float32), device=device),
            drivers=drv,
        )
    return model
