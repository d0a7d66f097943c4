"""Scripted motion of colliders: time [s] to a translation and a rotation, and the quaternions it uses; the rows
of the solver's transforms, one call per collider or (BatchedMotion) all of a batch's replicas at once."""

from __future__ import annotations

import math
from operator import attrgetter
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


# NumPy >= 2 (NEP 50) keeps a float32 scalar's type in arithmetic with Python floats; NumPy 1 made it float64.
# A batched form that replays a scalar motion's float32 arithmetic must know which.
FLOAT32_STAYS = type(np.float32(1.0) * 1.0) is np.float32


class BatchedMotion:
    """A Motion whose instances in a batch (one scripted collider per replica) are evaluated at once.

    A subclass defines ``__call__(t)`` (one collider: the reference) and ``placements``, which gives for all
    of its instances at all times the floats that ``transform_rows`` makes of their calls, so that a batch's
    transforms cost a few numpy passes instead of a Python call per replica per substep.
    """

    def __call__(self, t: float):
        raise NotImplementedError

    @classmethod
    def placements(cls, motions: list, pivots: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """((S, R, 3) pivot + translation, (S, R) angle about +z [rad]), float64, of ``motions`` (R instances of
        ``cls``, about ``pivots`` (R, 3)) at ``times`` (S,): what ``transform_rows`` computes, bit for bit (a float32
        result held exactly in float64). None where it cannot promise that (values of other types): the caller
        then calls them one by one."""
        raise NotImplementedError


class Spin(BatchedMotion):
    """A turn about +z at ``omega`` [rad/s] about the collider's pivot: motion(t) = ((0, 0, 0), omega * t)."""

    def __init__(self, omega: float):
        self.omega = omega

    def __call__(self, t: float):
        return (0.0, 0.0, 0.0), self.omega * t

    @classmethod
    def placements(cls, motions, pivots, times):
        omega = list(map(attrgetter("omega"), motions))
        if set(map(type, omega)) - {float}:  # Python floats only (a numpy float64 would change the arithmetic)
            return None
        angles = np.multiply.outer(times, np.array(omega))  # t * omega: the same product as omega * t
        return np.broadcast_to(pivots + 0.0, (len(times),) + pivots.shape), angles


def transform_rows(motions: list, pivots: list[tuple[float, float, float]], times) -> np.ndarray:
    """(S, R, 7) rows (position, quaternion x, y, z, w) of scripted ``motions`` about ``pivots`` (Python floats: a
    numpy float64 pivot would change the arithmetic of a float32 translation) at ``times``, one call each."""
    rows = []
    for t in times:
        for motion, (px, py, pz) in zip(motions, pivots):
            (dx, dy, dz), r = motion(t)
            # an angle about +z, as rotation_quaternion writes it (inlined: a call per collider per substep)
            q = (0.0, 0.0, math.sin(r / 2), math.cos(r / 2)) if type(r) is float else rotation_quaternion(r)
            rows.append((px + dx, py + dy, pz + dz) + q)
    return np.array(rows, dtype=np.float64).reshape(len(times), len(motions), 7)


def batched_transform_rows(cls, motions: list, pivots: np.ndarray, times) -> np.ndarray | None:
    """``transform_rows`` of ``motions`` (instances of the BatchedMotion ``cls``) through ``cls.placements``, or None."""
    times = np.asarray(times, dtype=np.float64)
    placed = cls.placements(motions, pivots, times)
    if placed is None:
        return None
    positions, angles = placed
    rows = np.empty(angles.shape + (7,), dtype=np.float64)
    rows[..., :3] = positions
    rows[..., 3:] = angle_quaternions(angles)
    return rows


def angle_quaternions(angles: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (0, 0, sin(a/2), cos(a/2)) of angles about +z: math.sin and math.cos, as the scalar
    path, on each distinct value (bit pattern: -0.0 apart) once; numpy's own may differ in the last bit."""
    halves = np.ascontiguousarray(angles, dtype=np.float64) / 2
    out = np.zeros(halves.shape + (4,), dtype=np.float64)
    if not halves.any() and not np.signbit(halves).any():  # all +0.0 (no turn): sin 0.0, cos 1.0
        out[..., 3] = 1.0
        return out
    bits, inverse = np.unique(halves.view(np.int64), return_inverse=True)
    distinct = bits.view(np.float64).tolist()
    out[..., 2] = np.fromiter(map(math.sin, distinct), np.float64, len(distinct))[inverse.reshape(halves.shape)]
    out[..., 3] = np.fromiter(map(math.cos, distinct), np.float64, len(distinct))[inverse.reshape(halves.shape)]
    return out
