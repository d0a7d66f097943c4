"""What a run measures: each frame's metrics and the summary of a run."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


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
    measure_every: int = 1  # the exact intersection check ran on frames 0, N, 2N, ... and the last (1: every frame)
    frames_checked: int = 0  # frames the exact intersection check ran on
    frames_intersecting: int = 0  # frames checked that had intersecting pairs
    first_intersection: dict | None = None  # record_run: that first frame's pairs by owner (intersection_report)

    def line(self) -> str:
        return (
            f"frames={self.frames} wall_s={self.wall_s:.3f} ms_per_frame={self.ms_per_frame:.3f} "
            f"max_inverted={self.max_inverted} intersections={self.intersections} substeps={self.substeps_mean:.1f} "
            f"(max {self.substeps_max}) retries={self.retries} unresolved={self.unresolved_frames} out={self.out}"
        ) + ("" if self.measure_every == 1 else f" checked={self.frames_checked}/{self.frames + 1} (every {self.measure_every} frames)")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)
