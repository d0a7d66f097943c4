"""Three (or more) closed layers of cloth around a capsule that sways and turns: the body pushes the
layers through the air between them; nothing intersects and no layer passes another.

The layers are offset copies of the capsule's surface (the same mesh pushed out along the capsule's
normals by gap, 2 gap, ...), so that the air is layered, one prism per body triangle and gap. The body
moves a few tenths of its length and turns by a few tens of degrees: motion that the fixed air mesh
follows without remeshing (the paper limits 3D air meshes to such small relative motion).
"""

from __future__ import annotations

import math

import numpy as np

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.motion import axis_angle_quaternion, quaternion_product
from airmesh_warp.shapes import capsule_surface
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from .layers_drop_3d import dress_sheets
from ._common import layer_count, length, motion_params, sheet_params, smoothstep

PARAMS = (
    layer_count(3, "cloth layers", high=32),
    length("radius", 0.1, "capsule radius", low=1e-3),
    length("half_length", 0.15, "half length of the capsule's cylinder", low=0.0),
    Param("around", 24, "", "vertices around the capsule", low=6, high=1024),
    Param("along", 12, "", "cells along the cylinder", low=1, high=1024),
    Param("cap_rings", 6, "", "rings per hemispherical cap", low=2, high=256),
    length("gap", 0.015, "rest gap between the body and the first layer, and between layers", low=1e-5),
    *sheet_params(1e-6, "cloth density", "the cloth's edges"),
    length("sway", 0.08, "amplitude of the body's sideways motion", low=0.0),
    Param("turn", 25.0, "deg", "amplitude of the body's turn about z (half of it about y)", low=0.0, high=90.0),
    *motion_params(period=1.5, ramp=0.3),
)


def capsule_offset(points: np.ndarray, half_length: float, distance: float) -> np.ndarray:
    """Points of a capsule along x centred at the origin, pushed out along its normals by ``distance``."""
    axis = np.zeros_like(points)
    axis[:, 0] = np.clip(points[:, 0], -half_length, half_length)
    n = points - axis
    return points + distance * n / np.linalg.norm(n, axis=1, keepdims=True)


class BodyMotion:
    """Sway in x and y and a turn about z and y, faded in by a smoothstep ramp."""

    def __init__(self, p):
        self.p = p

    def __call__(self, t: float):
        p = self.p
        fade = smoothstep(t / p["ramp"]) if p["ramp"] > 0.0 else 1.0
        phase = 2.0 * math.pi * t / p["period"]
        a = fade * math.sin(phase)
        turn = math.radians(p["turn"]) * a
        q = quaternion_product(axis_angle_quaternion((0.0, 0.0, 1.0), turn), axis_angle_quaternion((0.0, 1.0, 0.0), 0.5 * turn))
        return (p["sway"] * a, 0.5 * p["sway"] * fade * math.sin(2.0 * phase), 0.0), q


def geometry(p) -> SceneBuilder:
    """The body, the layers and their layered air (build's first stage: no density, compliance or motion read here)."""
    b = SceneBuilder("cloth_on_moving_body_3d", dimension=3)
    r, h, g = p["radius"], p["half_length"], p["gap"]
    pts, tris = capsule_surface((0.0, 0.0, 0.0), r, h, p["around"], p["along"], p["cap_rings"])
    body = b.add_surface_collider("body", pts, tris, pivot=(0.0, 0.0, 0.0))
    layers = [body.indices]
    for k in range(p["layers"]):
        sheet = b.add_sheet(f"layer_{k}", capsule_offset(pts, h, (k + 1) * g), tris, 1.0, 0.0, 0.0)  # dress sets the numbers
        layers.append(sheet.indices)
    b.add_air_layers(layers, tris)
    b.add_layer_check("layers", layers, kind="nested", triangles=tris)
    return b


def dress(b: SceneBuilder, p) -> None:
    """A point's own numbers (build's second stage): the layers' density and compliances, the body's motion."""
    dress_sheets(b, p)
    b.set_motion("body", BodyMotion(p))


SCENE = SceneDef(
    name="cloth_on_moving_body_3d",
    dimension=3,
    summary="closed cloth layers around a swaying, turning capsule: no intersections, no swapped layers",
    params=PARAMS,
    geometry=geometry,
    dress=dress,
    solver_defaults={"air_friction": 0.3, "frames": 120, "substeps": 8, "damping": 1.0, "remesh_interval": 0,
                     "quality_floor": 0.0, "min_area_fraction": 0.05,
                     # the layers landing on the body under gravity at the start left a few tets inverted
                     # with 4 + 4 sweeps (measured at 12 x 6 and 24 x 12)
                     "iterations": 8, "air_passes": 12},
)
