"""Scene assembly (host side): objects, colliders and the container, then ``finalize(device)``.

A builder only records geometry and material; ``finalize`` tessellates the air, colors the
constraints and uploads everything into an immutable :class:`~airmesh_warp.model.Model`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .errors import InputError

# A scripted motion maps time [s] to (translation [m], rotation angle about +z [rad]) applied to the
# collider's rest points about its pivot.
Motion = Callable[[float], tuple[tuple[float, float, float], float]]


@dataclass
class ObjectInfo:
    """One simulated object: particles ``start:start+count`` of the solver, in local order."""

    name: str
    kind: str  # "solid" | "strand" | "sheet"
    start: int
    count: int
    faces: np.ndarray | None  # (f, 3) local triangles (solids and sheets)
    boundary: np.ndarray  # (b, 2) global segments: a solid's boundary loop, a strand's segments
    curve: np.ndarray | None = None  # local polyline of a strand

    @property
    def indices(self) -> np.ndarray:
        return np.arange(self.start, self.start + self.count)


@dataclass
class ColliderInfo:
    """Fixed or scripted geometry: kinematic particles that belong to the air mesh."""

    name: str
    start: int
    count: int
    boundary: np.ndarray  # (b, 2) global segments
    closed: bool  # a closed loop bounds a solid region (no air inside); the container is closed too
    faces: np.ndarray | None = None  # local triangles of a closed collider, for USD
    curve: np.ndarray | None = None  # local polyline of an open collider
    motion: Motion | None = None
    pivot: tuple[float, float, float] = (0.0, 0.0, 0.0)
    is_container: bool = False

    @property
    def indices(self) -> np.ndarray:
        return np.arange(self.start, self.start + self.count)


@dataclass
class SpinDriver:
    object_name: str
    omega: float  # [rad/s]
    strength: float  # fraction of the velocity error removed per substep, in (0, 1]


def _loop_segments(start: int, count: int) -> np.ndarray:
    i = np.arange(count)
    return np.stack([start + i, start + (i + 1) % count], axis=1)


def _subdivide(points: np.ndarray, spacing: float | None, closed: bool) -> np.ndarray:
    """Inserts points along each edge so that no piece is longer than ``spacing``.

    Long collider edges make fans of sliver air triangles that invert at the slightest tilt of what
    they press on; vertices at the spacing of the objects keep the air elements between them regular.
    """
    if not spacing:
        return points
    out = []
    n = len(points)
    for k in range(n if closed else n - 1):
        a, b = points[k], points[(k + 1) % n]
        pieces = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing - 1e-9)))
        out.extend(a + (b - a) * s / pieces for s in range(pieces))
    if not closed:
        out.append(points[-1])
    return np.array(out)


def _polygon_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


class SceneBuilder:
    """Collects a 2D scene. Positions are [m], masses from densities [kg/m^2], compliances [m/N]."""

    def __init__(self, name: str = "scene", dimension: int = 2):
        self.name = name
        self.dimension = dimension
        self._points: list[np.ndarray] = []
        self._velocities: list[np.ndarray] = []
        self._inv_mass: list[np.ndarray] = []
        self._count = 0
        self.objects: list[ObjectInfo] = []
        self.colliders: list[ColliderInfo] = []
        self.distances: list[tuple[int, int, float]] = []  # (i, j, compliance); rest from positions
        self.areas: list[tuple[int, int, int, float]] = []  # (i, j, k, compliance); rest from positions
        self.spin_drivers: list[SpinDriver] = []
        # Called with the Simulation after every frame: scripted parts that react to the state (a piston
        # that presses until the gaps are closed) read it here and plan their next frame.
        self.frame_hooks: list[Callable] = []

    # -- particles -------------------------------------------------------------------------------

    @property
    def num_particles(self) -> int:
        return self._count

    def _add_particles(self, points, masses, velocity=(0.0, 0.0)) -> int:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        masses = np.broadcast_to(np.asarray(masses, dtype=np.float64), (len(points),))
        if not np.all(np.isfinite(points)):
            raise InputError(f"scene '{self.name}': a particle position is not finite")
        start = self._count
        self._points.append(points)
        vel = np.zeros((len(points), 2))
        vel[:] = np.asarray(velocity, dtype=np.float64)
        self._velocities.append(vel)
        with np.errstate(divide="ignore"):
            self._inv_mass.append(np.where(masses > 0.0, 1.0 / np.maximum(masses, 1e-300), 0.0))
        self._count += len(points)
        return start

    def _check_name(self, name: str) -> None:
        if any(o.name == name for o in self.objects) or any(c.name == name for c in self.colliders):
            raise InputError(f"scene '{self.name}': two objects are named '{name}'")

    @staticmethod
    def _lumped_masses(points: np.ndarray, faces: np.ndarray, density: float) -> np.ndarray:
        """Each triangle's mass split equally among its corners (lumped mass)."""
        masses = np.zeros(len(points))
        a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
        area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
        for k in range(3):
            np.add.at(masses, faces[:, k], density * area / 3.0)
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
        n = len(points)
        area = _polygon_area(points)
        if n < 3 or area <= 0.0:
            raise InputError(f"object '{name}': a polygon needs 3+ corners counter-clockwise with positive area")
        faces = np.array([[0, k, k + 1] for k in range(1, n - 1)], dtype=np.int32)
        start = self._add_particles(points, density * area / n, velocity)
        for i in range(n):
            for j in range(i + 1, n):
                self.distances.append((start + i, start + j, 0.0))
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
        angles = 2.0 * np.pi * np.arange(segments) / segments
        ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) * radius + np.asarray(center, dtype=np.float64)
        points = np.vstack([ring, np.asarray(center, dtype=np.float64)[None, :]])
        c = segments
        faces = np.array([[k, (k + 1) % segments, c] for k in range(segments)], dtype=np.int32)
        start = self._add_particles(points, self._lumped_masses(points, faces, density), velocity)
        for k in range(segments):
            self.distances.append((start + k, start + (k + 1) % segments, compliance))
            self.distances.append((start + k, start + c, compliance))
            self.distances.append((start + k, start + (k + 2) % segments, compliance))
        for f in faces:
            self.areas.append((start + f[0], start + f[1], start + f[2], area_compliance))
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
        xs = np.linspace(x0, x1, segments + 1)
        bottom = np.stack([xs, np.full_like(xs, y - thickness / 2)], axis=1)
        top = np.stack([xs[::-1], np.full_like(xs, y + thickness / 2)], axis=1)
        points = np.vstack([bottom, top])
        m = segments + 1
        n = 2 * m

        def top_of(i):  # top particle above bottom particle i
            return n - 1 - i

        faces = []
        for i in range(segments):
            a, b, c, d = i, i + 1, top_of(i + 1), top_of(i)
            faces += [[a, b, c], [a, c, d]]
        faces = np.array(faces, dtype=np.int32)
        masses = self._lumped_masses(points, faces, density)
        if pin_ends:
            for k in (0, m - 1, top_of(0), top_of(m - 1)):
                masses[k] = 0.0
        start = self._add_particles(points, masses)
        edges = set()
        for f in faces:
            for u, v in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
                edges.add((min(u, v), max(u, v)))
        for i in range(segments - 1):  # bending: skip-one edges along both rows
            edges.add((i, i + 2))
            edges.add((min(top_of(i), top_of(i + 2)), max(top_of(i), top_of(i + 2))))
        for u, v in sorted(edges):
            self.distances.append((start + u, start + v, compliance))
        for f in faces:
            self.areas.append((start + f[0], start + f[1], start + f[2], area_compliance))
        obj = ObjectInfo(name, "solid", start, n, faces, _loop_segments(start, n))
        self.objects.append(obj)
        return obj

    def add_strand(self, name, points, density=1.0, compliance=1e-6, pinned=()) -> ObjectInfo:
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
        start = self._add_particles(points, masses)
        for i in range(n - 1):
            self.distances.append((start + i, start + i + 1, compliance))
        for i in range(n - 2):
            self.distances.append((start + i, start + i + 2, compliance))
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
        points = _subdivide(points, spacing, closed)
        n = len(points)
        if closed and (n < 3 or _polygon_area(points) <= 0.0):
            raise InputError(f"collider '{name}': a closed collider needs 3+ points counter-clockwise")
        start = self._add_particles(points, 0.0)
        if closed:
            boundary = _loop_segments(start, n)
            faces = np.array([[0, k, k + 1] for k in range(1, n - 1)], dtype=np.int32)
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
        loop = _subdivide(np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], dtype=np.float64), spacing, True)
        start = self._add_particles(loop, 0.0)
        col = ColliderInfo(name, start, len(loop), _loop_segments(start, len(loop)), True, is_container=True)
        # The container is an inside-out boundary: USD shows it as its wall polyline.
        col.curve = np.append(np.arange(len(loop)), 0)
        self.colliders.append(col)
        return col

    def add_spin_driver(self, object_name: str, omega: float, strength: float = 0.5) -> None:
        if not any(o.name == object_name for o in self.objects):
            raise InputError(f"scene '{self.name}': no object '{object_name}' to drive")
        self.spin_drivers.append(SpinDriver(object_name, float(omega), float(strength)))

    # -- output ----------------------------------------------------------------------------------

    def arrays(self):
        """Positions (n, 3), velocities (n, 3) and inverse masses (n,) as float64 numpy arrays."""
        pts = np.vstack(self._points) if self._points else np.zeros((0, 2))
        vel = np.vstack(self._velocities) if self._velocities else np.zeros((0, 2))
        z = np.zeros((len(pts), 1))
        inv = np.concatenate(self._inv_mass) if self._inv_mass else np.zeros(0)
        return np.hstack([pts, z]), np.hstack([vel, z]), inv

    def finalize(self, device=None, min_area_fraction: float = 1e-3):
        """Tessellates the air, colors the constraints and returns the device :class:`Model`."""
        from .model import build_model

        return build_model(self, device, min_area_fraction=min_area_fraction)
