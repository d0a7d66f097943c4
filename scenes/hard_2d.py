"""2D scenes for the hard-case catalogue (``airmesh_warp.tools.hard_cases``) where the built-in ones don't fit.

Each is a :class:`SceneDef` like the built-in scenes; none is registered in ``scenes/__init__.py``
(``SCENES`` below lists them for whoever wants to).

- ``squeeze_2d``: stack_compress_2d with a piston that slows down near its target (total compression).
- ``shot_2d``: a box shot at a wall, optionally at a second box resting against it (fast impact).
- ``mass_stack_2d``: a column of boxes whose densities alternate by a ratio (1:1000).
- ``layers_2d``: free (unpinned) strips dropped on each other under gravity, then pressed by a piston.
- ``strands_2d``: two horizontal strands pinned at their ends, one above the other (entangled start).
- ``random_2d``: random non-overlapping boxes, blobs, polygons and strands with random velocities.
"""

from __future__ import annotations

import math

import numpy as np

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.errors import InputError
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from . import stack_compress_2d
from ._common import layer_count, length, press_hold_release

# -- total compression -----------------------------------------------------------------------------


class ApproachingPiston(stack_compress_2d.Piston):
    """stack_compress_2d's piston, but slowing down as it nears the target: each frame it covers at
    most half of what is left to the target gap total, and it holds once the gaps stop closing (2 %
    over 30 frames) even short of the target (``stalled``). At a fixed press speed, a piston planned one
    frame ahead overshoots by up to press_speed / fps (2.5 mm at the defaults, 2.4 % of the rest gaps),
    so it cannot stop at 1e-4 of the rest gaps without driving into the incompressible strips."""

    def __call__(self, sim) -> None:
        if self.phase != "press":
            return super().__call__(sim)
        self.now = t = sim.state.time
        y = self.offset(t)
        gaps = self.gap_total(sim.positions())
        self.min_gaps = min(self.min_gaps, gaps)
        target = self.p["compress_ratio"] * self.rest_gaps
        self.recent = (getattr(self, "recent", []) + [gaps])[-30:]
        # Stalled: the gaps shrank by less than 2 % over the last 30 frames; the strips give instead.
        self.stalled = len(self.recent) == 30 and self.recent[-1] > 0.98 * self.recent[0]
        if gaps <= target or self.stalled:
            self.phase, self.t0, self.y0, self.speed = "hold", t, y, 0.0
            self.hold_until = t + self.p["hold_time"]
        else:
            self.t0, self.y0 = t, y
            self.speed = -min(self.p["press_speed"], 0.5 * (gaps - target) / sim.frame_dt)


def _build_squeeze(p) -> SceneBuilder:
    b = stack_compress_2d.SCENE.build(p)
    old = next(h for h in b.frame_hooks if isinstance(h, stack_compress_2d.Piston))
    piston = ApproachingPiston(p, old.layers, old.floor_y, old.rest_bottom)
    next(c for c in b.colliders if c.name == "piston").motion = piston.motion
    b.frame_hooks = [piston]
    b.name = "squeeze_2d"
    return b


SQUEEZE = SceneDef(
    name="squeeze_2d",
    dimension=2,
    summary="stack_compress_2d with a piston that slows down near the target: total compression",
    params=stack_compress_2d.PARAMS,
    build=_build_squeeze,
    solver_defaults={**stack_compress_2d.SCENE.solver_defaults, "frames": 300},
)

# -- fast impact -----------------------------------------------------------------------------------


def _build_shot(p) -> SceneBuilder:
    b = SceneBuilder("shot_2d")
    w, h, s = p["width"], p["height"], p["size"]
    y = h / 2
    b.add_box("bullet", (0.2 * w, y), (s, s), velocity=(p["speed"], 0.0), density=p["density"])
    if p["target"]:
        # A second box sitting one gap in front of the wall: the bullet hits it, it hits the wall.
        b.add_box("target", (w - 0.55 * s - p["gap"], y), (s, s), density=p["density"])
    b.set_container(0.0, 0.0, w, h, spacing=p["wall_spacing"])
    return b


SHOT = SceneDef(
    name="shot_2d",
    dimension=2,
    summary="a box shot at a wall (or at a second box in front of it) at a given speed",
    params=(
        Param("speed", 50.0, "m/s", "initial speed of the bullet box towards +x"),
        Param("target", True, "", "put a second box in front of the wall"),
        length("width", 1.0, "inner width of the container", low=0.05),
        length("height", 0.4, "inner height of the container", low=0.05),
        length("size", 0.1, "side of the boxes", low=1e-3),
        length("gap", 0.02, "gap between the target box and the wall", low=1e-4),
        length("wall_spacing", 0.05, "wall vertex spacing", low=1e-3),
        Param("density", 100.0, "kg/m^2", "box density", low=1e-6),
    ),
    build=_build_shot,
    solver_defaults={"frames": 60, "gravity": 0.0, "damping": 0.0},
)

# -- mass ratios -----------------------------------------------------------------------------------


def _build_mass_stack(p) -> SceneBuilder:
    b = SceneBuilder("mass_stack_2d")
    n, s, g = p["boxes"], p["size"], p["gap"]
    w = 3.0 * s
    for k in range(n):
        # heavy boxes on top of light ones when heavy_on_top: the hardest order for PBD
        heavy = (k % 2 == 1) == bool(p["heavy_on_top"])
        density = p["density"] * (p["ratio"] if heavy else 1.0)
        b.add_box(f"box_{k}", (w / 2, g + s / 2 + k * (s + g)), (s, s), density=density)
    b.set_container(0.0, 0.0, w, n * (s + g) + 2 * s, spacing=0.5 * s)
    return b


MASS_STACK = SceneDef(
    name="mass_stack_2d",
    dimension=2,
    summary="a column of boxes whose densities alternate by a ratio (1:1000), resting under gravity",
    params=(
        Param("boxes", 6, "", "number of boxes", low=1, high=1000),
        Param("ratio", 1000.0, "", "density ratio heavy : light", low=1e-6),
        Param("heavy_on_top", True, "", "heavy boxes above light ones (else below)"),
        length("size", 0.1, "side of the boxes", low=1e-3),
        length("gap", 0.01, "initial gap between boxes", low=1e-5),
        Param("density", 10.0, "kg/m^2", "density of the light boxes", low=1e-9),
    ),
    build=_build_mass_stack,
    solver_defaults={"frames": 120, "damping": 1.0},
)

# -- many layers -----------------------------------------------------------------------------------


class _Press:
    """A piston that comes down by ``stroke`` after ``wait``, holds, and goes back (scripted in time)."""

    def __init__(self, p, stroke):
        self.p, self.stroke = p, stroke

    def motion(self, t):
        p = self.p
        f = press_hold_release(t, p["wait_time"], p["press_time"], p["hold_time"], p["press_time"])
        return (0.0, -self.stroke * f, 0.0), 0.0


def _build_layers(p) -> SceneBuilder:
    b = SceneBuilder("layers_2d")
    w, t, g, n, segs = p["width"], p["thickness"], p["gap"], p["layers"], p["segments"]
    clearance = 0.02 * w
    for k in range(n):
        y = g + t / 2 + k * (t + g)
        b.add_strip(f"layer_{k}", clearance, w - clearance, y, t, segs, density=p["density"],
                    compliance=p["compliance"], pin_ends=False)
    top = n * (t + g) + g
    # Under gravity the free strips settle to about n * t; the piston goes down to press_to of that.
    settled = n * t
    stroke = top - settled * (1.0 + p["press_to"])
    press = _Press(p, max(stroke, 0.0))
    x0 = 0.25 * w
    height = 0.1 * w
    corners = [(x0, top), (w - x0, top), (w - x0, top + height), (x0, top + height)]
    b.add_collider("piston", corners, motion=press.motion, spacing=(w - 2 * clearance) / segs)
    b.set_container(0.0, 0.0, w, top + height + 0.05 * w, spacing=0.1 * w)
    return b


LAYERS = SceneDef(
    name="layers_2d",
    dimension=2,
    summary="many free strips dropped on each other under gravity, then pressed by a piston",
    params=(
        layer_count(50, "strips", high=1000),
        Param("segments", 16, "", "segments along each strip", low=2, high=4096),
        length("width", 1.0, "inner width of the container", low=0.01),
        length("thickness", 0.004, "strip thickness", low=1e-5),
        length("gap", 0.006, "initial gap between strips", low=1e-5),
        Param("compliance", 1e-5, "m/N", "XPBD compliance of the strips' edges", low=0.0),
        Param("density", 50.0, "kg/m^2", "strip density", low=1e-6),
        Param("press_to", 0.1, "", "the piston stops this fraction of the settled stack height above it", low=0.0),
        Param("wait_time", 0.5, "s", "time before the piston starts (the strips fall meanwhile)", low=0.0),
        Param("press_time", 0.5, "s", "duration of the press (and of the release)", low=1e-3),
        Param("hold_time", 0.5, "s", "time the piston holds", low=0.0),
    ),
    build=_build_layers,
    solver_defaults={"frames": 150, "damping": 2.0, "substeps": 10},
)

# -- entangled start -------------------------------------------------------------------------------


def _build_strands(p) -> SceneBuilder:
    b = SceneBuilder("strands_2d")
    w, n = p["width"], p["points"]
    xs = np.linspace(0.1 * w, 0.9 * w, n)
    for k, y in enumerate((0.5 * w - p["separation"] / 2, 0.5 * w + p["separation"] / 2)):
        pts = np.stack([xs, np.full(n, y)], axis=1)
        b.add_strand(f"strand_{k}", pts, density=p["density"], compliance=p["compliance"], pinned=(0, n - 1))
    b.set_container(0.0, 0.0, w, w, spacing=0.1 * w)
    return b


STRANDS = SceneDef(
    name="strands_2d",
    dimension=2,
    summary="two strands pinned at their ends, one above the other (for the untangling case)",
    params=(
        Param("points", 21, "", "points per strand", low=3, high=10000),
        length("width", 1.0, "side of the square container", low=0.01),
        length("separation", 0.1, "vertical distance between the strands", low=1e-4),
        Param("compliance", 1e-6, "m/N", "XPBD compliance of the strands", low=0.0),
        Param("density", 1.0, "kg/m", "strand density per length", low=1e-9),
    ),
    build=_build_strands,
    solver_defaults={"frames": 120, "gravity": 0.0, "damping": 2.0},
)

# -- random scenes (fuzzing) -----------------------------------------------------------------------


def random_bodies(seed: int, count: int, container: float, size: float, max_speed: float):
    """A deterministic list of non-overlapping body specs in a grid of cells (for ``random_2d``).

    Each spec: ``(kind, center, scale, angle, velocity, extra)`` with kind box | blob | polygon | strand.
    """
    rng = np.random.default_rng(seed)
    cell = 1.5 * size
    cols = max(1, int((container - 0.2 * size) // cell))
    rows = max(1, int((container - 0.2 * size) // cell))
    if count > cols * rows:
        raise InputError(f"random_2d: only {cols * rows} bodies fit the container, {count} asked")
    cells = rng.permutation(cols * rows)[:count]
    off = (container - cols * cell) / 2
    specs = []
    for k, c in enumerate(cells):
        r, q = divmod(int(c), cols)
        center = (off + (q + 0.5) * cell, off + (r + 0.5) * cell)
        kind = ("box", "blob", "polygon", "strand")[int(rng.integers(4))]
        speed = rng.uniform(0.0, max_speed)
        heading = rng.uniform(0.0, 2 * math.pi)
        specs.append((kind, center, float(rng.uniform(0.4, 1.0)), float(rng.uniform(0.0, math.pi)),
                      (speed * math.cos(heading), speed * math.sin(heading)), int(rng.integers(3, 8))))
    return specs


def add_body(b: SceneBuilder, k: int, spec, size: float, density: float = 100.0) -> None:
    """Adds one spec of :func:`random_bodies` (or a hand-written one) to a builder."""
    kind, (cx, cy), scale, angle, velocity, extra = spec
    half = 0.5 * size * scale
    if kind == "box":
        b.add_box(f"box_{k}", (cx, cy), (2 * half, 2 * half * 0.6), angle=angle, velocity=velocity, density=density)
    elif kind == "blob":
        b.add_blob(f"blob_{k}", (cx, cy), half, segments=8, velocity=velocity, density=density)
    elif kind == "polygon":
        a = angle + 2 * math.pi * np.arange(extra) / extra
        pts = np.stack([cx + half * np.cos(a), cy + half * np.sin(a)], axis=1)
        b.add_rigid_polygon(f"poly_{k}", pts, velocity=velocity, density=density)
    else:
        t = np.linspace(-half, half, extra)
        pts = np.stack([cx + t * math.cos(angle), cy + t * math.sin(angle)], axis=1)
        b.add_strand(f"strand_{k}", pts, density=density * size, velocity=velocity)


def _build_random(p) -> SceneBuilder:
    b = SceneBuilder("random_2d")
    c, s = p["container"], p["size"]
    for k, spec in enumerate(random_bodies(p["seed"], p["bodies"], c, s, p["max_speed"])):
        add_body(b, k, spec, s)
    b.set_container(0.0, 0.0, c, c, spacing=0.5 * s)
    return b


RANDOM = SceneDef(
    name="random_2d",
    dimension=2,
    summary="random non-overlapping boxes, blobs, polygons and strands with random velocities",
    params=(
        Param("bodies", 8, "", "number of bodies", low=0, high=100000),
        Param("seed", 0, "", "random seed", low=0),
        length("container", 1.0, "side of the square container", low=0.05),
        length("size", 0.15, "largest body size", low=1e-3),
        Param("max_speed", 3.0, "m/s", "largest initial speed", low=0.0),
    ),
    build=_build_random,
    solver_defaults={"frames": 60},
)


SCENES = {s.name: s for s in (SQUEEZE, SHOT, MASS_STACK, LAYERS, STRANDS, RANDOM)}
