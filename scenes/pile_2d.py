"""Boxes and soft blobs of varied sizes dropped into a container, where they pile up and rest."""

import numpy as np

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from ._common import length

PARAMS = (
    Param("bodies", 20, "", "number of bodies", low=1, high=100000),
    Param("drop_speed", 0.0, "m/s", "extra downward speed at the start", low=0.0),
    length("width", 2.0, "inner width of the container", low=0.1),
    length("size", 0.2, "typical body size", low=1e-3),
    Param("blob_fraction", 0.5, "", "fraction of the bodies that are soft blobs", low=0.0, high=1.0),
    Param("blob_compliance", 1e-4, "m/N", "XPBD compliance of the blobs", low=0.0),
    Param("density", 100.0, "kg/m^2", "body density", low=1e-6),
    Param("seed", 1, "", "random seed of sizes, kinds and angles", low=0),
)


def geometry(p) -> SceneBuilder:
    """The bodies' shapes and places and the container: what points of equal geometry share (build's first stage;
    no density, compliance or speed read here, so a batch runs it once for points that differ in those)."""
    b = SceneBuilder("pile_2d")
    rng = np.random.default_rng(p["seed"])
    w, s, n = p["width"], p["size"], p["bodies"]
    cell = 1.6 * s  # one body per cell of a grid, so that nothing overlaps at the start
    cols = max(1, int((w - 0.2 * s) // cell))
    rows = (n + cols - 1) // cols
    blobs = rng.random(n) < p["blob_fraction"]
    for k in range(n):
        r, c = divmod(k, cols)
        cx = (w - cols * cell) / 2 + (c + 0.5) * cell + (0.25 * s if r % 2 else 0.0) * (c < cols - 1)
        cy = 0.6 * s + s + r * cell
        scale = rng.uniform(0.6, 1.0)
        if blobs[k]:
            b.add_blob(f"blob_{k}", (cx, cy), 0.5 * s * scale, segments=10)
        else:
            aspect = rng.uniform(0.6, 1.0)
            b.add_box(f"box_{k}", (cx, cy), (s * scale, s * scale * aspect), angle=rng.uniform(0, np.pi))
    top = 0.6 * s + s + rows * cell + s
    b.set_container(0.0, 0.0, w, top, spacing=0.5 * s)  # wall vertices at the bodies' scale keep the air regular
    return b


def dress(b: SceneBuilder, p) -> None:
    """A point's own numbers (build's second stage): the bodies' density and drop speed, the blobs' compliance."""
    b.set_density(p["density"])
    b.set_velocity((0.0, -p["drop_speed"]))
    for blob in b.objects:
        if blob.name.startswith("blob_"):
            b.set_compliance(blob.name, p["blob_compliance"])


SCENE = SceneDef(
    name="pile_2d",
    dimension=2,
    summary="boxes and soft blobs dropped into a container pile up and come to rest",
    params=PARAMS,
    solver_defaults={"frames": 180, "damping": 1.0},
    geometry=geometry,
    dress=dress,
)
