"""Small helpers shared by the built-in scenes."""

import math

from airmesh_warp.params import Param


def smoothstep(u: float) -> float:
    """0 at u <= 0, 1 at u >= 1, with zero slope at both ends (no velocity jumps for kinematic parts)."""
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def press_hold_release(t: float, wait: float, press: float, hold: float, release: float) -> float:
    """Fraction of the full stroke at time t [s]: rises over ``press``, holds, returns over ``release``."""
    if t < wait + press:
        return smoothstep((t - wait) / press)
    if t < wait + press + hold:
        return 1.0
    return 1.0 - smoothstep((t - wait - press - hold) / release)


def rotation(angle: float):
    return math.cos(angle), math.sin(angle)


def sheet_params(stretch_compliance: float, density_meaning: str = "sheet density", edges: str = "the sheets' edges") -> tuple[Param, ...]:
    """The parameters of a cloth-like sheet's material: density, stretch and bending compliance (XPBD)."""
    return (
        Param("density", 0.2, "kg/m^2", density_meaning, low=1e-6),
        Param("stretch_compliance", stretch_compliance, "m/N", f"XPBD compliance of {edges}", low=0.0),
        Param("bend_compliance", 1e-2, "m/N", "XPBD compliance of the distances across interior edges (bending)", low=0.0),
    )
