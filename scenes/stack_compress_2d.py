"""Thin elastic strips pinned at both ends, pressed flat by a piston, held, released.

The hard part is the squeeze: the piston goes down until the gaps under it total at most
``compress_ratio`` of their rest height, so the air triangles between layers are nearly flat, yet the
layers must keep their order and spring back once the piston withdraws.
"""

from __future__ import annotations

import numpy as np

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from ._common import compress_ratio, layer_count, length, press_params

PARAMS = (
    layer_count(6, "strips", high=200),
    compress_ratio("piston"),
    Param("segments", 24, "", "segments along each strip", low=2, high=4096),
    length("width", 1.0, "inner width of the container", low=0.01),
    length("thickness", 0.01, "strip thickness", low=1e-5),
    length("gap", 0.015, "rest gap between strips (and below the first, above the last)", low=1e-5),
    length("piston_width", 0.4, "width of the piston", low=1e-3),
    Param("compliance", 2e-5, "m/N", "XPBD compliance of the strips' edges", low=0.0),
    Param("area_compliance", 0.0, "m^2/N", "XPBD compliance of the strips' areas (0: incompressible)", low=0.0),
    Param("density", 50.0, "kg/m^2", "strip density", low=1e-6),
    *press_params("piston", wait=0.1, press_speed=0.15, hold=0.5, release_speed=0.3),
)


class Piston:
    """Presses until the measured gaps close to ``compress_ratio``, holds, withdraws to its start.

    Its motion is planned a frame ahead (``motion(t)`` is read for the substeps of the next frame) and
    re-planned after each frame from the measured gaps, through the builder's frame hook.
    """

    def __init__(self, p, layers, floor_y, rest_bottom):
        self.p = p
        self.layers = layers  # per layer: (bottom particle, top particle) of the middle column
        self.floor_y = floor_y
        self.rest_bottom = rest_bottom
        self.rest_gaps = (p["layers"] + 1) * p["gap"]
        self.phase = "wait"
        self.t0, self.y0, self.speed = 0.0, 0.0, 0.0  # offset(t) = y0 + speed * (t - t0)
        self.hold_until = None
        self.min_gaps = float("inf")

    def offset(self, t: float) -> float:
        return self.y0 + self.speed * (t - self.t0)

    def motion(self, t: float):
        # offset(t) clamped to <= 0, as min(0.0, offset) (inlined: a batch calls this per replica per substep)
        y = self.y0 + self.speed * (t - self.t0)
        return (0.0, y if y < 0.0 else 0.0, 0.0), 0.0

    def gap_total(self, x: np.ndarray) -> float:
        """Air height in the middle column: piston to floor minus the strips' own thicknesses."""
        piston = self.rest_bottom + self.offset(self.now)
        strips = sum(x[top, 1] - x[bottom, 1] for bottom, top in self.layers)
        return piston - self.floor_y - strips

    def __call__(self, sim) -> None:
        self.now = t = sim.state.time
        y = self.offset(t)
        p = self.p
        if self.phase == "wait" and t >= p["wait_time"]:
            self.phase, self.t0, self.y0, self.speed = "press", t, y, -p["press_speed"]
        elif self.phase == "press":
            gaps = self.gap_total(sim.positions())
            self.min_gaps = min(self.min_gaps, gaps)
            target = p["compress_ratio"] * self.rest_gaps
            if gaps <= target:
                self.phase, self.t0, self.y0, self.speed = "hold", t, y, 0.0
                self.hold_until = t + p["hold_time"]
            else:
                # Planned a frame ahead, a constant speed would overshoot by up to speed * frame time, far
                # beyond a small target: near it, cover at most half of what is left to (half) the target.
                left = gaps - 0.5 * target
                self.t0, self.y0 = t, y
                self.speed = -min(p["press_speed"], 0.5 * left * p["fps"])
        elif self.phase == "hold":
            self.min_gaps = min(self.min_gaps, self.gap_total(sim.positions()))
            if t >= self.hold_until:
                self.phase, self.t0, self.y0, self.speed = "release", t, y, p["release_speed"]
        elif self.phase == "release" and y >= 0.0:
            self.phase, self.t0, self.y0, self.speed = "done", t, 0.0, 0.0


def build(p) -> SceneBuilder:
    b = SceneBuilder("stack_compress_2d")
    w, t, g, n, segs = p["width"], p["thickness"], p["gap"], p["layers"], p["segments"]
    clearance = 0.02 * w
    middle = []
    for k in range(n):
        y = g + t / 2 + k * (t + g)
        strip = b.add_strip(f"layer_{k}", clearance, w - clearance, y, t, segs, density=p["density"],
                            compliance=p["compliance"], area_compliance=p["area_compliance"])
        i = segs // 2  # bottom row runs left to right, the top row back: top of i is 2*(segs+1)-1-i
        middle.append((strip.start + i, strip.start + 2 * (segs + 1) - 1 - i))
    start = n * (t + g) + g  # the piston's lower face starts one gap above the top layer
    piston = Piston(p, middle, 0.0, start)
    x0 = (w - p["piston_width"]) / 2
    height = 0.1 * w
    corners = [(x0, start), (x0 + p["piston_width"], start), (x0 + p["piston_width"], start + height), (x0, start + height)]
    # the piston's face gets vertices at the strips' spacing, so the air between them stays regular
    b.add_collider("piston", corners, motion=piston.motion, spacing=(w - 2 * clearance) / segs)
    b.set_container(0.0, 0.0, w, start + height + 0.05 * w, spacing=0.1 * w)
    b.frame_hooks.append(piston)
    return b


SCENE = SceneDef(
    name="stack_compress_2d",
    dimension=2,
    summary="elastic strips pressed flat by a piston, held, released: order kept, layers spring back",
    params=PARAMS,
    build=build,
    solver_defaults={"frames": 200, "gravity": 0.0, "damping": 2.0, "substeps": 10, "iterations": 4},
)
