"""Exact geometric predicates for float64 points: orient2d, incircle, orient3d, insphere.

The one module of exact predicates: every triangulation, tetrahedralization and intersection check
takes its signs from here.

Each predicate evaluates its determinant once in floating point and compares it with a proven error
bound (Shewchuk 1997, "Adaptive precision floating-point arithmetic and fast robust geometric
predicates": ``ccwerrboundA``, ``iccerrboundA``, ``o3derrboundA``, ``isperrboundA``, the 3D ones
doubled; insphere tries a cheaper bound from the largest lift before it forms the permanent). Only when the
bound cannot decide the sign is the determinant recomputed exactly, with the
same formula in Python integers (every float64 is a dyadic rational, so scaling all coordinates by
their common power-of-two denominator gives integers and leaves the sign unchanged).

Shewchuk's bounds assume that no operation underflows or overflows. One strategy makes that true for
all four predicates: the filter is trusted only when every non-zero coordinate difference lies in
``[SAFE_MIN, SAFE_MAX] = [2**-100, 2**100]``. Then every non-zero product, difference and sum the
filters form (degree 5 at most, with two levels of cancellation) is a normal float in
``[2**-660, 2**510]``; any other input goes straight to the exact path. Callers that check a whole
point set once (:func:`coordinates_safe`) skip the per-call range test.

Forms: scalar (``orient2d(a, b, c)``), rows of ``(k, dim)`` arrays (``orient2d_many``, ``incircle_many``,
``orient3d_np``, ``insphere_np``), coordinate-major broadcast arrays (``orient2d_cm``, ``orient3d_cm``,
for the intersection checks) and vertex indices into coordinate lists (:func:`indexed_predicates_2d`,
for the triangulation's hot loops). All give the same exact signs.
"""

from __future__ import annotations

import math
import types
from math import sqrt

import numpy as np

_EPS = 2.0**-53  # unit roundoff of float64 (half an ulp of 1.0)
#: Shewchuk's static error bounds, relative to the determinant's permanent.
CCW_ERRBOUND = (3.0 + 16.0 * _EPS) * _EPS
ICC_ERRBOUND = (10.0 + 96.0 * _EPS) * _EPS
O3D_ERRBOUND = 2.0 * (7.0 + 56.0 * _EPS) * _EPS
ISP_ERRBOUND = 2.0 * (16.0 + 224.0 * _EPS) * _EPS
#: Coordinate differences outside [SAFE_MIN, SAFE_MAX] (other than 0) bypass the filter.
SAFE_MIN = 2.0**-100
SAFE_MAX = 2.0**100

__all__ = [
    "CCW_ERRBOUND",
    "ICC_ERRBOUND",
    "O3D_ERRBOUND",
    "ISP_ERRBOUND",
    "SAFE_MIN",
    "SAFE_MAX",
    "orient2d",
    "incircle",
    "orient3d",
    "insphere",
    "orient2d_many",
    "incircle_many",
    "orient3d_np",
    "insphere_np",
    "orient2d_cm",
    "orient3d_cm",
    "orient2d_exact",
    "incircle_exact",
    "orient3d_exact",
    "insphere_exact",
    "orient2d_int",
    "orient3d_int",
    "indexed_predicates_2d",
    "indexed_predicates_3d",
    "tie_break_directions",
    "coordinates_safe",
    "float32_coordinates_safe",
    "exact_integer_coordinates",
]


# ----------------------------------------------------------------------------------------------
# The determinants, each written once, as a factory of a function on point indices: ``X[a]``, ``Y[a]``
# (``Z[a]``) are point a's coordinates. The same closure serves every form: Python floats in lists
# (the triangulation's hot loops, which need the formula inline in one call), tuples of numpy
# coordinate-major arrays indexed 0..k-1 (the vectorized forms) and Python integers (the exact path).
# ``errbound`` selects what it returns:
#   a float: the filtered sign (+-1 where |det| > the bound, 0 where the bound is 0: every product exactly
#   zero), ``fallback(*ids)`` where the filter cannot decide (inf: always);
#   0: the exact sign (integer or Fraction coordinates; the permanent is not formed);
#   None: ``(det, permanent)`` for the vectorized and scalar filters.
# No lambda or inner function in these closures: it would turn their locals into cells (slower in the hot
# loops, BENCHMARKS.md).
# ----------------------------------------------------------------------------------------------


def _orient2d_on(X, Y, errbound, fallback):
    """(a - c) x (b - c): positive for counter-clockwise a, b, c."""
    exact, bounded = errbound == 0, errbound is None

    def orient2d(a, b, c):
        cx, cy = X[c], Y[c]
        left = (X[a] - cx) * (Y[b] - cy)  # the differences unnamed: faster in the hot loops (BENCHMARKS.md)
        right = (Y[a] - cy) * (X[b] - cx)
        det = left - right
        if exact:
            return (det > 0) - (det < 0)
        permanent = abs(left) + abs(right)
        if bounded:
            return det, permanent
        eb = errbound * permanent
        return (1 if det > 0.0 else -1) if det > eb or -det > eb else 0 if eb == 0.0 else fallback(a, b, c)

    return orient2d


def _incircle_on(X, Y, errbound, fallback):
    """Shewchuk's incircle: positive for d inside the circle of counter-clockwise a, b, c."""
    exact, bounded = errbound == 0, errbound is None

    def incircle(a, b, c, d):
        dx, dy = X[d], Y[d]
        adx, ady = X[a] - dx, Y[a] - dy
        bdx, bdy = X[b] - dx, Y[b] - dy
        cdx, cdy = X[c] - dx, Y[c] - dy
        bdxcdy, cdxbdy = bdx * cdy, cdx * bdy
        cdxady, adxcdy = cdx * ady, adx * cdy
        adxbdy, bdxady = adx * bdy, bdx * ady
        alift = adx * adx + ady * ady
        blift = bdx * bdx + bdy * bdy
        clift = cdx * cdx + cdy * cdy
        det = alift * (bdxcdy - cdxbdy) + blift * (cdxady - adxcdy) + clift * (adxbdy - bdxady)
        if exact:
            return (det > 0) - (det < 0)
        permanent = (
            (abs(bdxcdy) + abs(cdxbdy)) * alift + (abs(cdxady) + abs(adxcdy)) * blift + (abs(adxbdy) + abs(bdxady)) * clift
        )
        if bounded:
            return det, permanent
        eb = errbound * permanent
        return (1 if det > 0.0 else -1) if det > eb or -det > eb else 0 if eb == 0.0 else fallback(a, b, c, d)

    return incircle


def _insphere_on(X, Y, Z, errbound, fallback):
    """Minus Shewchuk's insphere determinant: positive for e inside the sphere of positive a, b, c, d
    (the negation is exact: each sum and difference swaps its operands)."""
    exact, bounded = errbound == 0, errbound is None

    def insphere(a, b, c, d, e):
        ex, ey, ez = X[e], Y[e], Z[e]
        aex, aey, aez = X[a] - ex, Y[a] - ey, Z[a] - ez
        bex, bey, bez = X[b] - ex, Y[b] - ey, Z[b] - ez
        cex, cey, cez = X[c] - ex, Y[c] - ey, Z[c] - ez
        dex, dey, dez = X[d] - ex, Y[d] - ey, Z[d] - ez
        aexbey, bexaey = aex * bey, bex * aey
        bexcey, cexbey = bex * cey, cex * bey
        cexdey, dexcey = cex * dey, dex * cey
        dexaey, aexdey = dex * aey, aex * dey
        aexcey, cexaey = aex * cey, cex * aey
        bexdey, dexbey = bex * dey, dex * bey
        ab = aexbey - bexaey
        bc = bexcey - cexbey
        cd = cexdey - dexcey
        da = dexaey - aexdey
        ac = aexcey - cexaey
        bd = bexdey - dexbey
        abc = aez * bc - bez * ac + cez * ab
        bcd = bez * cd - cez * bd + dez * bc
        cda = cez * da + dez * ac + aez * cd
        dab = dez * ab + aez * bd + bez * da
        alift = aex * aex + aey * aey + aez * aez
        blift = bex * bex + bey * bey + bez * bez
        clift = cex * cex + cey * cey + cez * cez
        dlift = dex * dex + dey * dey + dez * dez
        det = (clift * dab - dlift * abc) + (alift * bcd - blift * cda)
        if exact:
            return (det > 0) - (det < 0)
        if not bounded:
            # a cheaper bound first, without the permanent's 20 abs(): the permanent is at most 12 L**2.5 for the
            # largest lift L (of its 12 terms each a lift, at most L, times a |x y| + |z w| of two points' coordinates,
            # at most (x**2 + y**2 + z**2 + w**2) / 2 <= L, times a |z|, at most sqrt(L)); 13 covers the rounding
            lift = max(alift, blift, clift, dlift)
            eb = 13.0 * errbound * lift * lift * sqrt(lift)
            if det > eb or -det > eb:
                return 1 if det > 0.0 else -1
        aezp, bezp, cezp, dezp = abs(aez), abs(bez), abs(cez), abs(dez)
        ab_p, bc_p = abs(aexbey) + abs(bexaey), abs(bexcey) + abs(cexbey)
        cd_p, da_p = abs(cexdey) + abs(dexcey), abs(dexaey) + abs(aexdey)
        ac_p, bd_p = abs(aexcey) + abs(cexaey), abs(bexdey) + abs(dexbey)
        permanent = (
            (cd_p * bezp + bd_p * cezp + bc_p * dezp) * alift
            + (da_p * cezp + ac_p * dezp + cd_p * aezp) * blift
            + (ab_p * dezp + bd_p * aezp + da_p * bezp) * clift
            + (bc_p * aezp + ac_p * bezp + ab_p * cezp) * dlift
        )
        if bounded:
            return det, permanent
        eb = errbound * permanent
        return (1 if det > 0.0 else -1) if det > eb or -det > eb else 0 if eb == 0.0 else fallback(a, b, c, d, e)

    return insphere


def _orient3d_on(X, Y, Z, errbound, fallback):
    """det[b - a, c - a, d - a] (Shewchuk's form with (pa, pb, pc, pd) = (b, c, d, a))."""
    exact, bounded = errbound == 0, errbound is None

    def orient3d(a, b, c, d):
        ax, ay, az = X[a], Y[a], Z[a]
        bx, by, bz = X[b] - ax, Y[b] - ay, Z[b] - az
        cx, cy, cz = X[c] - ax, Y[c] - ay, Z[c] - az
        dx, dy, dz = X[d] - ax, Y[d] - ay, Z[d] - az
        p1 = cx * dy
        p2 = dx * cy
        p3 = dx * by
        p4 = bx * dy
        p5 = bx * cy
        p6 = cx * by
        det = bz * (p1 - p2) + cz * (p3 - p4) + dz * (p5 - p6)
        if exact:
            return (det > 0) - (det < 0)
        permanent = (abs(p1) + abs(p2)) * abs(bz) + (abs(p3) + abs(p4)) * abs(cz) + (abs(p5) + abs(p6)) * abs(dz)
        if bounded:
            return det, permanent
        eb = errbound * permanent
        return (1 if det > 0.0 else -1) if det > eb or -det > eb else 0 if eb == 0.0 else fallback(a, b, c, d)

    return orient3d


def _separate_copy(factory):
    """``factory`` with its own copies of its code objects: the same bytecode, specialized apart. CPython
    (3.11+) specializes a code object to the types it runs on; the exact (integer) and vectorized (numpy)
    calls would undo the float specialization that the hot loops' calls get (BENCHMARKS.md)."""
    code = factory.__code__
    consts = tuple(c.replace() if isinstance(c, types.CodeType) else c for c in code.co_consts)
    return types.FunctionType(code.replace(co_consts=consts), factory.__globals__, factory.__name__)


class _Predicate:
    """A determinant: its factory on indices (above), its error bound, its dimension and the point whose
    coordinates it subtracts from the others'. ``on`` serves the float filter on indices (the hot loops),
    ``on_other`` the vectorized, scalar and exact calls."""

    def __init__(self, on, errbound: float, dim: int, base: int):
        self.on, self.on_other, self.errbound, self.dim, self.base = on, _separate_copy(on), errbound, dim, base

    def differences(self, pts):
        """The coordinate differences the determinant takes (what the range test checks)."""
        ref = pts[self.base]
        return [p[k] - ref[k] for i, p in enumerate(pts) if i != self.base for k in range(self.dim)]

    def on_points(self, pts, errbound):
        """The determinant's function on ``pts`` (each indexable by axis), called with ids 0..len(pts)-1."""
        return self.on_other(*(tuple(p[k] for p in pts) for k in range(self.dim)), errbound, None)(*range(len(pts)))


_ORIENT2D = _Predicate(_orient2d_on, CCW_ERRBOUND, 2, base=2)  # a - c, b - c
_INCIRCLE = _Predicate(_incircle_on, ICC_ERRBOUND, 2, base=3)  # a - d, b - d, c - d
_ORIENT3D = _Predicate(_orient3d_on, O3D_ERRBOUND, 3, base=0)  # b - a, c - a, d - a
_INSPHERE = _Predicate(_insphere_on, ISP_ERRBOUND, 3, base=4)  # a - e, b - e, c - e, d - e


def _sign(v) -> int:
    return (v > 0) - (v < 0)


def exact_integer_coordinates(values) -> list[int]:
    """Scales float64 values by one common power of two so that all become integers, exactly.

    Returns Python ints ``k_i`` with ``values[i] == k_i / D`` for one ``D = 2**e > 0`` shared by all.
    Raises ``ValueError`` on a non-finite value.
    """
    try:
        ratios = [float(v).as_integer_ratio() for v in values]
    except OverflowError as e:
        raise ValueError("exact predicate: non-finite coordinate") from e
    if not ratios:
        return []
    den = max(d for _, d in ratios)  # denominators are powers of two: the largest is a multiple of all
    return [num * (den // d) for num, d in ratios]


def _integer_sign(pred: _Predicate, pts) -> int:
    """The sign of the determinant for integer (or Fraction) coordinates, computed exactly."""
    return pred.on_points(pts, 0)


def _exact(pred: _Predicate, pts) -> int:
    """The exact sign for float coordinates: the same determinant in integers."""
    flat = exact_integer_coordinates([float(x) for p in pts for x in p[: pred.dim]])
    return _integer_sign(pred, [flat[i : i + pred.dim] for i in range(0, len(flat), pred.dim)])


def orient2d_int(a, b, c) -> int:
    """:func:`orient2d` for integer coordinates (as :func:`exact_integer_coordinates` gives)."""
    return _integer_sign(_ORIENT2D, (a, b, c))


def orient3d_int(a, b, c, d) -> int:
    """:func:`orient3d` for integer coordinates (as :func:`exact_integer_coordinates` gives)."""
    return _integer_sign(_ORIENT3D, (a, b, c, d))


def _in_range(diffs) -> bool:
    for v in diffs:
        v = abs(v)
        if v != 0.0 and not (SAFE_MIN <= v <= SAFE_MAX):
            return False  # also catches NaN and infinity
    return True


def _scalar(pred: _Predicate, pts) -> int:
    pts = [tuple(map(float, p[: pred.dim])) for p in pts]
    det, permanent = pred.on_points(pts, None)
    errbound = pred.errbound * permanent
    if _in_range(pred.differences(pts)) and (abs(det) > errbound or errbound == 0.0):
        return _sign(det)  # errbound 0: every product exactly zero (no underflow in the safe range)
    return _exact(pred, pts)


def orient2d(a, b, c) -> int:
    """+1 if ``a, b, c`` (points ``(x, y)``) are counter-clockwise, -1 if clockwise, 0 if collinear (exactly)."""
    return _scalar(_ORIENT2D, (a, b, c))


def incircle(a, b, c, d) -> int:
    """The exact sign of the in-circle determinant: for counter-clockwise ``a, b, c`` +1 when ``d`` lies
    strictly inside their circle, -1 strictly outside, 0 on it (clockwise ``a, b, c`` flip the sign)."""
    return _scalar(_INCIRCLE, (a, b, c, d))


def orient3d(a, b, c, d) -> int:
    """Sign (+1, 0, -1) of det[b-a, c-a, d-a]: the air constraint ``air_tet_c`` of ``kernels/geometry.py``,
    so +1 is a positively oriented (valid) air tetrahedron."""
    return _scalar(_ORIENT3D, (a, b, c, d))


def insphere(a, b, c, d, e) -> int:
    """+1 if ``e`` lies strictly inside the sphere through ``a, b, c, d`` (for orient3d(a, b, c, d) > 0;
    the sign flips with the orientation), 0 when the five points are co-spherical (or, for a flat
    ``a, b, c, d``, when ``e`` lies on their common plane or circle)."""
    return _scalar(_INSPHERE, (a, b, c, d, e))


def orient2d_exact(a, b, c) -> int:
    """:func:`orient2d` without the filter (reference)."""
    return _exact(_ORIENT2D, (a, b, c))


def incircle_exact(a, b, c, d) -> int:
    """:func:`incircle` without the filter (reference)."""
    return _exact(_INCIRCLE, (a, b, c, d))


def orient3d_exact(a, b, c, d) -> int:
    """:func:`orient3d` without the filter (reference)."""
    return _exact(_ORIENT3D, (a, b, c, d))


def insphere_exact(a, b, c, d, e) -> int:
    """:func:`insphere` without the filter (reference)."""
    return _exact(_INSPHERE, (a, b, c, d, e))


# ----------------------------------------------------------------------------------------------
# Vectorized: coordinate-major broadcast arrays (dim, ...), and rows of (k, dim) arrays
# ----------------------------------------------------------------------------------------------


def coordinates_safe(points) -> bool:
    """True when every non-zero difference of two coordinates on one axis of ``points`` (n, dim) lies
    in [SAFE_MIN, SAFE_MAX], so that predicates on these points may skip the per-call range test.

    Two sufficient tests: every |x| <= SAFE_MAX / 2 with every non-zero |x| >= 2**-48 (such an x is a
    multiple of 2**-100, so distinct coordinates differ by at least SAFE_MIN: linear, the common case),
    else the sorted coordinates per axis (their smallest gap at least 2 SAFE_MIN, their span at most SAFE_MAX / 2).
    """
    p = np.asarray(points, dtype=np.float64)
    p = p if p.ndim == 2 else p.reshape(len(p), -1)
    a = np.abs(p)
    if not np.isfinite(a).all():
        return False
    if a.max(initial=0.0) <= 0.5 * SAFE_MAX and ((a == 0.0) | (a >= 2.0**-48)).all():
        return True
    for axis in range(p.shape[1]):
        u = np.unique(p[:, axis])
        if len(u) > 1 and (float(np.min(np.diff(u))) < 2.0 * SAFE_MIN or float(u[-1] - u[0]) > 0.5 * SAFE_MAX):
            return False
    return True


def float32_coordinates_safe(points: np.ndarray) -> bool:
    """:func:`coordinates_safe` of float32 points (n, dim), by one sufficient test without sorting: every |x| <=
    SAFE_MAX / 2 with every non-zero |x| >= 2**-77 (a float32 that large is a multiple of 2**-100 = SAFE_MIN, so
    distinct coordinates differ by at least that), else the general test."""
    p = np.asarray(points)
    if p.dtype != np.float32:
        raise ValueError(f"expected float32 points, got {p.dtype}")
    a = np.abs(p)
    if np.isfinite(a).all() and a.max(initial=0.0) <= 0.5 * SAFE_MAX and ((a == 0.0) | (a >= 2.0**-77)).all():
        return True
    return coordinates_safe(p)


def _rows_of(x: np.ndarray, shape, idx) -> np.ndarray:
    """The points of ``x`` (coordinate-major, broadcast to ``shape``) at ``idx``, as (u, dim) rows."""
    return np.broadcast_to(x, x.shape[:1] + shape)[(slice(None),) + idx].T


# Entries per evaluation of the vectorized filter over more than _CHUNKED of them: its few dozen temporaries
# then stay in the cache (BENCHMARKS.md: one pass over 200k rows is several times slower; below some 30k
# entries chunks gain nothing).
_CHUNK = 4096
_CHUNKED = 8 * _CHUNK


def _vectorized(pred: _Predicate, pts, safe: bool) -> np.ndarray:
    """Signs (int8) over broadcast coordinate-major point arrays, exact on the entries the filter leaves;
    in chunks of _CHUNK along the last axis where it is longer than _CHUNKED."""
    pts = [np.asarray(p) for p in pts]
    n = max(p.shape[-1] if p.ndim > 1 else 1 for p in pts)
    if n > _CHUNKED:
        chunks = [[p[..., s : s + _CHUNK] if p.ndim > 1 and p.shape[-1] == n else p for p in pts] for s in range(0, n, _CHUNK)]
        return np.concatenate([_vectorized(pred, chunk, safe) for chunk in chunks], axis=-1)
    with np.errstate(all="ignore"):
        det, permanent = pred.on_points(pts, None)
        errbound = pred.errbound * permanent
        decided = (np.abs(det) > errbound) | (errbound == 0.0)
        out = np.sign(det).astype(np.int8)
    if not safe:
        for v in pred.differences(pts):
            av = np.abs(v)
            decided &= (av == 0.0) | ((av >= SAFE_MIN) & (av <= SAFE_MAX))
    if not decided.all():
        idx = np.nonzero(~decided)
        rows = [_rows_of(p, out.shape, idx).tolist() for p in pts]
        out[idx] = [_exact(pred, row) for row in zip(*rows)]
    return out


def orient2d_cm(a, b, c, safe: bool = False) -> np.ndarray:
    """:func:`orient2d` over broadcast coordinate-major arrays (2, ...) -> int8. ``safe``: the caller has
    checked the points with :func:`coordinates_safe`."""
    return _vectorized(_ORIENT2D, (a, b, c), safe)


def orient3d_cm(a, b, c, d, safe: bool = False) -> np.ndarray:
    """:func:`orient3d` over broadcast coordinate-major arrays (3, ...) -> int8 (``safe`` as :func:`orient2d_cm`)."""
    return _vectorized(_ORIENT3D, (a, b, c, d), safe)


def _rows(pred: _Predicate, arrays) -> np.ndarray:
    """Row-wise signs of (k, dim) arrays (float32 converts exactly)."""
    cols = []
    for x in arrays:
        x = np.asarray(x, dtype=np.float64)
        if pred.dim == 3:
            x = x.reshape(-1, 3)
        if x.ndim != 2 or x.shape[1] != pred.dim:
            raise ValueError(f"expected an array of shape (k, {pred.dim}), got {x.shape}")
        cols.append(x.T)
    return _vectorized(pred, cols, False).reshape(-1)


def orient2d_many(pa, pb, pc) -> np.ndarray:
    """:func:`orient2d` over rows of ``(k, 2)`` arrays; int8 signs."""
    return _rows(_ORIENT2D, (pa, pb, pc))


def incircle_many(pa, pb, pc, pd) -> np.ndarray:
    """:func:`incircle` over rows of ``(k, 2)`` arrays; int8 signs."""
    return _rows(_INCIRCLE, (pa, pb, pc, pd))


def orient3d_np(a, b, c, d) -> np.ndarray:
    """:func:`orient3d` over rows of ``(m, 3)`` arrays; int8 signs."""
    return _rows(_ORIENT3D, (a, b, c, d))


def insphere_np(a, b, c, d, e) -> np.ndarray:
    """:func:`insphere` over rows of ``(m, 3)`` arrays; int8 signs."""
    return _rows(_INSPHERE, (a, b, c, d, e))


# ----------------------------------------------------------------------------------------------
# On vertex indices, for the triangulation's hot loops
# ----------------------------------------------------------------------------------------------


class _IntegerCoordinates:
    """Exact integer coordinates of a whole point set (coordinate lists per axis), computed at the first
    exact fallback of any of its predicates."""

    def __init__(self, coords):
        self.coords, self.ints = coords, None

    def fallback(self, pred: _Predicate):
        """``pred``'s exact sign on vertex indices."""
        signs = None

        def exact(*ids) -> int:
            nonlocal signs
            if signs is None:
                if self.ints is None:
                    flat = exact_integer_coordinates([x for axis in self.coords for x in axis])
                    n = len(self.coords[0])
                    self.ints = [flat[k * n : (k + 1) * n] for k in range(len(self.coords))]
                signs = pred.on_other(*self.ints, 0, None)
            return signs(*ids)

        return exact


def _indexed(preds, coords, filter_ok: bool, ints=None):
    """The filtered predicates on vertex indices into ``coords`` (one list per axis): the formula inline,
    one call per predicate; every call exact where the point set failed the range check."""
    ints = ints or _IntegerCoordinates(coords)
    return tuple(p.on(*coords, p.errbound if filter_ok else math.inf, ints.fallback(p)) for p in preds)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    x = x + np.uint64(0x9E3779B97F4A7C15)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def tie_break_directions(points) -> np.ndarray:
    """(n, 3) int64 in [-2**31, 2**31): each point's direction of the symbolic perturbation, a hash of its
    coordinates' bits, so that a point gets the same one in every subset and order of a point set."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3) + 0.0  # -0.0 as 0.0
    bits = np.ascontiguousarray(p).view(np.uint64)
    with np.errstate(over="ignore"):
        h = _splitmix64(bits[:, 0] ^ _splitmix64(bits[:, 1] ^ _splitmix64(bits[:, 2])))
        out = [(_splitmix64(h + np.uint64(k)) >> np.uint64(32)).astype(np.int64) - 2**31 for k in range(3)]
    return np.stack(out, axis=1)


class _TieBreak:
    """The sign of a determinant whose exact value is 0, on the points moved by ``eps * direction`` for an
    infinitesimal eps (simulation of simplicity): the points' integer coordinates times 2**shift plus the
    direction, with 2**shift above the sum of all the polynomial's other coefficients (so the first non-zero
    one in powers of eps decides). A non-zero exact sign is never changed; orient3d and insphere see one
    perturbed point set, so the signs stay consistent (a Delaunay mesh of it is one), and only exact
    ties are broken."""

    def __init__(self, ints: _IntegerCoordinates, directions: np.ndarray):
        self.ints, self.d = ints, [directions[:, k].tolist() for k in range(3)]

    def sign(self, pred: _Predicate, degree: int, ids) -> int:
        if self.ints.ints is None:
            self.ints.fallback(pred)(*ids)  # computes the integer coordinates
        X, d = self.ints.ints, self.d
        big = max(abs(X[k][i]) for i in ids for k in range(3)).bit_length()
        shift = degree * (max(big, 32) + 2) + 24  # |coefficients| <= 2**(degree * (bits + 1) + 18)
        pts = [tuple((X[k][i] << shift) + d[k][i] for k in range(3)) for i in ids]
        return pred.on_points(pts, 0)


def indexed_predicates_2d(X: list, Y: list):
    """Filtered ``orient(a, b, c)`` and ``incircle(a, b, c, d)`` on indices into the coordinate lists.

    The whole point set is range-checked once (:func:`coordinates_safe`); if it fails, every call is
    exact.
    """
    filter_ok = coordinates_safe(np.stack([np.asarray(X), np.asarray(Y)], axis=1))
    return _indexed((_ORIENT2D, _INCIRCLE), (X, Y), filter_ok)


def indexed_predicates_3d(P, tie_break: bool = False):
    """``orient3d(a, b, c, d)`` and ``insphere(a, b, c, d, e)`` on indices into ``P`` ((n, 3): a list of
    (x, y, z) float tuples or an array), the whole point set range-checked once (:func:`coordinates_safe`).

    ``tie_break``: exact zeros (coplanar, co-spherical points) are replaced by the signs of an infinitesimal
    perturbation of the points (:class:`_TieBreak`, :func:`tie_break_directions`); non-zero signs are the
    exact ones. A tet positive by these signs may then be flat on the real points: callers check."""
    p = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    coords = tuple(p[:, k].tolist() for k in range(3))
    ints = _IntegerCoordinates(coords)
    orient, insphere = _indexed((_ORIENT3D, _INSPHERE), coords, coordinates_safe(p), ints)
    if not tie_break:
        return orient, insphere
    ties = _TieBreak(ints, tie_break_directions(p))

    def orient_tie_broken(a, b, c, d):
        return orient(a, b, c, d) or ties.sign(_ORIENT3D, 3, (a, b, c, d))

    def insphere_tie_broken(a, b, c, d, e):
        return insphere(a, b, c, d, e) or ties.sign(_INSPHERE, 5, (a, b, c, d, e))

    return orient_tie_broken, insphere_tie_broken
