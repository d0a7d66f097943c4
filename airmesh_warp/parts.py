"""The parts of a scene that a builder records and a Model keeps: objects, colliders, layer checks, spin
drivers (plain records, so that the model modules need not import the builder)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .motion import Motion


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
    # 3D: a deforming collider (a baked, skinned body): animation(t) -> its (count, 3) positions at time t [s]
    animation: Callable[[float], np.ndarray] | None = None

    @property
    def indices(self) -> np.ndarray:
        return np.arange(self.start, self.start + self.count)


@dataclass
class LayerCheck:
    """3D: layers that must keep their order (global vertex ids per layer, innermost/lowest first).

    ``kind = "stack"``: sheets with one grid, layer k above layer k-1 in y at every vertex (vertical
    probes, :func:`airmesh_warp.geometry.intersections3d.layer_order_violations`); for flat stacks.
    ``kind = "sheets"``: open sheets with the same local ``triangles`` that may slide along each other
    (draped cloth): every vertex of layer k stays on the side of layer k-1's surface where it started.
    ``kind = "nested"``: closed surfaces with the same local ``triangles``, every vertex of layer k-1
    inside the surface of layer k.
    """

    name: str
    kind: str
    layers: list[np.ndarray]
    triangles: np.ndarray | None = None
    sides: list[np.ndarray] | None = None  # "sheets": the side of layer k-1 each vertex of layer k starts on (model3d)
    device_meshes: object = None  # "sheets" / "nested": model3d._LayerMeshes, the surfaces kept on the device


@dataclass
class SpinDriver:
    object_name: str
    omega: float  # [rad/s]
    strength: float  # fraction of the velocity error removed per substep, in (0, 1]
