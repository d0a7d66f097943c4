"""A kinematic blade turning in a container full of loose bodies: sustained large relative motion."""

import math

import numpy as np

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.errors import InputError
from airmesh_warp.motion import Spin
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from ._common import length

PARAMS = (
    Param("bodies", 8, "", "number of loose bodies", low=0, high=10000),
    Param("spin", 2.0, "rad/s", "angular velocity of the blade"),
    length("container", 1.6, "side of the square container", low=0.1),
    length("blade_length", 0.9, "length of the blade", low=1e-3),
    length("blade_width", 0.06, "width of the blade", low=1e-4),
    length("size", 0.14, "typical body size", low=1e-3),
    Param("density", 100.0, "kg/m^2", "body density", low=1e-6),
    Param("seed", 2, "", "random seed", low=0),
)


def geometry(p) -> SceneBuilder:
    """The blade (not yet moving), the bodies and the container: what points of equal geometry share (build's first
    stage; no spin or density read here)."""
    b = SceneBuilder("mixer_2d")
    rng = np.random.default_rng(p["seed"])
    c, s = p["container"], p["size"]
    cx = cy = c / 2
    half_l, half_w = p["blade_length"] / 2, p["blade_width"] / 2
    blade = [(cx - half_l, cy - half_w), (cx + half_l, cy - half_w), (cx + half_l, cy + half_w), (cx - half_l, cy + half_w)]
    b.add_collider("blade", blade, pivot=(cx, cy, 0.0))
    # Bodies sit on a grid of cells outside the circle the blade sweeps, so nothing overlaps at the start.
    cell = 1.3 * s
    centers = [
        (x, y)
        for y in np.arange(cell / 2 + 0.05 * s, c - cell / 2, cell)
        for x in np.arange(cell / 2 + 0.05 * s, c - cell / 2, cell)
        if math.hypot(x - cx, y - cy) > half_l + 0.75 * cell
    ]
    if len(centers) < p["bodies"]:
        raise InputError(f"mixer_2d: only {len(centers)} bodies fit outside the blade's reach, {p['bodies']} asked")
    for k, (x, y) in enumerate(centers[: p["bodies"]]):
        scale = rng.uniform(0.6, 1.0)
        if k % 2:
            b.add_blob(f"blob_{k}", (x, y), 0.4 * s * scale, segments=10)
        else:
            b.add_box(f"box_{k}", (x, y), (0.7 * s * scale, 0.7 * s * scale), angle=rng.uniform(0, math.pi))
    b.set_container(0.0, 0.0, c, c, spacing=0.5 * s)  # wall vertices at the bodies' scale keep the air regular
    return b


def dress(b: SceneBuilder, p) -> None:
    """A point's own numbers (build's second stage): the blade's spin and the bodies' density."""
    b.set_motion("blade", Spin(p["spin"]))  # a batch turns all its blades at once
    b.set_density(p["density"])


SCENE = SceneDef(
    name="mixer_2d",
    dimension=2,
    summary="a kinematic blade stirring loose bodies in a container",
    params=PARAMS,
    solver_defaults={"frames": 240},
    geometry=geometry,
    dress=dress,
)
