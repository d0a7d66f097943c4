"""A 3D remesher round's host work by Warp CPU kernels (remesh3d_round.py, kernels/remesh3d_round.py,
kernels/remesh3d_adjacency.py) against its numpy path: the same flips, the same exact signs where the float
filter cannot decide, the same rest values bit for bit, the same selection and the same keys."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp.geometry import predicates
from airmesh_warp.kept_buffers import KeptBuffers
from airmesh_warp.kernels import remesh3d_round as krr
from airmesh_warp.remesh3d import TetRemesher, _six_volumes
from airmesh_warp.remesh3d_adjacency import TetAdjacency, edge_entries
from airmesh_warp.remesh3d_flips import BOUNDARY_FLATNESS
from airmesh_warp.remesh3d_round import NEW_WIDTH, OLD_WIDTH, Flips, build, positive, row_sums, select, shares
from airmesh_warp.geometry.tetrahedralize import layered_tets
from airmesh_warp.shapes import square_sheet

from test_remesh3d import moved, slide_case


@pytest.mark.parametrize("lookahead", [0.0, 0.5])
def test_kernel_round_makes_the_numpy_rounds_flips(lookahead):
    """The slide remeshed with the round's kernels and with its numpy path (no kept buffers): the same tets and
    rest values after every pass (with lookahead: the exact check at the positions ahead too)."""
    x, tets, surface, top, values = slide_case()
    runs = []
    for kernels in (True, False):
        remesher = TetRemesher(tets, surface, "cpu", flip_quality=0.3, adjacency=None if kernels else "sorted")
        if not kernels:
            remesher._round_buffers = remesher.adjacency.kept = None
        rest, frac, out = _six_volumes(x, tets), np.full(len(tets), 0.05), []
        for s in range(1, 31):
            p = moved(x, top, values, 0.1 * s / 30)
            v = wp.array((moved(x, top, values, 0.1 * (s + 1) / 30) - p).astype(np.float32), dtype=wp.vec3, device="cpu")
            r = remesher.remesh(wp.array(p.astype(np.float32), dtype=wp.vec3, device="cpu"), rest, frac, v, lookahead)
            rest, frac = r.rest, r.fraction
            out.append((r.tets, r.rest, r.flips))
        runs.append(out)
    assert sum(f for _, _, f in runs[0]) > 20
    for (t0, r0, f0), (t1, r1, f1) in zip(*runs):
        assert f0 == f1 and np.array_equal(t0, t1) and np.array_equal(r0, r1)


def _random_flips(rng, m, k, points):
    """m flips over k tets: random old tets (1 to OLD_WIDTH, distinct within a flip), new tets of random points."""
    old = np.full((m, OLD_WIDTH), -1, np.int64)
    old_count = rng.integers(2, OLD_WIDTH + 1, m)
    for f in range(m):
        old[f, : old_count[f]] = rng.choice(k, old_count[f], replace=False)
    new_count = rng.choice([2, 3, 4, 6, 8], m)
    new = rng.integers(0, points, (m, NEW_WIDTH, 4))
    kind = rng.integers(0, 9, m)
    key = rng.integers(0, 12, m)  # few keys: flips of a kind that share one
    gain = rng.random(m).astype(np.float32)
    gain[rng.random(m) < 0.2] = 0.5  # ties
    return Flips(kind, old, old_count, new, new_count, gain, key)


def test_kernel_shares_and_selection_are_the_numpy_ones():
    rng = np.random.default_rng(5)
    p = rng.normal(size=(200, 3)) * np.exp(rng.normal(0.0, 2.0, (200, 1)))
    flips = _random_flips(rng, 300, 500, 200)
    rest, fraction = rng.random(500) * np.exp(rng.normal(0.0, 3.0, 500)), rng.random(500) * 0.1
    fraction[:50] = 0.0
    kept = KeptBuffers()
    for a, b in zip(shares(p, flips, rest, fraction), shares(p, flips, rest, fraction, kept, kept.put("p", p, wp.vec3d))):
        assert a.dtype == b.dtype and np.array_equal(a, b)  # bit for bit (row sums of 8 included)
    chosen = select(flips, 500)
    assert 0 < len(chosen) < 300
    assert np.array_equal(chosen, select(flips, 500, kept))
    # flips sharing no tet: every one but those a better flip of its kind and key rules out (select's shortcut)
    apart = flips.take(np.arange(40))
    apart.old = np.where(apart.old >= 0, np.arange(40 * OLD_WIDTH).reshape(40, OLD_WIDTH), -1)
    apart.key = np.arange(40)
    assert np.array_equal(select(apart, 500), np.arange(40)) and np.array_equal(select(apart, 500, kept), np.arange(40))
    apart.key[7], apart.kind[7], apart.gain[7] = apart.key[3], apart.kind[3], apart.gain[3] - 0.25
    assert np.array_equal(select(apart, 500), np.delete(np.arange(40), 7))


def test_row_sums_are_numpys_sums_of_each_width():
    rng = np.random.default_rng(2)
    widths = rng.integers(1, 9, 2000)
    rows = rng.random((2000, 8)) * np.exp(rng.normal(0.0, 4.0, (2000, 8)))
    rows[np.arange(8) >= widths[:, None]] = 0.0
    sums = row_sums(rows, widths)
    for w in range(1, 9):
        at = widths == w
        assert np.array_equal(sums[at], rows[at, :w].copy().sum(1))


def test_filtered_signs_fall_back_to_the_exact_predicate():
    """Flips whose new tets are nearly flat (the float filter cannot decide) or flat: the kernel's filter leaves
    them to the exact orient3d, and positive gives its signs."""
    rng = np.random.default_rng(9)
    base = rng.normal(size=(40, 3))
    flat = base.copy()
    flat[:, 2] = 0.25 * flat[:, 0] - 0.5 * flat[:, 1]  # every point on one plane (not exactly, in floats)
    points = np.vstack([base, flat])
    flips = _random_flips(rng, 200, 300, 40)
    flips.new[:100] += 40  # the first half's new tets on the plane: signs the filter cannot give
    cm = np.ascontiguousarray(points.T)
    exact = positive([(points, cm, False, None)], flips)
    kept = KeptBuffers()
    dev = kept.put("p", points, wp.vec3d)
    assert np.array_equal(exact, positive([(points, cm, False, dev)], flips, kept))
    assert np.array_equal(exact, positive([(points, None, False, dev)], flips, kept))  # the coordinate-major copy made there
    assert (kept.buffer("positive", 200, wp.uint8)[1][:200] == krr.FLIP_UNDECIDED).sum() > 10  # the exact path was taken
    assert np.array_equal(exact, positive([(points, cm, predicates.coordinates_safe(points), dev)], flips, kept))
    made = np.arange(NEW_WIDTH) < flips.new_count[:, None]
    t = flips.new[:100][made[:100]]
    signs = predicates.orient3d_cm(*(cm[:, t[:, i]] for i in range(4)))
    assert (signs != 0).any() and (signs == 0).any()  # near the plane, some exactly on it
    # the filter's bound and the flatness are the host's
    assert float(krr.O3D_ERRBOUND) == predicates.O3D_ERRBOUND and float(krr.BOUNDARY_FLATNESS) == BOUNDARY_FLATNESS
    assert float(krr.SAFE_MIN) == predicates.SAFE_MIN and float(krr.SAFE_MAX) == predicates.SAFE_MAX


def test_points_kernel_is_the_float64_cast_and_the_float32_safety_test():
    """kernels.remesh3d_round.points_float64 (through TetRemesher._frames): the float64 points numpy's cast gives
    and float32_coordinates_safe's answer, also where its sufficient test fails (tiny, huge, inf, NaN)."""
    rng = np.random.default_rng(3)
    tets = np.array([[0, 1, 2, 3]])
    remesher = TetRemesher(tets, np.zeros((0, 3), np.int64), "cpu")
    for odd in (None, 1e-30, 3e-20, 1e30, np.inf, np.nan, 0.0):
        x32 = rng.normal(size=(50, 3)).astype(np.float32)
        if odd is not None:
            x32[7, 1] = odd
        x = wp.array(x32, dtype=wp.vec3, device="cpu")
        (q, cm, safe, q_dev), = remesher._frames([(x, x.numpy(), "p")])
        assert cm is None and np.array_equal(q, x32.astype(np.float64), equal_nan=True)
        assert np.array_equal(q_dev.numpy()[:50], q, equal_nan=True)
        assert safe == predicates.float32_coordinates_safe(x32)
        assert safe == (odd is None or abs(odd) < 1e29)  # 1e-30: safe by the general test (the sufficient one fails)


def _batch_case(extra_edge: bool):
    """Marked flips of every kind that build makes: bench_remesh3d.py's slab (two sheets in prisms) with its top
    slid a cell and every point jittered (2-3 flips, closed and open rings), and beside it two sets of three needle
    tets around an edge piercing a triangle (3-2 flips; the second's triangle a face of a tet of its own, so not
    ok). ``extra_edge``: also a tet on the new edge of the first marked 2-3 flip (not ok then)."""
    res = 8
    flat, tris = square_sheet((0.0, 0.0, 0.0), 1.0, res)
    n, cell = res * res, 1.0 / (res - 1)
    pts = np.vstack([flat, flat + np.array([0.0, 0.25 * cell, 0.0])])
    tets = layered_tets([np.arange(n), n + np.arange(n)], tris, pts).astype(np.int64)
    x = pts.copy()
    x[n:, 0] += cell
    x[n:, 2] += 0.4 * cell
    x += 0.2 * cell * np.random.default_rng(1).normal(size=x.shape) * np.array([1.0, 0.2, 1.0])
    h = np.sqrt(3.0) / 2.0
    needle = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, h, 0.0], [0.5, h / 3, -0.8], [0.5, h / 3, 0.8]])
    parts, k = [tets], len(x)
    for offset, own_face in ((3.0, False), (6.0, True)):
        t = k + np.array([[3, 4, 0, 1], [3, 4, 1, 2], [3, 4, 2, 0]] + ([[0, 1, 2, 5]] if own_face else []))
        x = np.vstack([x, needle + offset] + ([needle[:1] + offset + np.array([0.3, 0.3, 2.0])] if own_face else []))
        parts.append(t)
        k = len(x)
    tets = np.vstack(parts)
    if extra_edge:
        d, e = (int(v) for v in _marked_batch(x, tets, np.vstack([tris, tris + n]))[0].new[0, 0, 2:][::-1])
        x = np.vstack([x, [[9.0, 0.0, 0.0], [9.0, 1.0, 0.0]]])
        tets = np.vstack([tets, [[d, e, k, k + 1]]])
    flip = _six_volumes(x, tets) < 0
    tets[flip] = tets[flip][:, [1, 0, 2, 3]]
    return x, tets, np.vstack([tris, tris + n])


def _marked_batch(x, tets, surface):
    """build's numpy batch of the marked candidates, and what the kernel path needs."""
    remesher = TetRemesher(tets, surface, "cpu", flip_quality=1.0, adjacency="sorted")
    x_dev = wp.array(x.astype(np.float32), dtype=wp.vec3, device="cpu")
    remesher._mark_all(x_dev, x_dev)
    pairs, rings = remesher._marked()
    (p, _, safe, p_dev), = remesher._frames([(x_dev, x_dev.numpy(), "p")])
    return build(remesher.adjacency, remesher.tets, p, pairs, rings), remesher, (p, None, safe, p_dev), pairs, rings


@pytest.mark.parametrize("extra_edge", [False, True])
def test_batch_kernel_builds_and_looks_up_the_numpy_batch(extra_edge):
    """build_flips (one kernel for the batch, with its own search of the sorted keys and with the host's lookups)
    against build's numpy path: the same kinds, old and new tets, keys, gains and ok, for every flip kind."""
    reference, remesher, frame, pairs, rings = _marked_batch(*_batch_case(extra_edge))
    p, _, safe, p_dev = frame
    kinds = set(reference.kind.tolist())
    assert {0, 1, 2} <= kinds and len(kinds) >= 4 and reference.ok.any()
    assert (~reference.ok[reference.kind == 1]).sum() == 1 and (~reference.ok[reference.kind == 0]).sum() == int(extra_edge)
    adj, kept = remesher.adjacency, remesher._round_buffers
    assert adj.lookup_arrays() is None  # the entries of a rebuild: looked up on the host
    exact = positive([(p, np.ascontiguousarray(p.T), safe, None)], reference)
    looked_up = build(adj, remesher.tets, p, pairs, rings, kept, p_dev, remesher._tets_dev, safe)
    assert np.array_equal(positive([frame], looked_up, kept), exact)  # the batch kernel's filter, then the exact path
    batches = [looked_up.take(np.arange(len(reference.gain)))]
    batches[0].ok = looked_up.ok.copy()
    adj.edges.keys_dev = wp.array(adj.edges.base_keys, dtype=wp.int64, device="cpu")
    adj.faces.keys_dev = wp.array(adj.faces.base_keys, dtype=wp.int64, device="cpu")
    assert adj.lookup_arrays() is not None  # now searched by the kernel
    searched = build(adj, remesher.tets, p, pairs, rings, kept, p_dev, remesher._tets_dev, safe)
    assert np.array_equal(positive([frame], searched, kept), exact)
    batches.append(searched.take(np.arange(len(reference.gain))))
    batches[1].ok = searched.ok.copy()
    made = np.arange(NEW_WIDTH) < reference.new_count[:, None]
    for batch in batches:
        for name in ("kind", "old", "old_count", "new_count", "gain", "key", "ok"):
            assert np.array_equal(getattr(batch, name), getattr(reference, name)), name
        assert np.array_equal(batch.new[made], reference.new[made])


def test_entry_keys_kernel_gives_the_numpy_entries():
    rng = np.random.default_rng(4)
    tets = rng.integers(0, 900, (700, 4))
    ids = rng.permutation(700)[:600]
    protected = np.zeros((0, 3), np.int64)
    with_kernel, without = TetAdjacency(protected, 1000, 6, KeptBuffers()), TetAdjacency(protected, 1000, 6)
    rows = tets[ids]
    for few in (ids[:40], ids):  # the numpy path has a branch for few tets
        a, b = with_kernel._entries(tets[few], few), without._entries(tets[few], few)
        for u, v in zip(a, b):
            assert np.array_equal(u, v)
    fk, _ = without.face_entries(tets, ids)
    ek, _ = edge_entries(tets, ids, 1000)
    assert np.array_equal(with_kernel._entries(rows, ids)[0], fk) and np.array_equal(with_kernel._entries(rows, ids)[2], ek)


def test_candidate_kernels_list_the_numpy_candidates():
    """_all_candidates by the CPU kernels (a KeptBuffers) and by numpy: the same pairs and rings, row for row, in
    a mesh with folded faces (a face in three tets), edges in more than max_ring tets and protected faces and edges."""
    rng = np.random.default_rng(5)
    tets = rng.integers(0, 40, (900, 4))  # few vertices: faces in several tets, edges in many
    protected = rng.integers(0, 40, (60, 3))
    lists = []
    for kept in (KeptBuffers(), None):
        adjacency = TetAdjacency(protected, 64, 6, kept)
        adjacency.rebuild(tets)
        lists.append([*adjacency.pair_list.arrays()[:2], *adjacency.ring_list.arrays()[:2]])
    (keys, [pairs], ring_keys, rings), (keys0, [pairs0], ring_keys0, rings0) = lists
    assert len(pairs) and len(ring_keys) and np.array_equal(keys, keys0) and np.array_equal(pairs, pairs0)
    assert np.array_equal(ring_keys, ring_keys0) and all(np.array_equal(a, b) and a.dtype == b.dtype for a, b in zip(rings, rings0))
    assert (np.diff(keys) == 0).any() and (rings[1] < 6).any()  # a face with two pairs; rings of fewer tets than max_ring


def test_large_round_sorts_base_and_delta_without_merging_them():
    """_merge_into of entries with a delta and deleted base entries (SortedEntries.parts): the entries _merge
    makes of their merged list."""
    from airmesh_warp.remesh3d_adjacency import _merge, _merge_into
    from airmesh_warp.remesh3d_entries import SortedEntries

    rng = np.random.default_rng(8)
    keys = np.sort(rng.integers(0, 400, 3000))
    owner = rng.integers(0, 900, 3000)
    entries = SortedEntries(keys, owner, 400)
    entries.merge_fraction = 1.0  # keep the delta
    at = rng.choice(3000, 200, replace=False)
    new_keys, new_owner = rng.integers(0, 400, 150), rng.integers(0, 900, 150)
    entries.edit(keys[at], owner[at], new_keys, new_owner)
    assert len(entries.delta_keys) and entries.dead
    stale = rng.random(900) < 0.3
    more_keys, more_owner = rng.integers(0, 400, 500), rng.integers(0, 900, 500)
    expected = _merge(*_copy_merged(entries), stale, more_keys, more_owner, 400)
    got = _merge_into(entries, stale, more_keys, more_owner, 400)
    assert np.array_equal(expected[0], got[0]) and np.array_equal(expected[1], got[1])


def test_packed_merge_is_the_stable_sort_without_stale_and_dead_entries():
    """_merge's packed sort (its stale and dead entries raised past every key, into ``out`` buffers where given):
    the stable sort of the kept entries followed by the new ones, by key."""
    from airmesh_warp.remesh3d_adjacency import _merge

    rng = np.random.default_rng(9)
    keys = np.sort(rng.integers(0, 400, 3000))
    owner = rng.integers(0, 900, 3000)
    dead = rng.random(3000) < 0.1
    stale = rng.random(900) < 0.3
    new_keys, new_owner = rng.integers(0, 400, 700), rng.integers(0, 900, 700)
    kept = ~stale[owner] & ~dead
    all_keys = np.concatenate([keys[kept], new_keys])
    order = np.argsort(all_keys, kind="stable")
    expected = all_keys[order], np.concatenate([owner[kept], new_owner])[order]
    out = [np.full(3700, -1, np.int64), np.full(3700, -1, np.int64)]
    for given in (None, out):
        got = _merge(keys, owner, stale, new_keys, new_owner, 400, dead, given)
        assert np.array_equal(got[0], expected[0]) and np.array_equal(got[1], expected[1])
    assert np.shares_memory(got[0], out[0]) and np.shares_memory(got[1], out[1])


def _copy_merged(entries):
    """The entries' merged (keys, owner), leaving ``entries`` as it is."""
    from airmesh_warp.remesh3d_entries import SortedEntries

    copy = SortedEntries(entries.base_keys, entries.base_owner, entries.bound)
    copy.alive, copy.dead = entries.alive, entries.dead
    copy.delta_keys, copy.delta_owner = entries.delta_keys, entries.delta_owner
    return copy.arrays()


def test_member_of_increasing_unsorted_and_few_keys_is_isin():
    from airmesh_warp.remesh3d_adjacency import member

    rng = np.random.default_rng(1)
    for _ in range(50):
        protected = np.unique(rng.integers(0, 5000, rng.integers(1, 3000)))
        for keys in (np.unique(rng.integers(0, 5000, 800)), np.sort(rng.integers(0, 5000, 600)), rng.integers(0, 5000, 600),
                     rng.integers(0, 5000, 40)):
            assert np.array_equal(member(protected, keys), np.isin(keys, protected))


def test_ring_ears_rule_fans_out_as_their_own_tets_do():
    """The marking's shortcut (a fan whose first triangle, an ear of the ring, rules it out well below the cut-off
    rules out the fan two vertices on, whose last triangle is that ear) changes no mark: the slide remeshed with
    it and without (ear_margin past any quality) makes the same flips, and a marking gives the same gains."""
    x, tets, surface, top, values = slide_case()
    runs = []
    for margin in (None, 1.0e30):
        remesher = TetRemesher(tets, surface, "cpu", flip_quality=0.3)
        if margin is not None:
            remesher.ear_margin = margin
        rest, frac, out = _six_volumes(x, tets), np.full(len(tets), 0.05), []
        for s in range(1, 31):
            p = wp.array(moved(x, top, values, 0.1 * s / 30).astype(np.float32), dtype=wp.vec3, device="cpu")
            r = remesher.remesh(p, rest, frac)
            rest, frac = r.rest, r.fraction
            out.append((r.tets, r.rest))
        remesher._device_stale = True
        remesher._mark_all(p, p)
        rl = remesher.adjacency.ring_list
        runs.append((out, [np.array(m) for m in rl.arrays()[2]]))  # the live rows in key order
    (with_ears, marks), (without, marks_without) = runs
    for (t0, r0), (t1, r1) in zip(with_ears, without):
        assert np.array_equal(t0, t1) and np.array_equal(r0, r1)
    for a, b in zip(marks, marks_without):
        assert np.array_equal(a, b)
    assert (marks[0] > 0).sum() > 0 or len(marks[0]) > 100
