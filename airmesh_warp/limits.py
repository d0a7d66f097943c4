"""How large a scene may be: the particle limit (the ``max_particles`` parameter) and the coordinate bound.

A bad size or spacing would otherwise make a scene build for minutes and take gigabytes; counts are
estimated before any geometry is generated.
"""

from __future__ import annotations

import contextlib
import contextvars
import math

from .errors import InputError

# The most particles a scene may have unless the caller allows more (the `max_particles` parameter): a
# bad size or spacing would otherwise make a scene build for minutes and take gigabytes. Counts are
# estimated before any geometry is generated. 2M particles take about a minute to tessellate on 2 cores.
DEFAULT_MAX_PARTICLES = 2_000_000
# The largest coordinate [m] a particle may have: positions are float32 on the device, and beyond this a
# scene's size is a typo, not a simulation.
MAX_COORDINATE = 1e6
_MAX_PARTICLES: contextvars.ContextVar[int] = contextvars.ContextVar("airmesh_max_particles", default=DEFAULT_MAX_PARTICLES)


@contextlib.contextmanager
def particle_limit(limit: int):
    """Builders made (and geometry generated) inside refuse scenes of more than ``limit`` particles."""
    token = _MAX_PARTICLES.set(int(limit))
    try:
        yield
    finally:
        _MAX_PARTICLES.reset(token)


def check_particle_count(count: float, what: str, already: int = 0, limit: int | None = None) -> None:
    """InputError when ``what`` would bring a scene of ``already`` particles above the limit (or when
    ``count`` is not a finite number: an overflowing size)."""
    limit = _MAX_PARTICLES.get() if limit is None else limit
    count = float(count)
    if not math.isfinite(count) or already + count > limit:
        total = already + count
        shown = f"{total:,.0f}" if math.isfinite(total) and total < 1e15 else f"{total:.3g}"
        need = f"would bring the scene to {shown} particles" if already else f"would need {shown} particles"
        raise InputError(f"{what} {need}, more than max_particles = {limit:,} (a larger size or spacing, or --set max_particles=N)")


def current_particle_limit() -> int:
    """The limit in force here (particle_limit's, else DEFAULT_MAX_PARTICLES)."""
    return _MAX_PARTICLES.get()
