"""The seed report's Fig. 2: a dynamic box in a container, turned by a spin driver.

Without remeshing the air triangles between box and walls degenerate and lock the box; with
remeshing it turns freely.
"""

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.errors import InputError
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from ._common import length

PARAMS = (
    Param("spin", 3.0, "rad/s", "driven angular velocity of the box"),
    length("box_size", 0.5, "side of the box", low=1e-3),
    length("container", 1.0, "side of the square container", low=1e-3),
    Param("drive_strength", 0.3, "", "fraction of the spin error the driver removes per substep", low=0.0, high=1.0),
    Param("density", 100.0, "kg/m^2", "box density", low=1e-6),
)


def geometry(p) -> SceneBuilder:
    """The box and the container (build's first stage: no spin, driver strength or density read here)."""
    b = SceneBuilder("box_rotate_2d")
    c = p["container"]
    if p["box_size"] * 0.7072 >= c / 2:
        raise InputError("box_rotate_2d: the box does not fit the container when turned (box_size too large)")
    b.add_box("box", (c / 2, c / 2), (p["box_size"], p["box_size"]))
    b.set_container(0.0, 0.0, c, c)
    return b


def dress(b: SceneBuilder, p) -> None:
    """A point's own numbers (build's second stage): the box's density and its spin driver."""
    b.set_density(p["density"])
    b.add_spin_driver("box", p["spin"], p["drive_strength"])


SCENE = SceneDef(
    name="box_rotate_2d",
    dimension=2,
    summary="a box turned inside a container: locks without remeshing, turns freely with it",
    params=PARAMS,
    solver_defaults={"frames": 300, "gravity": 0.0, "damping": 0.0},
    geometry=geometry,
    dress=dress,
)
