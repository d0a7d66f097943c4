"""A batch's points of equal geometry built and finalized once: the others take its topology and their own numbers.

A sweep's points often differ in numbers only (compliances, densities, the air minimum, a driver's spin): their
builders then record the same geometry, and ``finalize`` would triangulate the same air, color the same
constraints and measure the same rest values for each. Which points share is not guessed from the parameters'
names: ``geometry_key`` is every input of ``build_model`` that is not a per-element number (positions, the
constraints' particle ids, the objects' and colliders' names, boundaries, kinds, pivots and whether they move;
in 3D also their triangles and the air's layers, tets and cut faces, which ``build_model3d`` checks and keeps),
as exact bytes, so a point shares a model only with points whose finalize would compute the same topology.
No number of a finalize decides a topology (``min_area_fraction`` and ``air_min_height`` only scale c_min, in 2D and 3D).
What a point keeps of its own is ``NUMBERS``' list, taken from its own builder by array operations (the formulas
of ``model.assemble_model`` / ``build_model``); its objects, colliders, motions and hooks are its builder's own,
and its layer checks copies of its builder's (a check keeps its device meshes and sides: model3d.layer_meshes).
The shared arrays are the same objects in every replica's model, which lets ``replicas.merge_models`` tile them.

Before that, a scene whose build has two stages (``SceneDef.geometry`` and ``dress``) runs its geometry stage once
for the points that agree on every parameter it read (``GeometryMemo``); each point dresses a copy of it.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping

import numpy as np
import warp as wp

from .builder import SceneBuilder
from .coloring import color_groups
from .held import moving_parts
from .model import ConstraintSet, DriverSet, KinematicSet, Model, air_min_fractions, kinematic_bodies, particle_owners, set_air_minimum
from .transfer import new_array

# What a point of a shared geometry has of its own: the Model fields (and fields of its sets) that ``with_numbers``
# makes from the point's builder; every other one is the template's (tests/test_shared_build.py checks both).
NUMBERS = ("initial_velocities", "inv_mass_np", "inv_mass", "objects", "colliders", "air.min_fraction", "air.c_min",
           "distances.compliance", "distances.lambdas", "areas.compliance", "areas.lambdas", "kinematics.colliders",
           "drivers.omega", "drivers.strength", "drivers.drivers", "layer_checks")


def _bytes(array) -> tuple:
    array = np.asarray(array)
    return array.dtype.str, array.shape, array.tobytes()


def _part_key(part) -> tuple:
    """What build_model reads of an object or collider besides its numbers (faces and curves are only passed on)."""
    moving = (getattr(part, "motion", None) is not None, getattr(part, "animation", None) is not None)
    return (type(part).__name__, part.name, getattr(part, "kind", None), part.start, part.count, getattr(part, "closed", None),
            getattr(part, "is_container", None), getattr(part, "pivot", None), moving, np.asarray(part.boundary, np.int64).tobytes())


def _part_key3d(part) -> tuple:
    """What build_model3d reads of an object or collider besides its numbers: its triangles too (the conformity
    check and the intersection check's triangles)."""
    return _part_key(part), None if part.faces is None else _bytes(part.faces)


def geometry_key(builder, x: np.ndarray) -> tuple:
    """Every input of ``build_model(builder)`` (or ``build_model3d``) other than per-element numbers, exactly
    (``x``: builder.arrays()'s positions)."""
    pairs = builder.constraint_arrays("distances")[0]
    faces = builder.constraint_arrays("areas")[0]
    key = (builder.name, builder.dimension, x.shape, x.tobytes(), pairs.shape, pairs.tobytes(), faces.shape, faces.tobytes(),
           tuple(d.object_name for d in builder.spin_drivers))
    if builder.dimension != 3:
        return (*key, tuple(map(_part_key, builder.objects)), tuple(map(_part_key, builder.colliders)))
    air = (tuple((tuple(map(_bytes, layers)), _bytes(tris)) for layers, tris in builder.air_layers),
           tuple(map(_bytes, builder.air_tets)), tuple(map(_bytes, builder.air_cut_faces)))
    return (*key, tuple(map(_part_key3d, builder.objects)), tuple(map(_part_key3d, builder.colliders)), air)


def _with_compliance(cs: ConstraintSet | None, compliance: np.ndarray) -> ConstraintSet | None:
    """The template's set with this point's compliances (and its own multipliers), everything else shared."""
    if cs is None:
        return None
    own = copy.copy(cs)
    own.compliance = new_array(compliance.astype(np.float32), wp.float32, cs.rest.device)
    own.lambdas = wp.zeros(cs.count, dtype=wp.float32, device=cs.rest.device)
    return own


def with_numbers(template: Model, builder, min_area_fraction: float, arrays=None, air_min_height: float = 0.0) -> Model:
    """``builder.finalize("cpu", min_area_fraction, air_min_height)`` for a builder of ``template``'s geometry key: the template's
    topology (the same arrays) with this builder's numbers, parts, motions, drivers and layer checks (``arrays``:
    its ``builder.arrays()`` when made already)."""
    _, v, inv_mass = arrays or builder.arrays()
    device = template.device
    model = copy.copy(template)
    model.initial_velocities, model.inv_mass_np = v, inv_mass  # rest_positions: the template's (x is the same bytes)
    model.inv_mass = new_array(inv_mass.astype(np.float32), wp.float32, device)
    model.objects, model.colliders = builder.objects, builder.colliders
    model.air = copy.copy(template.air)
    model.air.c_min = None  # a new array of its own (set_air_minimum writes into one it has)
    owner = particle_owners(list(template.objects) + list(template.colliders), template.num_particles)
    fractions = air_min_fractions(template.rest_positions, template.air.elements, owner, min_area_fraction, air_min_height)
    set_air_minimum(model.air, fractions, np.asarray(template.air.rest))
    model.distances = _with_compliance(template.distances, builder.constraint_arrays("distances")[1])
    model.areas = _with_compliance(template.areas, builder.constraint_arrays("areas")[1])
    if template.kinematics is not None:
        k = template.kinematics
        moving = [c for c, _, _ in moving_parts(builder, template.rest_positions)]
        model.kinematics = KinematicSet(particle=k.particle, local=k.local, body=k.body, colliders=moving)
    if template.drivers is not None:
        drv = builder.spin_drivers
        model.drivers = DriverSet(start=template.drivers.start, count=template.drivers.count,
                                  omega=wp.array(np.array([d.omega for d in drv], np.float32), device=device),
                                  strength=wp.array(np.array([d.strength for d in drv], np.float32), device=device), drivers=drv)
    # each its own check: the device meshes and sides a check keeps are found on the replica's model
    model.layer_checks = [dataclasses.replace(c, device_meshes=None) for c in builder.layer_checks]
    model.replica_models, model.replica_ranges = [], []
    return model


class SharedFinalize:
    """``finalize("cpu")`` of a batch's builders, one at a time (a point that fails to build fails alone): the first
    of each geometry key is finalized, the others take its topology (``with_numbers``)."""

    def __init__(self):
        self._templates: dict[tuple, Model] = {}

    def __call__(self, builder, min_area_fraction: float, air_min_height: float = 0.0) -> Model:
        if type(builder).finalize is not SceneBuilder.finalize or builder.spin_drivers and builder.dimension == 3:  # its own, or one that fails
            return builder.finalize("cpu", min_area_fraction=min_area_fraction, air_min_height=air_min_height)
        arrays = builder.arrays()
        key = geometry_key(builder, arrays[0])
        template = self._templates.get(key)
        if template is not None:
            return with_numbers(template, builder, min_area_fraction, arrays, air_min_height)
        model = builder.finalize("cpu", min_area_fraction=min_area_fraction, air_min_height=air_min_height)
        self._templates[key] = model
        return model


# -- one geometry stage for a batch's points (SceneDef.geometry) ----------------------------------------------

_ABSENT = object()


class ReadValues(Mapping):
    """A point's values as a scene's geometry stage reads them: the names it reads are kept (iterating reads them
    all); once the stage returned, a read raises (a part that kept them would read one point's values for all)."""

    def __init__(self, values: dict):
        self._values, self.read, self.everything, self.closed = values, {}, False, False

    def __getitem__(self, name):
        if self.closed:
            raise RuntimeError(f"a scene's geometry stage kept its parameters and read '{name}' later (move that to its dress stage)")
        self.read[name] = None
        return self._values[name]

    def __iter__(self):
        self.everything = True
        return iter(self._values)

    def __len__(self):
        self.everything = True
        return len(self._values)


def _same(a, b) -> bool:
    return type(a) is type(b) and a == b


class GeometryMemo:
    """A batch's geometry stages (SceneDef.geometry), each run once for the points that agree on every parameter it
    read (and on ``max_particles``, the limit it ran under); the builders are kept as they were made (SceneDef.builder
    dresses a copy), the last ``keep`` of them (all: None)."""

    def __init__(self, keep: int | None = None):
        self._entries: list[tuple[tuple, list, SceneBuilder]] = []
        self.keep = keep

    def geometry_of(self, scene, values: dict) -> SceneBuilder:
        for names, seen, builder in self._entries:
            if all(_same(values.get(k, _ABSENT), v) for k, v in zip(names, seen)):
                return builder
        tracked = ReadValues(values)
        try:
            builder = scene.geometry(tracked)
        finally:
            tracked.closed = True
        names = tuple(values) if tracked.everything else (*tracked.read, "max_particles")
        self._entries.append((names, [values.get(k, _ABSENT) for k in names], builder))
        if self.keep is not None and len(self._entries) > self.keep:
            del self._entries[0]
        return builder


# -- the merge of replicas that share one topology (replicas.merge_models) ----------------------------------

_SHARED_SETS = ("air", "distances", "areas")
_SHARED_ARRAYS = ("check_segments", "check_owner", "constrained_edges", "thin_owners", "check_triangles", "check_triangle_owner")


def share_topology(models: list[Model]) -> bool:
    """Whether ``models`` hold the same topology objects (``with_numbers``' replicas of one template, the template
    among them): then their merge tiles the first one's."""
    first = models[0]
    if len(models) < 2:
        return False

    def same(a, b) -> bool:
        return a is b or (a is None and b is None)

    for m in models[1:]:
        if m.num_particles != first.num_particles or len(m.objects) + len(m.colliders) != len(first.objects) + len(first.colliders):
            return False
        if not all(getattr(m, name) is getattr(first, name) for name in _SHARED_ARRAYS):
            return False
        for name in _SHARED_SETS:
            a, b = getattr(m, name), getattr(first, name)
            if (a is None) != (b is None) or (a is not None and not (same(a.elements, b.elements) and same(a.colors, b.colors) and same(a.rest, b.rest))):
                return False
        a, b = m.kinematics, first.kinematics
        if (a is None) != (b is None) or (a is not None and not (a.particle is b.particle and a.local is b.local and a.body is b.body)):
            return False
    return True


def _host(array: wp.array) -> np.ndarray:
    return np.asarray(array) if array.device.is_cpu else array.numpy()


def tiled(ids: np.ndarray, replicas: int, step: int) -> np.ndarray:
    """``ids`` repeated once per replica, replica r's shifted by r * step (np.concatenate([ids + r * step ...]))."""
    shift = np.arange(replicas, dtype=np.int64) * step
    return (np.asarray(ids)[None] + shift.reshape((-1,) + (1,) * np.ndim(ids))).reshape((-1,) + np.shape(ids)[1:])


def tiled_set(sets: list[ConstraintSet | None], particles: int, device) -> ConstraintSet | None:
    """replicas._merge_set of sets that share elements, colors and rest values: the same arrays, the elements and
    the color order tiled (each color's ids of replica r after those of replica r - 1: color_groups' order) and
    each replica's own numbers joined."""
    first = sets[0]
    if first is None or first.count == 0:
        return None
    R, k = len(sets), first.count
    elements = tiled(first.elements, R, particles).astype(np.int32)
    colors = np.tile(first.colors, R).astype(np.int32)
    own_order, own_offsets = color_groups(first.colors, int(first.colors.max()) + 1)
    order = np.concatenate([tiled(own_order[a:b], R, k) for a, b in zip(own_offsets[:-1], own_offsets[1:])]).astype(np.int32)
    vec = {2: wp.vec2i, 3: wp.vec3i, 4: wp.vec4i}[elements.shape[1]]

    def joined(name):
        return np.concatenate([_host(getattr(cs, name)) for cs in sets]).astype(np.float32)

    merged = ConstraintSet(
        elements=elements,
        elements_wp=wp.array(elements, dtype=vec, device=device),
        rest=wp.array(np.tile(_host(first.rest), R).astype(np.float32), dtype=wp.float32, device=device),
        compliance=None if first.compliance is None else wp.array(joined("compliance"), dtype=wp.float32, device=device),
        lambdas=None if first.lambdas is None else wp.zeros(len(elements), dtype=wp.float32, device=device),
        order=wp.array(order, dtype=wp.int32, device=device),
        offsets=[int(o) * R for o in own_offsets],
        natural=wp.array(np.arange(len(elements), dtype=np.int32), device=device),
        colors=colors,
        order_host=order,
    )
    if first.c_min is not None:
        merged.min_fraction = np.concatenate([cs.min_fraction for cs in sets])
        merged.c_min = wp.array(joined("c_min"), dtype=wp.float32, device=device)
    return merged


def tiled_kinematics(models: list[Model], offset_colliders, device) -> KinematicSet | None:
    """replicas._kinematics of replicas that share the kinematic arrays: particles and bodies tiled; each
    replica's colliders (its own motions) offset by ``offset_colliders(colliders, particle offset)``."""
    k = models[0].kinematics
    if k is None:
        return None
    R, n = len(models), models[0].num_particles
    moving = [c for r, m in enumerate(models) for c in offset_colliders(m.kinematics.colliders, r * n)]
    return KinematicSet(
        particle=wp.array(tiled(_host(k.particle), R, n).astype(np.int32), device=device),
        local=wp.array(np.tile(_host(k.local), (R, 1)).astype(np.float32), dtype=wp.vec3, device=device),
        body=wp.array(tiled(_host(k.body), R, kinematic_bodies(k.colliders)).astype(np.int32), device=device),
        colliders=moving,
    )
