"""Exact predicates against Fraction arithmetic on random and near-degenerate inputs."""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from airmesh_warp.geometry.predicates import (
    SAFE_MAX,
    SAFE_MIN,
    coordinates_safe,
    float32_coordinates_safe,
    incircle,
    incircle_exact,
    incircle_many,
    indexed_predicates_2d,
    indexed_predicates_3d,
    insphere,
    insphere_np,
    orient2d,
    orient2d_cm,
    orient2d_exact,
    orient2d_many,
    orient3d,
    orient3d_np,
)


def _sign(v):
    return (v > 0) - (v < 0)


def ref_orient(a, b, c):
    ax, ay, bx, by, cx, cy = (Fraction(float(v)) for v in (*a, *b, *c))
    return _sign((ax - cx) * (by - cy) - (ay - cy) * (bx - cx))


def ref_incircle(a, b, c, d):
    ax, ay, bx, by, cx, cy, dx, dy = (Fraction(float(v)) for v in (*a, *b, *c, *d))
    m = [(ax - dx, ay - dy), (bx - dx, by - dy), (cx - dx, cy - dy)]
    rows = [(x, y, x * x + y * y) for x, y in m]
    (a1, a2, a3), (b1, b2, b3), (c1, c2, c3) = rows
    det = a1 * (b2 * c3 - b3 * c2) - a2 * (b1 * c3 - b3 * c1) + a3 * (b1 * c2 - b2 * c1)
    return _sign(det)


def _near_collinear(rng, k):
    """Points on a line, each coordinate nudged by a few ulps (the classic filter killer)."""
    a = rng.uniform(-10, 10, 2)
    b = rng.uniform(-10, 10, 2)
    t = rng.uniform(-1, 2, (k, 3))
    pts = a + t[..., None] * (b - a)
    ulps = rng.integers(-2, 3, pts.shape)
    return np.nextafter(pts, np.where(ulps > 0, np.inf, -np.inf)) * (ulps != 0) + pts * (ulps == 0)


def _near_cocircular(rng, k):
    c = rng.uniform(-5, 5, 2)
    r = rng.uniform(0.1, 10)
    ang = rng.uniform(0, 2 * np.pi, (k, 4))
    pts = c + r * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    ulps = rng.integers(-1, 2, pts.shape)
    return np.where(ulps > 0, np.nextafter(pts, np.inf), np.where(ulps < 0, np.nextafter(pts, -np.inf), pts))


def test_orient_random_and_near_collinear():
    rng = np.random.default_rng(1)
    cases = list(rng.uniform(-1, 1, (300, 3, 2))) + list(_near_collinear(rng, 1500))
    # Exactly collinear triples (dyadic steps along lines with small integer slopes), then nudged.
    for _ in range(300):
        base = rng.integers(-50, 50, 2) * 0.125
        step = rng.integers(-5, 6, 2) * 0.25
        tri = np.array([base + k * step for k in rng.integers(-4, 5, 3)])
        cases.append(tri)
        cases.append(np.nextafter(tri, tri + np.array([[0, 0], [0, 0], [0, 1]])))
    for a, b, c in cases:
        ref = ref_orient(a, b, c)
        assert orient2d(a, b, c) == ref
        assert orient2d_exact(a, b, c) == ref
    arr = np.asarray(cases)
    many = orient2d_many(arr[:, 0], arr[:, 1], arr[:, 2])
    assert many.dtype == np.int8
    assert many.tolist() == [ref_orient(*c) for c in cases]
    # The nudged cases must actually exercise all three signs.
    assert set(many.tolist()) == {-1, 0, 1}


def test_orient_exactly_collinear_and_grid():
    for a, b, c in [((0, 0), (1, 1), (2, 2)), ((0.1, 0.1), (0.2, 0.2), (0.3, 0.3)), ((0.5, 0.5), (12, 12), (24, 24))]:
        assert orient2d(a, b, c) == ref_orient(a, b, c)
    # 0.1, 0.2, 0.3 are not exactly collinear in binary; the filter must not pretend they are.
    assert orient2d((0.1, 0.1), (0.2, 0.2), (0.3, 0.3)) == ref_orient((0.1, 0.1), (0.2, 0.2), (0.3, 0.3))
    g = [(x * 0.1, y * 0.1) for x in range(4) for y in range(4)]
    for a in g[:6]:
        for b in g:
            for c in g[::3]:
                assert orient2d(a, b, c) == ref_orient(a, b, c)
    assert orient2d((0, 0), (1, 0), (0, 1)) == 1
    assert orient2d((0, 0), (0, 1), (1, 0)) == -1


def test_incircle_random_and_near_cocircular():
    rng = np.random.default_rng(2)
    cases = list(rng.uniform(-1, 1, (300, 4, 2))) + list(_near_cocircular(rng, 1000))
    for a, b, c, d in cases:
        ref = ref_incircle(a, b, c, d)
        assert incircle(a, b, c, d) == ref
        assert incircle_exact(a, b, c, d) == ref
    arr = np.asarray(cases)
    many = incircle_many(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3])
    assert many.tolist() == [ref_incircle(*c) for c in cases]


def test_incircle_cocircular_grid():
    # Corners of grid squares are exactly co-circular; scaled by 0.1 they are not exactly so.
    for s in (1.0, 0.1, 1e-3, 3.0):
        sq = [(0, 0), (s, 0), (s, s), (0, s)]
        assert incircle(*sq) == ref_incircle(*sq)
    assert incircle((0, 0), (1, 0), (1, 1), (0, 1)) == 0
    assert incircle((0, 0), (1, 0), (0, 1), (0.25, 0.25)) == 1
    assert incircle((0, 0), (1, 0), (0, 1), (2, 2)) == -1
    g = [(x * 0.5, y * 0.5) for x in range(4) for y in range(4)]
    rng = np.random.default_rng(3)
    idx = rng.integers(0, len(g), (500, 4))
    arr = np.asarray(g)[idx]
    many = incircle_many(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3])
    assert many.tolist() == [ref_incircle(*c) for c in arr]
    assert 0 in many.tolist()


def test_float32_and_extreme_magnitudes():
    a32 = np.array([0.1, 0.1], dtype=np.float32)
    b32 = np.array([0.3, 0.3], dtype=np.float32)
    c32 = np.array([0.7, 0.7], dtype=np.float32)
    assert orient2d(a32, b32, c32) == ref_orient(a32.astype(float), b32.astype(float), c32.astype(float))
    # Tiny and huge coordinates bypass the filter (underflow/overflow) and stay exact.
    for s in (1e-300, 1e-160, 1e150, 1e300):
        pts = [(0, 0), (s, 0), (s, s), (0, s)]
        assert orient2d(pts[0], pts[1], pts[2]) == 1
        assert incircle(*pts) == 0
        assert incircle(pts[0], pts[1], pts[2], (s / 2, s / 2)) == 1
    tiny = [(5e-324, 0.0), (0.0, 5e-324), (1e-320, 1e-320)]
    assert orient2d(*tiny) == ref_orient(*tiny)


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
point = st.tuples(finite, finite)


@settings(max_examples=300, deadline=None)
@given(point, point, point, point)
def test_hypothesis_against_fractions(a, b, c, d):
    assert orient2d(a, b, c) == ref_orient(a, b, c)
    assert incircle(a, b, c, d) == ref_incircle(a, b, c, d)


@settings(max_examples=200, deadline=None)
@given(point, point, st.floats(min_value=-2, max_value=3), st.integers(-3, 3), st.integers(-3, 3))
def test_hypothesis_near_collinear(a, b, t, ux, uy):
    c = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
    for k, u in ((0, ux), (1, uy)):
        for _ in range(abs(u)):
            c[k] = float(np.nextafter(c[k], np.inf if u > 0 else -np.inf))
    assert orient2d(a, b, c) == ref_orient(a, b, c)


@pytest.mark.parametrize("shape", [(0, 2), (5, 2)])
def test_many_shapes(shape):
    z = np.zeros(shape)
    assert orient2d_many(z, z, z).shape == (shape[0],)
    assert incircle_many(z, z, z, z).shape == (shape[0],)


def ref_orient3d(a, b, c, d):
    a, b, c, d = ([Fraction(float(x)) for x in p] for p in (a, b, c, d))
    u, v, w = ([p[k] - a[k] for k in range(3)] for p in (b, c, d))
    return _sign(u[0] * (v[1] * w[2] - v[2] * w[1]) - u[1] * (v[0] * w[2] - v[2] * w[0]) + u[2] * (v[0] * w[1] - v[1] * w[0]))


def ref_insphere(a, b, c, d, e):
    rows = []
    for p in (a, b, c, d):
        r = [Fraction(float(p[k])) - Fraction(float(e[k])) for k in range(3)]
        rows.append(r + [r[0] * r[0] + r[1] * r[1] + r[2] * r[2]])

    def det(m):
        if len(m) == 1:
            return m[0][0]
        return sum((-1) ** j * m[0][j] * det([row[:j] + row[j + 1 :] for row in m[1:]]) for j in range(len(m)))

    return -_sign(det(rows))  # +1 inside for a positively oriented a, b, c, d


def _cases_3d(rng, scale):
    """Random tetrahedra and five-point sets, half of them nearly flat / co-spherical, at one scale."""
    pts = rng.uniform(-1, 1, (60, 5, 3))
    flat = pts[30:]
    flat[:, 3] = flat[:, 0] + 0.3 * (flat[:, 1] - flat[:, 0]) + 0.7 * (flat[:, 2] - flat[:, 0])  # coplanar-ish d
    sphere = rng.normal(size=(30, 5, 3))
    flat[:, :, :] = np.where(rng.uniform(size=(30, 1, 1)) < 0.5, flat, sphere / np.linalg.norm(sphere, axis=2, keepdims=True))
    return pts * scale


@pytest.mark.parametrize("scale", [1.0, 1e-160, 1e-300, 1e120, 1e300])
def test_3d_predicates_against_fractions_at_every_scale(scale):
    """orient3d / insphere in every form (scalar, rows, indexed) equal the Fraction reference, also where
    the filter must step aside (tiny or huge coordinates) and on near-degenerate inputs."""
    cases = _cases_3d(np.random.default_rng(7), scale)
    ref_o = [ref_orient3d(*c[:4]) for c in cases]
    ref_i = [ref_insphere(*c) for c in cases]
    assert [orient3d(*c[:4]) for c in cases] == ref_o
    assert [insphere(*c) for c in cases] == ref_i
    assert orient3d_np(*(cases[:, k] for k in range(4))).tolist() == ref_o
    assert insphere_np(*(cases[:, k] for k in range(5))).tolist() == ref_i
    o3, isp = indexed_predicates_3d([tuple(p) for p in cases.reshape(-1, 3).tolist()])
    assert [o3(*range(5 * i, 5 * i + 4)) for i in range(len(cases))] == ref_o
    assert [isp(*range(5 * i, 5 * i + 5)) for i in range(len(cases))] == ref_i


def test_insphere_near_its_filters_bounds():
    """The indexed insphere's two float filters (a bound from the largest lift, then Shewchuk's permanent) and the
    exact path: five points on a sphere, the fifth moved off it by 10**-16 .. 10**-6 of the radius, far from the
    other four and next to them (a small tet on a big sphere), and five of a cube's corners (exact ties), all equal
    to the Fraction reference."""
    rng = np.random.default_rng(11)
    cases = []
    for spread in (1.0, 1e-3):
        for eps in (0.0, 1e-16, 1e-14, 1e-13, 1e-12, 1e-11, 1e-10, 1e-8, 1e-6):
            u = rng.normal(size=(40, 5, 3))
            u[:, :4] = u[:, :1] + spread * u[:, :4]  # the tet's four points near one another (spread 1e-3) or not
            u /= np.linalg.norm(u, axis=2, keepdims=True)
            u[:, 4] *= 1.0 + eps * rng.choice([-1.0, 1.0], size=(40, 1))
            cases.append(rng.uniform(-3, 3, 3) + 2.0 * u)
    cube = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    cases.append(np.stack([cube[rng.choice(8, 5, replace=False)] * 0.5**k + 0.25 for k in range(8)]))  # co-spherical
    cases = np.concatenate(cases)
    o3, isp = indexed_predicates_3d(cases.reshape(-1, 3))
    got = [isp(*range(5 * i, 5 * i + 5)) for i in range(len(cases))]
    assert got == [ref_insphere(*c) for c in cases]
    assert 0 < sum(g == 0 for g in got) < len(got)


def test_exact_degenerate_3d():
    cube = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 1.0, 1.0)]
    assert orient3d(*cube[:4]) == 1 and orient3d(cube[0], cube[2], cube[1], cube[3]) == -1
    assert orient3d((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0), (5.0, 7.0, 0.0)) == 0
    assert insphere(*cube) == 0  # all five on the unit cube's circumsphere
    assert insphere(*cube[:4], (0.25, 0.25, 0.25)) == 1
    with pytest.raises(ValueError):
        orient3d((0.0, 0.0, float("nan")), *cube[1:4])


def test_2d_forms_agree():
    """orient2d / incircle scalar, rows, coordinate-major and indexed give the same exact signs."""
    rng = np.random.default_rng(3)
    pts = np.concatenate([_near_collinear(rng, 100)[:, :, :], rng.uniform(-1, 1, (100, 3, 2))])
    ref = [ref_orient(*c) for c in pts]
    assert orient2d_cm(*(pts[:, k].T for k in range(3))).tolist() == ref
    flat = pts.reshape(-1, 2)
    orient, incircle = indexed_predicates_2d(flat[:, 0].tolist(), flat[:, 1].tolist())
    assert [orient(3 * i, 3 * i + 1, 3 * i + 2) for i in range(len(pts))] == ref
    quads = _near_cocircular(rng, 100).reshape(-1, 2)
    orient, incircle = indexed_predicates_2d(quads[:, 0].tolist(), quads[:, 1].tolist())
    assert [incircle(*range(4 * i, 4 * i + 4)) for i in range(100)] == [ref_incircle(*q) for q in quads.reshape(-1, 4, 2)]


def test_coordinates_safe_edges():
    assert coordinates_safe(np.zeros((0, 3))) and coordinates_safe(np.zeros((4, 2)))
    assert coordinates_safe([(0.0, 1.0), (6e-17, 2.0)])  # tiny but not too close: the sorted-gap test
    assert not coordinates_safe([(0.0, 0.0), (1e-300, 0.0)])  # a difference below SAFE_MIN
    assert not coordinates_safe([(0.0, 0.0), (2.0**101, 0.0)])  # a difference above SAFE_MAX
    assert not coordinates_safe([(0.0, float("nan"))])


def test_float32_coordinates_safe_only_where_every_difference_is_in_range():
    """float32_coordinates_safe's shortcut (every non-zero |x| >= 2**-77) holds only where every non-zero
    difference of two coordinates on an axis lies in [SAFE_MIN, SAFE_MAX] (checked pair by pair, exactly)."""
    rng = np.random.default_rng(3)
    cases = [np.zeros((0, 3), np.float32), np.zeros((3, 3), np.float32)]
    for scale in (1.0, 1e-17, 2.0**-76, 2.0**-80, 1e-38, 1e30):
        p = (rng.random((12, 3)) * scale).astype(np.float32)
        p[0, 0] = 0.0
        cases += [p, -p]
    p = rng.random((12, 3)).astype(np.float32)
    p[1, 1] = np.float32(4e-17)  # the layered slab's tiny coordinates: the shortcut takes them
    cases.append(p)
    for p in cases:
        d = np.abs(p.astype(np.float64)[:, None, :] - p.astype(np.float64)[None, :, :])
        in_range = bool(((d == 0.0) | ((d >= SAFE_MIN) & (d <= SAFE_MAX))).all())
        safe = float32_coordinates_safe(p)
        assert safe >= coordinates_safe(p.astype(np.float64))  # never stricter than the general test
        assert in_range or not safe  # never wrong
    assert float32_coordinates_safe(cases[-1])
    with pytest.raises(ValueError):
        float32_coordinates_safe(np.zeros((2, 3)))


def test_long_inputs_evaluated_in_chunks_give_the_same_signs():
    """Past _CHUNKED entries the vectorized filter runs in chunks: the same signs as slices evaluated whole,
    near-degenerate rows (exact fallbacks) and broadcast arguments included."""
    from airmesh_warp.geometry import predicates as P

    rng = np.random.default_rng(5)
    n = P._CHUNKED + 3 * P._CHUNK + 17
    a, b, c, d = (rng.uniform(-1.0, 1.0, (n, 3)) for _ in range(4))
    d[::97] = a[::97] + 0.5 * (b[::97] - a[::97]) + 0.25 * (c[::97] - a[::97])  # coplanar up to rounding
    whole = np.concatenate([orient3d_np(a[s : s + 5000], b[s : s + 5000], c[s : s + 5000], d[s : s + 5000]) for s in range(0, n, 5000)])
    np.testing.assert_array_equal(orient3d_np(a, b, c, d), whole)
    origin = np.zeros((2, 1))
    sliced = np.concatenate([orient2d_cm(origin, a[s : s + 5000, :2].T, b[s : s + 5000, :2].T) for s in range(0, n, 5000)])
    np.testing.assert_array_equal(orient2d_cm(origin, a[:, :2].T, b[:, :2].T), sliced)


def test_tie_break_keeps_exact_signs_and_breaks_ties_consistently():
    """indexed_predicates_3d(tie_break=True): the exact sign where it is not zero, else a non-zero one that
    behaves as the sign of one perturbed point set (antisymmetric in two points, the same for the same points
    in another order or another point list)."""
    rng = np.random.default_rng(11)
    grid = np.stack(np.meshgrid(*[np.arange(3.0)] * 3, indexing="ij"), -1).reshape(-1, 3) * 0.1  # coplanar, co-spherical
    P = np.concatenate([grid, rng.uniform(0.0, 0.2, (5, 3))])
    orient, insphere = indexed_predicates_3d(P)
    orient_t, insphere_t = indexed_predicates_3d(P, tie_break=True)
    perm = rng.permutation(len(P))
    at = np.argsort(perm)  # point i of P is point at[i] of P[perm]
    orient_q, insphere_q = indexed_predicates_3d(P[perm], tie_break=True)
    ties = 0
    for a, b, c, d, e in (rng.choice(len(P), 5, replace=False).tolist() for _ in range(400)):
        s, t = orient(a, b, c, d), orient_t(a, b, c, d)
        assert t != 0 and (s == 0 or t == s)
        assert orient_t(b, a, c, d) == -t and orient_t(b, c, a, d) == t and orient_q(*at[[a, b, c, d]]) == t
        s5, t5 = insphere(a, b, c, d, e), insphere_t(a, b, c, d, e)
        assert t5 != 0 and (s5 == 0 or t5 == s5)
        assert insphere_t(b, a, c, d, e) == -t5 and insphere_q(*at[[a, b, c, d, e]]) == t5
        ties += (s == 0) + (s5 == 0)
    assert ties > 50  # the grid's ties were met, and broken
