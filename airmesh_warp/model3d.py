"""The 3D model: the same :class:`~airmesh_warp.model.Model` as in 2D, with (k, 4) air tetrahedra.

``build_model`` (model.py) branches here for ``dimension == 3``. The air region comes from the builder:
``add_air_layers`` (prisms between layers of one triangulation, three tets each, conforming by
construction) and ``add_air_tets`` (explicit tets). Whatever the route, a mesh that does not conform to
the objects is never simulated: every sheet or collider triangle whose three corners are air vertices
must be a face of some air tet, else InputError.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from .coloring import color_constraints
from .errors import InputError
from .geometry.intersections3d import layer_order_violations
from .geometry.measures import signed_six_volumes
from .geometry.tetrahedralize import check_conforming, face_keys, layered_tets, nonpositive_tets
from .kept_buffers import RecordedLaunches
from .kernels import metrics3d as mk3
from .model import PARALLEL_COLORING, assemble_model
from .parts import LayerCheck

if TYPE_CHECKING:  # annotations only: the builder imports this module
    from .builder import SceneBuilder


def air_tets(builder: SceneBuilder, x: np.ndarray) -> np.ndarray:
    """The positively oriented air tets (k, 4) of a 3D builder, checked to conform to its surfaces."""
    tets = gathered_air_tets(builder, x)
    check_air_tets(builder, x, tets)
    return tets.astype(np.int32)


def gathered_air_tets(builder: SceneBuilder, x: np.ndarray) -> np.ndarray:
    """The builder's air tets (k, 4) int64, each positively oriented; not yet checked against each other
    or the surfaces (check_air_tets)."""
    parts = []
    for layers, tris in builder.air_layers:
        try:  # positive by construction (exact orientation, flat or twisted prisms raise)
            parts.append(layered_tets(layers, tris, x).astype(np.int64))
        except InputError as exc:
            raise InputError(f"scene '{builder.name}': the layered air mesh cannot be built: {exc}") from None
    for tets in builder.air_tets:
        if tets.size and (tets.min() < 0 or tets.max() >= len(x)):
            raise InputError(f"scene '{builder.name}': an air tet references a particle outside 0..{len(x) - 1}")
        bad = nonpositive_tets(x, tets)
        if len(bad):
            raise InputError(
                f"scene '{builder.name}': {len(bad)} of {len(tets)} explicit air tetrahedra are flat or inverted at the "
                f"start (first {tets[bad[0]].tolist()}): objects overlap or the air region is wrong"
            )
        parts.append(tets)
    if not parts:
        raise InputError(f"scene '{builder.name}': a 3D scene needs an air region (add_air_layers or add_air_tets)")
    return np.concatenate(parts)


def check_air_tets(builder: SceneBuilder, x: np.ndarray, tets: np.ndarray):
    """InputError unless the air tets are distinct and conform to every sheet and collider."""
    srt = np.sort(tets, axis=1)
    hi, lo = (srt[:, 0] << 32) | srt[:, 1], (srt[:, 2] << 32) | srt[:, 3]  # ids < 2**31: two keys per tet
    order = np.lexsort((lo, hi))
    hi, lo = hi[order], lo[order]
    if np.any((hi[1:] == hi[:-1]) & (lo[1:] == lo[:-1])):
        raise InputError(f"scene '{builder.name}': the air region has the same tetrahedron twice")
    # Conformity: a surface triangle spanned by air vertices but not an air face would cut through air tets,
    # so that a collision across it would go unseen. All owners are checked at once (one sort of the faces).
    in_air = np.zeros(len(x), dtype=bool)
    in_air[tets.ravel()] = True
    owners = [o for o in list(builder.objects) + list(builder.colliders) if o.faces is not None]
    claimed, owner_of = [], []
    for k, owner in enumerate(owners):
        tris = owner.start + owner.faces.astype(np.int64)
        claimed.append(tris[in_air[tris].all(axis=1)])
        owner_of.append(np.full(len(claimed[-1]), k))
    if claimed:
        claimed, owner_of = np.concatenate(claimed), np.concatenate(owner_of)
        if builder.air_cut_faces:
            crossed = ~np.isin(face_keys(claimed), face_keys(np.concatenate(builder.air_cut_faces)))
            claimed, owner_of = claimed[crossed], owner_of[crossed]
        missing = check_conforming(tets, claimed)
        if len(missing):
            k = owner_of[missing[0]]
            raise InputError(
                f"scene '{builder.name}': the air mesh does not conform to '{owners[k].name}': "
                f"{int(np.sum(owner_of[missing] == k))} of its triangles are not air faces (first {claimed[missing[0]].tolist()})"
            )


def surface_triangles(model) -> tuple[np.ndarray, np.ndarray]:
    """Every sheet and collider triangle (global ids) and its owner index, for the intersection check."""
    tris, owner = [], []
    for k, o in enumerate(list(model.objects) + list(model.colliders)):
        if o.faces is not None:
            tris.append(o.start + o.faces.astype(np.int64))
            owner.append(np.full(len(o.faces), k, dtype=np.int64))
    if not tris:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    return np.concatenate(tris), np.concatenate(owner)


def build_model3d(builder: SceneBuilder, device=None, min_area_fraction: float = 1e-3, air_min_height: float = 0.0):
    """Tetrahedralizes the air of a 3D builder and returns the device Model (see model.build_model)."""
    device = wp.get_device(device)
    x = builder.arrays()[0]
    if builder.spin_drivers:
        raise InputError(f"scene '{builder.name}': spin drivers are 2D only")
    tets = gathered_air_tets(builder, x)
    tets32 = tets.astype(np.int32)
    with ThreadPoolExecutor(1) as pool:
        # A big air set's coloring (the longest part of a build) starts now, while this thread checks the
        # mesh and colors the distances; on bad input the error waits for it. The colors are the same.
        early = None
        if len(tets) + sum(len(block[0]) for block in builder.distances) >= PARALLEL_COLORING:
            early = pool.submit(color_constraints, tets32, len(x))
        check_air_tets(builder, x, tets)
        rest_c = signed_six_volumes(x, tets)
        if np.any(rest_c <= 0.0) or not np.all(np.isfinite(rest_c)):
            raise InputError(f"scene '{builder.name}': the air mesh has degenerate tetrahedra")
        model = assemble_model(builder, device, tets32, rest_c, min_area_fraction, air_coloring=early, air_min_height=air_min_height)
    model.check_triangles, model.check_triangle_owner = surface_triangles(model)
    model.owner_names = [o.name for o in list(builder.objects) + list(builder.colliders)]
    model.layer_checks = list(builder.layer_checks)
    return model


class _LayerMeshes:
    """A "sheets" or "nested" check's layer surfaces kept on the model's device: each layer's mesh is built once
    and refitted to the call's positions (with its winding-number data, for "nested"); the positions are the
    solver's device array or go up once a call; every layer's points are gathered in one launch (the meshes'
    points are views of one buffer) and every layer pair's probing vertices counted in one launch, with the
    sides they must be on kept on the device; the counts come back in one read (a mesh built, every position
    uploaded and a count read once a layer pair a frame was 27 BVH builds, uploads and waits a frame at the Cat
    Walk size, and then 27 count launches of 2,400 threads each: BENCHMARKS.md, *The GPU again* and *The
    sweeps' thread order*). ``counts``: a device int32 array of one slot a layer pair to count into, e.g. a view
    of a larger one that checks3d.FrameChecks3D zeroes and reads with the triangle check's counts (``launch``)."""

    def __init__(self, check: LayerCheck, device, counts: wp.array | None = None):
        self.device, self.nested = device, check.kind == "nested"
        sizes = [len(ids) for ids in check.layers]
        self.starts = np.concatenate(([0], np.cumsum(sizes))).astype(np.int64)
        self.layer_ids = wp.array(np.concatenate(check.layers).astype(np.int32), dtype=wp.int32, device=device)
        self.points = wp.empty(int(self.starts[-1]), dtype=wp.vec3, device=device)
        self.indices = wp.array(check.triangles.astype(np.int32).ravel(), dtype=wp.int32, device=device)
        self.layers = len(check.layers)
        self.meshes: list[wp.Mesh] | None = None  # one a layer pair: the surface it probes
        pairs = range(1, len(check.layers))
        probing = [self.pair(k)[1] for k in pairs]
        self.probe_ids = wp.array(np.concatenate([check.layers[j] for j in probing] or [np.zeros(0)]).astype(np.int32), dtype=wp.int32, device=device)
        self.probe_pair = wp.array(np.repeat(np.arange(len(probing)), [sizes[j] for j in probing]).astype(np.int32), dtype=wp.int32, device=device)
        self.counts = wp.zeros(count_slots(check), dtype=wp.int32, device=device) if counts is None else counts
        self._launches = RecordedLaunches(device)  # the same gather and count every frame: replayed
        # "nested": every vertex of layer k-1 inside layer k's closed surface; "sheets": the sides they start on
        # (+1 until layer_order_violations_3d has found them)
        default = [np.full(sizes[j], -1.0 if self.nested else 1.0, np.float32) for j in probing]
        self.set_expected(check.sides if not self.nested and check.sides is not None else default)

    def pair(self, k: int) -> tuple[int, int]:
        """(the layer whose surface is probed, the layer whose vertices probe it) of layer pair k >= 1."""
        return (k, k - 1) if self.nested else (k - 1, k)

    def set_expected(self, sides: list[np.ndarray]) -> None:
        """Per layer pair k >= 1 (``sides[k - 1]``): the side (+1 / -1) each probing vertex must be on."""
        flat = np.concatenate([np.asarray(side, np.float32) for side in sides] or [np.zeros(0, np.float32)])
        self.expected = wp.array(flat, dtype=wp.float32, device=self.device)

    def _refit(self, xs: wp.array) -> None:
        """The probed layers' meshes at positions xs (built at the first call; the layer no pair probes, the top
        sheet or the innermost closed layer, has none)."""
        self._launches.launch(mk3.gather_points, len(self.points), [xs, self.layer_ids], [self.points])
        if self.meshes is None:
            a, b = self.starts[:-1].tolist(), self.starts[1:].tolist()
            self.meshes = [wp.Mesh(points=self.points[a[j] : b[j]], indices=self.indices, support_winding_number=self.nested)
                           for j in (self.pair(k)[0] for k in range(1, self.layers))]
            self.mesh_ids = wp.array(np.array([mesh.id for mesh in self.meshes], dtype=np.uint64), dtype=wp.uint64, device=self.device)
        else:
            for mesh in self.meshes:
                mesh.refit()

    def off_side(self, x) -> np.ndarray:
        """Per layer pair k >= 1: the probing vertices not on their expected side of the probed surface. ``x``:
        host positions, or a wp.array of vec3 on the meshes' device (used as it is)."""
        self.counts.zero_()
        self.launch(x)
        return self.counts.numpy()[: self.layers - 1]

    def launch(self, x) -> None:
        """Adds to ``counts`` (zeroed by the caller) each layer pair's probing vertices off their side at ``x``."""
        dev = self.device
        on_device = isinstance(x, wp.array) and x.dtype == wp.vec3 and x.device == wp.get_device(dev)
        xs = x if on_device else wp.array(np.asarray(x, dtype=np.float32), dtype=wp.vec3, device=dev)
        self._refit(xs)
        if len(self.probe_ids):
            self._launches.launch(mk3.count_pairs_off_side, len(self.probe_ids),
                                  [self.mesh_ids, self.probe_pair, xs, self.probe_ids, self.expected, int(self.nested), 1.0e6],
                                  [self.counts])


def count_slots(check: LayerCheck) -> int:
    """The counts a "sheets" or "nested" check's layer meshes count into (one a layer pair, at least one)."""
    return max(len(check.layers) - 1, 1)


def layer_order_violations_3d(model, x) -> int:
    """Vertices out of order over every LayerCheck of the model (0: every layer keeps its place); ``x``: host
    positions or the model's device array of them."""
    total = 0
    for check in model.layer_checks:
        if check.kind == "stack":
            total += len(layer_order_violations(x.numpy() if isinstance(x, wp.array) else x, check.layers))
            continue
        total += int(layer_meshes(model, check).off_side(x).sum())
    return total


def layer_meshes(model, check: LayerCheck, counts: wp.array | None = None) -> _LayerMeshes:
    """A "sheets" or "nested" check's kept surfaces on the model's device (``check.device_meshes``), made at the
    first call (a "sheets" check's sides found then, at the rest positions); ``counts``: the slots they must count
    into (made anew where they count elsewhere)."""
    dev = model.device
    meshes = check.device_meshes
    if meshes is None or meshes.device != dev or (counts is not None and meshes.counts is not counts):
        meshes = check.device_meshes = _LayerMeshes(check, dev, counts)
    if check.kind == "sheets" and check.sides is None:
        # The side each vertex starts on (the sheets' windings need not agree): all +1 or all -1 per
        # layer pair, as the layers start apart.
        check.sides = []
        for k, off in enumerate(meshes.off_side(model.rest_positions).tolist(), start=1):
            if off not in (0, len(check.layers[k])):
                raise InputError(f"layer check '{check.name}': layer {k} does not start on one side of layer {k - 1}")
            check.sides.append(np.full(len(check.layers[k]), 1.0 if off == 0 else -1.0, np.float32))
        meshes.set_expected(check.sides)
    return meshes
