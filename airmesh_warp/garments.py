"""3D scenes of the user's own garments around a body: the 3D scene file, and the builder step it shares
with the built-in ``garment_on_body_3d``.

A 3D scene file (TOML or JSON; paths relative to the file)::

    name = "jacket_on_body"
    dimension = 3
    [[cloth]]                    # in order, innermost first (only for reading; the air does not need it)
    name = "shirt"
    mesh = "shirt.obj"           # .obj, .ply, or a USD file with prim = "/Path"
    weld = true                  # optional: vertices at one point merged (panels exported with unwelded seams)
    density = 0.2                # kg/m^2; optional: stretch_compliance, bend_compliance, pinned, velocity,
    pin_to = "body"              # optional: the pinned vertices move with this collider (else they stay put)
    [[collider]]
    name = "body"
    mesh = "body.usda"           # a Mesh, closed or open (a floor quad); time-sampled points: a baked animation
    prim = "/Body"
    motion = { sway = [0.05, 0, 0], turn = 10.0, period = 1.5, ramp = 0.3 }   # optional, static meshes only
    [air]
    margin = 0.05                # m: air only within this distance of the cloth (default: out to every collider)
    [parameters]                 # defaults of solver parameters
    frames = 120
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from .air_coverage import default_margin, uncovered_colliders, warn_uncovered
from .builder import SceneBuilder
from .errors import InputError
from .geometry.conforming_air import Surface, _distances, conforming_air
from .geometry.tetrahedralize import check_conforming
from .mesh_checks import check_apart, check_surface
from .mesh_io import Interpolator, MeshData, read_mesh, refine_long_edges, weld_coincident, with_midpoints
from .motion import axis_angle_quaternion
from .params import scene_file_parameters
from .scene import SceneDef

# The solver defaults of garment scenes: no 3D remesher (flips every substep free the sleeves everywhere and
# cost 1-4x: docs/LIMITS.md); the 3D built-ins' damping and iterations. Air kept at 10 % of its rest volume with 24
# air passes (not 5 % and 12): thin gaps (2 mm) and a 60-degree bend then run clean, and as no frame is redone the
# adaptive substeps stay near 8, so that a frame costs less than before (docs/LIMITS.md, "3D garments").
GARMENT_SOLVER_DEFAULTS = {"frames": 120, "substeps": 8, "iterations": 8, "air_passes": 24, "damping": 1.0,
                           "air_friction": 0.3, "remesh_interval": 0, "quality_floor": 0.0, "min_area_fraction": 0.1}

_CLOTH_KEYS = ({"name", "mesh"}, {"prim", "weld", "density", "stretch_compliance", "bend_compliance", "pinned", "pin_to", "velocity"})
_COLLIDER_KEYS = ({"name", "mesh"}, {"prim", "weld", "refine", "motion"})

# Where the build leaves cloth triangles in no air tet within COLLIDER_EDGE_RATIO times the cloth's median edge of a
# collider, the collider's edges longer than COLLIDER_FLATNESS times their distance to those triangles are split
# (mesh_io.refine_long_edges; not below that length) and the air built again (_split_near; the scene file's
# ``refine``): a cloth 1 cm over a floor quad had no air
# at all (its tets to the quad's corners were flat, and cut) and fell through; 0.3 m over it (a tenth of the
# quad's diagonal) it is held. Only there: without 3D flips a cloth vertex stays in the star of its tets, and a
# floor split everywhere kept a falling curtain standing (docs/LIMITS.md, "Open colliders").
COLLIDER_FLATNESS = 10.0
COLLIDER_EDGE_RATIO = 2.0
_MOTION_KEYS = {"sway", "turn", "period", "ramp"}
_TOP_KEYS = {"name", "summary", "dimension", "cloth", "collider", "air", "parameters"}


@dataclass
class Garment:
    """A cloth read from a file: its mesh and material."""

    name: str
    mesh: MeshData
    density: float = 0.2
    stretch_compliance: float = 1e-6
    bend_compliance: float = 1e-2
    pinned: tuple = ()
    pin_to: str | None = None  # a collider that carries the pinned vertices as it moves (held.py); None: the world
    velocity: tuple = (0.0, 0.0, 0.0)


@dataclass
class Body:
    """A kinematic collider: time-sampled (``mesh.samples``), an ``animation`` (t -> (n, 3) positions), a
    scripted ``motion``, or fixed."""

    name: str
    mesh: MeshData
    motion: object = None
    animation: object = None
    refine: bool = True  # its long edges split where cloth next to it has no air (_split_near)


class SwayMotion:
    """A collider's scripted motion: sways by ``sway`` [m] and turns by ``turn`` [deg] about +Y, sinusoidally
    over ``period`` [s], faded in over ``ramp`` [s] (no velocity jump at the start)."""

    def __init__(self, sway=(0.0, 0.0, 0.0), turn=0.0, period=1.5, ramp=0.3):
        self.sway, self.turn, self.period, self.ramp = np.asarray(sway, float), math.radians(turn), float(period), float(ramp)

    def __call__(self, t: float):
        u = min(max(t / self.ramp, 0.0), 1.0) if self.ramp > 0.0 else 1.0
        a = u * u * (3.0 - 2.0 * u) * math.sin(2.0 * math.pi * t / self.period)
        return tuple(self.sway * a), axis_angle_quaternion((0.0, 1.0, 0.0), self.turn * a)


def build_garments(name: str, garments: list[Garment], bodies: list[Body], margin: float | None, on_air=None, refine: bool = True) -> SceneBuilder:
    """A 3D builder of ``garments`` (sheets) around ``bodies`` (kinematic colliders), each surface checked
    (mesh_checks), none touching another at the start, with the conforming air within ``margin`` [m] (None:
    air_coverage.default_margin, out to every collider). ``on_air(points, surfaces, tets, margin)``, when
    given, sees the air that was built (the scene file's coverage warning). ``refine``: where cloth triangles
    next to a collider are in no air tet, the colliders that allow it are split near them and the air built again
    (_split_near); the first build is kept where that one fails."""
    b = SceneBuilder(name, dimension=3)
    parts, surfaces = [], []
    for g in garments:
        what = f"cloth '{g.name}'"
        check_surface(what, g.mesh.source, g.mesh.points, g.mesh.triangles)
        pinned = np.asarray(list(g.pinned), dtype=np.int64)
        if len(pinned) and (pinned.min() < 0 or pinned.max() >= len(g.mesh.points)):
            raise InputError(f"{what}: pinned vertex {int(pinned[(pinned < 0) | (pinned >= len(g.mesh.points))][0])} is not a vertex of {g.mesh.source} (0..{len(g.mesh.points) - 1})")
        o = b.add_sheet(g.name, g.mesh.points, g.mesh.triangles, g.density, g.stretch_compliance, g.bend_compliance,
                        pinned=pinned, velocity=g.velocity)
        parts.append((what, g.mesh.source, o.start, g.mesh.triangles))
        surfaces.append(Surface(what, o.start, o.count, o.start + g.mesh.triangles, True, pinned=o.start + pinned))
    for body in bodies:
        what = f"collider '{body.name}'"
        check_surface(what, body.mesh.source, body.mesh.points, body.mesh.triangles)  # open ones too: a floor quad
        anim = body.animation
        if body.mesh.samples is not None:
            if body.motion is not None:
                raise InputError(f"{what}: {body.mesh.source} is animated (time-sampled points): it takes no scripted motion")
            anim = Interpolator(body.mesh.times, body.mesh.samples)
        c = b.add_surface_collider(body.name, body.mesh.points, body.mesh.triangles, motion=body.motion, animation=anim)
        parts.append((what, body.mesh.source, c.start, body.mesh.triangles))
        surfaces.append(Surface(what, c.start, c.count, c.start + body.mesh.triangles, False))
    if not garments:
        raise InputError(f"scene '{name}': a garment scene needs at least one [[cloth]]")
    for g, o in zip(garments, b.objects):
        if g.pin_to is not None:
            b.hold_by_collider(g.pin_to, o.start + np.asarray(list(g.pinned), dtype=np.int64), f"cloth '{g.name}'")
    points = b.arrays()[0]
    check_apart(parts, points)
    margin_given = margin
    if margin is None:
        margin = default_margin(points, surfaces)
    air = conforming_air(points, surfaces, margin)
    if refine and any(body.refine for body in bodies):
        split = _split_near(points, surfaces, air.tets, garments, bodies)
        if split is not None:
            try:
                return build_garments(name, garments, split, margin_given, on_air, refine=False)
            except InputError:
                pass  # the split colliders' air does not conform: the first build stands
    b.air_margin = margin  # the margin used [m] (the benchmarks report it)
    b.add_air_tets(air.tets, cut_faces=air.cut_faces)
    if on_air is not None:
        on_air(points, surfaces, air.tets, margin)
    return b


def _with_midpoints_of(animation, parents: list):
    """An animation (t -> the file's vertices) of the refined collider: with its new vertices' midpoints."""
    return lambda t: with_midpoints(np.asarray(animation(t), dtype=np.float64), parents)


def _split_near(points: np.ndarray, surfaces: list[Surface], tets: np.ndarray, garments: list[Garment], bodies: list[Body]) -> list[Body] | None:
    """``bodies`` with the edges of those that allow it split where longer than COLLIDER_FLATNESS times a lower
    bound of their distance to the bare cloth: its triangles in no air tet ``tets`` and within COLLIDER_EDGE_RATIO
    times its median edge of a collider (cloth next to a collider with no air between). Not below that length;
    None where no edge is split."""
    lengths = np.concatenate([np.linalg.norm(g.mesh.points[g.mesh.triangles] - g.mesh.points[np.roll(g.mesh.triangles, 1, axis=1)], axis=2).ravel()
                              for g in garments])
    shortest = COLLIDER_EDGE_RATIO * float(np.median(lengths))
    cloth = np.concatenate([s.triangles for s in surfaces if s.free])
    bare = cloth[check_conforming(tets, cloth)]
    cap = 2.0 * float(np.ptp(points, axis=0).max()) + 1.0
    colliders = [Surface("the colliders", 0, len(points), np.concatenate([s.triangles for s in surfaces if not s.free]), True)]
    if len(bare):
        bare = bare[_distances(points, colliders, points[bare].mean(axis=1), cap) < shortest]
    if len(bare) == 0:
        return None
    near_cloth = [Surface("the bare cloth", 0, len(points), bare, True)]

    def allowed(ends: np.ndarray) -> np.ndarray:
        # every point of an edge is within a quarter of its length of its ends or midpoint: L <= k (near - L / 4)
        near = _distances(points, near_cloth, np.concatenate([ends[:, 0], ends.mean(axis=1), ends[:, 1]]), cap).reshape(3, -1).min(axis=0)
        return np.maximum(shortest, COLLIDER_FLATNESS * near / (1.0 + 0.25 * COLLIDER_FLATNESS))

    out, changed = [], False
    for body in bodies:
        if not body.refine:
            out.append(body)
            continue
        mesh, parents = refine_long_edges(body.mesh, allowed)
        anim = _with_midpoints_of(body.animation, parents) if parents and body.animation is not None else body.animation
        out.append(Body(body.name, mesh, body.motion, anim, body.refine))
        changed |= bool(parents)
    return out if changed else None


# -- the scene file ------------------------------------------------------------------------------


def _number(where: str, value, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where}: {value!r} is not a number")
    if (positive and value <= 0) or (nonnegative and value < 0):
        raise InputError(f"{where}: {value!r} must be {'positive' if positive else 'at least 0'}")
    return float(value)


def _vec3(where: str, value) -> tuple:
    if not isinstance(value, list) or len(value) != 3:
        raise InputError(f"{where}: {value!r} is not a list of three numbers")
    return tuple(_number(where, v) for v in value)


def _tables(path: str, data: dict, kind: str, keys) -> list[dict]:
    tables = data.get(kind, [])
    if not isinstance(tables, list):
        raise InputError(f"scene file '{path}': '{kind}' must be a list of tables ([[{kind}]])")
    required, optional = keys
    for k, t in enumerate(tables):
        if not isinstance(t, dict):
            raise InputError(f"scene file '{path}': {kind} #{k + 1} is not a table")
        missing, extra = sorted(required - set(t)), sorted(set(t) - required - optional)
        if missing:
            raise InputError(f"scene file '{path}': {kind} #{k + 1} lacks '{missing[0]}'")
        if extra:
            raise InputError(f"scene file '{path}': {kind} #{k + 1} has unknown key '{extra[0]}'")
        for key in ("name", "mesh", "prim"):
            if key in t and not isinstance(t[key], str):
                raise InputError(f"scene file '{path}': {kind} #{k + 1} '{key}': {t[key]!r} is not a string")
    return tables


def _mesh_of(path: str, kind: str, t: dict) -> tuple[MeshData, np.ndarray | None]:
    """The table's mesh, welded where it says ``weld = true``, and then each file vertex's id in it."""
    mesh_path = os.path.join(os.path.dirname(os.path.abspath(path)), t["mesh"])
    mesh = read_mesh(mesh_path, t.get("prim"), f"scene file '{path}': {kind} '{t['name']}'")
    weld = t.get("weld", False)
    if not isinstance(weld, bool):
        raise InputError(f"scene file '{path}': {kind} '{t['name']}' 'weld': {weld!r} is not true or false")
    return weld_coincident(mesh) if weld else (mesh, None)


def _garment(path: str, t: dict) -> Garment:
    where = f"scene file '{path}': cloth '{t['name']}'"
    mesh, of_file = _mesh_of(path, "cloth", t)
    g = Garment(t["name"], mesh)
    g.density = _number(f"{where} 'density'", t.get("density", g.density), positive=True)
    g.stretch_compliance = _number(f"{where} 'stretch_compliance'", t.get("stretch_compliance", g.stretch_compliance), nonnegative=True)
    g.bend_compliance = _number(f"{where} 'bend_compliance'", t.get("bend_compliance", g.bend_compliance), nonnegative=True)
    pinned = t.get("pinned", [])
    if not isinstance(pinned, list) or not all(isinstance(v, int) and not isinstance(v, bool) for v in pinned):
        raise InputError(f"{where} 'pinned': {pinned!r} is not a list of vertex ids")
    if of_file is not None:  # ids of the file, as the user sees them: the welded mesh's after
        bad = [v for v in pinned if not 0 <= v < len(of_file)]
        if bad:
            raise InputError(f"{where} 'pinned': vertex {bad[0]} is not a vertex of {mesh.source} (0..{len(of_file) - 1})")
        pinned = sorted({int(of_file[v]) for v in pinned})
    g.pinned = tuple(pinned)
    if "pin_to" in t:
        if not isinstance(t["pin_to"], str):
            raise InputError(f"{where} 'pin_to': {t['pin_to']!r} is not a collider's name")
        g.pin_to = t["pin_to"]
    if "velocity" in t:
        g.velocity = _vec3(f"{where} 'velocity'", t["velocity"])
    return g


def _body(path: str, t: dict) -> Body:
    where = f"scene file '{path}': collider '{t['name']}' 'motion'"
    motion = None
    if "motion" in t:
        m = t["motion"]
        if not isinstance(m, dict):
            raise InputError(f"{where}: must be a table (sway, turn, period, ramp)")
        extra = sorted(set(m) - _MOTION_KEYS)
        if extra:
            raise InputError(f"{where}: unknown key '{extra[0]}'")
        motion = SwayMotion(_vec3(f"{where}.sway", m.get("sway", [0.0, 0.0, 0.0])), _number(f"{where}.turn", m.get("turn", 0.0)),
                            _number(f"{where}.period", m.get("period", 1.5), positive=True),
                            _number(f"{where}.ramp", m.get("ramp", 0.3), nonnegative=True))
    refine = t.get("refine", True)
    if not isinstance(refine, bool):
        raise InputError(f"scene file '{path}': collider '{t['name']}' 'refine': {refine!r} is not true or false")
    return Body(t["name"], _mesh_of(path, "collider", t)[0], motion, refine=refine)


def load_scene_file_3d(path: str, data: dict) -> SceneDef:
    """The SceneDef of a parsed 3D scene file; its meshes are read and checked here, once."""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise InputError(f"scene file '{path}': unknown key '{unknown[0]}' (a 3D scene file has cloth, collider, air, parameters)")
    for key in ("name", "summary"):
        if key in data and not isinstance(data[key], str):
            raise InputError(f"scene file '{path}': '{key}': {data[key]!r} is not a string")
    name = data.get("name", os.path.splitext(os.path.basename(path))[0])
    cloths = _tables(path, data, "cloth", _CLOTH_KEYS)
    colliders = _tables(path, data, "collider", _COLLIDER_KEYS)
    if not cloths:
        raise InputError(f"scene file '{path}': a 3D scene file needs at least one [[cloth]]")
    air = data.get("air", {})
    if not isinstance(air, dict) or sorted(set(air) - {"margin"}):
        raise InputError(f"scene file '{path}': [air] takes only 'margin' (m)")
    margin = _number(f"scene file '{path}': air.margin", air["margin"], positive=True) if "margin" in air else None
    parameters = scene_file_parameters(path, data)
    garments = [_garment(path, t) for t in cloths]
    bodies = [_body(path, t) for t in colliders]
    names = [t["name"] for t in cloths + colliders]
    if len(set(names)) != len(names):
        raise InputError(f"scene file '{path}': two objects are named '{next(n for n in names if names.count(n) > 1)}'")

    warned = []

    def warn_once(points, surfaces, tets, used) -> None:  # a sweep builds the geometry again: one warning a scene
        if not warned:
            warned.append(True)
            warn_uncovered(uncovered_colliders(points, surfaces, tets, used), used, explicit=margin is not None)

    def geometry(values) -> SceneBuilder:  # reads no value: a batch's points (solver settings) share its conforming air
        try:
            return build_garments(name, garments, bodies, margin, on_air=warn_once)
        except InputError as exc:
            raise InputError(f"scene file '{path}': {exc}") from None

    return SceneDef(name=name, dimension=3, summary=str(data.get("summary", f"scene file {path}")), params=(), geometry=geometry,
                    dress=lambda b, values: None, solver_defaults={**GARMENT_SOLVER_DEFAULTS, **parameters})
