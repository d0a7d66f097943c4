import numpy as np
import pytest
import warp as wp
from hypothesis import given, settings
from hypothesis import strategies as st

from airmesh_warp.coloring import (
    _assign_in_batches,
    _independent_batches,
    color_balance,
    color_constraints,
    color_groups,
    constraint_graph_edges,
    recolor_changed,
    recolor_priority,
    validate_coloring,
)
from airmesh_warp.errors import InputError


def grid_triangles(n):
    idx = np.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]), (n + 1) ** 2


def brute_edges(elements):
    k = len(elements)
    out = set()
    for i in range(k):
        si = set(int(x) for x in elements[i] if x >= 0)
        for j in range(i + 1, k):
            if si & set(int(x) for x in elements[j] if x >= 0):
                out.add((i, j))
    return out


def test_edges_match_brute_force():
    rng = np.random.default_rng(1)
    el = rng.integers(0, 30, size=(60, 3))
    el[rng.random(el.shape) < 0.1] = -1  # padding
    edges, high = constraint_graph_edges(el, 30, max_valence=1000)
    assert high.size == 0
    assert set(map(tuple, edges.tolist())) == brute_edges(el)


@pytest.mark.parametrize("seed", range(3))
def test_random_meshes_valid(seed):
    rng = np.random.default_rng(seed)
    tris, n = grid_triangles(12)
    # air triangles plus random distance constraints on the same particles
    pairs = rng.integers(0, n, size=(150, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    for el in (tris, pairs, rng.integers(0, 40, size=(200, 3))):
        num = int(el.max()) + 1
        colors, nc = color_constraints(el, num)
        assert colors.dtype == np.int32 and colors.shape == (len(el),)
        assert colors.min() == 0 and colors.max() == nc - 1
        assert validate_coloring(el, colors)


def test_balance_on_grid():
    tris, n = grid_triangles(20)
    colors, nc = color_constraints(tris, n, balance_ratio=1.1)
    assert validate_coloring(tris, colors)
    assert color_balance(colors, nc) <= 1.15
    assert nc <= 10
    unbalanced, nc2 = color_constraints(tris, n, balance_ratio=None)
    assert validate_coloring(tris, unbalanced)


def test_validate_detects_conflict():
    tris, n = grid_triangles(4)
    colors, _ = color_constraints(tris, n)
    bad = colors.copy()
    # triangles 0 and 16 (same cell) share an edge
    bad[16] = bad[0]
    assert not validate_coloring(tris, bad)
    assert not validate_coloring(tris, -np.ones(len(tris), np.int32))


def test_groups():
    tris, n = grid_triangles(6)
    colors, nc = color_constraints(tris, n)
    order, offsets = color_groups(colors, nc)
    assert offsets[0] == 0 and offsets[-1] == len(tris)
    assert sorted(order.tolist()) == list(range(len(tris)))
    for c in range(nc):
        g = order[offsets[c] : offsets[c + 1]]
        assert np.all(colors[g] == c)
        assert np.all(np.diff(g) > 0)


@pytest.mark.parametrize("num_colors", [1, 200, 300, 70_000])
def test_groups_order_is_the_stable_sort(num_colors):
    """color_groups sorts narrow colors in a narrow type (a radix sort): the order is the stable argsort."""
    colors = np.random.default_rng(num_colors).integers(0, num_colors, 5000).astype(np.int32)
    order, offsets = color_groups(colors, num_colors)
    assert np.array_equal(order, np.argsort(colors, kind="stable")) and order.dtype == np.int32
    assert np.array_equal(np.diff(offsets), np.bincount(colors, minlength=num_colors))


def test_high_valence_fan():
    # 200 triangles around one centre particle: a clique of 200 constraints
    m = 200
    el = np.stack([np.zeros(m, int), 1 + np.arange(m), 1 + (np.arange(m) + 1) % m], axis=1)
    colors, nc = color_constraints(el, m + 1, max_valence=16)
    assert validate_coloring(el, colors)
    assert nc == m


def test_empty_and_isolated():
    colors, nc = color_constraints(np.empty((0, 3), int), 5)
    assert colors.shape == (0,) and nc == 0
    colors, nc = color_constraints(np.array([[0, 1], [2, 3]]), 4)
    assert nc == 1 and validate_coloring(np.array([[0, 1], [2, 3]]), colors)
    with pytest.raises(InputError):
        color_constraints(np.array([[0, 9]]), 4)


def test_recolor_keeps_unchanged_and_is_valid():
    rng = np.random.default_rng(3)
    tris, n = grid_triangles(15)
    colors, nc = color_constraints(tris, n)
    # rewrite some triangles to random particles (like a remesh would, locally)
    new = tris.copy()
    changed = rng.choice(len(tris), 40, replace=False)
    new[changed] = rng.integers(0, n, size=(40, 3))
    c2, nc2 = recolor_changed(new, colors, changed, n)
    assert validate_coloring(new, c2)
    keep = np.setdiff1d(np.arange(len(tris)), changed)
    assert np.array_equal(c2[keep], colors[keep])
    assert nc2 >= nc - 1 and nc2 == c2.max() + 1


def sequential_greedy(elements, colors, changed):
    """The specification of recolor_changed, one constraint at a time in priority order: the smallest color
    that no neighbour (a constraint sharing a particle, padding < 0 aside) holds; negative colors are none."""
    ref = np.array(colors, dtype=np.int32)
    changed = np.unique(changed)
    ref[changed] = -1
    parts = [set(int(p) for p in row if p >= 0) for row in elements]
    for i in changed[np.argsort(recolor_priority(changed))]:
        used = {int(ref[j]) for j in range(len(elements)) if j != i and ref[j] >= 0 and parts[i] & parts[j]}
        c = 0
        while c in used:
            c += 1
        ref[i] = c
    return ref


def test_recolor_matches_sequential_greedy():
    rng = np.random.default_rng(4)
    el = rng.integers(0, 25, size=(80, 3))
    colors, _ = color_constraints(el, 25)
    changed = np.sort(rng.choice(80, 20, replace=False))
    c2, _ = recolor_changed(el, colors, changed, 25)
    assert np.array_equal(c2, sequential_greedy(el, colors, changed))


def random_case(rng, kind):
    """(elements, colors, changed, num_particles) like a remesh's: a valid coloring of a mesh whose
    changed constraints were rewritten. kind: triangles, tets (with padding rows), or a batch of two
    disjoint replicas of one mesh (particles offset), or a fan of more than 64 colors."""
    if kind == "fan":
        m = 90
        el = np.stack([np.zeros(m, int), 1 + np.arange(m), 1 + (np.arange(m) + 1) % m], axis=1)
        n = m + 1
    else:
        n = int(rng.integers(8, 60))
        el = rng.integers(0, n, size=(int(rng.integers(20, 150)), 4 if kind == "tets" else 3))
        if kind == "batch":
            el, n = np.vstack([el, el + n]), 2 * n
    colors, _ = color_constraints(el, n)
    changed = rng.choice(len(el), int(rng.integers(1, len(el) // 2 + 2)))  # repeats allowed
    el = el.copy()
    el[changed] = rng.integers(0, n, size=(changed.size, el.shape[1]))
    if kind == "tets":
        el[rng.random(el.shape) < 0.2] = -1  # padding: constraints of fewer particles (changed ones too)
    colors[rng.choice(len(el), 3)] = -1  # unchanged constraints without a color hold none
    return el, colors, changed, n


@pytest.mark.parametrize("kind", ["triangles", "tets", "batch", "fan"])
def test_recolor_matches_sequential_greedy_on_random_cases(kind):
    rng = np.random.default_rng(["triangles", "tets", "batch", "fan"].index(kind))
    for _ in range(15):
        el, colors, changed, n = random_case(rng, kind)
        c2, nc2 = recolor_changed(el, colors, changed, n)
        ref = sequential_greedy(el, colors, changed)
        assert np.array_equal(c2, ref) and c2.dtype == np.int32 and nc2 == ref.max() + 1


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(2, 30),
    k=st.integers(1, 60),
    a=st.integers(1, 4),
    seed=st.integers(0, 2**31 - 1),
    frac=st.floats(0.0, 1.0),
)
def test_incremental_property(n, k, a, seed, frac):
    rng = np.random.default_rng(seed)
    el = rng.integers(0, n, size=(k, a))
    colors, _ = color_constraints(el, n, max_valence=int(rng.integers(2, 10)))
    assert validate_coloring(el, colors)
    changed = np.flatnonzero(rng.random(k) < frac)
    el2 = el.copy()
    el2[changed] = rng.integers(0, n, size=(changed.size, a))
    c2, nc2 = recolor_changed(el2, colors, changed, n)
    assert validate_coloring(el2, c2)
    unchanged = np.setdiff1d(np.arange(k), changed)
    assert np.array_equal(c2[unchanged], colors[unchanged])


def test_colorings_remembered_are_copies_and_follow_the_elements():
    """color_constraints remembers recent sets (a sweep colors the same ones again): the same colors, a
    fresh copy each call, and other elements colored anew."""
    from airmesh_warp.coloring import color_constraints

    elements = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]], np.int32)
    first, n = color_constraints(elements, 4)
    kept = first.copy()
    first[:] = 99
    again, n2 = color_constraints(elements, 4)
    assert np.array_equal(again, kept) and n2 == n
    other, _ = color_constraints(elements[:3], 4)
    assert len(other) == 3 and other[0] != other[1] and other[1] != other[2]


def _objects_set(seed: int, arity: int, objects: int = 1500) -> tuple[np.ndarray, int]:
    """Random constraints inside each of many small objects (contiguous particle ranges, added in order), some
    rows padded, some particles shared by more than DEFAULT_MAX_VALENCE constraints of one object."""
    rng = np.random.default_rng(seed)
    blocks, start = [], 0
    for o in range(objects):
        m = int(rng.integers(2, 12))
        e = start + rng.integers(0, m, (int(rng.integers(0, 15)), arity))
        if arity > 2 and o % 7 == 0:
            e[:, 2:] = -1
        if o == 11:
            e = np.concatenate([e, np.stack([np.full(70, start), start + 1 + np.arange(70) % (m - 1)] + [np.full(70, -1)] * (arity - 2), 1)])
        blocks.append(e[e[:, 0] != e[:, 1]])
        start += m
    return np.concatenate(blocks), start


@pytest.mark.parametrize("seed,arity", [(0, 2), (1, 3)])
def test_coloring_in_independent_runs_is_one_calls(seed, arity):
    """Warp's coloring called once per run of whole objects colors as one call over all (MCS colors each
    connected component alone); a set with no cut (shuffled) takes one call."""
    elements, n = _objects_set(seed, arity)
    edges, _ = constraint_graph_edges(elements, n)
    assert len(_independent_batches(elements)) > 2
    one = wp.zeros(len(elements), dtype=wp.int32, device="cpu")
    count = wp.utils.graph_coloring_assign(wp.array(edges, dtype=wp.int32, device="cpu"), one, wp.utils.GraphColoringAlgorithm.MCS)
    runs = np.zeros(len(elements), np.int32)
    assert _assign_in_batches(elements, edges, runs, wp.utils.GraphColoringAlgorithm.MCS) == count
    np.testing.assert_array_equal(runs, one.numpy())
    shuffled = elements[np.random.default_rng(seed).permutation(len(elements))]
    assert len(_independent_batches(shuffled)) == 2
