"""Exact 2D segment intersection check: hand cases and a brute-force Fraction reference."""

from __future__ import annotations

from fractions import Fraction
import zlib
from itertools import combinations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from airmesh_warp.geometry.intersections import (
    count_segment_intersections,
    find_segment_intersections,
)


# ----------------------------------------------------------------------------------------------
# Brute-force reference: Fractions, every pair.
# ----------------------------------------------------------------------------------------------


def _orient_frac(p, q, r):
    d = (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    return (d > 0) - (d < 0)


def _intersect_frac(a, b, c, d):
    s1, s2 = _orient_frac(c, d, a), _orient_frac(c, d, b)
    s3, s4 = _orient_frac(a, b, c), _orient_frac(a, b, d)
    if s1 * s2 > 0 or s3 * s4 > 0:
        return False
    if s1 == s2 == s3 == s4 == 0:
        return all(
            min(a[k], b[k]) <= max(c[k], d[k]) and min(c[k], d[k]) <= max(a[k], b[k])
            for k in range(2)
        )
    return True


def brute_force(points, segments, owner, thin):
    pts = [(Fraction(float(x)), Fraction(float(y))) for x, y in np.asarray(points, np.float64)[:, :2]]
    thin = set(thin)
    out = []
    for i, j in combinations(range(len(segments)), 2):
        si, sj = segments[i], segments[j]
        if owner[i] == owner[j]:
            if owner[i] not in thin or set(si) & set(sj):
                continue
        if _intersect_frac(pts[si[0]], pts[si[1]], pts[sj[0]], pts[sj[1]]):
            out.append((i, j))
    return np.array(out, np.int64).reshape(-1, 2)


def two_segments(p0, p1, q0, q1, owners=(0, 1), thin=()):
    pts = np.array([p0, p1, q0, q1], np.float64)
    segs = np.array([[0, 1], [2, 3]])
    return count_segment_intersections(pts, segs, np.array(owners), thin)


# ----------------------------------------------------------------------------------------------
# Hand cases
# ----------------------------------------------------------------------------------------------


def test_crossing():
    assert two_segments((0, 0), (1, 1), (0, 1), (1, 0)) == 1
    pairs = find_segment_intersections(
        np.array([[0, 0], [1, 1], [0, 1], [1, 0]], float), np.array([[0, 1], [2, 3]]), [0, 1], []
    )
    assert pairs.dtype == np.int64 and pairs.tolist() == [[0, 1]]


def test_disjoint():
    assert two_segments((0, 0), (1, 0), (0, 1), (1, 1)) == 0
    assert two_segments((0, 0), (1, 1), (2, 0), (1.6, 0.5)) == 0


def test_touching_at_endpoint():
    assert two_segments((0, 0), (1, 0), (1, 0), (2, 1)) == 1
    assert two_segments((0, 0), (1, 0), (1, 0), (1, 5)) == 1


def test_t_junction():
    assert two_segments((0, 0), (2, 0), (1, 0), (1, 1)) == 1
    assert two_segments((0, 0), (2, 0), (1, -1), (1, 0)) == 1


def test_collinear_overlap_and_disjoint():
    assert two_segments((0, 0), (2, 0), (1, 0), (3, 0)) == 1  # overlap
    assert two_segments((0, 0), (3, 0), (1, 0), (2, 0)) == 1  # containment
    assert two_segments((0, 0), (1, 0), (1, 0), (2, 0)) == 1  # touching end to end
    assert two_segments((0, 0), (1, 0), (2, 0), (3, 0)) == 0  # disjoint on one line
    assert two_segments((0, 0), (1, 1), (2, 2), (3, 3)) == 0  # disjoint diagonal
    assert two_segments((0, 0), (2, 2), (1, 1), (3, 3)) == 1  # overlapping diagonal


def test_degenerate_point_segments():
    assert two_segments((0.5, 0), (0.5, 0), (0, 0), (1, 0)) == 1
    assert two_segments((0.5, 1e-300), (0.5, 1e-300), (0, 0), (1, 0)) == 0
    assert two_segments((2, 0), (2, 0), (0, 0), (1, 0)) == 0
    assert two_segments((2, 0), (2, 0), (2, 0), (2, 0)) == 1


def test_parallel_near_miss_by_one_ulp():
    y = 0.1
    y_up = np.nextafter(y, 1.0)
    assert two_segments((0, y), (1, y), (0, y_up), (1, y_up)) == 0
    assert two_segments((0, y), (1, y), (0.5, y), (1.5, y)) == 1
    # A T-junction that falls one ulp short, and one that reaches.
    assert two_segments((0, 0), (1, 0), (0.5, np.nextafter(0.0, 1.0)), (0.5, 1)) == 0
    assert two_segments((0, 0), (1, 0), (0.5, 0.0), (0.5, 1)) == 1
    # Sloped: the float filter cannot decide, the exact fallback must.
    a, b = (0.1, 0.2), (0.7, 0.5)
    for t in (0.25, 0.5, 1 / 3):
        px = a[0] + t * (b[0] - a[0])
        py = a[1] + t * (b[1] - a[1])
        for dy in (-1, 0, 1):
            qy = py
            for _ in range(abs(dy)):
                qy = np.nextafter(qy, np.inf * dy)
            pts = np.array([a, b, (px, qy), (px, qy + 1.0)])
            got = count_segment_intersections(pts, np.array([[0, 1], [2, 3]]), [0, 1], [])
            ref = len(brute_force(pts, [(0, 1), (2, 3)], [0, 1], []))
            assert got == ref


def test_same_owner_closed_loop_ignored():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    segs = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    assert count_segment_intersections(square, segs, [7, 7, 7, 7], []) == 0
    # Even a self-crossing closed owner (bow tie) is not tested against itself.
    bow = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float)
    assert count_segment_intersections(bow, segs, [7, 7, 7, 7], []) == 0
    assert count_segment_intersections(bow, segs, [7, 7, 7, 7], [7]) == 1


def test_strand_self_crossing_counted():
    # A strand that loops over itself: segment 0 and segment 3 cross.
    pts = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, -1]], float)
    segs = np.array([[0, 1], [1, 2], [2, 3], [3, 4]])
    assert find_segment_intersections(pts, segs, [3, 3, 3, 3], [3]).tolist() == [[0, 3]]
    assert count_segment_intersections(pts, segs, [3, 3, 3, 3], []) == 0


def test_adjacent_strand_segments_ignored():
    pts = np.array([[0, 0], [1, 0], [2, 0], [3, 0.5]], float)
    segs = np.array([[0, 1], [1, 2], [2, 3]])
    assert count_segment_intersections(pts, segs, [0, 0, 0], [0]) == 0
    # Folding back collinearly onto the previous segment shares a vertex: ignored.
    pts2 = np.array([[0, 0], [2, 0], [1, 0]], float)
    assert count_segment_intersections(pts2, np.array([[0, 1], [1, 2]]), [0, 0], [0]) == 0


def test_strand_against_other_owner_counted_even_when_sharing_vertex():
    # Different owners share no vertex in practice; if they do, they touch.
    pts = np.array([[0, 0], [1, 0], [1, 1]], float)
    assert count_segment_intersections(pts, np.array([[0, 1], [1, 2]]), [0, 1], [0]) == 1


def test_float32_and_3d_points():
    pts = np.array([[0, 0, 5], [1, 1, -3], [0, 1, 0], [1, 0, 9]], np.float32)
    assert count_segment_intersections(pts, np.array([[0, 1], [2, 3]]), [0, 1], []) == 1


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_raises(bad):
    pts = np.array([[0, 0], [1, 1], [0, 1], [1, bad]], float)
    with pytest.raises(ValueError):
        count_segment_intersections(pts, np.array([[0, 1], [2, 3]]), [0, 1], [])


def test_malformed_inputs_raise():
    pts = np.zeros((3, 2))
    with pytest.raises(ValueError):
        count_segment_intersections(pts, np.array([[0, 5]]), [0], [])
    with pytest.raises(ValueError):
        count_segment_intersections(pts, np.array([[0, 1]]), [0, 1], [])
    with pytest.raises(ValueError):
        count_segment_intersections(np.zeros((3, 4)), np.array([[0, 1]]), [0], [])


def test_empty_and_single():
    assert count_segment_intersections(np.zeros((0, 2)), np.zeros((0, 2), int), [], []) == 0
    assert find_segment_intersections(np.zeros((2, 2)), np.array([[0, 1]]), [0], []).shape == (0, 2)


def test_long_walls_and_many_small_boxes():
    """Long collider walls are cut into pieces by the broad phase; nothing may be missed."""
    rng = np.random.default_rng(1)
    pts, segs, own = [], [], []
    for b in range(60):
        c = rng.uniform(0.5, 9.5, 2)
        s = 0.15
        base = len(pts)
        pts += [c + (-s, -s), c + (s, -s), c + (s, s), c + (-s, s)]
        segs += [(base + k, base + (k + 1) % 4) for k in range(4)]
        own += [b] * 4
    base = len(pts)
    pts += [(0, 0), (10, 0), (10, 10), (0, 10), (0.2, 9.9), (9.8, 0.1)]
    segs += [(base, base + 1), (base + 1, base + 2), (base + 2, base + 3), (base + 3, base),
             (base + 4, base + 5)]
    own += [100, 100, 100, 100, 101]
    pts = np.array(pts)
    got = find_segment_intersections(pts, np.array(segs), np.array(own), [101])
    ref = brute_force(pts, segs, own, [101])
    assert got.tolist() == ref.tolist()
    assert len(ref) > 0  # the diagonal crosses some boxes


# ----------------------------------------------------------------------------------------------
# Random stress against the reference
# ----------------------------------------------------------------------------------------------


def _random_scene(rng, n_seg, mode, scale):
    if mode == "grid":  # heavy degeneracy: shared coordinates, collinear, touching
        pts = rng.integers(0, 6, size=(2 * n_seg, 2)).astype(np.float64) * scale
    elif mode == "tenth":  # grid of inexact decimals: near-degenerate in float64
        pts = rng.integers(0, 8, size=(2 * n_seg, 2)) * 0.1 * scale
    else:
        pts = rng.uniform(0, 1, size=(2 * n_seg, 2)) * scale
    # Reuse some points so that vertices are shared, and make some segments strands.
    segs = rng.integers(0, len(pts), size=(n_seg, 2))
    owner = rng.integers(0, 4, size=n_seg)
    thin = [0, 2]
    return pts, segs, owner, thin


@pytest.mark.parametrize("mode", ["grid", "tenth", "uniform"])
@pytest.mark.parametrize("scale", [1.0, 1e-200, 1e200, 1e305, 3.0e-310])
def test_random_vs_bruteforce(mode, scale):
    rng = np.random.default_rng(zlib.crc32(f"{mode}{scale}".encode()))
    for _ in range(6):
        pts, segs, owner, thin = _random_scene(rng, 40, mode, scale)
        got = find_segment_intersections(pts, segs, owner, thin)
        ref = brute_force(pts, segs.tolist(), owner.tolist(), thin)
        assert got.tolist() == ref.tolist()


coord = st.one_of(
    st.integers(-4, 4).map(float),
    st.integers(-40, 40).map(lambda k: k * 0.1),
    st.floats(-2, 2, allow_nan=False, allow_infinity=False, width=32),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.tuples(coord, coord), min_size=2, max_size=14),
    st.data(),
)
def test_hypothesis_vs_bruteforce(points, data):
    n = len(points)
    m = data.draw(st.integers(1, 12))
    segs = data.draw(
        st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), min_size=m, max_size=m)
    )
    owner = data.draw(st.lists(st.integers(0, 2), min_size=m, max_size=m))
    pts = np.array(points, np.float64)
    got = find_segment_intersections(pts, np.array(segs), np.array(owner), [1])
    ref = brute_force(pts, segs, owner, [1])
    assert got.tolist() == ref.tolist()


def test_random_boxes_performance_smoke():
    """Many small non-intersecting boxes: zero hits, and the brute force agrees on a subset."""
    rng = np.random.default_rng(3)
    nb = 400
    k = 20
    g = np.stack(np.meshgrid(np.arange(k), np.arange(k)), -1).reshape(-1, 2).astype(float)
    c = g + 0.5 + rng.uniform(-0.1, 0.1, (nb, 2))
    s = rng.uniform(0.1, 0.25, nb)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    pts = (c[:, None, :] + s[:, None, None] * corners).reshape(-1, 2)
    b = np.arange(nb)[:, None] * 4
    segs = np.stack([b + np.arange(4), b + (np.arange(4) + 1) % 4], -1).reshape(-1, 2)
    own = np.repeat(np.arange(nb), 4)
    assert count_segment_intersections(pts, segs, own, []) == 0
    # Move one box onto its neighbour: exactly its overlapping edges are reported.
    pts2 = pts.copy()
    pts2[:4] += (0.5, 0.0)
    got = find_segment_intersections(pts2, segs, own, [])
    sub = np.flatnonzero(np.isin(own, [0, 1, 20, 21]))
    ref = brute_force(pts2, segs[sub].tolist(), own[sub].tolist(), [])
    assert got.tolist() == sub[ref].tolist()


def test_groups_checked_together_count_as_checked_alone():
    """A batch's replicas overlap in space: checked in one pass with a group per segment, each group's count is
    its count checked alone (no pair across groups), strands' own crossings included."""
    rng = np.random.default_rng(5)
    points, segments, owners, groups, alone = [], [], [], [], []
    for g in range(4):
        p = rng.uniform(0.0, 1.0, size=(40, 2))
        s = np.stack([np.arange(0, 40, 2), np.arange(1, 40, 2)], axis=1)
        o = np.arange(20) % 5  # five owners of four segments each; owner 0 a strand
        alone.append(count_segment_intersections(p, s, o, thin_owners=[0]))
        base, obase = 40 * g, 5 * g
        points.append(p)
        segments.append(s + base)
        owners.append(o + obase)
        groups.append(np.full(20, g))
    thin = [5 * g for g in range(4)]
    group = np.concatenate(groups)
    pairs = find_segment_intersections(np.vstack(points), np.vstack(segments), np.concatenate(owners), thin, group)
    counts = np.bincount(group[pairs[:, 0]], minlength=4)
    assert counts.tolist() == alone and sum(alone) > 0
    together = count_segment_intersections(np.vstack(points), np.vstack(segments), np.concatenate(owners), thin)
    assert together > sum(alone)  # without groups the overlapping replicas would cross each other
