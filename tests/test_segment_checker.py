"""The 2D exact check with its broad phase and certified filter on the device (geometry/segment_checker.py):
the same pairs as the host's find_segment_intersections and the Fraction brute force, on degenerate inputs."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
import warp as wp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from airmesh_warp.geometry.intersections import find_segment_intersections
from airmesh_warp.geometry.segment_checker import SegmentIntersectionChecker
from test_intersections import brute_force


def _find(points32, segs, owner, thin, group=None, groups=1, wanted=None, prefilter=True, device="cpu"):
    checker = SegmentIntersectionChecker(segs, owner, thin, group, groups, device=device, prefilter=prefilter)
    x = wp.array(np.column_stack((points32[:, :2], np.zeros(len(points32), np.float32))), dtype=wp.vec3, device=device)
    return checker.find(x, wanted), checker


def _scene(rng, n_seg, mode, scale):
    if mode == "grid":  # shared coordinates, collinear, touching, T-junctions
        pts = rng.integers(0, 6, size=(2 * n_seg, 2)) * scale
    elif mode == "tenth":  # inexact decimals: near-degenerate
        pts = rng.integers(0, 8, size=(2 * n_seg, 2)) * 0.1 * scale
    elif mode == "line":  # everything on one line
        pts = np.column_stack((rng.uniform(0, 1, 2 * n_seg), np.full(2 * n_seg, 0.5))) * scale
    else:
        pts = rng.uniform(0, 1, size=(2 * n_seg, 2)) * scale
    segs = rng.integers(0, len(pts), size=(n_seg, 2))
    return pts.astype(np.float32), segs, rng.integers(0, 4, size=n_seg), [0, 2]


@pytest.mark.parametrize("mode", ["grid", "tenth", "line", "uniform"])
@pytest.mark.parametrize("scale", [1.0, 1e-30, 1e30, 1e-41])
def test_same_pairs_as_the_brute_force(mode, scale):
    rng = np.random.default_rng(zlib.crc32(f"{mode}{scale}".encode()))
    for _ in range(4):
        pts, segs, owner, thin = _scene(rng, 40, mode, scale)
        ref = brute_force(pts, segs.tolist(), owner.tolist(), thin)
        for prefilter in (True, False):
            got, _ = _find(pts, segs, owner, thin, prefilter=prefilter)
            assert got.tolist() == ref.tolist()


coord = st.one_of(st.integers(-4, 4).map(float), st.integers(-40, 40).map(lambda k: k * 0.1),
                  st.floats(-2, 2, allow_nan=False, allow_infinity=False, width=32))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(coord, coord), min_size=2, max_size=14), st.data())
def test_hypothesis_against_the_host_check(points, data):
    n = len(points)
    m = data.draw(st.integers(2, 12))
    segs = np.array(data.draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), min_size=m, max_size=m)))
    owner = np.array(data.draw(st.lists(st.integers(0, 2), min_size=m, max_size=m)))
    pts = np.array(points, np.float32)
    got, _ = _find(pts, segs, owner, [1])
    assert got.tolist() == find_segment_intersections(pts, segs, owner, [1]).tolist()


def test_groups_and_wanted_groups():
    """Groups overlap in space but never meet; only the wanted groups are checked (the others may hold
    anything, NaN included: a failed replica of a batch)."""
    rng = np.random.default_rng(7)
    pts, segs, owner, thin = _scene(rng, 60, "grid", 0.25)
    group = rng.integers(0, 3, size=len(segs))
    got, checker = _find(pts, segs, owner, thin, group, 3)
    assert got.tolist() == find_segment_intersections(pts, segs, owner, thin, group).tolist()
    counts = checker.count_by_group(checker_positions(pts), wanted=[0, 2])
    for g in (0, 2):
        alone = find_segment_intersections(pts, segs[group == g], owner[group == g], thin)
        assert counts[g] == len(alone)
    assert counts[1] == 0
    bad = pts.copy()
    bad[segs[group == 1][0, 0]] = np.nan
    counts2 = checker.count_by_group(checker_positions(bad), wanted=[0, 2])
    assert counts2.tolist() == counts.tolist()
    with pytest.raises(ValueError, match="non-finite"):
        checker.find(checker_positions(bad))


def checker_positions(pts32):
    return wp.array(np.column_stack((pts32[:, :2], np.zeros(len(pts32), np.float32))), dtype=wp.vec3, device="cpu")


def test_refitted_tree_follows_the_motion_and_filters_apart_pairs():
    """Boxes of a grid, moved between calls: the refitted tree finds the new contacts; pairs of boxes apart
    never reach the host (the filter decides them)."""
    k = 8
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float32) * 0.3
    centers = np.stack(np.meshgrid(np.arange(k), np.arange(k)), -1).reshape(-1, 2).astype(np.float32)
    pts = (centers[:, None, :] + corners).reshape(-1, 2)
    b = np.arange(k * k)[:, None] * 4
    segs = np.stack([b + np.arange(4), b + (np.arange(4) + 1) % 4], -1).reshape(-1, 2)
    own = np.repeat(np.arange(k * k), 4)
    checker = SegmentIntersectionChecker(segs, own, [], device="cpu")
    assert len(checker.find(checker_positions(pts))) == 0 and checker.last_undecided == 0
    moved = pts.copy()
    moved[:4] += np.float32(0.5)  # box 0 onto its neighbours
    got = checker.find(checker_positions(moved))
    assert got.tolist() == find_segment_intersections(moved, segs, own, []).tolist() and len(got) > 0


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs CUDA")
def test_cuda_same_pairs_as_the_host():
    rng = np.random.default_rng(11)
    for mode, scale in (("grid", 1.0), ("tenth", 1.0), ("uniform", 1.0), ("grid", 1e-41), ("tenth", 1e30)):
        pts, segs, owner, thin = _scene(rng, 200, mode, scale)
        got, _ = _find(pts, segs, owner, thin, device="cuda:0")
        assert got.tolist() == find_segment_intersections(pts, segs, owner, thin).tolist()


def test_vertex_ids_past_the_points_raise():
    checker = SegmentIntersectionChecker(np.array([[0, 1], [2, 5]]), np.array([0, 1]), device="cpu")
    with pytest.raises(ValueError, match="out of range"):
        checker.find(checker_positions(np.zeros((4, 2), np.float32)))
