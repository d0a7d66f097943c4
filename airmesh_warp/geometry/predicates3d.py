"""Exact 3D geometric predicates for float64 points.

``orient3d(a, b, c, d)`` is the sign of ``det[b-a, c-a, d-a]``: the same determinant as the air
constraint ``air_tet_c`` in ``kernels/geometry.py``, so ``+1`` means a positively oriented (valid)
air tetrahedron. ``insphere(a, b, c, d, e)`` is ``+1`` when ``e`` lies strictly inside the sphere
through ``a, b, c, d``, for a positively oriented ``a, b, c, d`` (the sign flips with the
orientation), ``0`` when the five points are co-spherical (or, for a flat ``a, b, c, d``, when
``e`` lies on their common plane or circle).

Both are decided in two stages:

1. a floating-point evaluation with the a-priori error bound of Shewchuk ("Adaptive Precision
   Floating-Point Arithmetic and Fast Robust Geometric Predicates", 1997, bounds ``errboundA``):
   the computed determinant is trusted when its magnitude exceeds ``bound * permanent``, where the
   permanent is the same expression with every term replaced by its absolute value. The bounds
   used here are twice Shewchuk's (safe, slightly more conservative);
2. otherwise (and for non-finite or tiny values, where underflow could void the bound) an exact
   evaluation in Python integers: every float64 is ``n / 2**k`` exactly, so all coordinates of the
   query are scaled by one common power of two into integers and the determinant is evaluated
   exactly. Both determinants are homogeneous (degree 3 and 5), so the positive scale keeps the sign.

The numpy variants (``orient3d_np``, ``insphere_np``) run stage 1 vectorized and stage 2 only on
the undecided rows.
"""

from __future__ import annotations

import math

import numpy as np

_EPS = 2.0**-53
# Shewchuk's o3derrboundA = (7 + 56 eps) eps and isperrboundA = (16 + 224 eps) eps, doubled.
O3D_BOUND = 2.0 * (7.0 + 56.0 * _EPS) * _EPS
ISP_BOUND = 2.0 * (16.0 + 224.0 * _EPS) * _EPS
# Below this permanent, underflow could make the relative bound invalid: decide exactly.
_TINY = 1e-280

_stats = {"orient_exact": 0, "insphere_exact": 0}


def exact_call_counts() -> dict:
    """How often each predicate needed the exact fallback (for tests and benchmarks)."""
    return dict(_stats)


def _to_ints(pts):
    """Exact integers proportional (one common positive power-of-two scale) to the coordinates."""
    ratios = [float(x).as_integer_ratio() for p in pts for x in p]
    den = max(d for _, d in ratios)
    ints = [n * (den // d) for n, d in ratios]
    return [ints[i : i + 3] for i in range(0, len(ints), 3)]


def _sign(x) -> int:
    return (x > 0) - (x < 0)


def orient3d_exact(a, b, c, d) -> int:
    """Exact sign of det[b-a, c-a, d-a] in integer arithmetic."""
    for p in (a, b, c, d):
        for x in p:
            if not math.isfinite(x):
                raise ValueError("orient3d: non-finite coordinate")
    A, B, C, D = _to_ints((a, b, c, d))
    ux, uy, uz = B[0] - A[0], B[1] - A[1], B[2] - A[2]
    vx, vy, vz = C[0] - A[0], C[1] - A[1], C[2] - A[2]
    wx, wy, wz = D[0] - A[0], D[1] - A[1], D[2] - A[2]
    det = ux * (vy * wz - vz * wy) - uy * (vx * wz - vz * wx) + uz * (vx * wy - vy * wx)
    return _sign(det)


def insphere_exact(a, b, c, d, e) -> int:
    """Exact insphere sign (see module docstring) in integer arithmetic."""
    for p in (a, b, c, d, e):
        for x in p:
            if not math.isfinite(x):
                raise ValueError("insphere: non-finite coordinate")
    A, B, C, D, E = _to_ints((a, b, c, d, e))
    rows = []
    for P in (A, B, C, D):
        x, y, z = P[0] - E[0], P[1] - E[1], P[2] - E[2]
        rows.append((x, y, z, x * x + y * y + z * z))

    def det3(r0, r1, r2, i, j, k):
        return (
            r0[i] * (r1[j] * r2[k] - r1[k] * r2[j])
            - r0[j] * (r1[i] * r2[k] - r1[k] * r2[i])
            + r0[k] * (r1[i] * r2[j] - r1[j] * r2[i])
        )

    a_, b_, c_, d_ = rows
    # 4x4 determinant of rows [p - e, |p - e|^2], expanded along the lift column.
    det = (
        -a_[3] * det3(b_, c_, d_, 0, 1, 2)
        + b_[3] * det3(a_, c_, d_, 0, 1, 2)
        - c_[3] * det3(a_, b_, d_, 0, 1, 2)
        + d_[3] * det3(a_, b_, c_, 0, 1, 2)
    )
    # Sign convention: a positively oriented (orient3d > 0) tetrahedron gives +1 for an interior e
    # (checked in the tests against the circumcentre).
    return -_sign(det)


def _no_underflow(*xs) -> bool:
    return all(x == 0.0 or 1e-140 < abs(x) < 1e140 for x in xs)


def orient3d(a, b, c, d) -> int:
    """Sign (+1, 0, -1) of det[b-a, c-a, d-a] for float64 points (sequences of 3 floats)."""
    ax, ay, az = a[0], a[1], a[2]
    bdx, bdy, bdz = b[0] - ax, b[1] - ay, b[2] - az
    cdx, cdy, cdz = c[0] - ax, c[1] - ay, c[2] - az
    ddx, ddy, ddz = d[0] - ax, d[1] - ay, d[2] - az
    # Shewchuk's expression with (pa, pb, pc, pd) = (b, c, d, a).
    p1 = cdx * ddy
    p2 = ddx * cdy
    p3 = ddx * bdy
    p4 = bdx * ddy
    p5 = bdx * cdy
    p6 = cdx * bdy
    det = bdz * (p1 - p2) + cdz * (p3 - p4) + ddz * (p5 - p6)
    perm = (abs(p1) + abs(p2)) * abs(bdz) + (abs(p3) + abs(p4)) * abs(cdz) + (abs(p5) + abs(p6)) * abs(ddz)
    if _TINY < perm < 1e280:
        bound = O3D_BOUND * perm
        if det > bound:
            return 1
        if -det > bound:
            return -1
    elif perm == 0.0 and _no_underflow(bdx, bdy, bdz, cdx, cdy, cdz, ddx, ddy, ddz):
        # Every product is exactly zero with no underflow: each has an exactly-zero factor
        # (a float difference is zero iff the operands are equal), so the true det is zero.
        return 0
    _stats["orient_exact"] += 1
    return orient3d_exact(a, b, c, d)


def insphere(a, b, c, d, e) -> int:
    """+1 if e is strictly inside the sphere through a, b, c, d (orient3d(a,b,c,d) > 0), 0 on it."""
    ex, ey, ez = e[0], e[1], e[2]
    aex, aey, aez = a[0] - ex, a[1] - ey, a[2] - ez
    bex, bey, bez = b[0] - ex, b[1] - ey, b[2] - ez
    cex, cey, cez = c[0] - ex, c[1] - ey, c[2] - ez
    dex, dey, dez = d[0] - ex, d[1] - ey, d[2] - ez
    aexbey = aex * bey
    bexaey = bex * aey
    bexcey = bex * cey
    cexbey = cex * bey
    cexdey = cex * dey
    dexcey = dex * cey
    dexaey = dex * aey
    aexdey = aex * dey
    aexcey = aex * cey
    cexaey = cex * aey
    bexdey = bex * dey
    dexbey = dex * bey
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
    det = (dlift * abc - clift * dab) + (blift * cda - alift * bcd)
    aezp, bezp, cezp, dezp = abs(aez), abs(bez), abs(cez), abs(dez)
    ab_p = abs(aexbey) + abs(bexaey)
    bc_p = abs(bexcey) + abs(cexbey)
    cd_p = abs(cexdey) + abs(dexcey)
    da_p = abs(dexaey) + abs(aexdey)
    ac_p = abs(aexcey) + abs(cexaey)
    bd_p = abs(bexdey) + abs(dexbey)
    perm = (
        (cd_p * bezp + bd_p * cezp + bc_p * dezp) * alift
        + (da_p * cezp + ac_p * dezp + cd_p * aezp) * blift
        + (ab_p * dezp + bd_p * aezp + da_p * bezp) * clift
        + (bc_p * aezp + ac_p * bezp + ab_p * cezp) * dlift
    )
    bound = ISP_BOUND * perm
    if perm > _TINY and perm < 1e280:
        if det > bound:
            return -1
        if -det > bound:
            return 1
    _stats["insphere_exact"] += 1
    return insphere_exact(a, b, c, d, e)


# ----------------------------------------------------------------------------------------------
# numpy-vectorized variants
# ----------------------------------------------------------------------------------------------


def orient3d_np(a, b, c, d) -> np.ndarray:
    """Row-wise orient3d for (m, 3) float64 arrays; returns int8 signs (m,)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    c = np.asarray(c, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(d, dtype=np.float64).reshape(-1, 3)
    bd = b - a
    cd = c - a
    dd = d - a
    p1 = cd[:, 0] * dd[:, 1]
    p2 = dd[:, 0] * cd[:, 1]
    p3 = dd[:, 0] * bd[:, 1]
    p4 = bd[:, 0] * dd[:, 1]
    p5 = bd[:, 0] * cd[:, 1]
    p6 = cd[:, 0] * bd[:, 1]
    det = bd[:, 2] * (p1 - p2) + cd[:, 2] * (p3 - p4) + dd[:, 2] * (p5 - p6)
    perm = (
        (np.abs(p1) + np.abs(p2)) * np.abs(bd[:, 2])
        + (np.abs(p3) + np.abs(p4)) * np.abs(cd[:, 2])
        + (np.abs(p5) + np.abs(p6)) * np.abs(dd[:, 2])
    )
    bound = O3D_BOUND * perm
    ok = (perm > _TINY) & (perm < 1e280)
    pos = ok & (det > bound)
    neg = ok & (-det > bound)
    diffs = np.abs(np.concatenate([bd, cd, dd], axis=1))
    safe = ((diffs == 0.0) | ((diffs > 1e-140) & (diffs < 1e140))).all(axis=1)
    zero = (perm == 0.0) & safe
    out = np.zeros(det.shape[0], dtype=np.int8)
    out[pos] = 1
    out[neg] = -1
    undecided = np.nonzero(~(pos | neg | zero))[0]
    for i in undecided:
        _stats["orient_exact"] += 1
        out[i] = orient3d_exact(a[i].tolist(), b[i].tolist(), c[i].tolist(), d[i].tolist())
    return out


def insphere_np(a, b, c, d, e) -> np.ndarray:
    """Row-wise insphere for (m, 3) float64 arrays; returns int8 signs (m,)."""
    arrs = [np.asarray(x, dtype=np.float64).reshape(-1, 3) for x in (a, b, c, d, e)]
    a, b, c, d, e = arrs
    m = a.shape[0]
    rel = [p - e for p in (a, b, c, d)]
    with np.errstate(all="ignore"):
        x = [r[:, 0] for r in rel]
        y = [r[:, 1] for r in rel]
        z = [r[:, 2] for r in rel]
        lift = [r[:, 0] ** 2 + r[:, 1] ** 2 + r[:, 2] ** 2 for r in rel]

        def pair(i, j):
            return x[i] * y[j], x[j] * y[i]

        ab1, ab2 = pair(0, 1)
        bc1, bc2 = pair(1, 2)
        cd1, cd2 = pair(2, 3)
        da1, da2 = pair(3, 0)
        ac1, ac2 = pair(0, 2)
        bd1, bd2 = pair(1, 3)
        ab, bc, cd, da, ac, bd = ab1 - ab2, bc1 - bc2, cd1 - cd2, da1 - da2, ac1 - ac2, bd1 - bd2
        az, bz, cz, dz = z
        abc = az * bc - bz * ac + cz * ab
        bcd = bz * cd - cz * bd + dz * bc
        cda = cz * da + dz * ac + az * cd
        dab = dz * ab + az * bd + bz * da
        al, bl, cl, dl = lift
        det = (dl * abc - cl * dab) + (bl * cda - al * bcd)
        ap, bp, cp, dp = np.abs(az), np.abs(bz), np.abs(cz), np.abs(dz)
        abp = np.abs(ab1) + np.abs(ab2)
        bcp = np.abs(bc1) + np.abs(bc2)
        cdp = np.abs(cd1) + np.abs(cd2)
        dap = np.abs(da1) + np.abs(da2)
        acp = np.abs(ac1) + np.abs(ac2)
        bdp = np.abs(bd1) + np.abs(bd2)
        perm = (
            (cdp * bp + bdp * cp + bcp * dp) * al
            + (dap * cp + acp * dp + cdp * ap) * bl
            + (abp * dp + bdp * ap + dap * bp) * cl
            + (bcp * ap + acp * bp + abp * cp) * dl
        )
        bound = ISP_BOUND * perm
        ok = (perm > _TINY) & (perm < 1e280)
        pos = ok & (det > bound)
        neg = ok & (-det > bound)
    out = np.zeros(m, dtype=np.int8)
    out[pos] = -1
    out[neg] = 1
    for i in np.nonzero(~(pos | neg))[0]:
        _stats["insphere_exact"] += 1
        out[i] = insphere_exact(*(p[i].tolist() for p in arrs))
    return out
