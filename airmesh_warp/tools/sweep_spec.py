"""The sweep file of ``airmesh sweep`` (sweep.py): read, checked and expanded into points before anything runs."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

from .. import scenes
from ..errors import InputError
from ..scenes_api import load_scene, read_toml

# Metrics every run gives (from the per-frame FrameMetrics, as RunSummary reduces them).
METRICS = ("max_inverted", "intersections", "flips", "min_quality", "max_air_violation", "max_distance_error")
TRAJECTORY_METRIC = "trajectory_error"  # needs a [reference] table
TIMING_COLUMNS = ("ms_per_frame", "wall_s")
_TOP_KEYS = {"scene", "description", "combine", "frames", "repeats", "metrics", "set", "axes", "reference"}
_RANGE_KEYS = {"start", "stop", "num", "step", "log"}
MAX_POINTS = 100_000
DEFAULT_BATCH = 16


# -- the sweep file ---------------------------------------------------------------------------------


@dataclass
class Point:
    """One run of the sweep: ``overrides`` (set + axes) resolved into ``values``; ``id`` names it in the
    results (a hash of the scene, every resolved value and the repeat), so that a re-run can skip it."""

    index: int
    repeat: int
    axes: dict[str, Any]
    overrides: dict[str, Any]
    values: dict[str, Any]
    id: str


@dataclass
class SweepSpec:
    path: str
    name: str
    scene_ref: str  # what load_scene takes, absolute for a scene file (workers load it again)
    scene: Any  # SceneDef
    fixed: dict[str, Any]
    axes: dict[str, list]
    combine: str
    repeats: int
    metrics: list[str]
    reference: dict[str, Any] | None
    points: list[Point] = field(default_factory=list)
    description: str = ""

    @property
    def columns(self) -> list[str]:
        return ["point", "repeat", *self.axes, "status", "ms_per_frame", "frames", *self.metrics, "batch", "wall_s", "device", "error", "id"]


def builtin_sweeps() -> dict[str, str]:
    """Built-in sweep files by name: ``scenes/sweep_<name>.toml`` answers to ``<name>`` and ``sweep_<name>``."""
    folder = os.path.dirname(scenes.__file__)
    out = {}
    for f in sorted(os.listdir(folder)):
        if f.startswith("sweep_") and f.endswith(".toml"):
            stem = f[: -len(".toml")]
            out[stem[len("sweep_") :]] = out[stem] = os.path.join(folder, f)
    return out


def find_sweep_file(ref: str) -> str:
    if os.path.isfile(ref):
        return ref
    found = builtin_sweeps().get(ref)
    if found is None:
        names = sorted(k for k in builtin_sweeps() if not k.startswith("sweep_"))
        raise InputError(f"sweep '{ref}' is neither a file nor a built-in sweep (built-in: {', '.join(names) or 'none'})")
    return found


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _tidy(v: float):
    """Range values rounded to 12 significant digits: 0.1 + 2 * 0.1 is 0.3, here and in the point ids."""
    return float(f"{v:.12g}")


def axis_values(where: str, spec) -> list:
    """The values of one axis: a non-empty list of scalars, or a range table (see the module docstring)."""
    if isinstance(spec, list):
        if not spec:
            raise InputError(f"{where}: the list is empty")
        for k, v in enumerate(spec):
            if not isinstance(v, (bool, int, float, str)):
                raise InputError(f"{where}[{k}]: {v!r} is not a number, string or boolean")
        return list(spec)
    if not isinstance(spec, dict):
        raise InputError(f"{where}: expected a list of values or a range {{start, stop, num}} / {{start, stop, step}}, got {spec!r}")
    unknown = sorted(set(spec) - _RANGE_KEYS)
    if unknown:
        raise InputError(f"{where}.{unknown[0]}: unknown range key (known: {', '.join(sorted(_RANGE_KEYS))})")
    for key in ("start", "stop"):
        if key not in spec:
            raise InputError(f"{where}: a range needs '{key}'")
        if not is_number(spec[key]):
            raise InputError(f"{where}.{key}: {spec[key]!r} is not a number")
    if ("num" in spec) == ("step" in spec):
        raise InputError(f"{where}: a range needs exactly one of 'num' and 'step'")
    start, stop = spec["start"], spec["stop"]
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise InputError(f"{where}.log: {log!r} is not true or false")
    if "num" in spec:
        num = spec["num"]
        if not isinstance(num, int) or isinstance(num, bool) or num < 1:
            raise InputError(f"{where}.num: {num!r} is not a positive integer")
        if num > MAX_POINTS:
            raise InputError(f"{where}.num: {num} values are more than the {MAX_POINTS} a sweep may have")
        if log:
            if start <= 0 or stop <= 0:
                raise InputError(f"{where}: a log range needs start > 0 and stop > 0")
            values = [start * (stop / start) ** (k / (num - 1)) if num > 1 else start for k in range(num)]
        else:
            values = [start + (stop - start) * k / (num - 1) if num > 1 else start for k in range(num)]
        values = [_tidy(v) for v in values]
        if isinstance(start, int) and isinstance(stop, int) and all(v.is_integer() for v in values):
            values = [int(v) for v in values]
        return values
    if log:
        raise InputError(f"{where}.log: only a range with 'num' can be logarithmic")
    step = spec["step"]
    if not is_number(step) or step == 0:
        raise InputError(f"{where}.step: {step!r} is not a non-zero number")
    span = (stop - start) / step
    if span < 0:
        raise InputError(f"{where}: step {step} does not lead from {start} to {stop}")
    count = int(math.floor(span + 1e-9)) + 1
    if count > MAX_POINTS:
        raise InputError(f"{where}: {count} values are more than the {MAX_POINTS} a sweep may have")
    if all(isinstance(v, int) for v in (start, stop, step)):
        return [start + k * step for k in range(count)]
    return [_tidy(start + k * step) for k in range(count)]


def _point_id(scene_name: str, values: dict, repeat: int) -> str:
    text = json.dumps({"scene": scene_name, "values": values, "repeat": repeat}, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def load_sweep(ref: str) -> SweepSpec:
    """Reads and checks a sweep file (path or built-in name) and expands its points; InputError names
    the key at fault. Nothing runs."""
    path = find_sweep_file(ref)
    data = read_toml(path, "sweep file")
    where = os.path.basename(path)
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise InputError(f"{where}: unknown key '{unknown[0]}' (known: {', '.join(sorted(_TOP_KEYS))})")
    if "scene" not in data or not isinstance(data["scene"], str):
        raise InputError(f"{where}: 'scene' (a built-in scene name or a scene file) is required")
    scene_ref = data["scene"]
    if os.path.splitext(scene_ref)[1].lower() in (".toml", ".json"):
        scene_ref = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(path)), scene_ref))
    try:
        scene = load_scene(scene_ref)
    except InputError as exc:
        raise InputError(f"{where}: scene: {exc}") from None
    params = scene.parameters()

    def table(key) -> dict:
        t = data.get(key, {})
        if not isinstance(t, dict):
            raise InputError(f"{where}: '{key}' must be a table ([{key}])")
        return t

    def check_param(loc: str, name: str, value):
        if name not in params:
            raise InputError(f"{where}: {loc}: scene '{scene.name}' has no parameter '{name}' (see 'airmesh scenes {scene.name}')")
        try:
            return params[name].parse(value)
        except InputError as exc:
            raise InputError(f"{where}: {loc}: {exc}") from None

    fixed = {k: check_param(f"set.{k}", k, v) for k, v in table("set").items()}
    if "frames" in data:
        if "frames" in fixed:
            raise InputError(f"{where}: frames: given both at the top and in [set]")
        fixed["frames"] = check_param("frames", "frames", data["frames"])
    axes = {}
    for k, spec in table("axes").items():
        if k in fixed:
            raise InputError(f"{where}: axes.{k}: also fixed in [set] (or by 'frames')")
        raw = axis_values(f"axes.{k}", spec)
        if k not in params:
            check_param(f"axes.{k}", k, None)
        axes[k] = [check_param(f"axes.{k}[{i}]", k, v) for i, v in enumerate(raw)]
    reference = None
    if "reference" in data:
        reference = {k: check_param(f"reference.{k}", k, v) for k, v in table("reference").items()}

    combine = data.get("combine", "grid")
    if combine not in ("grid", "zip"):
        raise InputError(f"{where}: combine: '{combine}' is not 'grid' or 'zip'")
    if combine == "zip" and axes:
        lengths = {k: len(v) for k, v in axes.items()}
        first = next(iter(lengths))
        for k, n in lengths.items():
            if n != lengths[first]:
                raise InputError(f"{where}: axes.{k}: {n} values, but axes.{first} has {lengths[first]} (combine = 'zip' needs equal lengths)")
    repeats = data.get("repeats", 1)
    if not isinstance(repeats, int) or isinstance(repeats, bool) or repeats < 1:
        raise InputError(f"{where}: repeats: {repeats!r} is not a positive integer")

    default_metrics = list(METRICS) + ([TRAJECTORY_METRIC] if reference is not None else [])
    metrics = data.get("metrics", default_metrics)
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        raise InputError(f"{where}: metrics: expected a list of metric names")
    for k, m in enumerate(metrics):
        if m == TRAJECTORY_METRIC and reference is None:
            raise InputError(f"{where}: metrics[{k}]: '{m}' needs a [reference] table (the overrides of the reference run, e.g. solver = \"serial\")")
        if m not in METRICS and m != TRAJECTORY_METRIC:
            raise InputError(f"{where}: metrics[{k}]: unknown metric '{m}' (known: {', '.join(METRICS + (TRAJECTORY_METRIC,))})")
    if len(set(metrics)) != len(metrics):
        raise InputError(f"{where}: metrics: a metric is named twice")

    if combine == "grid":
        count = math.prod(len(v) for v in axes.values()) * repeats
        combos = itertools.product(*axes.values())
    else:
        count = (len(next(iter(axes.values()))) if axes else 1) * repeats
        combos = zip(*axes.values()) if axes else iter([()])
    if count > MAX_POINTS:
        raise InputError(f"{where}: axes: {count} points are more than the {MAX_POINTS} a sweep may have")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise InputError(f"{where}: description: expected a string")
    spec = SweepSpec(
        path=os.path.abspath(path), name=os.path.splitext(os.path.basename(path))[0], scene_ref=scene_ref, scene=scene,
        fixed=fixed, axes=axes, combine=combine, repeats=repeats, metrics=list(metrics), reference=reference, description=description,
    )
    for combo in combos:
        point_axes = dict(zip(axes, combo))
        overrides = {**fixed, **point_axes}
        try:
            values = scene.resolve(overrides)
            if reference is not None:
                scene.resolve({**overrides, **reference})
        except InputError as exc:
            raise InputError(f"{where}: point {point_axes}: {exc}") from None
        for r in range(repeats):
            spec.points.append(Point(len(spec.points), r, point_axes, overrides, values, _point_id(scene.name, values, r)))
    return spec
