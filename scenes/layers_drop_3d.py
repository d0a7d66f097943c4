"""Square cloth sheets stacked a gap apart, dropped onto a fixed sphere: they drape, stay ordered and
never pass through each other or the sphere.

The air is layered: one prism per grid triangle and gap, from the sphere's top face (an equiangular cube
sphere whose +y face has the sheets' grid, vertex for vertex) through every sheet. The sheets are as
wide as that face reaches along its diagonals, so that they drape over the cap the air covers; a sheet
much wider would hang beside the sphere where no air protects it.
"""

from __future__ import annotations

import numpy as np

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.shapes import match_vertices, radial_order, renumber, sphere_surface, square_sheet
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from ._common import layer_count, length, sheet_params

PARAMS = (
    layer_count(5, "sheets"),
    Param("resolution", 32, "", "vertices along each side of a sheet (and of each face of the sphere)", low=3, high=1024),
    length("radius", 0.5, "sphere radius", low=1e-3),
    Param("coverage", 0.85, "", "sheet half-diagonal as a fraction of the arc from the sphere's top to its top face's corner", low=0.1, high=1.0),
    length("gap", 0.02, "rest gap between sheets, and between the sphere's top and the lowest sheet", low=1e-5),
    *sheet_params(1e-6),
)


def geometry(p) -> SceneBuilder:
    """The sphere, the sheets and their layered air (build's first stage: no density or compliance read here)."""
    b = SceneBuilder("layers_drop_3d", dimension=3)
    n, r, g, res = p["layers"], p["radius"], p["gap"], p["resolution"]
    # The sheets' (i, j) grid and the sphere's +y face, which has that grid at equal angles from -45 to
    # +45 degrees, both numbered from the centre out.
    flat, grid_tris = square_sheet((0.0, 0.0, 0.0), 1.0, res)
    order = radial_order(flat, res)
    tris = renumber(flat, grid_tris, order)[1]
    sphere_pts, sphere_tris = sphere_surface((0.0, 0.0, 0.0), r, res - 1)
    t = np.tan(0.25 * np.pi * np.linspace(-1.0, 1.0, res))
    u, w = np.meshgrid(t, t, indexing="ij")
    cap = np.stack([u.ravel(), np.ones(u.size), w.ravel()], 1)
    cap_local = match_vertices(sphere_pts, r * cap / np.linalg.norm(cap, axis=1, keepdims=True), 1e-6 * r)[order]
    rest = np.setdiff1d(np.arange(len(sphere_pts)), cap_local)
    sphere = b.add_surface_collider("sphere", *renumber(sphere_pts, sphere_tris, np.concatenate([cap_local, rest])), pivot=(0.0, 0.0, 0.0))
    layers = [sphere.start + np.arange(res * res)]
    # The face's corners lie at arc length r * acos(1/sqrt(3)) from its centre: a sheet whose half-diagonal
    # is that arc wraps onto the face without overhanging its corners, where no air would hold it.
    size = p["coverage"] * np.sqrt(2.0) * r * np.arccos(1.0 / np.sqrt(3.0))
    for k in range(n):
        pts = (flat[order] * size) + np.array([0.0, r + (k + 1) * g, 0.0])
        sheet = b.add_sheet(f"sheet_{k}", pts, tris, 1.0, 0.0, 0.0)  # dress sets the numbers
        layers.append(sheet.indices)
    b.add_air_layers(layers, tris)
    b.add_layer_check("sheets", layers[1:], kind="sheets", triangles=tris)
    return b


def dress_sheets(b: SceneBuilder, p) -> None:
    """A point's own numbers (build's second stage of the layered scenes): the sheets' density and compliances."""
    b.set_density(p["density"])
    for sheet in b.objects:
        b.set_sheet_compliance(sheet.name, p["stretch_compliance"], p["bend_compliance"])


SCENE = SceneDef(
    name="layers_drop_3d",
    dimension=3,
    summary="stacked cloth sheets dropped onto a fixed sphere: they drape, ordered, without intersections",
    params=PARAMS,
    geometry=geometry,
    dress=dress_sheets,
    solver_defaults={"air_friction": 0.5, "frames": 120, "substeps": 8, "damping": 1.0,
                    # with 4 iterations the landing sheets, not yet stretched back, overlapped themselves
                    # in their plane (a few triangle pairs at resolution 8 to 12; the air, between the
                    # layers, cannot see that)
                    "iterations": 8, "remesh_interval": 0, "quality_floor": 0.0,
                    # resting layers keep 5% of their gap: more than gravity moves a layer in one substep, so
                    # that the few air passes per substep never leave a layer pushed through the one below
                    "min_area_fraction": 0.05},
)
