import numpy as np
import pytest

from airmesh_warp.intersections3d import (
    count_triangle_intersections,
    find_triangle_intersections,
    layer_order_ok,
    layer_order_violations,
)
from airmesh_warp.predicates3d import orient3d

DEV = "cpu"


def grid_sheet(n, h=1.0):
    x, z = np.meshgrid(np.arange(n) * h, np.arange(n) * h, indexing="ij")
    pts = np.stack([x.ravel(), np.zeros(n * n), z.ravel()], 1)
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            tris += [[a, a + n, a + 1], [a + 1, a + n, a + n + 1]]
    return pts, np.array(tris)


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
