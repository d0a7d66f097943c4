"""Two sleeves with different triangulations on an arm that bends at the elbow and sways: a fitted inner
sleeve (a grid of rings) and a looser, longer outer one (staggered rings, coarser), draped under gravity.

The arm is a capsule along x whose vertices are skinned to two bones (upper arm, forearm) with weights
blended over the elbow: a deforming body, given to the simulator as positions per vertex and time, the way
a baked character animation arrives from a USD file. The air between arm and sleeves is the general
conforming air mesh (geometry/conforming_air.py), not prisms: the three surfaces share no triangulation.

``write_example_files(dir)`` writes the same scene as files (the sleeves as OBJ, the arm as a USD Mesh with
time-sampled points, a scene TOML that loads them): ``scenes/data/`` holds them.
"""

from __future__ import annotations

import math
import os

import numpy as np
from pxr import Gf, Usd, UsdGeom, Vt

from airmesh_warp.garments import GARMENT_SOLVER_DEFAULTS, Body, Garment, build_garments
from airmesh_warp.limits import check_particle_count
from airmesh_warp.mesh_io import MeshData
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef
from airmesh_warp.scenes._common import length, motion_params, sheet_params, smoothstep
from airmesh_warp.shapes import capsule_surface, grid_triangles

PARAMS = (
    length("radius", 0.06, "arm radius", low=1e-3),
    length("half_length", 0.2, "half length of the arm's cylinder (the elbow is at its middle)", low=0.01),
    Param("around", 20, "", "arm vertices around", low=6, high=512),
    Param("along", 16, "", "arm cells along the cylinder", low=2, high=1024),
    Param("inner_around", 24, "", "inner sleeve vertices around", low=6, high=512),
    Param("inner_rings", 18, "", "inner sleeve rings", low=2, high=1024),
    Param("outer_around", 18, "", "outer sleeve vertices around (staggered rings)", low=6, high=512),
    Param("outer_rings", 15, "", "outer sleeve rings", low=2, high=1024),
    length("gap", 0.012, "rest gap between the arm and the inner sleeve", low=1e-4),
    length("outer_gap", 0.015, "rest gap between the sleeves", low=1e-4),
    # 0.06, not 0.04: the arm's caps beyond the sleeves' ends get air too; at 0.04 some frames are redone (docs/LIMITS.md)
    length("margin", 0.06, "air only within this distance of the sleeves", low=1e-4),
    Param("jitter", 0.02, "", "vertices moved at random along their normals by up to this fraction of the gap (0: "
          "the tubes' quads exactly planar and co-circular: docs/LIMITS.md)", low=0.0, high=0.3),
    Param("seed", 1, "", "random seed of the jitter", low=0),
    *sheet_params(1e-6, "cloth density (both sleeves)", "the sleeves' edges"),
    Param("bend", 35.0, "deg", "largest elbow angle", low=0.0, high=60.0),
    length("sway", 0.03, "amplitude of the arm's sway in y and z", low=0.0),
    *motion_params(period=2.0, ramp=0.4),
)


def sleeve_grid(radius: float, x0: float, x1: float, around: int, rings: int, staggered: bool):
    """An open tube along x: ``rings`` rings of ``around`` vertices; ``staggered`` turns every other ring by
    half a step (near-equilateral triangles) instead of stacking them (right triangles of a grid)."""
    check_particle_count(float(rings) * float(around), f"a sleeve of {rings} x {around} vertices")
    i, j = np.divmod(np.arange(rings * around), around)
    phase = 0.5 * (i % 2) if staggered else 0.0
    angle = 2.0 * np.pi * (j + phase) / around
    x = x0 + (x1 - x0) * i / (rings - 1)
    pts = np.stack([x, radius * np.cos(angle), radius * np.sin(angle)], 1)
    if not staggered:
        return pts, grid_triangles(rings, around, wrap_v=True)
    a = i[: (rings - 1) * around] * around + j[: (rings - 1) * around]
    jj = j[: (rings - 1) * around]
    up = (a + around)  # the vertex above a, half a step ahead on odd rings
    nxt = a - jj + (jj + 1) % around
    even = (i[: (rings - 1) * around] % 2 == 0)
    # even ring: a, a+1 below; the ring above is half a step ahead: triangles (a, a+1, up) and (a, up, up-1)
    prev_up = up - jj + (jj - 1) % around
    next_up = up - jj + (jj + 1) % around
    t1 = np.where(even[:, None], np.stack([a, nxt, up], 1), np.stack([a, nxt, next_up], 1))
    t2 = np.where(even[:, None], np.stack([a, up, prev_up], 1), np.stack([a, next_up, up], 1))
    return pts, np.concatenate([t1, t2]).astype(np.int64)


class ArmAnimation:
    """Skinned arm: the forearm (x > 0) turns about z at the elbow by up to ``bend`` degrees, weights blended
    over one radius either side; the whole arm sways in y and z. Positions per vertex at time t [s]."""

    def __init__(self, rest: np.ndarray, p):
        self.rest, self.p = rest, p
        self.weight = np.array([smoothstep((x + p["radius"]) / (2.0 * p["radius"])) for x in rest[:, 0]])

    def amplitude(self, t: float) -> float:
        p = self.p
        fade = smoothstep(t / p["ramp"]) if p["ramp"] > 0.0 else 1.0
        return fade * math.sin(2.0 * math.pi * t / p["period"])

    def __call__(self, t: float) -> np.ndarray:
        p = self.p
        a = self.amplitude(t)
        angle = math.radians(p["bend"]) * 0.5 * (1.0 - math.cos(math.pi * a)) * self.weight  # 0 .. bend, smooth
        c, s = np.cos(angle), np.sin(angle)
        x, y = self.rest[:, 0], self.rest[:, 1]
        out = self.rest.copy()
        out[:, 0], out[:, 1] = c * x - s * y, s * x + c * y
        out[:, 1] += p["sway"] * a
        out[:, 2] += 0.5 * p["sway"] * math.sin(2.0 * math.pi * a)
        return out


def garment_meshes(p):
    """(arm points, arm triangles, [(name, points, triangles)] of the sleeves): the scene's geometry."""
    r, h = p["radius"], p["half_length"]
    arm, arm_tris = capsule_surface((0.0, 0.0, 0.0), r, h, p["around"], p["along"], 4)
    r1, r2 = r + p["gap"], r + p["gap"] + p["outer_gap"]
    inner = sleeve_grid(r1, -0.85 * h, 0.85 * h, p["inner_around"], p["inner_rings"], staggered=False)
    outer = sleeve_grid(r2, -0.95 * h, 0.95 * h, p["outer_around"], p["outer_rings"], staggered=True)
    rng = np.random.default_rng(int(p["seed"]))
    amount = p["jitter"] * min(p["gap"], p["outer_gap"])

    def jittered(pts):  # along the normal of the tube or capsule (away from the x axis), at most +-amount
        radial = pts.copy()
        radial[:, 0] = 0.0 if pts is not arm else pts[:, 0] - np.clip(pts[:, 0], -h, h)
        radial /= np.linalg.norm(radial, axis=1, keepdims=True)
        return pts + amount * rng.uniform(-1.0, 1.0, (len(pts), 1)) * radial

    return jittered(arm), arm_tris, [("inner_sleeve", jittered(inner[0]), inner[1]), ("outer_sleeve", jittered(outer[0]), outer[1])]


def _garments(p):
    arm, arm_tris, sleeves = garment_meshes(p)
    garments = [Garment(name, MeshData(pts, tris, f"built-in {name}"), p["density"], p["stretch_compliance"], p["bend_compliance"])
                for name, pts, tris in sleeves]
    return arm, arm_tris, garments


def geometry(p):
    """The arm, the sleeves and the conforming air between them: what points of equal geometry share (build's first
    stage, nearly all of its time; no density, compliance or motion read here)."""
    arm, arm_tris, sleeves = garment_meshes(p)
    garments = [Garment(name, MeshData(pts, tris, f"built-in {name}")) for name, pts, tris in sleeves]
    return build_garments("garment_on_body_3d", garments, [Body("arm", MeshData(arm, arm_tris, "built-in arm"))], p["margin"])


def dress(b, p) -> None:
    """A point's own numbers (build's second stage): the sleeves' density and compliances, the arm's animation."""
    b.set_density(p["density"])
    for sleeve in b.objects:
        b.set_sheet_compliance(sleeve.name, p["stretch_compliance"], p["bend_compliance"])
    arm = next(c for c in b.colliders if c.name == "arm")
    b.set_animation("arm", ArmAnimation(b.points_of(arm), p))


SCENE = SceneDef(
    name="garment_on_body_3d",
    dimension=3,
    summary="two sleeves of different triangulations on an arm that bends and sways (general conforming air)",
    params=PARAMS,
    solver_defaults=dict(GARMENT_SOLVER_DEFAULTS),
    geometry=geometry,
    dress=dress,
)


def write_example_files(directory: str, p=None, fps: float = 30.0) -> list[str]:
    """The scene as files in ``directory``: the sleeves as OBJ, the arm as ``arm.usdc``, a USD Mesh with
    points time-sampled at ``fps`` over the default run (the simulator interpolates them to its substeps),
    and ``garment_on_body_3d.toml`` loading them."""
    import meshio  # only here (see mesh_io._read_meshio)

    p = p or SCENE.resolve()
    arm, arm_tris, garments = _garments(p)
    os.makedirs(directory, exist_ok=True)
    written = []
    for g in garments:
        path = os.path.join(directory, f"{g.name}.obj")
        meshio.write_points_cells(path, g.mesh.points, [("triangle", g.mesh.triangles)])
        written.append(path)
    path = os.path.join(directory, "arm.usdc")
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    frames = int(math.ceil(p["frames"] / p["fps"] * fps))
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(frames)
    mesh = UsdGeom.Mesh.Define(stage, "/Arm")
    stage.SetDefaultPrim(mesh.GetPrim())
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(arm_tris)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(arm_tris.ravel().tolist()))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    anim = ArmAnimation(arm, p)
    points = mesh.CreatePointsAttr()
    for f in range(frames + 1):
        points.Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, q)) for q in anim(f / fps)]), Usd.TimeCode(f))
    stage.GetRootLayer().Save()
    written.append(path)
    path = os.path.join(directory, "garment_on_body_3d.toml")
    with open(path, "w", encoding="utf-8") as f:
        f.write(
            'name = "garment_on_body_file"\n'
            'summary = "garment_on_body_3d from files: OBJ sleeves, a USD arm with time-sampled points"\n'
            "dimension = 3\n\n"
            + "".join(
                f'[[cloth]]\nname = "{g.name}"\nmesh = "{g.name}.obj"\ndensity = {g.density!r}\n'
                f"stretch_compliance = {g.stretch_compliance!r}\nbend_compliance = {g.bend_compliance!r}\n\n"
                for g in garments
            )
            + '[[collider]]\nname = "arm"\nmesh = "arm.usdc"\nprim = "/Arm"\n\n'
            f'[air]\nmargin = {p["margin"]!r}\n\n[parameters]\nframes = {p["frames"]}\n'
        )
    written.append(path)
    return written
