"""Thin elastic strips pinned at both ends, pressed flat by a piston, held, released.

The hard part is the squeeze: every gap closes to ``compress_ratio`` of its rest height, so the air
triangles between layers are nearly flat, yet the layers must keep their order and spring back.
"""

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from ._common import press_hold_release

PARAMS = (
    Param("layers", 6, "", "number of strips", low=1, high=200),
    Param("compress_ratio", 0.01, "", "the gaps under the piston total at most this fraction of their rest height", low=0.0, high=1.0),
    Param("segments", 24, "", "segments along each strip", low=2, high=4096),
    Param("width", 1.0, "m", "inner width of the container", low=0.01),
    Param("thickness", 0.02, "m", "strip thickness", low=1e-5),
    Param("gap", 0.03, "m", "rest gap between strips (and below the first, above the last)", low=1e-5),
    Param("piston_width", 0.5, "m", "width of the piston", low=1e-3),
    Param("compliance", 2e-5, "m/N", "XPBD compliance of the strips' edges and areas", low=0.0),
    Param("density", 50.0, "kg/m^2", "strip density", low=1e-6),
    Param("wait_time", 0.1, "s", "time before the piston starts", low=0.0),
    Param("press_time", 1.0, "s", "time the piston takes to press", low=1e-3),
    Param("hold_time", 0.5, "s", "time the piston holds", low=0.0),
    Param("release_time", 0.5, "s", "time the piston takes to withdraw", low=1e-3),
)


def piston_bottom_target(p) -> float:
    """Height of the piston's lower face at full press: the strips' rest thickness plus the allowed gaps."""
    rest_gaps = (p["layers"] + 1) * p["gap"]
    return p["layers"] * p["thickness"] + p["compress_ratio"] * rest_gaps


def build(p) -> SceneBuilder:
    b = SceneBuilder("stack_compress_2d")
    w, t, g, n = p["width"], p["thickness"], p["gap"], p["layers"]
    clearance = 0.02 * w
    for k in range(n):
        y = g + t / 2 + k * (t + g)
        b.add_strip(f"layer_{k}", clearance, w - clearance, y, t, p["segments"], density=p["density"], compliance=p["compliance"])
    start = n * (t + g) + g  # the piston's lower face starts one gap above the top layer
    height = 0.1 * w
    stroke = start - piston_bottom_target(p)
    x0 = (w - p["piston_width"]) / 2
    timing = (p["wait_time"], p["press_time"], p["hold_time"], p["release_time"])

    def motion(time):
        return (0.0, -stroke * press_hold_release(time, *timing), 0.0), 0.0

    b.add_collider("piston", [(x0, start), (x0 + p["piston_width"], start), (x0 + p["piston_width"], start + height), (x0, start + height)],
                   motion=motion, spacing=(w - 2 * clearance) / p["segments"])
    b.set_container(0.0, 0.0, w, start + height + 0.05 * w, spacing=0.1 * w)
    return b


SCENE = SceneDef(
    name="stack_compress_2d",
    dimension=2,
    summary="elastic strips pressed flat by a piston, held, released: order kept, layers spring back",
    params=PARAMS,
    build=build,
    solver_defaults={"frames": 180, "gravity": 0.0, "damping": 2.0, "substeps": 10, "iterations": 4},
)
