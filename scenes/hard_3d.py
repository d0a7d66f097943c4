"""3D scenes for the hard-case catalogue (``airmesh_warp.tools.hard_cases``) where the built-in ones don't fit.

Each is a :class:`SceneDef` like the built-in scenes; none is registered in ``scenes/__init__.py``
(``SCENES`` below lists them for whoever wants to).

- ``impact_drop_3d``: layers_drop_3d (its build function, unchanged) with every sheet given an extra
  downward speed ``drop_speed`` at the start (fast impact).
- ``sheets_3d``: square sheets pinned along their borders like drum skins, one a gap above the other,
  no gravity, air only between consecutive sheets (entangled start).
"""

from __future__ import annotations

import numpy as np

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.shapes import square_sheet
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from ._common import layer_count, length, sheet_params

from . import layers_drop_3d

# -- fast impact -----------------------------------------------------------------------------------


def set_object_velocity(b: SceneBuilder, name: str, velocity) -> None:
    """Sets the initial velocity of every particle of object ``name`` of a builder.

    The builder has no API to change a velocity after an object was added, so this writes its per-call
    velocity blocks (``_velocities``, one (count, 3) array per added object, in the order of the
    particles) where they overlap the object's particle range.
    """
    obj = next(o for o in b.objects if o.name == name)
    lo, hi = obj.start, obj.start + obj.count
    offset = 0
    for block in b._velocities:
        a, z = max(lo, offset), min(hi, offset + len(block))
        if a < z:
            block[a - offset : z - offset] = np.asarray(velocity, dtype=np.float64)
        offset += len(block)


def _build_impact_drop(p) -> SceneBuilder:
    b = layers_drop_3d.SCENE.build(p)
    b.name = "impact_drop_3d"
    for obj in b.objects:
        if obj.kind == "sheet":
            set_object_velocity(b, obj.name, (0.0, -p["drop_speed"], 0.0))
    return b


IMPACT_DROP = SceneDef(
    name="impact_drop_3d",
    dimension=3,
    summary="layers_drop_3d with the sheets thrown down at drop_speed onto the sphere",
    params=layers_drop_3d.PARAMS + (Param("drop_speed", 10.0, "m/s", "initial downward speed of every sheet", low=0.0),),
    build=_build_impact_drop,
    solver_defaults=dict(layers_drop_3d.SCENE.solver_defaults),
)

# -- entangled start -------------------------------------------------------------------------------


def _build_sheets(p) -> SceneBuilder:
    b = SceneBuilder("sheets_3d", dimension=3)
    res, w, g = p["resolution"], p["width"], p["gap"]
    flat, tris = square_sheet((0.0, 0.0, 0.0), w, res)
    i, j = np.divmod(np.arange(res * res), res)
    border = np.nonzero((i == 0) | (j == 0) | (i == res - 1) | (j == res - 1))[0]
    layers = []
    for k in range(p["layers"]):
        sheet = b.add_sheet(f"sheet_{k}", flat + np.array([0.0, k * g, 0.0]), tris, p["density"],
                            p["stretch_compliance"], p["bend_compliance"], pinned=border)
        layers.append(sheet.indices)
    b.add_air_layers(layers, tris)
    b.add_layer_check("sheets", layers, kind="stack")
    return b


SHEETS = SceneDef(
    name="sheets_3d",
    dimension=3,
    summary="square sheets pinned at their borders, one a gap above the other (for the untangling case)",
    params=(
        layer_count(2, "sheets", low=2),
        Param("resolution", 9, "", "vertices along each side of a sheet", low=3, high=1024),
        length("width", 0.6, "side of the sheets (their borders are pinned)", low=0.01),
        length("gap", 0.02, "rest gap between consecutive sheets", low=1e-5),
        *sheet_params(1e-5),
    ),
    build=_build_sheets,
    solver_defaults={"frames": 90, "gravity": 0.0, "damping": 2.0, "substeps": 8, "iterations": 8, "air_friction": 0.0,
                     "remesh_interval": 0, "quality_floor": 0.0, "min_area_fraction": 0.002},
)

SCENES = {s.name: s for s in (IMPACT_DROP, SHEETS)}
