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
"""

from __future__ import annotations

import json
import os
from typing import Any

from .builder import SceneBuilder
from .errors import InputError
from .scene import SceneDef

_BODY_ARGS = {
    "box": ({"name", "center", "size"}, {"angle", "velocity", "density"}),
    "blob": ({"name", "center", "radius"}, {"segments", "velocity", "density", "compliance", "area_compliance"}),
    "strip": ({"name", "x0", "x1", "y", "thickness", "segments"}, {"density", "compliance", "area_compliance", "pin_ends"}),
    "strand": ({"name", "points"}, {"pinned", "density", "compliance", "velocity"}),
    "collider": ({"name", "points"}, {"closed"}),
}
_TOP_KEYS = {"name", "summary", "dimension", "container", "parameters"} | set(_BODY_ARGS)


def list_scenes() -> list[SceneDef]:
    from .scenes import BUILTIN

    return list(BUILTIN.values())


def load_scene(name_or_path: str) -> SceneDef:
    """A built-in scene by name, or a scene file by path; InputError names what is wrong."""
    from .scenes import BUILTIN

    if name_or_path in BUILTIN:
        return BUILTIN[name_or_path]
    if os.path.splitext(name_or_path)[1].lower() in (".toml", ".json"):
        return load_scene_file(name_or_path)
    raise InputError(f"unknown scene '{name_or_path}' (built-in: {', '.join(BUILTIN)}; or a .toml/.json scene file)")


def _read(path: str) -> dict[str, Any]:
    if not os.path.isfile(path):
        raise InputError(f"scene file '{path}' does not exist")
    try:
        if path.lower().endswith(".json"):
            with open(path, encoding="utf-8") as f:
                return json.load(f)
        try:
            import tomllib
        except ModuleNotFoundError:  # Python 3.10
            import tomli as tomllib
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"scene file '{path}' cannot be parsed: {exc}") from None


def load_scene_file(path: str) -> SceneDef:
    data = _read(path)
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise InputError(f"scene file '{path}': unknown key '{unknown[0]}'")
    if int(data.get("dimension", 2)) != 2:
        raise InputError(f"scene file '{path}': only 2D scene files are supported")
    name = str(data.get("name", os.path.splitext(os.path.basename(path))[0]))
    for kind, (required, optional) in _BODY_ARGS.items():
        for k, body in enumerate(data.get(kind, [])):
            if not isinstance(body, dict):
                raise InputError(f"scene file '{path}': {kind} #{k + 1} is not a table")
            missing = sorted(required - set(body))
            extra = sorted(set(body) - required - optional)
            if missing:
                raise InputError(f"scene file '{path}': {kind} #{k + 1} lacks '{missing[0]}'")
            if extra:
                raise InputError(f"scene file '{path}': {kind} #{k + 1} has unknown key '{extra[0]}'")
    container = data.get("container")
    if not isinstance(container, dict) or "bounds" not in container:
        raise InputError(f"scene file '{path}': it needs [container] with bounds = [x0, y0, x1, y1]")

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
        except (TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"scene file '{path}': a bad value: {exc}") from None
        return b

    return SceneDef(name=name, dimension=2, summary=str(data.get("summary", f"scene file {path}")), params=(), build=build,
                    solver_defaults=dict(data.get("parameters", {})))
