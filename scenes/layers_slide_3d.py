"""A cloth sheet pulled along a wavy channel by several element sizes: with 3D remeshing (flips of the air
tets) it slides; without, the air locks it, tets invert and the sheets pass through each other.

The channel: a bottom sheet pinned at every vertex and a fixed cover (a box whose lower face is the sheets'
grid) two gaps above it, both waving along x (amplitude ``wave``); the top sheet lies between them, one gap
above the bottom one, the air layered from the bottom sheet through the top sheet to the cover. Moving along
the wave, a top vertex must rise and fall, so that a tet joining it to the bottom or cover vertices it started
next to has to invert once it has moved on by part of a wavelength. The top sheet's leading edge (its row at the
largest x) is held by stiff links to a kinematic bar two cells beyond it, which moves ``slide`` along x over
``slide_time`` (smoothstep) and stays. The bar is no part of the air mesh (nothing can reach it: the links
hold the sheet away from it). The sheets' inner vertices are jittered in their planes (``jitter``).
"""

from __future__ import annotations

import numpy as np

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.shapes import box_surface, match_vertices, square_sheet
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from .layers_drop_3d import dress_sheets
from ._common import length, sheet_params, smoothstep

PARAMS = (
    Param("resolution", 16, "", "vertices along each side of a sheet", low=4, high=512),
    length("width", 0.5, "side of the sheets", low=0.01),
    length("gap", 0.01, "rest gap between the sheets", low=1e-5),
    length("wave", 0.01, "amplitude of the bottom sheet's wave along x (0: flat)", low=0.0),
    length("wavelength", 0.25, "wavelength of that wave", low=1e-3),
    length("slide", 0.1, "how far the bar pulls the top sheet's leading edge along x (0.1: 3 cells at resolution 16)", low=0.0),
    Param("slide_time", 1.0, "s", "time the pull takes (smoothstep: no jerk at either end)", low=1e-3),
    Param("jitter", 0.5, "", "each sheet's inner vertices are moved in their plane by up to this fraction of the gap, independently, "
          "as in garments of different cuts (exact translates of one grid have parallel edges everywhere, which only edge "
          "removals can flip; they slide clean too)", low=0.0, high=0.7),
    Param("seed", 1, "", "random seed of the jitter", low=0),
    *sheet_params(1e-6, edges="the sheets' edges and of the links to the bar"),
)


class Pull:
    """The bar's scripted motion: ``slide`` along x over ``slide_time``, smoothstep."""

    def __init__(self, slide: float, duration: float):
        self.slide, self.duration = slide, duration

    def offset(self, t: float) -> float:
        return self.slide * smoothstep(t / self.duration)

    def __call__(self, t: float):
        return (self.offset(t), 0.0, 0.0), 0.0


def geometry(p) -> SceneBuilder:
    """The channel, the top sheet, their layered air, the bar and its links (build's first stage: no density,
    compliance or pull read here)."""
    b = SceneBuilder("layers_slide_3d", dimension=3)
    res, w, g = p["resolution"], p["width"], p["gap"]
    flat, tris = square_sheet((0.0, 0.0, 0.0), w, res)
    cell = w / (res - 1)
    rng = np.random.default_rng(p["seed"])
    inner = (np.abs(flat[:, 0]) < 0.5 * w - 1e-9 * w) & (np.abs(flat[:, 2]) < 0.5 * w - 1e-9 * w)

    def wavy(y: float):
        """The grid at height y on the wave, its inner vertices jittered in x and z."""
        pts = flat.copy()
        pts[np.ix_(inner, [0, 2])] += rng.uniform(-1.0, 1.0, (int(inner.sum()), 2)) * p["jitter"] * g
        pts[:, 1] = y + p["wave"] * np.sin(2.0 * np.pi * pts[:, 0] / p["wavelength"])
        return pts

    bottom_pts = wavy(0.0)
    bottom = b.add_sheet("bottom", bottom_pts, tris, 1.0, 0.0, 0.0, pinned=np.arange(len(flat)))  # dress sets the numbers
    top = b.add_sheet("top", wavy(g), tris, 1.0, 0.0, 0.0)
    # the cover: a fixed box whose lower face is the sheets' grid, 2 gaps above the bottom sheet, wavy as it
    cover_pts, cover_tris = box_surface((0.0, 2.0 * g + 0.5 * cell, 0.0), (w, cell, w), (res - 1, 1, res - 1))
    face = match_vertices(cover_pts, flat + np.array([0.0, 2.0 * g, 0.0]), 1e-6 * w)
    cover_pts[face] = wavy(2.0 * g)
    cover_pts[:, 1] += np.where(np.isin(np.arange(len(cover_pts)), face), 0.0,
                                p["wave"] * np.sin(2.0 * np.pi * cover_pts[:, 0] / p["wavelength"]))
    cover = b.add_surface_collider("cover", cover_pts, cover_tris)
    b.add_air_layers([bottom.indices, top.indices, cover.start + face], tris)

    # the bar: a thin box one cell beyond the leading edge (x = w/2), its -x face's vertex rows along z
    lead = np.flatnonzero(np.isclose(flat[:, 0], 0.5 * w))  # square_sheet: vertex (i, j) at x_i, z_j
    y_lead = float(g + bottom_pts[lead[0], 1])
    size = (0.5 * cell, 0.5 * cell, w)
    center = (0.5 * w + 2.0 * cell + 0.5 * size[0], y_lead, 0.0)
    bar_pts, bar_tris = box_surface(center, size, (1, 1, res - 1))
    bar = b.add_surface_collider("bar", bar_pts, bar_tris, motion=Pull(0.0, 1.0), pivot=center)  # moving: dress gives its pull
    near = bar_pts[:, 0] < center[0] - 0.25 * size[0]  # the -x face
    links = []
    for v in lead:
        target = np.array([0.5 * w + 2.0 * cell, y_lead, flat[v, 2]])
        d = np.linalg.norm(bar_pts - target, axis=1) + np.where(near, 0.0, np.inf)
        links.append((top.start + v, bar.start + int(np.argmin(d))))
    b.add_links(links, 0.0)
    b.lead = top.start + lead
    b.top = top
    return b


def dress(b: SceneBuilder, p) -> None:
    """A point's own numbers (build's second stage): the sheets' density and compliances, the links', the pull."""
    dress_sheets(b, p)
    b.set_link_compliance(p["stretch_compliance"])
    b.pull = Pull(p["slide"], p["slide_time"])
    b.set_motion("bar", b.pull)


SCENE = SceneDef(
    name="layers_slide_3d",
    dimension=3,
    summary="a cloth sheet pulled along a wavy channel (a pinned sheet, a fixed cover) by 2-3 cells: it slides because the air tets flip",
    params=PARAMS,
    geometry=geometry,
    dress=dress,
    solver_defaults={"frames": 90, "substeps": 8, "iterations": 8, "damping": 1.0, "air_friction": 0.0,
                     "min_area_fraction": 0.05, "remesh_interval": 1, "quality_floor": 0.02,
                     # the layered tets are about 0.1-0.3 at rest: flip those that fell below (0.3: the same runs
                     # clean, 11 % slower at resolution 16)
                     "flip_quality": 0.1},
)
