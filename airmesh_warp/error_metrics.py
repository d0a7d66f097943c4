"""Error measures of a run, on the host in float64 (defined in words in docs/ERROR.md).

- trajectory error: RMS particle-position deviation from a reference run of the same scene over the same
  frames, divided by the scene's size (the container's diagonal);
- constraint error: relative violation of the hard object constraints (zero-compliance edge lengths and
  triangle areas) and of the air constraints, max and RMS, at the end of each frame;
- robustness: inverted air elements (signed area or volume <= 0), intersections by the independent check
  (segments in 2D, triangles in 3D) and, in 3D, vertices out of layer order.

The simulation itself runs in float32 (Warp kernels), so errors below about 1e-6 of the scene's size are
at the level of rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import SimulationError
from .geometry.measures import air_values, signed_double_areas


# -- the scene's scale ----------------------------------------------------------------------------


def scene_size(model) -> float:
    """The container's diagonal [m] at rest (2D), or the diagonal of the whole scene's box at rest (3D, which
    has no container): the length errors are divided by."""
    if model.dimension == 3:
        p = model.rest_positions
        return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    for c in model.colliders:
        if c.is_container:
            p = model.rest_positions[c.indices][:, :2]
            return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    p = model.rest_positions[:, :2]
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))


def dynamic_particles(model) -> np.ndarray:
    """Boolean mask of the simulated particles (inverse mass > 0): fixed and scripted ones always agree."""
    return np.asarray(model.inv_mass_np) > 0.0


# -- trajectory error -----------------------------------------------------------------------------


def trajectory_error(positions, reference, scale: float, mask: np.ndarray | None = None) -> float:
    """RMS over frames and particles of |x - x_ref|, divided by ``scale``.

    Args:
        positions: (frames, n, 3) or (n, 3) positions [m] of the run.
        reference: the same shape, the reference run's positions [m] at the same frames.
        scale: the scene's size [m] (``scene_size``).
        mask: (n,) particles to include (default all).
    """
    x = np.asarray(positions, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    if x.shape != r.shape:
        raise ValueError(f"trajectory shapes differ: {x.shape} vs {r.shape}")
    if mask is not None:
        x, r = x[..., mask, :], r[..., mask, :]
    if x.size == 0:
        return 0.0
    squared = np.sum((x - r) ** 2, axis=-1)
    return float(math.sqrt(np.mean(squared)) / scale)


# -- constraint error -----------------------------------------------------------------------------


def relative_edge_errors(x: np.ndarray, pairs: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """|l - l_rest| / l_rest per edge."""
    if len(pairs) == 0:
        return np.zeros(0)
    length = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    return np.abs(length - rest) / rest


def relative_area_errors(x: np.ndarray, tris: np.ndarray, rest_area: np.ndarray) -> np.ndarray:
    """|A - A_rest| / A_rest per object triangle (rest_area: the signed area at rest)."""
    if len(tris) == 0:
        return np.zeros(0)
    return np.abs(0.5 * signed_double_areas(x, tris) - rest_area) / np.abs(rest_area)


def air_violations(x: np.ndarray, elements: np.ndarray, rest_c: np.ndarray, c_min: np.ndarray) -> np.ndarray:
    """max(0, c_min - C) / C_rest per air element: how far each is below its minimum, relative to rest."""
    return np.maximum(c_min - air_values(x, elements), 0.0) / rest_c


def inverted_count(x: np.ndarray, elements: np.ndarray) -> int:
    """Air elements with non-positive C, in float64 (independent of the float32 device metric)."""
    return int(np.count_nonzero(air_values(x, elements) <= 0.0))


@dataclass
class HardConstraints:
    """Host copies of the hard (zero-compliance) object constraints of a model."""

    pairs: np.ndarray
    pair_rest: np.ndarray
    tris: np.ndarray
    tri_rest: np.ndarray

    @classmethod
    def of(cls, model) -> "HardConstraints":
        pairs, pair_rest = np.zeros((0, 2), np.int64), np.zeros(0)
        tris, tri_rest = np.zeros((0, 3), np.int64), np.zeros(0)
        # Compliant constraints are elastic: their stretch is the material's response, not a solver error.
        if model.distances is not None:
            hard = model.distances.compliance.numpy() == 0.0
            pairs = model.distances.elements[hard].astype(np.int64)
            pair_rest = model.distances.rest.numpy()[hard].astype(np.float64)
        if model.areas is not None:
            hard = model.areas.compliance.numpy() == 0.0
            tris = model.areas.elements[hard].astype(np.int64)
            tri_rest = model.areas.rest.numpy()[hard].astype(np.float64)
        return cls(pairs, pair_rest, tris, tri_rest)


def frame_constraint_errors(x: np.ndarray, model, hard: HardConstraints) -> dict[str, float]:
    """Constraint errors at one instant: arrays of per-constraint errors reduced to max and mean square."""
    x = np.asarray(x, dtype=np.float64)
    air = model.air
    viol = air_violations(x, air.elements.astype(np.int64), air.rest.numpy().astype(np.float64), air.c_min.numpy().astype(np.float64))
    edge = relative_edge_errors(x, hard.pairs, hard.pair_rest)
    area = relative_area_errors(x, hard.tris, hard.tri_rest)
    out = {}
    for key, e in (("edge", edge), ("area", area), ("air", viol)):
        out[f"{key}_max"] = float(e.max()) if e.size else 0.0
        out[f"{key}_ms"] = float(np.mean(e * e)) if e.size else 0.0
    out["inverted"] = inverted_count(x, air.elements.astype(np.int64))
    return out


# -- a whole recorded run -------------------------------------------------------------------------


@dataclass
class RunRecord:
    """Positions at every frame end (frame 0 included) and the per-frame errors and timings of one run."""

    positions: list[np.ndarray] = field(default_factory=list)
    frame_errors: list[dict] = field(default_factory=list)
    step_ms: list[float] = field(default_factory=list)
    remesh_ms: list[float] = field(default_factory=list)
    flips: list[int] = field(default_factory=list)
    intersections: list[int] = field(default_factory=list)
    order_violations: list[int] = field(default_factory=list)  # 3D layer checks (-1 when not run)
    device_inverted: list[int] = field(default_factory=list)
    status: str = "ok"
    scale: float = 1.0
    mask: np.ndarray | None = None

    @property
    def frames(self) -> int:
        return len(self.positions) - 1

    def trajectory(self) -> np.ndarray:
        return np.stack(self.positions)

    def summary(self) -> dict[str, float | int | str]:
        """The run's constraint and robustness figures: max over frames of the max, RMS over frames of the RMS."""
        fe = self.frame_errors[1:] or self.frame_errors
        out: dict = {"status": self.status}
        for key in ("edge", "area", "air"):
            out[f"{key}_max"] = max(e[f"{key}_max"] for e in fe)
            out[f"{key}_rms"] = math.sqrt(float(np.mean([e[f"{key}_ms"] for e in fe])))
        out["constraint_error"] = max(out["edge_max"], out["area_max"], out["air_max"])
        out["inverted"] = max(max(e["inverted"] for e in self.frame_errors), max(self.device_inverted, default=0))
        out["intersections"] = int(sum(max(i, 0) for i in self.intersections))
        out["order_violations"] = int(sum(max(i, 0) for i in self.order_violations))
        steps = self.step_ms[1:] or self.step_ms  # the first frame pays for warm-up (allocations, first launches)
        out["ms_per_frame"] = float(np.mean(steps)) if steps else float("nan")
        out["ms_per_frame_median"] = float(np.median(steps)) if steps else float("nan")
        out["remesh_ms_per_frame"] = float(np.mean(self.remesh_ms[1:] or self.remesh_ms)) if self.remesh_ms else 0.0
        out["flips"] = int(sum(self.flips))
        return out


def measure_run(sim, frames: int) -> RunRecord:
    """Steps ``sim`` (a Simulation) ``frames`` frames, recording positions and errors after each.

    A non-finite state ends the record early with status "non-finite" (the frames before it are kept).
    """
    model = sim.model
    hard = HardConstraints.of(model)
    rec = RunRecord(scale=scene_size(model), mask=dynamic_particles(model))

    def take(m) -> None:
        x = sim.positions().astype(np.float64)
        rec.positions.append(x)
        rec.frame_errors.append(frame_constraint_errors(x, model, hard))
        rec.intersections.append(m.intersections)
        rec.order_violations.append(m.order_violations)
        rec.device_inverted.append(m.inverted)

    take(sim.history[-1])
    for _ in range(frames):
        try:
            m = sim.step_frame()
        except SimulationError:
            rec.status = "non-finite"
            break
        rec.step_ms.append(m.step_ms)
        rec.remesh_ms.append(m.remesh_ms)
        rec.flips.append(m.flips)
        take(m)
    return rec


def compare(run: RunRecord, reference: RunRecord) -> dict[str, float | None]:
    """Trajectory error of ``run`` against ``reference`` over their common frames (None if the run failed)."""
    if run.status != "ok" or run.frames != reference.frames:
        return {"trajectory_error": None, "final_error": None}
    traj, ref = run.trajectory(), reference.trajectory()
    return {
        "trajectory_error": trajectory_error(traj[1:], ref[1:], reference.scale, reference.mask),
        "final_error": trajectory_error(traj[-1], ref[-1], reference.scale, reference.mask),
    }
