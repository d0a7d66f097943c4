"""A scene run end to end: build, tessellate, then per frame solve, remesh, measure, record."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any, Callable

import numpy as np
import warp as wp

from .errors import SimulationError
from .geometry.intersections import count_segment_intersections
from .geometry.intersections3d import TriangleIntersectionChecker
from .kernels import metrics as mk
from .kernels import metrics3d as mk3
from .model import Model, apply_air_flips, recolor, restore_air
from .remesh3d import TetRemesher, apply_tet_remesh, set_air_tets
from .geometry.predicates import orient2d_many
from .geometry.predicates3d import orient3d_np
from .scene import SceneDef
from .solver import AIR_CONTACT_FACTOR, Solver, SolverSettings


@dataclass
class FrameMetrics:
    frame: int
    inverted: int  # air elements with signed area <= 0 at the end of the frame
    min_quality: float
    max_air_violation: float  # largest (c_min - C) / C_rest
    max_distance_error: float  # largest relative edge-length error of object constraints
    intersections: int  # by the independent segment check (-1 when not run)
    flips: int
    remesh_ms: float
    step_ms: float
    order_violations: int = -1  # 3D: vertices out of layer order (-1 when not run)
    substeps: int = 0  # substeps the frame took (its last attempt)
    retries: int = 0  # how often the frame was redone with twice the substeps (adaptive_substeps)
    unresolved: bool = False  # it ended with more inverted air elements than it began with, at max_substeps


@dataclass
class RunSummary:
    scene: str
    device: str
    solver: str
    frames: int
    wall_s: float
    ms_per_frame: float
    max_inverted: int
    intersections: int
    flips: int
    min_quality: float
    remesh_ms_per_frame: float
    out: str | None = None
    status: str = "ok"
    order_violations: int = 0  # 3D: summed over frames
    failed_frame: int | None = None
    error: str | None = None
    substeps_mean: float = 0.0  # substeps per frame, over the frames
    substeps_max: int = 0
    retries: int = 0  # frames redone, summed over the frames (each retry doubles that frame's substeps)
    unresolved_frames: int = 0  # frames that still ended with new inverted air elements at max_substeps

    def line(self) -> str:
        return (
            f"frames={self.frames} wall_s={self.wall_s:.3f} ms_per_frame={self.ms_per_frame:.3f} "
            f"max_inverted={self.max_inverted} intersections={self.intersections} substeps={self.substeps_mean:.1f} "
            f"(max {self.substeps_max}) retries={self.retries} unresolved={self.unresolved_frames} out={self.out}"
        )

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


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
    for o in model.objects:
        s = 0.0
        if o.kind == "solid" and model.dimension == 2 and len(o.boundary):
            a, b = x[o.boundary[:, 0], :2], x[o.boundary[:, 1], :2]
            area = 0.5 * abs(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
            s = 2.0 * area / max(np.linalg.norm(b - a, axis=1).sum(), 1e-30)
        elif o.kind == "solid" and o.faces is not None and len(o.faces):
            f = x[o.start + np.asarray(o.faces)]
            cross = np.cross(f[:, 1] - f[:, 0], f[:, 2] - f[:, 0])
            volume = abs(np.einsum("ij,ij->i", f[:, 0], cross).sum()) / 6.0
            s = 3.0 * volume / max(0.5 * np.linalg.norm(cross, axis=1).sum(), 1e-30)
        size[o.start : o.start + o.count] = s
    return size


def substep_bound(model: Model, solver: Solver, state, frame_dt: float, sizes, bound_v, bound, low: int, high: int) -> int:
    """The substeps the coming frame needs, between low and high: the largest over the air elements of
    kernels/metrics.py ``substeps_for`` (how fast the element closes against the largest of its height, its
    height at rest and its objects' size, unless it is pressed; its vertices' relative speed against its
    objects' size), scripted colliders at their mean speed over the frame (one kernel, an atomic max, one int
    read back). ``sizes``: particle_sizes on the device; ``bound_v`` (n vec3), ``bound`` (1 int): scratch."""
    v = solver.frame_velocities(state, frame_dt, bound_v)
    bound.zero_()
    kernel = mk3.required_substeps_tets if model.dimension == 3 else mk.required_substeps_triangles
    air = model.air
    inputs = [air.elements_wp, air.rest, air.c_min, AIR_CONTACT_FACTOR, state.x, v, sizes, frame_dt, SUBSTEP_TRAVEL]
    wp.launch(kernel, dim=air.count, inputs=inputs, outputs=[bound], device=model.device)
    return int(min(max(int(bound.numpy()[0]), low), high))


def solver_settings(values: dict[str, Any]) -> SolverSettings:
    """The solver's settings from resolved parameters."""
    return SolverSettings(
        mode=values["solver"], iterations=values["iterations"], relaxation=values["relaxation"],
        gravity=values["gravity"], damping=values["damping"], air_passes=values["air_passes"],
        air_friction=values["air_friction"], collider_friction=values["collider_friction"], contact_mass_ratio=values["contact_mass_ratio"],
        deterministic=values["deterministic"],
        object_min_area=values["object_min_area"],
    )


class Simulation:
    """Builds ``scene`` with ``values`` (resolved parameters) on ``device`` and steps it frame by frame.

    Example::

        sim = Simulation(BUILTIN["pile_2d"], BUILTIN["pile_2d"].resolve({"bodies": 5}), device="cpu")
        for _ in range(10):
            sim.step_frame()
        print(sim.positions()[:3], sim.history[-1])
    """

    def __init__(self, scene: SceneDef, values: dict[str, Any], device=None, model: Model | None = None):
        """``model``: one built before from the same scene and scene parameters (benchmarks reuse one across
        solver settings, since building is the slow part); it is used as it is, so it must not be remeshed."""
        self.scene = scene
        self.values = values
        builder = scene.builder(values)
        self.frame_hooks = list(builder.frame_hooks)
        self.model: Model = model or builder.finalize(device, min_area_fraction=values["min_area_fraction"])
        self.device = self.model.device
        self.solver = Solver(self.model, solver_settings(values))
        self.state = self.model.state()
        self.frame = 0
        self.substeps = values["substeps"]  # the fewest a frame takes (its count while adaptive_substeps is off)
        self.adaptive = bool(values["adaptive_substeps"])
        self.max_substeps = max(values["max_substeps"], self.substeps)
        self.frame_dt = 1.0 / values["fps"]
        self.dt = self.frame_dt / self.substeps  # the last frame's substep
        self.remesh_interval = values["remesh_interval"]
        self.remesh_lookahead = values["remesh_lookahead"]  # substeps
        self.quality_floor = values["quality_floor"]
        self.remesher = None
        if self.model.dimension == 3 and (self.remesh_interval > 0 or self.quality_floor > 0.0):
            # flips of air tets; the cloth and collider triangles stay air faces
            self.remesher = TetRemesher(self.model.air.elements, self.model.check_triangles, self.device,
                                        flip_quality=values["flip_quality"], flip_hysteresis=values["flip_hysteresis"])
            self.solver.air_recolored()
        elif self.remesh_interval > 0 or self.quality_floor > 0.0:
            from .remesh import Remesher

            self.remesher = Remesher(
                self.model.air.elements, self.model.constrained_edges, self.device,
                flip_quality=values["flip_quality"], flip_hysteresis=values["flip_hysteresis"],
            )
        n_air = self.model.air.count
        self.air_quality = wp.zeros(n_air, dtype=wp.float32, device=self.device)
        self._fm = wp.zeros(3, dtype=wp.float32, device=self.device)
        self._im = wp.zeros(3, dtype=wp.int32, device=self.device)
        if self.adaptive:
            self._sizes = wp.array(particle_sizes(self.model), dtype=wp.float32, device=self.device)
            self._bound_v = wp.zeros(self.model.num_particles, dtype=wp.vec3, device=self.device)
            self._bound = wp.zeros(1, dtype=wp.int32, device=self.device)
            self._saved = (wp.empty_like(self.state.x), wp.empty_like(self.state.v))  # the frame's start, for a redo
        self._start_air = None  # the air before this frame's first flip (to redo the frame)
        self._carry, self._calm = 0, 0  # substeps lent by the last redone frame (CARRY_FRAMES)
        self.check_intersections = bool(values["check_intersections"])
        self._checker = None  # the 3D TriangleIntersectionChecker, built at the first check
        self.topology_changed = True  # frame 0 writes the topology
        self.history: list[FrameMetrics] = [self.measure(flips=0, remesh_ms=0.0, step_ms=0.0)]
        if self.check_intersections:
            self.history[0].intersections = self.count_intersections()
            self.history[0].order_violations = self.count_order_violations()

    # -- stepping --------------------------------------------------------------------------------

    def positions(self) -> np.ndarray:
        """(n, 3) particle positions [m] in solver order: a host copy (on the CPU ``numpy()`` is a view that
        the next step would overwrite)."""
        return self.state.x.numpy().copy()

    def step_frame(self) -> FrameMetrics:
        """Advances one frame, measures it and returns its metrics.

        With ``adaptive_substeps`` the frame takes the substeps its motion needs (``required_substeps``), and
        a frame that ends with more inverted air elements than it began with (exact signs) is redone from its
        start at twice the substeps, up to ``max_substeps``; one still inverted there is kept and marked
        ``unresolved``. Raises SimulationError when the state went non-finite (the state is then not recorded).
        """
        t0 = time.perf_counter()
        n = self.substeps
        start = None
        if self.adaptive:
            n = max(self.required_substeps(), min(self._carry, self.max_substeps))
            saved_x, saved_v = self._saved
            wp.copy(saved_x, self.state.x)
            wp.copy(saved_v, self.state.v)
            start = (saved_x, saved_v, self.state.time, self.history[-1].inverted)
            self._start_air = None
        retries = 0
        while True:
            m = self._advance_frame(n)
            if start is None or m.inverted <= start[3] or self._bad_particle != int(mk.NO_PARTICLE):
                break
            if n >= self.max_substeps:
                m.unresolved = True
                break
            self._restore(start)
            n, retries = min(2 * n, self.max_substeps), retries + 1
        self._start_air = None
        if retries:
            self._carry, self._calm = n, 0
        elif self._carry:
            self._calm += 1
            if self._calm >= CARRY_FRAMES:
                self._carry, self._calm = self._carry // 2, 0
        wp.synchronize_device(self.device)
        m.step_ms = (time.perf_counter() - t0) * 1e3
        m.substeps, m.retries = n, retries
        self.frame += 1
        m.frame = self.frame
        self._check_finite()
        if self.check_intersections:
            m.intersections = self.count_intersections()
            m.order_violations = self.count_order_violations()
        self.history.append(m)
        for hook in self.frame_hooks:
            hook(self)
        return m

    def required_substeps(self) -> int:
        """The substeps the coming frame needs (``substep_bound``), between ``substeps`` and ``max_substeps``."""
        return substep_bound(self.model, self.solver, self.state, self.frame_dt, self._sizes, self._bound_v, self._bound,
                             self.substeps, self.max_substeps)

    def _advance_frame(self, n: int) -> FrameMetrics:
        """n substeps (remeshing as configured), then the frame's metrics (step_ms, frame not set)."""
        self.dt = self.frame_dt / n
        flips, remesh_ms = 0, 0.0
        self.solver.set_kinematics(self.state.time, self.dt, n)
        chunk = self.remesh_interval if self.remesher is not None and self.remesh_interval > 0 else n
        done = 0
        while done < n:
            k = min(chunk, n - done)
            self.solver.advance(self.state, self.dt, k, first=done)
            done += k
            if self.remesher is not None and self.remesh_interval > 0:
                f, ms = self.remesh()
                flips += f
                remesh_ms += ms
        m = self.measure(flips, remesh_ms, 0.0)
        if self.remesher is not None and self.quality_floor > 0.0 and m.min_quality < self.quality_floor:
            f, ms = self.remesh()
            if f:
                flips += f
                remesh_ms += ms
                m = self.measure(flips, remesh_ms, 0.0)
        return m

    def _restore(self, start) -> None:
        """Back to the frame's start: positions, velocities, time, and the air topology if the frame flipped."""
        x, v, t, _ = start
        self.state.x.assign(x)
        self.state.v.assign(v)
        self.state.time = t
        if self._start_air is not None:
            elements = self._start_air[0]
            if self.model.dimension == 3:
                elements, rest, fraction, colors, _ = self._start_air
                set_air_tets(self.model.air, elements, rest, fraction, colors)
                self.remesher.set_tets(elements)
            else:
                restore_air(self.model.air, *self._start_air)
                self.remesher.set_triangles(elements)
            self.solver.topology_changed()
            self.topology_changed = True
            self._start_air = None

    def remesh(self) -> tuple[int, float]:
        """Flips air edges (3D: faces and edges of air tets) where quality dropped; rewrites the air
        constraints and their coloring."""
        if self.model.dimension == 3:
            return self._remesh_tets()
        result = self.remesher.remesh(self.state.x, self.state.v, self.remesh_lookahead * self.dt, measure_quality=False)
        if result.flips == 0:
            return 0, result.milliseconds
        t0 = time.perf_counter()
        air = self.model.air
        if self.adaptive and self._start_air is None:  # the frame's first flip: keep what a redo puts back
            self._start_air = (air.elements, air.rest.numpy().copy(), air.min_fraction, air.colors, list(air.offsets))
        tris = self.remesher.triangles.astype(np.int32)
        apply_air_flips(air, tris, result.flip_pairs, result.changed_triangles, self.state.x.numpy())
        recolor(air, self.model.num_particles, self.device, changed=result.changed_triangles)
        self.solver.topology_changed()
        self.topology_changed = True
        return result.flips, result.milliseconds + (time.perf_counter() - t0) * 1e3

    def _remesh_tets(self) -> tuple[int, float]:
        air = self.model.air
        result = self.remesher.remesh(self.state.x, air.rest.numpy(), air.min_fraction, self.state.v, self.remesh_lookahead * self.dt)
        if result.flips == 0:
            return 0, result.milliseconds
        t0 = time.perf_counter()
        if self.adaptive and self._start_air is None:  # the frame's first flip: keep what a redo puts back
            self._start_air = (air.elements, air.rest.numpy().copy(), air.min_fraction, air.colors, list(air.offsets))
        apply_tet_remesh(air, result, self.model.num_particles)
        self.solver.topology_changed()
        self.topology_changed = True
        return result.flips, result.milliseconds + (time.perf_counter() - t0) * 1e3

    # -- measuring -------------------------------------------------------------------------------

    def measure(self, flips: int, remesh_ms: float, step_ms: float) -> FrameMetrics:
        m, dev = self.model, self.device
        if self.air_quality.shape[0] != m.air.count:  # 3D flips change the number of air tets
            self.air_quality = wp.zeros(m.air.count, dtype=wp.float32, device=dev)
        wp.launch(mk.reset_metrics, dim=1, inputs=[], outputs=[self._fm, self._im], device=dev)
        wp.launch(
            mk3.measure_air_tets if m.dimension == 3 else mk.measure_air_triangles, dim=m.air.count,
            inputs=[m.air.elements_wp, m.air.rest, m.air.c_min, self.state.x],
            outputs=[self.air_quality, self._fm, self._im], device=dev,
        )
        if m.distances is not None:
            wp.launch(mk.measure_distances, dim=m.distances.count, inputs=[m.distances.elements_wp, m.distances.rest, self.state.x], outputs=[self._fm], device=dev)
        wp.launch(mk.find_non_finite, dim=m.num_particles, inputs=[self.state.x, self.state.v], outputs=[self._im], device=dev)
        fm, im = self._fm.numpy(), self._im.numpy()
        self._bad_particle = int(im[1])
        inverted = self.exact_inverted() if im[2] > 0 and self._bad_particle == int(mk.NO_PARTICLE) else int(im[0])
        return FrameMetrics(self.frame, inverted, float(fm[0]), float(fm[1]), float(fm[2]), -1, flips, remesh_ms, step_ms)

    def exact_inverted(self) -> int:
        """Air elements whose exact signed area / volume is <= 0 (predicates.py / predicates3d.py: a float64
        filter, exact arithmetic where it cannot decide) at the current float32 positions. ``measure`` calls it
        only when its float32 filter left an element undecided (kernels/metrics.py SIGN_FILTER)."""
        p = self.positions().astype(np.float64)
        e = self.model.air.elements
        if self.model.dimension == 3:
            signs = orient3d_np(p[e[:, 0]], p[e[:, 1]], p[e[:, 2]], p[e[:, 3]])
        else:
            signs = orient2d_many(p[e[:, 0], :2], p[e[:, 1], :2], p[e[:, 2], :2])
        return int(np.count_nonzero(signs <= 0))

    def _check_finite(self) -> None:
        if self._bad_particle != int(mk.NO_PARTICLE):
            i = self._bad_particle
            owner = self.owner_of_particle(i)
            raise SimulationError(f"the state became non-finite at frame {self.frame} (first bad particle {i}, of '{owner}')", self.frame)

    def owner_of_particle(self, i: int) -> str:
        for o in list(self.model.objects) + list(self.model.colliders):
            if o.start <= i < o.start + o.count:
                return o.name
        return "?"

    def count_intersections(self, positions: np.ndarray | None = None) -> int:
        """Intersecting boundary-segment pairs by the exact check that ignores the air mesh."""
        m = self.model
        if m.dimension == 3:
            # built once (device buffers, BVH refitted per call); the solver's device positions by default
            if self._checker is None or self._checker.triangles is not m.check_triangles:
                self._checker = TriangleIntersectionChecker(m.check_triangles, m.check_triangle_owner, device=self.device)
            return self._checker.count_intersections(self.state.x if positions is None else positions)
        p = self.positions() if positions is None else positions
        return count_segment_intersections(p, m.check_segments, m.check_owner, m.thin_owners)

    def count_order_violations(self, positions: np.ndarray | None = None) -> int:
        """3D: vertices out of layer order over the scene's layer checks (0 in 2D, where there are none)."""
        if self.model.dimension != 3 or not self.model.layer_checks:
            return 0
        from .model3d import layer_order_violations_3d

        return layer_order_violations_3d(self.model, self.positions() if positions is None else positions)

    # -- the whole run ---------------------------------------------------------------------------

    def run(self, frames: int, on_frame: Callable[["Simulation", FrameMetrics], None] | None = None) -> RunSummary:
        """Steps ``frames`` frames, calling ``on_frame`` after each (and once for frame 0)."""
        t0 = time.perf_counter()
        if on_frame:
            on_frame(self, self.history[0])
        for _ in range(frames):
            m = self.step_frame()
            if on_frame:
                on_frame(self, m)
        return self.summary(time.perf_counter() - t0)

    def summary(self, wall_s: float, out: str | None = None, status: str = "ok") -> RunSummary:
        h = self.history[1:] or self.history
        steps = [m.step_ms for m in h]
        return RunSummary(
            scene=self.scene.name,
            device=str(self.device),
            solver=self.values["solver"],
            frames=len(self.history) - 1,
            wall_s=wall_s,
            ms_per_frame=float(np.mean(steps)) if steps else 0.0,
            max_inverted=max(m.inverted for m in self.history),
            intersections=sum(max(m.intersections, 0) for m in self.history),
            flips=sum(m.flips for m in self.history),
            min_quality=min(m.min_quality for m in self.history),
            remesh_ms_per_frame=float(np.mean([m.remesh_ms for m in h])) if h else 0.0,
            out=out,
            status=status,
            order_violations=sum(max(m.order_violations, 0) for m in self.history),
            substeps_mean=float(np.mean([m.substeps for m in h])) if h else 0.0,
            substeps_max=max(m.substeps for m in h) if h else 0,
            retries=sum(m.retries for m in self.history),
            unresolved_frames=sum(m.unresolved for m in self.history),
        )
