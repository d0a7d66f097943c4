"""The builder's vectorized geometry against plain per-edge and per-segment loops, bit for bit."""

import numpy as np
import pytest

from airmesh_warp.builder import SceneBuilder, _subdivide


def _subdivide_one_edge_at_a_time(points, spacing, closed):
    n = len(points)
    edges = n if closed else n - 1
    out = []
    for k in range(edges):
        a, b = points[k], points[(k + 1) % n]
        count = int(max(1.0, np.ceil(np.linalg.norm(b - a) / spacing - 1e-9)))
        out.extend(a + (b - a) * s / count for s in range(count))
    if not closed:
        out.append(points[-1])
    return np.array(out)


@pytest.mark.parametrize("closed", [True, False])
def test_subdivision_matches_one_edge_at_a_time(closed):
    rng = np.random.default_rng(3)
    for _ in range(40):
        points = rng.normal(size=(int(rng.integers(2, 8)), int(rng.integers(2, 4)))) * rng.uniform(0.01, 5.0)
        spacing = float(rng.uniform(0.05, 2.0))
        assert _subdivide(points, spacing, closed).tobytes() == _subdivide_one_edge_at_a_time(points, spacing, closed).tobytes()


@pytest.mark.parametrize("segments", [1, 2, 5, 24])
def test_strip_faces_and_edges_match_the_loops(segments):
    b = SceneBuilder("strip")
    strip = b.add_strip("s", 0.1, 0.9, 0.3, 0.01, segments)
    n = 2 * (segments + 1)
    faces = []
    for i in range(segments):  # bottom i, i + 1 under top n - 2 - i, n - 1 - i
        faces += [[i, i + 1, n - 2 - i], [i, n - 2 - i, n - 1 - i]]
    assert strip.faces.dtype == np.int32 and np.array_equal(strip.faces, faces)
    i = np.arange(segments - 1)
    bending = np.concatenate([np.stack([i, i + 2], 1), np.stack([n - 3 - i, n - 1 - i], 1)])
    edges = np.concatenate([np.sort(strip.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), bending])
    pairs, _ = b.constraint_arrays("distances")
    assert np.array_equal(pairs, np.unique(edges, axis=0))


def test_strips_of_one_segment_count_share_their_topology_read_only():
    """add_strip's topology is made once per segment count (a sweep's points build the same strips): a second
    strip's distances and areas are the first's offset by its start, its faces the same read-only array, and
    its particles' masses and pinned ends its own."""
    b = SceneBuilder("strips")
    first = b.add_strip("a", 0.1, 0.9, 0.3, 0.01, 6, compliance=1e-5)
    second = b.add_strip("b", 0.2, 0.7, 0.5, 0.02, 6, density=3.0, compliance=2e-4)
    assert second.faces is first.faces and not first.faces.flags.writeable
    (pairs_a, comp_a), (pairs_b, comp_b) = b.distances
    assert np.array_equal(pairs_b, pairs_a + second.start) and pairs_b.dtype == np.int64
    assert np.array_equal(b.areas[1][0], b.areas[0][0] + second.start)
    assert np.all(comp_a == 1e-5) and np.all(comp_b == 2e-4) and comp_b.dtype == np.float64
    _, _, inv = b.arrays()
    n = 2 * 7
    pinned = [second.start + k for k in (0, 6, 7, 13)]
    assert np.all(inv[pinned] == 0.0) and np.all(np.delete(inv[second.start : second.start + n], [0, 6, 7, 13]) > 0.0)


@pytest.mark.parametrize("bad, message", [(np.nan, "not finite"), (np.inf, "not finite"), (-np.inf, "not finite"), (2e6, "beyond")])
def test_particles_out_of_bounds_or_not_finite_are_refused(bad, message):
    from airmesh_warp.errors import InputError

    with pytest.raises(InputError, match=message):
        SceneBuilder("bad").add_strand("s", [(0.0, 0.0), (1.0, 0.0), (bad, 1.0)])
