"""Named parameters of scenes and of the solver: defaults, units, meanings, parsing and checks."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

from .limits import DEFAULT_MAX_PARTICLES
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


SHARED = "shared"  # the merged solver of a batch applies it to every replica alike: part of the batch key
PER_REPLICA = "per_replica"  # each replica of a batch has its own


def setting(default, unit: str, meaning: str, *, low=None, high=None, choices=None, batch: str = SHARED, parameter: bool = True):
    """A field of SolverSettings: its default, unit, meaning and bounds, declared once. ``parameter``: a
    named parameter (CLI ``--set``, scene files, sweeps, the USD's parameter dictionary); False for a
    switch of the Python API only."""
    meta = {"unit": unit, "meaning": meaning, "low": low, "high": high, "choices": choices, "batch": batch, "parameter": parameter}
    return field(default=default, metadata=meta)


@dataclass
class SolverSettings:
    """Every solver and run setting, each declared once here: the CLI's parameter table, scene resolution,
    the sweep file checks, the batch key and the Python API's defaults are derived from these fields, so
    ``SolverSettings()`` runs what ``airmesh run`` runs. Values are checked like a ``--set`` of them."""

    frames: int = setting(120, "frames", "frames to simulate after frame 0", low=0)
    fps: float = setting(60.0, "1/s", "frames per second of the animation", low=1e-3)
    substeps: int = setting(8, "", "PBD substeps per frame (with adaptive_substeps: the fewest a frame takes)", low=1, high=10000)
    adaptive_substeps: bool = setting(True, "", "choose each frame's substeps from the motion (particle and collider speeds against the air elements' heights and the objects' sizes, between substeps and max_substeps) and redo a frame that ends with new inverted air elements at twice the substeps, up to max_substeps")
    max_substeps: int = setting(64, "", "adaptive_substeps: the most substeps a frame may take", low=1, high=10000)
    iterations: int = setting(4, "", "solver iterations per substep", low=1, high=10000)
    solver: str = setting("gs", "", "gs (graph-colored Gauss-Seidel), jacobi, serial (reference), or vgs (particle-colored Gauss-Seidel: one launch per particle color for every kind of constraint; its air shares are over-relaxed by relaxation)", choices=("gs", "jacobi", "serial", "vgs"))
    gs_launch: str = setting("auto", "", "how gs launches: colors (one launch per color, per sweep), block (whole substeps in one thread block: 2D, for scenes whose colors a block covers; the same arithmetic), or auto: block on the CPU (where both are one ordered walk of the colors) and on CUDA for 2D scenes whose largest color (of a batch: of a replica) has at most 1024 constraints, colors otherwise", choices=("auto", "colors", "block"))
    air_passes: int = setting(4, "", "extra sweeps of the air constraints alone at the end of each substep", low=0, high=1000)
    air_friction: float = setting(0.1, "", "contact friction: in air elements pressed below twice their minimum, free vertices' velocities are pulled this fraction per substep toward the element's mean", low=0.0, high=1.0)
    collider_friction: float = setting(0.0, "", "Coulomb friction coefficient between objects and kinematic geometry (walls, colliders) in pressed air: their tangential relative velocity is removed up to this times the air's push, per substep (0 = off; 0.5 stops resting bodies creeping but costs 21 % of the Cat Walk frame on an H100; its bound is the air's net push against kinematic geometry: on an inclined plane gs and jacobi slide at g (sin - mu cos) within 5 %, 3D jacobi at mu 0.2 within 14 %; vgs (experimental) slides 6-23 % fast in 2D and sticks in 3D: docs/LIMITS.md)", low=0.0)
    object_friction: float = setting(0.0, "", "Coulomb friction coefficient between free objects (cloth on cloth, body on body) in pressed air of two or more objects and no kinematic vertex: each vertex's tangential velocity relative to the element's mean is removed up to this times the air's net push of the vertex (its moves summed as vectors over those elements) over dt, per substep, before air_friction pulls what is left (0 = off; on an inclined plane the rate of sliding is right within 3 % with every solver, 3D vgs within 6 %: docs/LIMITS.md)", low=0.0)
    contact_mass_ratio: float = setting(10.0, "", "0 = exact masses in contact; > 0: air constraints treat no vertex as more than this many times lighter than another in the same element (10 by default since issue 12: supports 1:1000 stacks; contacts between masses more than 10x apart then do not conserve momentum exactly)", low=0.0)
    deterministic: bool = setting(False, "", "jacobi: gather each particle's corrections in a fixed order instead of atomic sums, so that CUDA runs are bit-identical (gs and vgs always are)")
    jacobi_gather: bool = setting(False, "", "jacobi (the other solvers do not read it, as deterministic): sweep the air one thread per particle, each evaluating its air elements and summing its own corners' corrections in a fixed order (no atomics, bit-identical run to run; a violated element is evaluated once per corner, about 4x the arithmetic, so slower on the CPU); with deterministic=true the air uses this gather and the other constraints keep the stored corrections")
    relaxation: float = setting(1.5, "", "Jacobi over-relaxation factor (1.5: the most robust measured, 2D pareto and the 3D Dancer drop); vgs: over-relaxation of its air shares", low=0.01, high=4.0)
    chebyshev_rho: float = setting(0.0, "", "jacobi, experimental: Chebyshev semi-iterative acceleration (Wang 2015) of each substep's iterations with this estimate of the spectral radius (0 = off, the default; no robustness gain measured, and rho near 1 or momentum in the air passes breaks the air: docs/LIMITS.md)", low=0.0, high=0.9999)
    chebyshev_start: int = setting(2, "", "jacobi with chebyshev_rho > 0: plain iterations before the first accelerated one (the paper's S)", low=1, high=10000)
    chebyshev_air: str = setting("plain", "", "jacobi with chebyshev_rho > 0: the air passes plain, continuing the iterations' Chebyshev sequence (continue), or on one of their own (restart: chebyshev_start plain passes first)", choices=("plain", "continue", "restart"))
    gravity: float = setting(-9.81, "m/s^2", "gravity along y")
    damping: float = setting(0.5, "1/s", "velocity damping rate", low=0.0)
    object_min_area: float = setting(0.1, "", "2D: object triangles are kept above this fraction of their rest area by a unilateral constraint like the air's, projected with it (so a crushed body flattens instead of folding through itself; 0 = off)", low=0.0, high=0.9)
    min_area_fraction: float = setting(1e-3, "", "air elements are restored to this fraction of their rest area", low=0.0, high=0.5, batch=PER_REPLICA)
    air_min_height: float = setting(0.0, "m", "the air's minimum lowered where min_area_fraction would hold two parts (objects, colliders) farther apart than this (their gap at rest: a vertex to the other's face, or edge to edge): what comes to rest on another lies within this of it, not at min_area_fraction of its starting distance (0 = off; 0.002 lays a dropped cloth on a floor, at a price: docs/LIMITS.md)", low=0.0, batch=PER_REPLICA)
    remesh_interval: int = setting(1, "substeps", "remesh every this many substeps (0 = off)", low=0)
    remesh_on: str = setting("auto", "", "where 2D edge flips run: device (kernels inside the captured substep loop, read back once a frame; gs only), host (candidates read back every substep, flipped in numpy), or auto: device on CUDA, host on the CPU (the two choose flips differently: docs/LIMITS.md)", choices=("auto", "host", "device"))
    remesh_lookahead: float = setting(0.0, "substeps", "flip edges also by the quality the air will have this many substeps ahead at the current velocities (0 = now only): lets contacts slide past wall vertices", low=0.0)
    # Chosen with the sweep of benchmarks/bench_remesh.py. Up to 0.8 the threshold itself prevents
    # flip-flopping (a fresh flip lands well above it); at 1.0 edges oscillate under jitter. The hysteresis is
    # relative: an absolute one blocks the small but needed gains of sliver pairs between resting bodies.
    flip_quality: float = setting(0.8, "", "air elements below this quality are flip candidates (2D: the edges of triangles; 3D: the faces and edges of tets, the paper's eq. 4 quality)", low=0.0, high=1.0)
    flip_hysteresis: float = setting(0.05, "", "a flip must raise the minimum quality of the elements it replaces by more than this fraction of it", low=0.0, high=10.0)
    quality_floor: float = setting(0.02, "", "remesh at once when the minimum air quality falls below this (0 = never)", low=0.0, high=1.0, batch=PER_REPLICA)
    rescue_flips: bool = setting(True, "", "3D, adaptive_substeps, a run (or a batch's replica) without remeshing: a frame still inverted at max_substeps is run once more from its start after 3D flips of the air tets below quality 0.01 there (each new tet keeps a simulated vertex), kept if it ends with fewer inverted tets: where the air locks, tets pressed flat in pairs that cannot both keep their minimum (docs/LIMITS.md); off or no better: the frame is kept as it was (unresolved)")
    check_intersections: bool = setting(True, "", "run the independent exact intersection check (and the 3D layer-order check) on the frames measure_every selects", batch=PER_REPLICA)
    measure_every: int = setting(1, "frames", "check frames 0, N, 2N, ... and the last one with the exact intersection check (1: every frame, the default; larger values trade that guarantee for speed, and the summary names the frames checked)", low=1)
    max_particles: int = setting(DEFAULT_MAX_PARTICLES, "", "refuse to build a scene of more particles than this (counted before building: a typo in a size or spacing would otherwise build for minutes and take gigabytes)", low=1, batch=PER_REPLICA)
    # capture the substep loop as a graph (CUDA graph on GPUs; Warp's CPU graph on the CPU, which cuts the
    # per-launch overhead from microseconds to a fraction of one)
    use_graph: bool = setting(True, "", "capture the substep loop as a graph", parameter=False)

    def __post_init__(self):
        for f in fields(self):
            if f.metadata["parameter"]:
                setattr(self, f.name, _PARAM_OF_FIELD[f.name].parse(getattr(self, f.name)))

    @property
    def mode(self) -> str:
        """The solver: gs, jacobi, serial or vgs (the parameter ``solver``)."""
        return self.solver

    @classmethod
    def from_values(cls, values: dict[str, Any], **switches) -> "SolverSettings":
        """The settings among resolved parameters (a scene's own parameters are ignored)."""
        return cls(**{name: values[name] for name in PARAMETER_NAMES if name in values}, **switches)

    def batch_key(self) -> tuple:
        """Runs with equal keys (of one scene) can run as replicas of one batch."""
        return tuple((name, getattr(self, name)) for name in BATCH_KEY)


def _param(f) -> Param:
    m = f.metadata
    return Param(f.name, f.default, m["unit"], m["meaning"], low=m["low"], high=m["high"], choices=m["choices"])


_SETTING_FIELDS = [f for f in fields(SolverSettings) if f.metadata["parameter"]]
# The named solver parameters shared by every scene (a scene may change a default, e.g. its frames).
SOLVER_PARAMS = tuple(_param(f) for f in _SETTING_FIELDS)
_PARAM_OF_FIELD = {p.name: p for p in SOLVER_PARAMS}
PARAMETER_NAMES = tuple(p.name for p in SOLVER_PARAMS)
# Settings the merged solver of a batch applies to every replica: runs differing in one never share a batch.
BATCH_KEY = tuple(f.name for f in _SETTING_FIELDS if f.metadata["batch"] == SHARED)
SOLVER_MODES = _PARAM_OF_FIELD["solver"].choices


def air_minimum(values: dict[str, Any]) -> dict[str, float]:
    """The settings of the air's minimum, as ``SceneBuilder.finalize`` takes them (one place names them)."""
    return {"min_area_fraction": float(values["min_area_fraction"]), "air_min_height": float(values["air_min_height"])}


def batch_key(values: dict[str, Any]) -> tuple:
    """Resolved parameters with equal keys (of one scene) can run as replicas of one batch."""
    return tuple((k, values[k]) for k in BATCH_KEY)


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


def scene_file_parameters(path: str, data: dict) -> dict:
    """A scene file's [parameters] table, each value checked like a --set of it (2D and 3D scene files)."""
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        raise InputError(f"scene file '{path}': 'parameters' must be a table ([parameters])")
    shared = param_table(SOLVER_PARAMS)
    for key, value in parameters.items():
        if key not in shared:
            raise InputError(f"scene file '{path}': parameters has unknown key '{key}' (it sets solver parameters: see 'airmesh scenes {path}')")
        try:
            shared[key].parse(value)
        except InputError as exc:
            raise InputError(f"scene file '{path}': parameters.{key}: {exc}") from None
    return parameters


def parse_set_options(items: list[str]) -> dict[str, str]:
    """Splits repeated ``--set KEY=VALUE`` options."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--set '{item}': expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out
