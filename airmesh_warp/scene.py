"""A scene definition: a name, its parameters, and a function that builds it into a SceneBuilder."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any, Callable

from .builder import SceneBuilder
from .limits import DEFAULT_MAX_PARTICLES, particle_limit
from .errors import InputError
from .params import SOLVER_PARAMS, Param, param_table, resolve



def _two_stages(geometry, dress, values: dict[str, Any]) -> SceneBuilder:
    """A scene's build of two stages in one call: dress(geometry(values), values)."""
    b = geometry(values)
    dress(b, values)
    return b


@dataclass
class SceneDef:
    """``build(values)`` receives every resolved parameter (scene and solver) and returns a builder.
    ``solver_defaults`` changes the default of shared solver parameters for this scene.

    A scene may also give its build as two stages (then ``build`` is left out: ``dress(geometry(values), values)``):
    ``geometry`` what points of equal geometry share (a batch runs it once for them: shared_build.GeometryMemo
    keys it on the parameters it reads), ``dress`` what each point adds to a copy of it (its own numbers,
    motions and hooks)."""

    name: str
    dimension: int
    summary: str
    params: tuple[Param, ...]
    build: Callable[[dict[str, Any]], SceneBuilder] | None = None  # None: made of geometry and dress
    solver_defaults: dict[str, Any] = field(default_factory=dict)
    geometry: Callable[[Any], SceneBuilder] | None = None
    dress: Callable[[SceneBuilder, dict[str, Any]], None] | None = None

    def __post_init__(self):
        if self.build is None:
            if self.geometry is None or self.dress is None:
                raise ValueError(f"scene '{self.name}' needs build, or geometry and dress")
            self.build = functools.partial(_two_stages, self.geometry, self.dress)

    def parameters(self) -> dict[str, Param]:
        """Every parameter of this scene, its own first, then the solver's with this scene's defaults."""
        shared = [p.with_default(p.parse(self.solver_defaults[p.name])) if p.name in self.solver_defaults else p for p in SOLVER_PARAMS]
        return param_table(list(self.params) + shared)

    def builder(self, values: dict[str, Any], shared=None) -> SceneBuilder:
        """``build(values)`` within the particle limit ``values["max_particles"]``: a scene that would be
        larger is refused (InputError naming what is too large) before its geometry is generated. ``shared``: a
        batch's shared_build.GeometryMemo, whose geometry a scene of two stages dresses a copy of."""
        try:
            with particle_limit(values.get("max_particles", DEFAULT_MAX_PARTICLES)):
                if shared is None or self.geometry is None:
                    return self.build(values)
                b = shared.geometry_of(self, values).copy()
                self.dress(b, values)
                return b
        except (OverflowError, MemoryError) as exc:
            raise InputError(f"scene '{self.name}': its parameters make a scene too large to build ({type(exc).__name__}: {exc})") from None

    def resolve(self, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        return resolve(self.parameters(), overrides or {}, self.name)

    def resolve_each(self, overrides: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """``resolve`` of each of ``overrides`` (a batch's points), the parameter table made once."""
        params = self.parameters()
        return [resolve(params, o or {}, self.name) for o in overrides]
