"""chebyshev_rho > 0 (jacobi, experimental): the buffers and blend weights of the Chebyshev-accelerated sweeps
(Wang 2015; kernels/integrate.py's apply_chebyshev_deltas and chebyshev_omegas)."""

from __future__ import annotations

from typing import NamedTuple

import warp as wp

from .kernels import integrate as ik
from .params import SolverSettings


class Chebyshev(NamedTuple):
    """chebyshev_rho > 0: the last two accelerated iterates, the weights of a substep's sweeps (None: plain)."""
    last: wp.array
    older: wp.array
    iterations: list
    passes: list


def schedule(s: SolverSettings) -> tuple[list, list]:
    """The blend weights of the iterations and of the air passes (None: a plain pass), from chebyshev_air."""
    rho, start = s.chebyshev_rho, s.chebyshev_start
    if s.chebyshev_air == "continue":
        omegas = ik.chebyshev_omegas(s.iterations + s.air_passes, rho, start)
        return omegas[: s.iterations], omegas[s.iterations :]
    passes = ik.chebyshev_omegas(s.air_passes, rho, start) if s.chebyshev_air == "restart" else [None] * s.air_passes
    return ik.chebyshev_omegas(s.iterations, rho, start), passes


def chebyshev_of(s: SolverSettings, num_particles: int, device) -> Chebyshev | None:
    """The Chebyshev sequence's buffers and weights where jacobi runs with chebyshev_rho > 0, else None."""
    if s.mode != "jacobi" or s.chebyshev_rho <= 0.0:
        return None
    n = num_particles
    return Chebyshev(wp.zeros(n, dtype=wp.vec3, device=device), wp.zeros(n, dtype=wp.vec3, device=device), *schedule(s))
