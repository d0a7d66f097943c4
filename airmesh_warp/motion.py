"""Scripted motion of colliders: time [s] to a translation and a rotation, and the quaternions it uses."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .errors import InputError

# A scripted motion maps time [s] to (translation [m], rotation) applied to the collider's rest points
# about its pivot. The rotation is an angle about +z [rad] (the 2D form) or, for 3D colliders, a unit
# quaternion (x, y, z, w) (see rotation_quaternion).
Motion = Callable[[float], tuple[tuple[float, float, float], "float | tuple[float, float, float, float]"]]


def rotation_quaternion(rotation) -> tuple[float, float, float, float]:
    """The (x, y, z, w) quaternion of a Motion's rotation: an angle about +z [rad] or a quaternion."""
    if type(rotation) is float or isinstance(rotation, (int, float, np.floating, np.integer)):
        return (0.0, 0.0, math.sin(rotation / 2), math.cos(rotation / 2))
    q = tuple(float(c) for c in rotation)
    if len(q) != 4:
        raise InputError(f"a motion's rotation must be an angle or a quaternion (x, y, z, w), got {rotation!r}")
    return q


def axis_angle_quaternion(axis, angle: float) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a rotation by ``angle`` [rad] about ``axis``."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    s = math.sin(angle / 2)
    return (float(a[0] * s), float(a[1] * s), float(a[2] * s), math.cos(angle / 2))


def quaternion_product(q, r) -> tuple[float, float, float, float]:
    """q * r (apply r first), both (x, y, z, w)."""
    x1, y1, z1, w1 = q
    x2, y2, z2, w2 = r
    return (
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    )
