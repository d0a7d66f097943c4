from itertools import combinations

import numpy as np
import pytest
import warp as wp
from hypothesis import given, settings
from hypothesis import strategies as st

from airmesh_warp.geometry import intersections3d as i3d
from airmesh_warp.errors import InputError
from airmesh_warp.geometry.intersections3d import (
    count_triangle_intersections,
    find_triangle_intersections,
    layer_order_ok,
    layer_order_violations,
)
from airmesh_warp.geometry.predicates import orient3d
from grids import grid_sheet

DEV = "cpu"


def test_crossing_pair():
    P = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0.5, 0.5, -1], [0.5, 0.5, 1], [0.5, -1, 0.2]], float)
    T = np.array([[0, 1, 2], [3, 4, 5]])
    assert find_triangle_intersections(P, T, device=DEV).tolist() == [[0, 1]]
    assert count_triangle_intersections(P, T, owner=[0, 1], device=DEV) == 1
    assert count_triangle_intersections(P, T, owner=[0, 0], device=DEV, include_same_owner=False) == 0


def test_touching_and_near_miss():
    base = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0]], float)
    T = np.array([[0, 1, 2], [3, 4, 5]])
    # a vertex exactly on the other triangle: contact counts
    touch = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 1.0], [1.0, 0.2, 1.0]])
    assert count_triangle_intersections(np.concatenate([base, touch]), T, device=DEV) == 1
    # same, lifted by 1e-3: a clear miss
    miss = touch + [0.0, 0.0, 1e-3]
    assert count_triangle_intersections(np.concatenate([base, miss]), T, device=DEV) == 0
    # parallel triangles at a small gap, scale 1e-3 (cloth-sized): no false contact
    small = np.concatenate([base, base + [0.3, 0.3, 0.01]]) * 1e-3
    assert count_triangle_intersections(small, T, device=DEV) == 0


def test_shared_vertex_pairs_ignored():
    # two triangles sharing vertex 0 that cross each other
    P = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [1, 1, -1], [1, 1, 1]], float)
    T = np.array([[0, 1, 2], [0, 3, 4]])
    assert count_triangle_intersections(P, T, device=DEV) == 0
    pts, tris = grid_sheet(6)
    assert count_triangle_intersections(pts, tris, device=DEV) == 0  # flat sheet: only neighbours


def test_folded_sheet_intersects_itself():
    n = 8
    pts, tris = grid_sheet(n, 1.0 / (n - 1))
    x = pts[:, 0].copy()
    # fold the half x > 0.5 back over the other half, passing through it
    right = x > 0.5
    pts = pts.copy()
    pts[right, 0] = 1.0 - x[right]
    pts[right, 1] = 0.3 * np.sin(3 * np.pi * pts[right, 2])  # wavy: it crosses y = 0
    pairs = find_triangle_intersections(pts, tris, device=DEV)
    assert len(pairs) > 0
    assert np.all(pairs[:, 0] < pairs[:, 1]) and len(np.unique(pairs, axis=0)) == len(pairs)


def test_clean_stack_has_no_intersections_and_order_ok():
    n, L = 6, 5
    pts, tris = grid_sheet(n, 0.02)
    P = np.concatenate([pts + [0.0, 0.004 * k, 0.0] for k in range(L)])
    ids = [np.arange(n * n) + n * n * k for k in range(L)]
    T = np.concatenate([tris + n * n * k for k in range(L)])
    owner = np.repeat(np.arange(L), len(tris))
    assert count_triangle_intersections(P, T, owner, device=DEV) == 0
    assert layer_order_ok(P, ids)
    P2 = P.copy()
    P2[ids[2][7], 1] = P[ids[1][7], 1] - 0.001  # layer 2 pokes below layer 1 at vertex 7
    assert not layer_order_ok(P2, ids)
    assert layer_order_violations(P2, ids).tolist() == [[2, 7]]
    assert layer_order_ok(P2, ids, probe_ids=[0, 1, 2])
    assert count_triangle_intersections(P2, T, owner, device=DEV, include_same_owner=False) > 0


def _seg_crosses(p, q, a, b, c):
    s1, s2 = orient3d(a, b, c, p), orient3d(a, b, c, q)
    if s1 * s2 >= 0:
        return False
    o = (orient3d(p, q, a, b), orient3d(p, q, b, c), orient3d(p, q, c, a))
    return all(s > 0 for s in o) or all(s < 0 for s in o)


def _ref(P, t1, t2):
    A, B = P[t1], P[t2]
    for u, v in ((0, 1), (1, 2), (2, 0)):
        if _seg_crosses(A[u], A[v], *B) or _seg_crosses(B[u], B[v], *A):
            return True
    return False


def _clear(P, t1, t2, tol=1e-3):
    """Every vertex of each triangle is clearly off the other's plane (relative tol)."""
    for X, Y in ((P[t1], P[t2]), (P[t2], P[t1])):
        nrm = np.cross(Y[1] - Y[0], Y[2] - Y[0])
        nrm /= np.linalg.norm(nrm)
        if np.min(np.abs((X - Y[0]) @ nrm)) < tol:
            return False
    # and no edge passes close to the other triangle's boundary: shrink/grow test agreement
    return True


def test_brute_force_agreement_random():
    rng = np.random.default_rng(11)
    f = 120
    centers = rng.random((f, 1, 3))
    P = (centers + 0.25 * rng.standard_normal((f, 3, 3))).reshape(-1, 3)
    T = np.arange(3 * f).reshape(f, 3)
    got = {tuple(p) for p in find_triangle_intersections(P, T, device=DEV).tolist()}
    checked = 0
    for i in range(f):
        for j in range(i + 1, f):
            if not _clear(P, T[i], T[j]):
                continue
            ref = _ref(P, T[i], T[j])
            # robustness margin: the reference must not change under a tiny shrink of both triangles
            c1, c2 = P[T[i]].mean(0), P[T[j]].mean(0)
            Q = P.copy()
            Q[T[i]] = c1 + (P[T[i]] - c1) * (1 - 1e-3)
            Q[T[j]] = c2 + (P[T[j]] - c2) * (1 - 1e-3)
            R = P.copy()
            R[T[i]] = c1 + (P[T[i]] - c1) * (1 + 1e-3)
            R[T[j]] = c2 + (P[T[j]] - c2) * (1 + 1e-3)
            if _ref(Q, T[i], T[j]) != ref or _ref(R, T[i], T[j]) != ref:
                continue
            checked += 1
            assert ((i, j) in got) == ref, (i, j, ref)
    assert checked > 5000 and len(got) > 50


# ----------------------------------------------------------------------------------------------
# exactness: an independent exact reference (rational LP feasibility) and near-degenerate cases
# ----------------------------------------------------------------------------------------------


def _basic_solution_nonneg(cols, rhs):
    """Exact (integer Gauss-Jordan): independent columns, a consistent system, a solution >= 0?"""
    s, nr = len(cols), len(rhs)
    M = [[cols[k][r] for k in range(s)] + [rhs[r]] for r in range(nr)]
    for c in range(s):
        pr = next((r for r in range(c, nr) if M[r][c] != 0), None)
        if pr is None:
            return False  # dependent columns: not a basic solution
        M[c], M[pr] = M[pr], M[c]
        p = M[c][c]
        for r in range(nr):
            if r != c and M[r][c] != 0:
                f = M[r][c]
                M[r] = [x * p - f * y for x, y in zip(M[r], M[c])]
    if any(M[r][s] != 0 for r in range(s, nr)):
        return False  # inconsistent
    return all(M[k][k] * M[k][s] >= 0 for k in range(s))  # x_k = M[k][s] / M[k][k]


def exact_ref(A, B):
    """Do the closed triangles A, B (3x3 floats, possibly degenerate) share a point? Exactly.

    Rational feasibility of sum_i l_i A_i = sum_j m_j B_j with l, m >= 0, sum l = sum m = 1: it is
    feasible iff it has a basic feasible solution (independent support columns), enumerated here.
    All coordinates are scaled by one common power of two to integers (exact), so integer
    elimination decides every basic solution's signs exactly.
    """
    ratios = [float(x).as_integer_ratio() for v in list(A) + list(B) for x in v]
    den = max(d for _, d in ratios)
    ints = [n * (den // d) for n, d in ratios]
    a = [ints[3 * i : 3 * i + 3] for i in range(3)]
    b = [ints[3 * i : 3 * i + 3] for i in range(3, 6)]
    cols = [a[i] + [1, 0] for i in range(3)] + [[-x for x in b[j]] + [0, 1] for j in range(3)]
    for s in range(2, 6):
        for S in combinations(range(6), s):
            if S[0] < 3 <= S[-1] and _basic_solution_nonneg([cols[k] for k in S], [0, 0, 0, 1, 1]):
                return True
    return False


def test_exact_reference_sanity():
    base = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0]], float)
    assert exact_ref(base, base + [0.5, 0.5, 0])  # coplanar overlap
    assert exact_ref(base, base + [2, 0, 0])  # coplanar, touching at a vertex
    assert not exact_ref(base, base + [2.001, 0, 0])
    assert exact_ref(base, np.array([[1, 1, 0], [1, 1, 1], [2, 2, 1]], float))  # vertex on the edge
    assert not exact_ref(base, np.array([[1, 1, 1e-300], [1, 1, 1], [2, 2, 1]], float))
    assert exact_ref(base, np.array([[0.5, 0.5, -1], [0.5, 0.5, 1], [0.5, -1, 0.2]], float))


def _unit(v):
    return v / np.linalg.norm(v)


def _gen_pairs(rng, n):
    """(n, 2, 3, 3) pairs: random, nearly/exactly coplanar, touching / nearly touching, degenerate."""
    out = []
    for k in range(n):
        kind = k % 10
        A = rng.random((3, 3))
        if kind == 0:  # random
            B = rng.random((3, 3))
        elif kind == 1:  # nearly coplanar: B in A's plane (rounded) plus tiny normal noise
            nrm = _unit(np.cross(A[1] - A[0], A[2] - A[0]))
            w = rng.random((3, 3)) * 1.6 - 0.3
            w /= w.sum(1, keepdims=True)
            B = w @ A + nrm * rng.choice([0.0, 1e-17, 1e-15, 1e-12, 1e-9]) * rng.standard_normal((3, 1))
        elif kind == 2:  # exactly coplanar in an axis plane (a float32 cloth sheet), or 1e-7 off it
            y = np.float32(rng.random())
            A = np.stack([rng.random(3), np.full(3, y), rng.random(3)], 1).astype(np.float32).astype(float)
            B = np.stack([rng.random(3), np.full(3, y), rng.random(3)], 1).astype(np.float32).astype(float)
            if rng.random() < 0.5:
                B[:, 1] += rng.choice([1e-7, -1e-7, 0.0]) * rng.standard_normal(3)
        elif kind == 3:  # exactly coplanar, tilted plane x + y + z = 1 (dyadic coordinates)
            xy = rng.integers(0, 16, size=(2, 3, 2)) / 16.0
            A, B = (np.concatenate([q, 1.0 - q.sum(1, keepdims=True)], 1) for q in xy)
        elif kind == 4:  # a vertex of B on A (vertex, edge midpoint, centroid), exactly or nearly
            A = rng.integers(0, 8, size=(3, 3)) / 8.0
            which = rng.integers(3)
            i = rng.integers(3)
            q = A[i] if which == 0 else (0.5 * (A[i] + A[(i + 1) % 3]) if which == 1 else A.mean(0))
            B = rng.integers(0, 8, size=(3, 3)) / 8.0
            B[0] = q + rng.choice([0.0, 0.0, 1e-16, -1e-16, 1e-12]) * rng.standard_normal(3)
        elif kind == 5:  # an edge of B through a point of an edge of A, nearly
            i = rng.integers(3)
            m = A[i] + rng.random() * (A[(i + 1) % 3] - A[i])
            d = rng.standard_normal(3)
            B = np.stack([m + 0.3 * d, m - 0.3 * rng.random() * d, rng.random(3)])
            B[:2] += rng.choice([0.0, 1e-16, 1e-13, 1e-10]) * rng.standard_normal(3)
        elif kind == 6:  # degenerate triangles: collinear or repeated vertices (exact)
            A = rng.integers(0, 8, size=(3, 3)) / 8.0
            B = rng.integers(0, 8, size=(3, 3)) / 8.0
            A[2] = 0.5 * (A[0] + A[1]) if rng.random() < 0.5 else A[rng.integers(2)]
            if rng.random() < 0.5:
                B[2] = 0.5 * (B[0] + B[1]) if rng.random() < 0.5 else B[0]
        elif kind == 7:  # coplanar small integer grids: shared positions, collinear edges
            A = np.zeros((3, 3))
            B = np.zeros((3, 3))
            A[:, [0, 2]] = rng.integers(0, 4, size=(3, 2))
            B[:, [0, 2]] = rng.integers(0, 4, size=(3, 2))
            perm = rng.permutation(3)
            A, B = A[:, perm], B[:, perm]
        elif kind == 8:  # parallel planes at tiny gaps, overlapping in projection
            nrm = _unit(np.cross(A[1] - A[0], A[2] - A[0]))
            B = A[[1, 2, 0]] * 0.9 + 0.1 * A.mean(0) + nrm * rng.choice([0.0, 1e-16, 1e-10, -1e-10])
        else:  # float32: a vertex of B rounded onto A's plane
            A = A.astype(np.float32).astype(float)
            w = rng.random(3)
            B = rng.random((3, 3))
            B[0] = (w / w.sum()) @ A
            B = B.astype(np.float32).astype(float)
        out.append(np.stack([A, B]))
    return np.array(out, dtype=np.float64)


def test_narrow_phase_matches_exact_reference():
    X = _gen_pairs(np.random.default_rng(5), 2000)
    n = len(X)
    got = i3d._decide_pairs(X.reshape(-1, 3), np.arange(6 * n).reshape(2 * n, 3), 2 * np.arange(n), 2 * np.arange(n) + 1)
    ref = np.array([exact_ref(x[0], x[1]) for x in X])
    assert 0.2 < ref.mean() < 0.8
    bad = np.flatnonzero(got != ref)
    assert len(bad) == 0, [(int(b), int(b % 10), bool(ref[b])) for b in bad[:10]]


def test_api_matches_exact_reference_near_degenerate():
    X = _gen_pairs(np.random.default_rng(6), 1000)
    n = len(X)
    X = X + (8.0 * np.arange(n))[:, None, None, None] * np.array([1.0, 0.0, 0.0])  # pairs far apart
    got = {tuple(r) for r in find_triangle_intersections(X.reshape(-1, 3), np.arange(6 * n).reshape(2 * n, 3), device=DEV).tolist()}
    ref = {(2 * k, 2 * k + 1) for k in range(n) if exact_ref(X[k, 0], X[k, 1])}
    assert got == ref


def _flat_pair(noise=0.0, seed=0):
    """Two triangles of one flat float32 cloth sheet (cell h = 1/54, at y = 0.498042) in diagonal
    cells: A = (0.00926, 0.10186), (0.02778, 0.10186), (0.02778, 0.12038) and B = (0.02778, 0.08333),
    (0.0463, 0.08333), (0.0463, 0.10186) in (x, z), 0.013 apart; ``noise``: normal noise in y."""
    h = 1.0 / 54.0
    g = [(i + 0.5) * h for i in range(7)]
    y = 0.498042
    A = [[g[0], y, g[5]], [g[1], y, g[5]], [g[1], y, g[6]]]
    B = [[g[1], y, g[4]], [g[2], y, g[4]], [g[2], y, g[5]]]
    P = np.array(A + B, dtype=np.float64)
    if noise:
        P[:, 1] += noise * np.random.default_rng(seed).standard_normal(6)
    return P.astype(np.float32), np.array([[0, 1, 2], [3, 4, 5]])


def test_coplanar_cloth_near_miss_is_not_an_intersection():
    P, T = _flat_pair()
    assert count_triangle_intersections(P, T, device=DEV) == 0
    assert count_triangle_intersections(P.astype(np.float64), T, device=DEV) == 0
    # float32 noise ~1e-7 in y: nearly coplanar, still 0.013 apart in the plane (wp.intersect_tri_tri
    # reported some of these as intersecting)
    for noise in (3e-8, 1e-7):
        for seed in range(60):
            P, T = _flat_pair(noise, seed)
            assert count_triangle_intersections(P, T, device=DEV) == 0, (noise, seed)
            assert not exact_ref(P[:3].astype(float), P[3:].astype(float))


def test_coplanar_overlap_and_touching_count():
    P, T = _flat_pair()
    P2 = P.copy()
    P2[3:] += np.array([-0.009, 0.0, 0.012], np.float32)  # B slides into A: coplanar overlap
    assert exact_ref(P2[:3], P2[3:])
    assert count_triangle_intersections(P2, T, device=DEV) == 1
    base = np.array([[0, 0, 0], [2, 0, 0], [0, 0, 2]], float)
    T = np.array([[0, 1, 2], [3, 4, 5]])
    # touching at a vertex only (same position, different vertex ids)
    assert count_triangle_intersections(np.concatenate([base, base + [2, 0, 0]]), T, device=DEV) == 1
    assert count_triangle_intersections(np.concatenate([base, base + [2 + 1e-12, 0, 0]]), T, device=DEV) == 0
    # a vertex of B on A's hypotenuse (coplanar), and just off it
    B = np.array([[1, 0, 1], [3, 0, 1], [2, 0, 3]], float)
    assert count_triangle_intersections(np.concatenate([base, B]), T, device=DEV) == 1
    assert count_triangle_intersections(np.concatenate([base, B + [1e-12, 0, 0]]), T, device=DEV) == 0
    # sharing an edge by position only: counts; sharing a vertex id: skipped
    B = np.array([[2, 0, 0], [0, 0, 2], [2, 0, 2]], float)
    assert count_triangle_intersections(np.concatenate([base, B]), T, device=DEV) == 1
    assert count_triangle_intersections(np.concatenate([base, B]), [[0, 1, 2], [1, 2, 5]], device=DEV) == 0
    # a shared vertex id skips the pair even when the triangles overlap
    P = np.concatenate([base, [[1.5, 0, 1.5], [-1, 0, 0.5]]])
    assert count_triangle_intersections(P, [[0, 1, 2], [0, 3, 4]], device=DEV) == 0
    assert count_triangle_intersections(np.concatenate([P, P[:1]]), [[0, 1, 2], [5, 3, 4]], device=DEV) == 1


def test_candidate_buffer_overflow_retry_and_float32():
    rng = np.random.default_rng(3)
    f = 60  # all in one unit box: ~all pairs are candidates, far more than the first buffer
    P = rng.random((3 * f, 3)).astype(np.float32)
    T = np.arange(3 * f).reshape(f, 3)
    got = find_triangle_intersections(P, T, device=DEV)  # a fresh buffer of 1024 rows: it overflows and retries
    ref = [[i, j] for i in range(f) for j in range(i + 1, f) if exact_ref(P[T[i]].astype(float), P[T[j]].astype(float))]
    assert got.tolist() == ref and len(ref) > 100
    assert find_triangle_intersections(P.astype(np.float64), T, device=DEV).tolist() == ref


# ----------------------------------------------------------------------------------------------
# the device prefilter (certainly-apart pairs dropped in the BVH query) against the reference path
# ----------------------------------------------------------------------------------------------


def _same_as_reference(P, T, owner=None, device=DEV, include_same_owner=True):
    """Every path gives the reference's pairs; returns them."""
    ref = find_triangle_intersections(P, T, owner, device=device, include_same_owner=include_same_owner, prefilter=False)
    got = find_triangle_intersections(P, T, owner, device=device, include_same_owner=include_same_owner)
    assert got.tolist() == ref.tolist()
    chk = i3d.TriangleIntersectionChecker(T, owner, device=device, include_same_owner=include_same_owner)
    assert chk.find(P).tolist() == ref.tolist()
    assert chk.find(P).tolist() == ref.tolist()  # a second call (refitted BVH, reused buffers)
    if np.asarray(P).dtype == np.float32:  # the solver's case: positions already on the device
        x = wp.array(P, dtype=wp.vec3, device=device)
        assert chk.find(x).tolist() == ref.tolist()
    return ref


def _pair_soup(X, spacing=8.0):
    """(n, 2, 3, 3) pairs -> points and triangles, each pair far from the others along x."""
    n = len(X)
    X = X + (spacing * np.arange(n))[:, None, None, None] * np.array([1.0, 0.0, 0.0])
    return X.reshape(-1, 3), np.arange(6 * n).reshape(2 * n, 3)


def test_prefilter_matches_reference_random(device):
    rng = np.random.default_rng(21)
    f = 150
    P = (rng.random((f, 1, 3)) + 0.2 * rng.standard_normal((f, 3, 3))).reshape(-1, 3)
    T = np.arange(3 * f).reshape(f, 3)
    owner = rng.integers(0, 3, f)
    assert len(_same_as_reference(P, T, owner, device)) > 50
    _same_as_reference(P, T, owner, device, include_same_owner=False)
    _same_as_reference(P.astype(np.float32), T, owner, device)


def test_prefilter_matches_exact_reference_on_adversarial_pairs(device):
    X = _gen_pairs(np.random.default_rng(7), 600)
    P, T = _pair_soup(X)
    Y = P.reshape(X.shape)  # shifted (rounded): the reference decides these coordinates
    ref = {(2 * k, 2 * k + 1) for k in range(len(X)) if exact_ref(Y[k, 0], Y[k, 1])}
    assert {tuple(r) for r in _same_as_reference(P, T, device=device).tolist()} == ref
    _same_as_reference(P.astype(np.float32), T, device=device)


def test_prefilter_ulp_gaps_large_and_tiny_coordinates(device):
    """Parallel and crossing pairs k ulps off touching (k = 0 touches), axis-aligned and rotated, at
    scales from 1e-300 to beyond the filter's coordinate range (2**200, where the host decides)."""
    base = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    parallel = base + [0.2, 0.0, 0.2]
    crossing = np.array([[0.3, 0.0, 0.3], [1.0, 0.0, 0.3], [0.3, 1.0, 0.5]])  # two vertices on base's plane
    c, s_ = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s_], [0.0, s_, c]])
    hits = 0
    for scale in (1e-300, 1e-30, 1.0, 1e6, 1e30, 2.0**199, 2.0**201):
        X = []
        for k in (-2, -1, 0, 1, 3):
            for B in (parallel, crossing):
                low = B[:, 1] == 0.0
                Bs = B * scale
                Bs[low, 1] = k * np.spacing(scale)  # the low vertices k ulps (of the scale) off A's plane
                for R in (np.eye(3), rot):
                    X.append(np.stack([base * scale, Bs]) @ R.T)
        X = np.array(X)
        P, T = _pair_soup(X, spacing=8.0 * scale)
        Y = P.reshape(X.shape)
        got = {tuple(r) for r in _same_as_reference(P, T, device=device).tolist()}
        assert got == {(2 * q, 2 * q + 1) for q in range(len(X)) if exact_ref(Y[q, 0], Y[q, 1])}, scale
        hits += len(got)
    assert hits > 20


def test_prefilter_shared_positions_across_owners_and_degenerate(device):
    """Two sheets with the same vertex positions but different ids (every neighbour pair touches),
    a sheet with collapsed (zero-area) triangles, and an exactly coplanar float32 stack."""
    pts, tris = grid_sheet(5, 0.1)
    P = np.concatenate([pts, pts])
    T = np.concatenate([tris, tris + len(pts)])
    owner = np.repeat([0, 1], len(tris))
    assert len(_same_as_reference(P, T, owner, device)) > 0
    D = pts.copy()
    D[6] = D[7]  # two vertices on one position: zero-area triangles
    D[12] = 0.5 * (D[11] + D[13])  # a collinear triangle
    _same_as_reference(D, tris, device=device)
    S = np.concatenate([pts + [0.0, 1e-7 * k, 0.0] for k in range(3)]).astype(np.float32)
    TS = np.concatenate([tris + len(pts) * k for k in range(3)])
    assert len(_same_as_reference(S, TS, np.repeat(np.arange(3), len(tris)), device)) == 0


def test_filter_decides_a_clean_stack_on_the_device(device):
    """Stacked float32 sheets 1e-4 apart, wavy: every candidate pair is certified apart, none reaches the host."""
    n, L = 10, 4
    pts, tris = grid_sheet(n, 0.02)
    P = np.concatenate([pts + [0.0, 1e-4 * k, 0.0] for k in range(L)])
    P[:, 1] += 0.01 * np.sin(P[:, 0] * 20) * np.cos(P[:, 2] * 15)
    T = np.concatenate([tris + n * n * k for k in range(L)])
    chk = i3d.TriangleIntersectionChecker(T, np.repeat(np.arange(L), len(tris)), device=device)
    x = wp.array(P.astype(np.float32), dtype=wp.vec3, device=device)
    assert chk.count_intersections(x) == 0 and chk.last_undecided == 0
    reference = i3d.TriangleIntersectionChecker(T, device=device, prefilter=False)
    assert reference.count_intersections(P) == 0 and reference.last_undecided > 1000  # the candidates it decided


def test_checker_reuse_overflow_and_inputs(device):
    rng = np.random.default_rng(4)
    f = 50
    T = np.arange(3 * f).reshape(f, 3)
    chk = i3d.TriangleIntersectionChecker(T, device=device)
    for spread in (3.0, 0.05, 1.0):  # few, then ~all pairs undecided: the buffer grows
        P = (rng.random((f, 1, 3)) + spread * rng.random((f, 3, 3))).reshape(-1, 3).astype(np.float32)
        ref = find_triangle_intersections(P, T, device=device, prefilter=False)
        assert chk.find(P).tolist() == ref.tolist()
        assert chk.find(wp.array(P, dtype=wp.vec3, device=device)).tolist() == ref.tolist()
    assert i3d.TriangleIntersectionChecker(T, device=device, refit=False).find(P).tolist() == ref.tolist()
    assert chk.find(wp.array(P.astype(np.float64), dtype=wp.vec3d, device=device)).tolist() == ref.tolist()
    bad = P.copy()
    bad[5, 1] = np.nan
    with pytest.raises(InputError):
        chk.find(bad)
    with pytest.raises(InputError):
        chk.find(wp.array(bad, dtype=wp.vec3, device=device))
    with pytest.raises(InputError):
        chk.find(P[:-1])
    with pytest.raises(InputError):
        chk.find(wp.array(P[:-1], dtype=wp.vec3, device=device))
    assert i3d.TriangleIntersectionChecker(T[:1], device=device).find(P).shape == (0, 2)


_coord = st.integers(-4, 4).map(lambda k: k / 4.0)
_jitter = st.sampled_from([0.0, 0.0, 1e-7, -1e-7, 1e-16, 2.0**-30])


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.lists(_coord, min_size=18, max_size=18), _jitter, st.integers(0, 17)), min_size=1, max_size=24),
    st.sampled_from([1.0, 1e-20, 1e20]),
)
def test_hypothesis_prefilter_equals_reference(pairs, scale):
    """Pairs on a coarse lattice (shared positions, coplanar, collinear, degenerate), one coordinate
    nudged by a tiny amount: the prefiltered path always equals the reference."""
    X = []
    for coords, jitter, which in pairs:
        x = np.array(coords, dtype=np.float64)
        x[which] += jitter
        X.append(x.reshape(2, 3, 3))
    P, T = _pair_soup(np.array(X) * scale, spacing=8.0 * scale)
    ref = find_triangle_intersections(P, T, device=DEV, prefilter=False)
    assert find_triangle_intersections(P, T, device=DEV).tolist() == ref.tolist()


def _edge_touching_pairs(rng, n):
    """B touches A exactly at B0, the midpoint of A's edge A1A2 (exact in float64), while A0 has full
    53-bit coordinates, so that the differences B0 - A0 round: without its error bound the filter
    would call some of these apart."""
    X = []
    for _ in range(n):
        B0 = np.floor((0.5 + 0.5 * rng.random(3)) * 2.0**52) / 2.0**52
        h = rng.integers(1, 2**20, 3) * 2.0**-30
        A = np.stack([-rng.random(3), B0 - h, B0 + h])
        nrm = np.cross(A[1] - A[0], A[2] - A[0])
        out = np.cross(nrm, A[2] - A[1])  # in A's plane, away from A0 (or towards it)
        if out @ (A[0] - B0) > 0:
            out = -out
        nrm, out = _unit(nrm), _unit(out)
        B = np.stack([B0, B0 + 0.3 * nrm + 0.2 * out + 0.1 * (A[2] - A[1]), B0 + 0.2 * nrm + 0.3 * out])
        X.append(np.stack([A, B]))
    return np.array(X)


def test_prefilter_exact_touching_with_rounded_differences(device):
    X = _edge_touching_pairs(np.random.default_rng(8), 240)
    assert all(exact_ref(x[0], x[1]) for x in X[:20])
    T = np.arange(6 * 30).reshape(-1, 3)
    for q in range(0, len(X), 30):  # 30 pairs in place per call (no shift: the coordinates stay exact)
        got = {tuple(r) for r in _same_as_reference(X[q : q + 30].reshape(-1, 3), T, device=device).tolist()}
        assert all((2 * r, 2 * r + 1) in got for r in range(30))
