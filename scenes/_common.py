"""Small helpers shared by the built-in scenes."""

import math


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
