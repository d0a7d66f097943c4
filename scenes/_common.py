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


# The bound on every length parameter of the built-in scenes [m] (README: Sizes).
MAX_LENGTH = 1000.0


def length(name: str, default: float, meaning: str, low: float) -> Param:
    """A length parameter [m], at least ``low`` and at most MAX_LENGTH."""
    return Param(name, default, "m", meaning, low=low, high=MAX_LENGTH)


def layer_count(default: int, what: str, low: int = 1, high: int = 64) -> Param:
    """The number of layers (``what``: strips, sheets) of a layered scene."""
    return Param("layers", default, "", f"number of {what}", low=low, high=high)


def compress_ratio(tool: str) -> Param:
    """How far a press goes (``tool``: piston, plate): until the gaps under it total this fraction of their rest height."""
    return Param("compress_ratio", 0.01, "", f"the gaps under the {tool} total at most this fraction of their rest height", low=0.0, high=1.0)


def press_params(tool: str, wait: float, press_speed: float, hold: float, release_speed: float,
                 press_speed_is: str = "speed") -> tuple[Param, ...]:
    """The timing of a scripted press (``tool``: piston, plate): wait, go down, hold at full press, go back up."""
    return (
        Param("wait_time", wait, "s", f"time before the {tool} starts", low=0.0),
        Param("press_speed", press_speed, "m/s", f"{press_speed_is} of the {tool} going down", low=1e-4),
        Param("hold_time", hold, "s", f"time the {tool} holds at full press", low=0.0),
        Param("release_speed", release_speed, "m/s", f"speed of the {tool} going back up", low=1e-4),
    )


def motion_params(period: float, ramp: float) -> tuple[Param, ...]:
    """The period of a body's scripted motion and the time over which it fades in."""
    return (
        Param("period", period, "s", "period of the motion", low=0.05),
        Param("ramp", ramp, "s", "the motion fades in over this time", low=0.0),
    )


def sheet_params(stretch_compliance: float, density_meaning: str = "sheet density", edges: str = "the sheets' edges") -> tuple[Param, ...]:
    """The parameters of a cloth-like sheet's material: density, stretch and bending compliance (XPBD)."""
    return (
        Param("density", 0.2, "kg/m^2", density_meaning, low=1e-6),
        Param("stretch_compliance", stretch_compliance, "m/N", f"XPBD compliance of {edges}", low=0.0),
        Param("bend_compliance", 1e-2, "m/N", "XPBD compliance of the distances across interior edges (bending)", low=0.0),
    )
