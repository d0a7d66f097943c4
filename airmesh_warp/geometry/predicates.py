"""Exact geometric predicates for float64 points: orientation and in-circle.

Each predicate first evaluates its determinant in floating point and compares it with a proven
error bound (Shewchuk 1997, "Adaptive precision floating-point arithmetic and fast robust geometric
predicates", bounds ``ccwerrboundA`` and ``iccerrboundA``). Only when the bound cannot decide the
sign is the determinant recomputed exactly with Python integers (every float64 is a dyadic rational,
so scaling all coordinates by their common power-of-two denominator gives integers and leaves the
sign unchanged).

Shewchuk's bounds assume that no operation underflows or overflows. We make that assumption true
instead of hoping for it: the filter is trusted only when every non-zero coordinate difference lies in
``[2**-200, 2**200]``. Then every product and sum the filter forms is a normal float (products of up
to four such differences stay within ``[2**-904, 2**805]``), and any other input goes straight to the
exact path.
"""

from __future__ import annotations

import numpy as np

_EPS = 2.0**-53  # unit roundoff of float64 (half an ulp of 1.0)
#: Shewchuk's static error bound for orient2d, relative to |l| + |r|.
CCW_ERRBOUND = (3.0 + 16.0 * _EPS) * _EPS
#: Shewchuk's static error bound for incircle, relative to the permanent.
ICC_ERRBOUND = (10.0 + 96.0 * _EPS) * _EPS
#: Coordinate differences outside [SAFE_MIN, SAFE_MAX] (other than 0) bypass the filter.
SAFE_MIN = 2.0**-200
SAFE_MAX = 2.0**200

__all__ = [
    "CCW_ERRBOUND",
    "ICC_ERRBOUND",
    "SAFE_MIN",
    "SAFE_MAX",
    "orient2d",
    "incircle",
    "orient2d_many",
    "incircle_many",
    "orient2d_exact",
    "incircle_exact",
    "orient2d_int",
    "incircle_int",
    "exact_integer_coordinates",
]


def _sign(v) -> int:
    return (v > 0) - (v < 0)


def exact_integer_coordinates(values) -> list[int]:
    """Scales float64 values by one common power of two so that all become integers, exactly.

    Args:
        values: iterable of finite floats.

    Returns:
        Python ints ``k_i`` with ``values[i] == k_i / D`` for one ``D = 2**e > 0`` shared by all.
    """
    ratios = [float(v).as_integer_ratio() for v in values]
    if not ratios:
        return []
    # Denominators are powers of two, so the largest is a multiple of all of them.
    den = max(d for _, d in ratios)
    return [num * (den // d) for num, d in ratios]


def orient2d_int(ax: int, ay: int, bx: int, by: int, cx: int, cy: int) -> int:
    """Exact sign of the orientation determinant for integer (or Fraction) coordinates."""
    return _sign((ax - cx) * (by - cy) - (ay - cy) * (bx - cx))


def incircle_int(ax, ay, bx, by, cx, cy, dx, dy) -> int:
    """Exact sign of the in-circle determinant for integer (or Fraction) coordinates."""
    adx, ady = ax - dx, ay - dy
    bdx, bdy = bx - dx, by - dy
    cdx, cdy = cx - dx, cy - dy
    det = (
        (adx * adx + ady * ady) * (bdx * cdy - cdx * bdy)
        + (bdx * bdx + bdy * bdy) * (cdx * ady - adx * cdy)
        + (cdx * cdx + cdy * cdy) * (adx * bdy - bdx * ady)
    )
    return _sign(det)


def orient2d_exact(a, b, c) -> int:
    """Exact orientation sign without any filter (reference and fallback)."""
    k = exact_integer_coordinates((a[0], a[1], b[0], b[1], c[0], c[1]))
    return orient2d_int(*k)


def incircle_exact(a, b, c, d) -> int:
    """Exact in-circle sign without any filter (reference and fallback)."""
    k = exact_integer_coordinates((a[0], a[1], b[0], b[1], c[0], c[1], d[0], d[1]))
    return incircle_int(*k)


def _safe(*diffs: float) -> bool:
    """True when no non-zero difference can make the filter underflow or overflow."""
    for v in diffs:
        v = abs(v)
        if v != 0.0 and not (SAFE_MIN <= v <= SAFE_MAX):
            return False  # also catches NaN and infinity
    return True


def orient2d(a, b, c) -> int:
    """Exact orientation of three float64 points.

    Args:
        a, b, c: points ``(x, y)``.

    Returns:
        +1 if ``a, b, c`` are counter-clockwise, -1 if clockwise, 0 if collinear (exactly).
    """
    ax, ay, bx, by, cx, cy = float(a[0]), float(a[1]), float(b[0]), float(b[1]), float(c[0]), float(c[1])
    acx, bcx, acy, bcy = ax - cx, bx - cx, ay - cy, by - cy
    if _safe(acx, bcx, acy, bcy):
        left = acx * bcy
        right = acy * bcx
        det = left - right
        errbound = CCW_ERRBOUND * (abs(left) + abs(right))
        if det > errbound:
            return 1
        if -det > errbound:
            return -1
        if errbound == 0.0:
            return 0  # both products exactly zero (no underflow is possible here)
    return orient2d_exact((ax, ay), (bx, by), (cx, cy))


def incircle(a, b, c, d) -> int:
    """Exact in-circle test of four float64 points.

    Args:
        a, b, c: points of the circle; d: the query point.

    Returns:
        The exact sign of the in-circle determinant: for counter-clockwise ``a, b, c`` it is +1 when
        ``d`` lies strictly inside their circle, -1 strictly outside, 0 on it. (Clockwise ``a, b, c``
        flip the sign.)
    """
    ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
    cx, cy, dx, dy = float(c[0]), float(c[1]), float(d[0]), float(d[1])
    adx, ady, bdx, bdy, cdx, cdy = ax - dx, ay - dy, bx - dx, by - dy, cx - dx, cy - dy
    if _safe(adx, ady, bdx, bdy, cdx, cdy):
        bdxcdy, cdxbdy = bdx * cdy, cdx * bdy
        cdxady, adxcdy = cdx * ady, adx * cdy
        adxbdy, bdxady = adx * bdy, bdx * ady
        alift = adx * adx + ady * ady
        blift = bdx * bdx + bdy * bdy
        clift = cdx * cdx + cdy * cdy
        det = alift * (bdxcdy - cdxbdy) + blift * (cdxady - adxcdy) + clift * (adxbdy - bdxady)
        permanent = (
            (abs(bdxcdy) + abs(cdxbdy)) * alift
            + (abs(cdxady) + abs(adxcdy)) * blift
            + (abs(adxbdy) + abs(bdxady)) * clift
        )
        errbound = ICC_ERRBOUND * permanent
        if det > errbound:
            return 1
        if -det > errbound:
            return -1
        if errbound == 0.0:
            return 0  # every term is exactly zero
    return incircle_exact((ax, ay), (bx, by), (cx, cy), (dx, dy))


def _as_points(p) -> np.ndarray:
    """(k, 2) float64 view/copy of an array of points (float32 converts exactly)."""
    arr = np.asarray(p, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"expected an array of shape (k, 2), got {arr.shape}")
    return arr


def _safe_rows(*diffs: np.ndarray) -> np.ndarray:
    ok = np.ones(diffs[0].shape, dtype=bool)
    for v in diffs:
        a = np.abs(v)
        ok &= (a == 0.0) | ((a >= SAFE_MIN) & (a <= SAFE_MAX))
    return ok


def orient2d_many(pa, pb, pc) -> np.ndarray:
    """Vectorized :func:`orient2d` over rows of ``(k, 2)`` arrays; returns an int8 array of signs."""
    pa, pb, pc = _as_points(pa), _as_points(pb), _as_points(pc)
    acx, acy = pa[:, 0] - pc[:, 0], pa[:, 1] - pc[:, 1]
    bcx, bcy = pb[:, 0] - pc[:, 0], pb[:, 1] - pc[:, 1]
    with np.errstate(all="ignore"):
        left = acx * bcy
        right = acy * bcx
        det = left - right
        errbound = CCW_ERRBOUND * (np.abs(left) + np.abs(right))
        out = np.zeros(len(pa), dtype=np.int8)
        out[det > errbound] = 1
        out[-det > errbound] = -1
    safe = _safe_rows(acx, acy, bcx, bcy)
    decided = safe & ((det > errbound) | (-det > errbound) | (errbound == 0.0))
    for i in np.flatnonzero(~decided):
        out[i] = orient2d_exact(pa[i], pb[i], pc[i])
    return out


def incircle_many(pa, pb, pc, pd) -> np.ndarray:
    """Vectorized :func:`incircle` over rows of ``(k, 2)`` arrays; returns an int8 array of signs."""
    pa, pb, pc, pd = _as_points(pa), _as_points(pb), _as_points(pc), _as_points(pd)
    adx, ady = pa[:, 0] - pd[:, 0], pa[:, 1] - pd[:, 1]
    bdx, bdy = pb[:, 0] - pd[:, 0], pb[:, 1] - pd[:, 1]
    cdx, cdy = pc[:, 0] - pd[:, 0], pc[:, 1] - pd[:, 1]
    with np.errstate(all="ignore"):
        bdxcdy, cdxbdy = bdx * cdy, cdx * bdy
        cdxady, adxcdy = cdx * ady, adx * cdy
        adxbdy, bdxady = adx * bdy, bdx * ady
        alift = adx * adx + ady * ady
        blift = bdx * bdx + bdy * bdy
        clift = cdx * cdx + cdy * cdy
        det = alift * (bdxcdy - cdxbdy) + blift * (cdxady - adxcdy) + clift * (adxbdy - bdxady)
        permanent = (
            (np.abs(bdxcdy) + np.abs(cdxbdy)) * alift
            + (np.abs(cdxady) + np.abs(adxcdy)) * blift
            + (np.abs(adxbdy) + np.abs(bdxady)) * clift
        )
        errbound = ICC_ERRBOUND * permanent
        out = np.zeros(len(pa), dtype=np.int8)
        out[det > errbound] = 1
        out[-det > errbound] = -1
    safe = _safe_rows(adx, ady, bdx, bdy, cdx, cdy)
    decided = safe & ((det > errbound) | (-det > errbound) | (errbound == 0.0))
    for i in np.flatnonzero(~decided):
        out[i] = incircle_exact(pa[i], pb[i], pc[i], pd[i])
    return out
