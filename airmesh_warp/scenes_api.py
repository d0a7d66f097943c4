"""Finding scenes: built-in names, or scene files (.toml / .json) that describe bodies directly.

A scene file::

    name = "two_boxes"
    summary = "two boxes fall on a blob"
    [container]
    bounds = [0.0, 0.0, 2.0, 1.5]     # x0, y0, x1, y1 [m]
    spacing = 0.25                     # wall subdivision [m] (optional)
    [[box]]
    name = "a"
    center = [0.6, 0.8]
    size = [0.3, 0.2]
    angle = 0.3                        # optional: velocity, density
    [[blob]]                           # center, radius; optional: segments, velocity, density, compliance, area_compliance
    [[strip]]                          # x0, x1, y, thickness, segments; optional: density, compliance, pin_ends
    [[strand]]                         # points; optional: pinned, density, compliance
    [[collider]]                       # points; optional: closed (fixed geometry)
    [parameters]                       # defaults of solver parameters, e.g. frames = 60

A file with ``dimension = 3`` describes garments from mesh files around a body instead (garments.py).
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from .builder import SceneBuilder
from .errors import InputError
from .garments import load_scene_file_3d
from .params import scene_file_parameters
from .scene import SceneDef
from .scenes import BUILTIN

_BODY_ARGS = {
    "box": ({"name", "center", "size"}, {"angle", "velocity", "density"}),
    "blob": ({"name", "center", "radius"}, {"segments", "velocity", "density", "compliance", "area_compliance"}),
    "strip": ({"name", "x0", "x1", "y", "thickness", "segments"}, {"density", "compliance", "area_compliance", "pin_ends"}),
    "strand": ({"name", "points"}, {"pinned", "density", "compliance", "velocity"}),
    "collider": ({"name", "points"}, {"closed"}),
}
_TOP_KEYS = {"name", "summary", "dimension", "container", "parameters"} | set(_BODY_ARGS)
_CONTAINER_KEYS = {"bounds", "spacing"}

# What each body key holds: "number", "int" (a whole number), "bool", "str", "vec2" (two numbers),
# "vec4" (four numbers), "points" (a list of [x, y]) or "ints" (a list of whole numbers).
_KEY_TYPES = {
    "name": "str", "center": "vec2", "size": "vec2", "angle": "number", "velocity": "vec2", "density": "number",
    "radius": "number", "segments": "int", "compliance": "number", "area_compliance": "number",
    "x0": "number", "x1": "number", "y": "number", "thickness": "number", "pin_ends": "bool",
    "points": "points", "pinned": "ints", "closed": "bool", "bounds": "vec4", "spacing": "number",
}
_TYPE_WORDS = {
    "number": "a number", "int": "a whole number", "bool": "true or false", "str": "a string",
    "vec2": "a list of two numbers", "vec4": "a list of four numbers [x0, y0, x1, y1]",
    "points": "a list of [x, y] points", "ints": "a list of whole numbers",
}


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v) -> bool:
    return _is_number(v) and float(v).is_integer()


def _check_type(where: str, key: str, value) -> None:
    """InputError naming ``where`` and ``key`` unless ``value`` is what that key holds."""
    kind = _KEY_TYPES.get(key)
    ok = {
        None: lambda v: True,
        "number": _is_number,
        "int": _is_int,
        "bool": lambda v: isinstance(v, bool),
        "str": lambda v: isinstance(v, str),
        "vec2": lambda v: isinstance(v, list) and len(v) == 2 and all(map(_is_number, v)),
        "vec4": lambda v: isinstance(v, list) and len(v) == 4 and all(map(_is_number, v)),
        "points": lambda v: isinstance(v, list) and all(isinstance(p, list) and len(p) == 2 and all(map(_is_number, p)) for p in v),
        "ints": lambda v: isinstance(v, list) and all(map(_is_int, v)),
    }[kind](value)
    if not ok:
        raise InputError(f"{where} '{key}': {value!r} is not {_TYPE_WORDS[kind]}")


def list_scenes() -> list[SceneDef]:
    return list(BUILTIN.values())


def load_scene(name_or_path: str) -> SceneDef:
    """A built-in scene by name, or a scene file by path; InputError names what is wrong."""
    if name_or_path in BUILTIN:
        return BUILTIN[name_or_path]
    if os.path.splitext(name_or_path)[1].lower() in (".toml", ".json"):
        return load_scene_file(name_or_path)
    raise InputError(f"unknown scene '{name_or_path}' (built-in: {', '.join(BUILTIN)}; or a .toml/.json scene file)")


def read_toml(path: str, what: str) -> dict:
    """The parsed TOML file; InputError naming ``what`` (e.g. "sweep file") when it cannot be parsed."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"{what} '{path}' cannot be parsed: {exc}") from None


def _read(path: str) -> dict[str, Any]:
    if not os.path.isfile(path):
        raise InputError(f"scene file '{path}' does not exist")
    if not path.lower().endswith(".json"):
        return read_toml(path, "scene file")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"scene file '{path}' cannot be parsed: {exc}") from None


def load_scene_file(path: str) -> SceneDef:
    data = _read(path)
    if data.get("dimension") == 3:  # garments around a body, from mesh files (garments.py)
        return load_scene_file_3d(path, data)
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise InputError(f"scene file '{path}': unknown key '{unknown[0]}'")
    dimension = data.get("dimension", 2)
    if not _is_int(dimension) or dimension not in (2, 3):
        raise InputError(f"scene file '{path}': 'dimension': {dimension!r} is not 2 or 3")
    for key in ("name", "summary"):
        if key in data:
            _check_type(f"scene file '{path}':", key, data[key])
    name = str(data.get("name", os.path.splitext(os.path.basename(path))[0]))
    for kind, (required, optional) in _BODY_ARGS.items():
        bodies = data.get(kind, [])
        if not isinstance(bodies, list):
            raise InputError(f"scene file '{path}': '{kind}' must be a list of tables ([[{kind}]])")
        for k, body in enumerate(bodies):
            if not isinstance(body, dict):
                raise InputError(f"scene file '{path}': {kind} #{k + 1} is not a table")
            missing = sorted(required - set(body))
            extra = sorted(set(body) - required - optional)
            if missing:
                raise InputError(f"scene file '{path}': {kind} #{k + 1} lacks '{missing[0]}'")
            if extra:
                raise InputError(f"scene file '{path}': {kind} #{k + 1} has unknown key '{extra[0]}'")
            for key, value in body.items():
                _check_type(f"scene file '{path}': {kind} #{k + 1}", key, value)
    container = data.get("container")
    if not isinstance(container, dict) or "bounds" not in container:
        raise InputError(f"scene file '{path}': it needs [container] with bounds = [x0, y0, x1, y1]")
    extra = sorted(set(container) - _CONTAINER_KEYS)
    if extra:
        raise InputError(f"scene file '{path}': container has unknown key '{extra[0]}'")
    for key, value in container.items():
        _check_type(f"scene file '{path}': container", key, value)
    parameters = scene_file_parameters(path, data)

    def build(values) -> SceneBuilder:
        b = SceneBuilder(name)
        try:
            for body in data.get("box", []):
                b.add_box(**body)
            for body in data.get("blob", []):
                b.add_blob(**body)
            for body in data.get("strip", []):
                b.add_strip(**body)
            for body in data.get("strand", []):
                b.add_strand(**body)
            for body in data.get("collider", []):
                b.add_collider(**body)
            x0, y0, x1, y1 = (float(v) for v in container["bounds"])
            b.set_container(x0, y0, x1, y1, spacing=container.get("spacing"))
        except InputError as exc:
            raise InputError(f"scene file '{path}': {exc}") from None
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"scene file '{path}': a bad value: {exc}") from None
        return b

    return SceneDef(name=name, dimension=2, summary=str(data.get("summary", f"scene file {path}")), params=(), build=build,
                    solver_defaults=dict(parameters))
