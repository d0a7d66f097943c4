"""Named parameters of scenes and of the solver: defaults, units, meanings, parsing and checks."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from .builder import DEFAULT_MAX_PARTICLES
from .errors import InputError


@dataclass(frozen=True)
class Param:
    """One parameter. ``low``/``high`` are inclusive bounds; ``choices`` restricts a str."""

    name: str
    default: Any
    unit: str
    meaning: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None

    @property
    def kind(self) -> type:
        return type(self.default)

    def with_default(self, default) -> "Param":
        return replace(self, default=default)

    def parse(self, text: str | Any):
        """Converts a command-line string (or a Python value) and checks it; raises InputError."""
        kind = self.kind
        try:
            if kind is bool:
                if isinstance(text, bool):
                    value = text
                elif str(text).lower() in ("1", "true", "yes", "on"):
                    value = True
                elif str(text).lower() in ("0", "false", "no", "off"):
                    value = False
                else:
                    raise ValueError
            elif kind is int:
                if isinstance(text, float) and not text.is_integer():
                    raise ValueError
                value = int(text) if not isinstance(text, str) else int(text.strip(), 10)
            elif kind is float:
                value = float(text)
                if value != value or value in (float("inf"), float("-inf")):
                    raise ValueError
            else:
                value = str(text)
        except (TypeError, ValueError):
            raise InputError(f"parameter '{self.name}': '{text}' is not a valid {kind.__name__}") from None
        if self.low is not None and value < self.low:
            raise InputError(f"parameter '{self.name}': {value} is below the minimum {self.low}")
        if self.high is not None and value > self.high:
            raise InputError(f"parameter '{self.name}': {value} is above the maximum {self.high}")
        if self.choices is not None and value not in self.choices:
            raise InputError(f"parameter '{self.name}': '{value}' is not one of {', '.join(self.choices)}")
        return value


# Shared by every scene; a scene may change a default (e.g. its number of frames).
SOLVER_PARAMS = (
    Param("frames", 120, "frames", "frames to simulate after frame 0", low=0),
    Param("fps", 60.0, "1/s", "frames per second of the animation", low=1e-3),
    Param("substeps", 8, "", "PBD substeps per frame (with adaptive_substeps: the fewest a frame takes)", low=1, high=10000),
    Param("adaptive_substeps", True, "", "choose each frame's substeps from the motion (particle and collider speeds against the air elements' heights and the objects' sizes, between substeps and max_substeps) and redo a frame that ends with new inverted air elements at twice the substeps, up to max_substeps"),
    Param("max_substeps", 64, "", "adaptive_substeps: the most substeps a frame may take", low=1, high=10000),
    Param("iterations", 4, "", "solver iterations per substep", low=1, high=10000),
    Param("solver", "gs", "", "gs (graph-colored Gauss-Seidel), jacobi, serial (reference), or vgs (particle-colored Gauss-Seidel: one launch per particle color for every kind of constraint; its air shares are over-relaxed by relaxation)", choices=("gs", "jacobi", "serial", "vgs")),
    Param("air_passes", 4, "", "extra sweeps of the air constraints alone at the end of each substep", low=0, high=1000),
    Param("air_friction", 0.1, "", "contact friction: in air elements pressed below twice their minimum, free vertices' velocities are pulled this fraction per substep toward the element's mean", low=0.0, high=1.0),
    Param("collider_friction", 0.0, "", "Coulomb friction coefficient between objects and kinematic geometry (walls, colliders) in pressed air: their tangential relative velocity is removed up to this times the air's push, per substep (0 = off)", low=0.0),
    Param("contact_mass_ratio", 0.0, "", "0 = exact masses in contact; > 0: air constraints treat no vertex as more than this many times lighter than another in the same element (supports 1:1000 stacks; contacts then do not conserve momentum exactly)", low=0.0),
    Param("deterministic", False, "", "jacobi: gather each particle's corrections in a fixed order instead of atomic sums, so that CUDA runs are bit-identical (gs and vgs always are)"),
    Param("relaxation", 1.5, "", "Jacobi over-relaxation factor (1.5: the most robust measured, 2D pareto and the 3D Dancer drop); vgs: over-relaxation of its air shares", low=0.01, high=4.0),
    Param("gravity", -9.81, "m/s^2", "gravity along y"),
    Param("damping", 0.5, "1/s", "velocity damping rate", low=0.0),
    Param("object_min_area", 0.1, "", "2D: object triangles are kept above this fraction of their rest area by a unilateral constraint like the air's, projected with it (so a crushed body flattens instead of folding through itself; 0 = off)", low=0.0, high=0.9),
    Param("min_area_fraction", 1e-3, "", "air elements are restored to this fraction of their rest area", low=0.0, high=0.5),
    Param("remesh_interval", 1, "substeps", "remesh every this many substeps (0 = off)", low=0),
    Param("remesh_lookahead", 0.0, "substeps", "flip edges also by the quality the air will have this many substeps ahead at the current velocities (0 = now only): lets contacts slide past wall vertices", low=0.0),
    Param("flip_quality", 0.8, "", "air elements below this quality are flip candidates (2D: the edges of triangles; 3D: the faces and edges of tets, the paper's eq. 4 quality)", low=0.0, high=1.0),
    Param("flip_hysteresis", 0.05, "", "a flip must raise the minimum quality of the elements it replaces by more than this fraction of it", low=0.0, high=10.0),
    Param("quality_floor", 0.02, "", "remesh at once when the minimum air quality falls below this (0 = never)", low=0.0, high=1.0),
    Param("check_intersections", True, "", "run the independent segment intersection check every frame"),
    Param("max_particles", DEFAULT_MAX_PARTICLES, "", "refuse to build a scene of more particles than this (counted before building: a typo in a size or spacing would otherwise build for minutes and take gigabytes)", low=1),
)


def param_table(params) -> dict[str, Param]:
    table = {}
    for p in params:
        table[p.name] = p
    return table


def resolve(params: dict[str, Param], overrides: dict[str, Any], where: str) -> dict[str, Any]:
    """Defaults overlaid with overrides (strings or values). Unknown keys raise InputError."""
    unknown = sorted(set(overrides) - set(params))
    if unknown:
        raise InputError(f"{where}: unknown parameter '{unknown[0]}' (see 'airmesh scenes {where}')")
    values = {name: p.default for name, p in params.items()}
    for key, text in overrides.items():
        values[key] = params[key].parse(text)
    return values


def parse_set_options(items: list[str]) -> dict[str, str]:
    """Splits repeated ``--set KEY=VALUE`` options."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--set '{item}': expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out
