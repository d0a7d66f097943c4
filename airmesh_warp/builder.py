"""Scene assembly (host side): objects, colliders and the container, then ``finalize(device)``.

A builder only records geometry and material; ``finalize`` tessellates the air, colors the
constraints and uploads everything into an immutable :class:`~airmesh_warp.model.Model`.
"""

from __future__ import annotations

import functools
import math
from typing import Callable

import numpy as np

from .builder_dress import DensityPlan, Dressing, inverse_masses, per_row
from .errors import InputError
from .geometry.triangulate import air_triangles
from .held import Held, check_held
from .limits import MAX_COORDINATE, check_particle_count, current_particle_limit
from .model import build_model
from .model3d import build_model3d
from .motion import Motion
from .parts import ColliderInfo, LayerCheck, ObjectInfo, SpinDriver
from .shapes import box_surface, capsule_surface, check_triangles, edges_and_bending_pairs, sphere_surface, triangle_areas


def _loop_segments(start: int, count: int) -> np.ndarray:
    return start + _local_loop(count)


@functools.lru_cache(maxsize=64)
def _local_loop(count: int) -> np.ndarray:
    """The closed loop 0 -> 1 -> ... -> count-1 -> 0 as (count, 2) segments; read-only, made once per count
    (a sweep builds the same loops for every point)."""
    i = np.arange(count)
    loop = np.stack([i, (i + 1) % count], axis=1)
    loop.flags.writeable = False
    return loop


def _check_coordinates(points: np.ndarray, what: str) -> None:
    if not points.size:
        return
    largest = float(np.max(np.abs(points)))  # NaN where any is NaN, inf where any is infinite: one pass for both checks
    if not math.isfinite(largest):
        raise InputError(f"{what}: a position is not finite")
    if largest > MAX_COORDINATE:
        raise InputError(f"{what}: a coordinate of {largest:.3g} m is beyond the +-{MAX_COORDINATE:g} m a scene may span")


def _subdivide(points: np.ndarray, spacing: float | None, closed: bool, what: str = "a collider", already: int = 0, limit: int | None = None) -> np.ndarray:
    """Inserts points along each edge so that no piece is longer than ``spacing``.

    Long collider edges make fans of sliver air triangles that invert at the slightest tilt of what
    they press on; vertices at the spacing of the objects keep the air elements between them regular.
    The number of points is checked against the particle limit before any is made.
    """
    if not spacing:
        return points
    spacing = float(spacing)
    if not (math.isfinite(spacing) and spacing > 0.0):
        raise InputError(f"{what}: spacing {spacing:g} m is not a positive number")
    _check_coordinates(points, what)
    n = len(points)
    edges = n if closed else n - 1
    lengths = np.linalg.norm(points[np.arange(1, edges + 1) % n] - points[:edges], axis=1)
    pieces = np.maximum(1.0, np.ceil(lengths / spacing - 1e-9))
    check_particle_count(float(pieces.sum()) + (0 if closed else 1), f"{what} at spacing {spacing:g} m", already, limit)
    # edge k gives a + (b - a) * s / count for s = 0 .. count - 1, all edges at once
    counts = pieces.astype(np.int64)
    edge = np.repeat(np.arange(edges), counts)
    s = np.arange(len(edge)) - np.repeat(np.cumsum(counts) - counts, counts)
    a, b = points[edge], points[(edge + 1) % n]
    out = a + (b - a) * s[:, None] / counts[edge][:, None]
    return out if closed else np.vstack([out, points[-1:]])


def _polygon_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _polygon_triangles(points: np.ndarray, name: str) -> np.ndarray:
    """Local triangles of a simple counter-clockwise polygon, none of zero area (a fan over the
    collinear points of a subdivided edge would have some): its constrained Delaunay triangulation."""
    n = len(points)
    loop = np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1)
    return air_triangles(points, loop, np.zeros(n, np.int64), [name], [0], container_owner=0)


@functools.lru_cache(maxsize=8)
def _blob_topology(segments: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A blob's unit ring (segments, 2), fan triangles about its centre (local id ``segments``) and distance
    pairs (per ring particle: ring edge, spoke, skip-one edge); made once per segment count (a scene of 10^4
    blobs), read-only: shared by every blob of that count."""
    angles = 2.0 * np.pi * np.arange(segments) / segments
    unit = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    c = segments
    faces = np.array([[k, (k + 1) % segments, c] for k in range(segments)], dtype=np.int32)
    k = np.arange(segments)
    pairs = np.stack([k, (k + 1) % segments, k, np.full(segments, c), k, (k + 2) % segments], axis=1)
    for a in (unit, faces, pairs):
        a.flags.writeable = False
    return unit, faces, pairs


@functools.lru_cache(maxsize=8)
def _strip_topology(segments: int) -> tuple[np.ndarray, np.ndarray]:
    """A strip's local triangles (2 per segment) and distance pairs (its triangles' unique edges and the skip-one
    bending pairs of both rows, sorted), for add_strip's particle order; made once per segment count (a sweep
    builds the same strips for every point), read-only."""
    n = 2 * (segments + 1)

    def top_of(i):  # top particle above bottom particle i
        return n - 1 - i

    i = np.arange(segments)
    a, b, c, d = i, i + 1, top_of(i + 1), top_of(i)
    faces = np.stack([a, b, c, a, c, d], axis=1).reshape(-1, 3).astype(np.int32)  # per segment (a, b, c), (a, c, d)
    i = np.arange(segments - 1)
    bending = np.concatenate([np.stack([i, i + 2], 1), np.stack([top_of(i + 2), top_of(i)], 1)])  # skip-one, both rows
    edges = np.concatenate([np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), bending])
    # the unique rows, sorted (np.unique(edges, axis=0), which is slower): ids < n, so a * n + b orders them alike
    key = np.unique(edges[:, 0].astype(np.int64) * n + edges[:, 1])
    pairs = np.stack([key // n, key % n], axis=1)
    for arr in (faces, pairs):
        arr.flags.writeable = False
    return faces, pairs


def _rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


class SceneBuilder(Dressing):
    """Collects a 2D scene. Positions are [m], masses from densities [kg/m^2], compliances [m/N]. Its copy and
    the setters of a scene's dress stage (set_compliance, set_density, ...): builder_dress.Dressing."""

    def __init__(self, name: str = "scene", dimension: int = 2):
        self.name = name
        self.dimension = dimension
        self.max_particles = current_particle_limit()  # see particle_limit
        self._points: list[np.ndarray] = []
        self._velocities: list[np.ndarray] = []
        self._inv_mass: list[np.ndarray] = []
        self._count = 0
        self.objects: list[ObjectInfo] = []
        self._names: set[str] = set()  # of objects and colliders: a set keeps 100k-body scenes linear
        self.colliders: list[ColliderInfo] = []
        # Blocks of constraints, one per add_*: (global ids (k, 2) or (k, 3), compliances (k,)), rest from
        # positions; arrays rather than tuples per constraint keep 100k-constraint scenes fast to build.
        self.distances: list[tuple[np.ndarray, np.ndarray]] = []
        self.areas: list[tuple[np.ndarray, np.ndarray]] = []
        self.spin_drivers: list[SpinDriver] = []
        # Called with the Simulation after every frame: scripted parts that react to the state (a piston
        # that presses until the gaps are closed) read it here and plan their next frame.
        self.frame_hooks: list[Callable] = []
        # 3D only (see the 3D section below): the air region and the layer-order checks.
        self.air_layers: list[tuple[list[np.ndarray], np.ndarray]] = []
        self.air_tets: list[np.ndarray] = []
        self.air_cut_faces: list[np.ndarray] = []
        self.layer_checks: list[LayerCheck] = []
        self.held: list[Held] = []  # pinned cloth vertices a moving collider carries (hold_by_collider)
        self._sheet_topology: tuple = (None, None, None)  # add_sheet's last (triangles bytes, edges, bending)
        self._blocks: dict[str, tuple[int, int]] = {}  # a strip's or blob's distance and area blocks (set_compliance)
        self._sheet_blocks: dict[str, tuple[int, int]] = {}  # a sheet's stretch and bend blocks (set_sheet_compliance)
        self._link_blocks: list[int] = []  # add_links' blocks (set_link_compliance)
        self._mass_rules: dict[str, tuple] = {}  # how an object's masses come from its density (set_density)
        self._density_plan = DensityPlan()  # set_density's arrays, shared by this builder's copies

    # -- particles -------------------------------------------------------------------------------

    @property
    def num_particles(self) -> int:
        return self._count

    def _add_particles(self, points, masses, velocity=None) -> int:
        """Adds particles of 2D or 3D points (the scene's dimension); stores them with z = 0 in 2D."""
        points = np.atleast_2d(np.asarray(points, dtype=np.float64))
        d = points.shape[1]
        if d != self.dimension:
            raise InputError(f"scene '{self.name}': a {d}D object was added to a {self.dimension}D scene")
        masses = per_row(masses, len(points))
        _check_coordinates(points, f"scene '{self.name}'")
        self._reserve(len(points), f"scene '{self.name}'")
        start = self._count
        padded = np.zeros((len(points), 3))
        padded[:, :d] = points
        self._points.append(padded)
        vel = np.zeros((len(points), 3))
        if velocity is not None:
            vel[:, :d] = np.asarray(velocity, dtype=np.float64)
        self._velocities.append(vel)
        self._inv_mass.append(inverse_masses(masses))
        self._count += len(points)
        return start

    def _reserve(self, count: float, what: str) -> None:
        """InputError unless ``count`` more particles keep this scene within its particle limit."""
        check_particle_count(count, what, self._count, self.max_particles)

    def _add_distances(self, start: int, pairs, compliance) -> None:
        """Distance constraints between local ids ``pairs`` (k, 2) of the object at ``start``."""
        pairs = start + np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        self.distances.append((pairs, per_row(compliance, len(pairs))))

    def _add_areas(self, start: int, faces, compliance) -> None:
        faces = start + np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        self.areas.append((faces, per_row(compliance, len(faces))))

    def constraint_arrays(self, which: str):
        """All ``"distances"`` or ``"areas"`` in the order added: global ids (k, 2 or 3) int64, compliances (k,)."""
        blocks, cols = (self.distances, 2) if which == "distances" else (self.areas, 3)
        if not blocks:
            return np.zeros((0, cols), np.int64), np.zeros(0)
        return np.concatenate([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks])

    def _check_name(self, name: str) -> None:
        if name in self._names:
            raise InputError(f"scene '{self.name}': two objects are named '{name}'")
        self._names.add(name)

    def _lumped_masses(self, name: str, points: np.ndarray, faces: np.ndarray, density: float, pinned=()) -> np.ndarray:
        """Each triangle's mass split equally among its corners (lumped mass), ``pinned`` local ids 0; noted
        as object ``name``'s rule (set_density makes them anew so, its start being the next particle)."""
        a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
        area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
        # the corners' shares added in np.add.at's order (first corners, then second, then third): the same sums
        corners, corner_areas = faces.T.ravel(), np.tile(area, 3)
        masses = np.bincount(corners, weights=density * corner_areas / 3.0, minlength=len(points))
        pinned = np.asarray(pinned, np.int64)
        masses[pinned] = 0.0
        self._mass_rules[name] = ("lumped", self._count, len(points), corners, corner_areas, pinned)
        return masses

    # -- objects ---------------------------------------------------------------------------------

    def add_box(self, name, center, size, angle=0.0, velocity=(0.0, 0.0), density=1.0) -> ObjectInfo:
        """A rigid box: four corner particles held by six zero-compliance distance constraints.

        We keep rigid bodies as rigid distance sets rather than shape matching: shape matching needs a
        reduction over the whole body per iteration, whereas distance constraints color and run in
        parallel with everything else, and six of them make a quad exactly rigid when converged.
        """
        w, h = float(size[0]), float(size[1])
        if w <= 0.0 or h <= 0.0:
            raise InputError(f"object '{name}': box size must be positive, got {w} x {h}")
        local = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
        points = local @ _rotation(angle).T + np.asarray(center, dtype=np.float64)
        return self.add_rigid_polygon(name, points, velocity=velocity, density=density)

    def add_rigid_polygon(self, name, points, velocity=(0.0, 0.0), density=1.0) -> ObjectInfo:
        """A rigid convex polygon (counter-clockwise): distance constraints between all corner pairs."""
        self._check_name(name)
        points = np.asarray(points, dtype=np.float64)
        _check_coordinates(points, f"object '{name}'")
        n = len(points)
        area = _polygon_area(points)
        if n < 3 or area <= 0.0:
            raise InputError(f"object '{name}': a polygon needs 3+ corners counter-clockwise with positive area")
        faces = _polygon_triangles(points, name)
        start = self._add_particles(points, density * area / n, velocity)
        self._mass_rules[name] = ("polygon", start, n, area)
        self._add_distances(start, np.stack(np.triu_indices(n, 1), axis=1), 0.0)  # every pair i < j
        obj = ObjectInfo(name, "solid", start, n, faces, _loop_segments(start, n))
        self.objects.append(obj)
        return obj

    def add_blob(self, name, center, radius, segments=12, velocity=(0.0, 0.0), density=1.0, compliance=1e-4, area_compliance=0.0) -> ObjectInfo:
        """A soft round body: a ring plus a centre particle, fan triangles with XPBD area, ring, spoke and
        skip-one distances (the skip-one edges give it bending stiffness). ``compliance`` [m/N] is that of
        the edges, ``area_compliance`` [m^2/N] that of the areas (0: incompressible)."""
        self._check_name(name)
        if radius <= 0.0 or segments < 3:
            raise InputError(f"object '{name}': a blob needs radius > 0 and segments >= 3")
        self._reserve(segments + 1, f"object '{name}' ({segments} segments)")
        unit, faces, pairs = _blob_topology(segments)
        ring = unit * radius + np.asarray(center, dtype=np.float64)
        points = np.vstack([ring, np.asarray(center, dtype=np.float64)[None, :]])
        start = self._add_particles(points, self._lumped_masses(name, points, faces, density), velocity)
        self._add_distances(start, pairs, compliance)
        self._add_areas(start, faces, area_compliance)
        self._blocks[name] = (len(self.distances) - 1, len(self.areas) - 1)
        obj = ObjectInfo(name, "solid", start, segments + 1, faces, _loop_segments(start, segments))
        self.objects.append(obj)
        return obj

    def add_strip(self, name, x0, x1, y, thickness, segments, density=1.0, compliance=1e-6, area_compliance=0.0, pin_ends=True) -> ObjectInfo:
        """A thin deformable strip: a 2 x (segments+1) grid of particles with XPBD edge distances and areas.

        With ``pin_ends`` its four end particles are fixed, so that it springs back like a drum skin.
        ``compliance`` [m/N] is that of the edges, ``area_compliance`` [m^2/N] that of the areas.
        The particles run along the bottom row left to right, then the top row right to left, which
        makes the boundary loop the particle order itself (counter-clockwise).
        """
        self._check_name(name)
        if not (x1 > x0 and thickness > 0.0 and segments >= 1):
            raise InputError(f"object '{name}': a strip needs x1 > x0, thickness > 0 and segments >= 1")
        self._reserve(2 * (segments + 1), f"object '{name}' ({segments} segments)")
        xs = np.linspace(x0, x1, segments + 1)
        bottom = np.stack([xs, np.full_like(xs, y - thickness / 2)], axis=1)
        top = np.stack([xs[::-1], np.full_like(xs, y + thickness / 2)], axis=1)
        points = np.vstack([bottom, top])
        m = segments + 1
        n = 2 * m

        faces, pairs = _strip_topology(int(segments))
        pinned = (0, m - 1, n - 1, n - m) if pin_ends else ()  # the ends of the bottom row and the top particles above them
        masses = self._lumped_masses(name, points, faces, density, pinned)
        start = self._add_particles(points, masses)
        self._add_distances(start, pairs, compliance)
        self._add_areas(start, faces, area_compliance)
        self._blocks[name] = (len(self.distances) - 1, len(self.areas) - 1)
        obj = ObjectInfo(name, "solid", start, n, faces, _loop_segments(start, n))
        self.objects.append(obj)
        return obj

    def add_strand(self, name, points, density=1.0, compliance=1e-6, pinned=(), velocity=(0.0, 0.0)) -> ObjectInfo:
        """A thin polyline with air on both sides: XPBD segment and skip-one (bending) distances.
        ``density`` is per length [kg/m]."""
        self._check_name(name)
        points = np.asarray(points, dtype=np.float64)
        n = len(points)
        if n < 2:
            raise InputError(f"object '{name}': a strand needs at least 2 points")
        seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
        masses = np.zeros(n)
        masses[:-1] += density * seg / 2
        masses[1:] += density * seg / 2
        masses[list(pinned)] = 0.0
        start = self._add_particles(points, masses, velocity)
        i = np.arange(n)
        self._add_distances(start, np.concatenate([np.stack([i[:-1], i[1:]], 1), np.stack([i[:-2], i[2:]], 1)]), compliance)
        boundary = np.stack([start + np.arange(n - 1), start + np.arange(1, n)], axis=1)
        obj = ObjectInfo(name, "strand", start, n, None, boundary, curve=np.arange(n))
        self.objects.append(obj)
        return obj

    # -- colliders -------------------------------------------------------------------------------

    def add_collider(self, name, points, closed=True, motion: Motion | None = None, pivot=None, spacing=None) -> ColliderInfo:
        """Kinematic geometry: a closed counter-clockwise polygon or an open polyline, optionally moved by
        ``motion(t) -> ((dx, dy, dz), angle)`` about ``pivot`` (default: its centroid). ``spacing`` [m]
        subdivides its edges."""
        self._check_name(name)
        points = np.asarray(points, dtype=np.float64)
        if pivot is None:
            pivot = tuple(points.mean(axis=0)) + (0.0,)
        points = _subdivide(points, spacing, closed, f"collider '{name}'", self._count, self.max_particles)
        n = len(points)
        if closed and (n < 3 or _polygon_area(points) <= 0.0):
            raise InputError(f"collider '{name}': a closed collider needs 3+ points counter-clockwise")
        start = self._add_particles(points, 0.0)
        if closed:
            boundary = _loop_segments(start, n)
            faces = _polygon_triangles(points, name)
            curve = None
        else:
            boundary = np.stack([start + np.arange(n - 1), start + np.arange(1, n)], axis=1)
            faces, curve = None, np.arange(n)
        col = ColliderInfo(name, start, n, boundary, closed, faces, curve, motion, tuple(float(p) for p in pivot))
        self.colliders.append(col)
        return col

    def set_container(self, x0, y0, x1, y1, spacing=None, name="container") -> ColliderInfo:
        """The fixed rectangle that bounds the air. ``spacing`` [m] subdivides its walls, which keeps the
        air triangles along the walls from becoming long slivers."""
        if any(c.is_container for c in self.colliders):
            raise InputError(f"scene '{self.name}': the container is set twice")
        if not (x1 > x0 and y1 > y0):
            raise InputError(f"scene '{self.name}': the container needs x1 > x0 and y1 > y0")
        self._check_name(name)
        corners = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], dtype=np.float64)
        loop = _subdivide(corners, spacing, True, f"scene '{self.name}': the container's walls", self._count, self.max_particles)
        start = self._add_particles(loop, 0.0)
        col = ColliderInfo(name, start, len(loop), _loop_segments(start, len(loop)), True, is_container=True)
        # The container is an inside-out boundary: USD shows it as its closed wall polyline.
        col.curve = np.arange(len(loop))
        self.colliders.append(col)
        return col

    def add_spin_driver(self, object_name: str, omega: float, strength: float = 0.5) -> None:
        if not any(o.name == object_name for o in self.objects):
            raise InputError(f"scene '{self.name}': no object '{object_name}' to drive")
        self.spin_drivers.append(SpinDriver(object_name, float(omega), float(strength)))

    # -- output ----------------------------------------------------------------------------------

    def arrays(self):
        """Positions (n, 3), velocities (n, 3) and inverse masses (n,) as float64 numpy arrays (z = 0 in 2D)."""
        pts = np.vstack(self._points) if self._points else np.zeros((0, 3))
        vel = np.vstack(self._velocities) if self._velocities else np.zeros((0, 3))
        inv = np.concatenate(self._inv_mass) if self._inv_mass else np.zeros(0)
        return pts, vel, inv

    def finalize(self, device=None, min_area_fraction: float = 1e-3, air_min_height: float = 0.0):
        """Tessellates the air, colors the constraints and returns the device :class:`Model`; the air's minimum
        as the settings of those names say (``params.air_minimum(values)`` gives both)."""
        build = build_model3d if self.dimension == 3 else build_model
        return build(self, device, min_area_fraction=min_area_fraction, air_min_height=air_min_height)

    # =============================================================================================
    # 3D: sheets (cloth), closed surface colliders and the air region. Used with dimension=3 only;
    # positions are (n, 3) [m]. Air tetrahedra are built where the scene says collisions can happen
    # (``add_air_layers``: prisms between layers with one triangulation, split into tets, conforming by
    # construction; ``add_air_tets``: explicit tets, checked to conform).
    # =============================================================================================

    def _require_3d(self, what: str) -> None:
        if self.dimension != 3:
            raise InputError(f"scene '{self.name}': {what} needs a 3D scene (SceneBuilder(dimension=3))")

    def points_of(self, info) -> np.ndarray:
        """The rest positions (count, 3) of an object or collider, in its local order."""
        pts, _, _ = self.arrays()
        return pts[info.start : info.start + info.count]

    def add_sheet(self, name, points, triangles, density, stretch_compliance, bend_compliance, pinned=(), velocity=(0.0, 0.0, 0.0)) -> ObjectInfo:
        """A cloth sheet: particles at ``points`` (n, 3) [m], ``triangles`` (f, 3) local ids.

        Mass: each triangle's ``density`` [kg/m^2] times its area, split among its corners. Stretch: XPBD
        distance on every edge, ``stretch_compliance`` [m/N]. Bending: XPBD distance between the two
        vertices opposite each interior edge, ``bend_compliance`` [m/N]. We chose this over dihedral or
        isometric bending because it reuses ``solve_distances`` and its coloring (no second kernel, no
        per-constraint angle bookkeeping), and the air mesh, not the bending model, is what this
        simulator tests; its known drawback is that it also stiffens in-plane shear a little.
        ``pinned``: local ids of fixed vertices (inverse mass 0).
        """
        self._require_3d("add_sheet")
        self._check_name(name)
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        tris = check_triangles(name, triangles, len(points))
        areas = triangle_areas(points, tris)
        if np.any(areas <= 0.0):
            raise InputError(f"sheet '{name}': triangle {int(np.argmin(areas))} has zero area")
        if not density > 0.0:
            raise InputError(f"sheet '{name}': density must be positive, got {density}")
        masses = np.zeros(len(points))
        for k in range(3):
            np.add.at(masses, tris[:, k], density * areas / 3.0)
        # set_density's rule: the corners' shares in np.add.at's order (first corners, then second, then third)
        self._mass_rules[name] = ("lumped", self._count, len(points), tris.T.ravel(), np.tile(areas, 3), np.asarray(list(pinned), np.int64))
        if np.any(masses <= 0.0):
            raise InputError(f"sheet '{name}': vertex {int(np.argmin(masses))} belongs to no triangle")
        pinned = np.asarray(list(pinned), dtype=np.int64)
        if len(pinned) and (pinned.min() < 0 or pinned.max() >= len(points)):
            raise InputError(f"sheet '{name}': a pinned vertex id is outside 0..{len(points) - 1}")
        masses[pinned] = 0.0
        start = self._add_particles(points, masses, velocity)
        free = masses > 0.0
        key = tris.tobytes()
        if self._sheet_topology[0] != key:  # stacked sheets share one triangulation: computed once
            edges, opposite = edges_and_bending_pairs(tris)
            # a bending pair that is also an edge (a vertex of valence 3) is left to the edge
            n = len(points)
            opposite = opposite[~np.isin(opposite[:, 0] * n + opposite[:, 1], edges[:, 0] * n + edges[:, 1])]
            self._sheet_topology = (key, edges, opposite)
        _, edges, opposite = self._sheet_topology
        self._add_distances(start, edges[free[edges].any(axis=1)], float(stretch_compliance))
        self._add_distances(start, opposite[free[opposite].any(axis=1)], float(bend_compliance))
        self._sheet_blocks[name] = (len(self.distances) - 2, len(self.distances) - 1)
        obj = ObjectInfo(name, "sheet", start, len(points), tris.astype(np.int32), np.zeros((0, 2), np.int64))
        self.objects.append(obj)
        return obj

    def add_surface_collider(self, name, points, triangles, motion: Motion | None = None, pivot=None, animation=None) -> ColliderInfo:
        """A kinematic triangle surface, closed (a body, outward winding) or open (a floor, a table top, a body
        mesh with holes; a manifold, every edge in one or two triangles): its vertices are particles of the air
        mesh with inverse mass 0, moved by ``motion(t) -> ((dx, dy, dz), rotation)`` about ``pivot``
        (default: the centroid of its vertices); see :data:`Motion`. Or, for a deforming body,
        ``animation(t)`` gives all its (count, 3) positions at time t [s] (vertex by vertex)."""
        if motion is not None and animation is not None:
            raise InputError(f"collider '{name}': a scripted motion or an animation, not both")
        self._require_3d("add_surface_collider")
        self._check_name(name)
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        tris = check_triangles(name, triangles, len(points))
        edges = np.sort(tris[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        _, counts = np.unique(edges[:, 0] * len(points) + edges[:, 1], return_counts=True)  # one key per edge (unique rows sort far slower)
        if np.any(counts > 2):
            raise InputError(f"collider '{name}': the surface is not a manifold ({int(np.sum(counts > 2))} edges in more than two triangles)")
        if pivot is None:
            pivot = points.mean(axis=0)
        start = self._add_particles(points, 0.0)
        col = ColliderInfo(name, start, len(points), np.zeros((0, 2), np.int64), True, tris.astype(np.int32), None, motion,
                           tuple(float(c) for c in pivot), animation=animation)
        self.colliders.append(col)
        return col

    def add_box_collider(self, name, center, size, segments=(1, 1, 1), motion=None) -> ColliderInfo:
        """A box [m] centred at ``center`` with ``segments`` (nx, ny, nz) grid cells along each axis."""
        return self.add_surface_collider(name, *box_surface(center, size, segments), motion=motion, pivot=center)

    def add_plane_collider(self, name, center, size, thickness, segments=(1, 1), motion=None) -> ColliderInfo:
        """A horizontal plate (a thin closed box): ``size`` (sx, sz) [m], top face at center[1] + thickness/2."""
        sx, sz = size
        return self.add_box_collider(name, center, (sx, thickness, sz), (segments[0], 1, segments[1]), motion)

    def add_sphere_collider(self, name, center, radius, segments=8, motion=None) -> ColliderInfo:
        """A sphere: an equiangular cube sphere with ``segments`` x ``segments`` cells on each of its six faces."""
        return self.add_surface_collider(name, *sphere_surface(center, radius, segments), motion=motion, pivot=center)

    def add_capsule_collider(self, name, center, radius, half_length, around=16, along=8, cap_rings=4, motion=None) -> ColliderInfo:
        """A capsule along x: a cylinder of ``half_length`` [m] either side of ``center`` capped by hemispheres."""
        return self.add_surface_collider(
            name, *capsule_surface(center, radius, half_length, around, along, cap_rings), motion=motion, pivot=center
        )

    def add_air_layers(self, layers, triangles) -> None:
        """Air between consecutive layers (lists of global vertex ids, one per layer, same local order)
        that share the local ``triangles``: one prism per triangle and gap, three tets each
        (:func:`airmesh_warp.geometry.tetrahedralize.layered_tets`)."""
        self._require_3d("add_air_layers")
        self.air_layers.append(([np.asarray(ids, dtype=np.int64) for ids in layers], np.asarray(triangles, dtype=np.int64)))

    def add_air_tets(self, tets, cut_faces=None) -> None:
        """Explicit air tetrahedra (k, 4) of global ids; ``finalize`` rejects them (InputError) unless every
        sheet or collider triangle whose corners are all air vertices is a face of the air mesh, except
        ``cut_faces`` (m, 3): triangles shown to be faces of a complete conforming mesh that these tets are
        a part of (:mod:`airmesh_warp.geometry.conforming_air`), so that no air tet crosses them."""
        self._require_3d("add_air_tets")
        self.air_tets.append(np.asarray(tets, dtype=np.int64).reshape(-1, 4))
        if cut_faces is not None:
            self.air_cut_faces.append(np.asarray(cut_faces, dtype=np.int64).reshape(-1, 3))

    def add_links(self, pairs, compliance: float) -> None:
        """XPBD distance constraints between particles of different objects or colliders, (m, 2) global ids,
        rest lengths from the positions at the start, ``compliance`` [m/N]: a sheet held by a scripted
        handle (layers_slide_3d)."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        if len(pairs) and (pairs.min() < 0 or pairs.max() >= self.num_particles):
            raise InputError(f"scene '{self.name}': a link references a particle outside 0..{self.num_particles - 1}")
        self._add_distances(0, pairs, float(compliance))
        self._link_blocks.append(len(self.distances) - 1)

    def hold_by_collider(self, collider: str, particles, what: str = "") -> None:
        """Pinned particles (global ids) that collider ``collider`` carries as it moves (airmesh_warp.held): on a
        rigid one as its own, on an animated one on their nearest triangles; a fixed one leaves them pinned."""
        particles = np.asarray(particles, dtype=np.int64).reshape(-1)
        check_held(self, collider, particles, what or f"scene '{self.name}'")
        self.held.append(Held(collider, particles))

    def add_layer_check(self, name, layers, kind="stack", triangles=None) -> LayerCheck:
        """Layers whose order the simulation checks every frame (see :class:`LayerCheck`)."""
        self._require_3d("add_layer_check")
        if kind not in ("stack", "sheets", "nested"):
            raise InputError(f"layer check '{name}': kind must be 'stack', 'sheets' or 'nested', got '{kind}'")
        if kind != "stack" and triangles is None:
            raise InputError(f"layer check '{name}': kind '{kind}' needs the layers' triangles")
        check = LayerCheck(name, kind, [np.asarray(ids, dtype=np.int64) for ids in layers],
                           None if triangles is None else np.asarray(triangles, dtype=np.int64))
        self.layer_checks.append(check)
        return check
