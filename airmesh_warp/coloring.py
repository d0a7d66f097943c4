"""Graph coloring of constraints for Gauss-Seidel batches.

Two constraints are adjacent when they share a particle; constraints of one color share no particle and
can be projected in parallel. The full coloring runs Warp's CPU graph coloring
(``wp.utils.graph_coloring_assign`` + ``graph_coloring_balance``); after a remesh, ``recolor_changed``
recolors only the constraints whose particles changed, keeping every other color.

``elements`` is an ``(k, a)`` integer array: the particle ids of each of ``k`` constraints; entries < 0
are padding (a constraint with fewer than ``a`` particles) and are ignored.
"""

from __future__ import annotations

import sys

import numpy as np
import warp as wp

from .array_memo import ArrayMemo
from .errors import InputError

# A particle used by more constraints than this contributes no clique to the edge list handed to Warp
# (its clique alone would be valence*(valence-1)/2 edges); its constraints are made distinct afterwards
# by the incremental greedy recolor instead. A clique of v constraints needs v colors either way.
DEFAULT_MAX_VALENCE = 64
# Balancing evens the colors' sizes, not their number (the number of gs launches); it is not worth minutes.
BALANCE_LIMIT = 300_000


def _check_elements(elements, num_particles) -> np.ndarray:
    elements = np.asarray(elements)
    if elements.ndim == 1:
        elements = elements.reshape(-1, 1)
    if elements.ndim != 2:
        raise InputError(f"constraint elements must be a (k, a) array, got shape {elements.shape}")
    if elements.size and not np.issubdtype(elements.dtype, np.integer):
        raise InputError(f"constraint elements must be integer particle ids, got dtype {elements.dtype}")
    elements = elements.astype(np.int64, copy=False)
    if elements.size and elements.max() >= num_particles:
        raise InputError(f"constraint elements reference particle {int(elements.max())} >= num_particles {num_particles}")
    return elements


def sorted_incidences(elements: np.ndarray):
    """The (k, a) int64 ``elements``' incidences sorted by particle (ties by position): (particle, flat
    position e * a + slot), padding (< 0) dropped. Also incidence.py's rows."""
    flat = elements.ravel()
    pos = np.flatnonzero(flat >= 0)
    # One distinct key per incidence, particle first: a plain (SIMD) sort of it is the stable sort by particle.
    bits = max(1, int(flat.size).bit_length())
    key = (flat[pos] << bits) | pos
    key.sort()
    return key >> bits, key & ((1 << bits) - 1)


def _incidences(elements: np.ndarray, with_rank: bool = False):
    """(particle, constraint) incidence pairs sorted by particle (ties by constraint), padding dropped;
    ``with_rank`` also gives each kept incidence's sorted position and constraint, in (constraint, slot) order."""
    a = elements.shape[1]
    part, at = sorted_incidences(elements)
    cid = at // a
    if not with_rank:
        return part, cid
    flat = elements.ravel()
    pos = np.flatnonzero(flat >= 0)
    kept = at if pos.size == flat.size else np.searchsorted(pos, at)  # index among the kept incidences
    rank = np.empty_like(kept)
    rank[kept] = np.arange(kept.size)
    return part, cid, rank, pos // a


def _sorted_unique(x: np.ndarray):
    """Unique values of a sorted array with the start and size of each run (sort-based, no hashing)."""
    if x.size == 0:
        return x, np.empty(0, np.int64), np.empty(0, np.int64)
    start = np.flatnonzero(np.concatenate(([True], x[1:] != x[:-1])))
    sizes = np.diff(np.append(start, x.size))
    return x[start], start, sizes


# Constraints per block of constraint_graph_edges: a block's pair keys (~45 per tet) stay a few tens of MB,
# which malloc reuses; one array for all of them cost more in page faults than in sorting.
EDGE_BLOCK = 1 << 16


def constraint_graph_edges(elements, num_particles: int, max_valence: int = DEFAULT_MAX_VALENCE):
    """Edges (m, 2) int32 (i < j, unique, sorted) of the constraint adjacency graph, and the ids of particles
    whose valence exceeds ``max_valence`` (their cliques are left out)."""
    elements = _check_elements(elements, num_particles)
    k = elements.shape[0]
    part, cid, rank, owner = _incidences(elements, with_rank=True)
    if part.size == 0:
        return np.empty((0, 2), np.int32), np.empty(0, np.int64)
    uniq, starts, sizes = _sorted_unique(part)
    high = uniq[sizes > max_valence]
    # The clique of a particle pairs each of its incidences with the ``after`` ones behind it in its run, and
    # the constraint ids ascend along a run (the incidence sort is stable): pair (i, i + d) is the edge
    # (cid[i], cid[i + d]). Blocks of constraints, in order, give the edges sorted by their first id.
    size_of = np.repeat(sizes, sizes)
    after = size_of - 1 - (np.arange(part.size) - np.repeat(starts, sizes))
    after[size_of > max_valence] = 0
    repeated = bool(np.any((part[1:] == part[:-1]) & (cid[1:] == cid[:-1])))  # a particle twice in a constraint
    edges = np.empty((int(after.sum()), 2), np.int32)  # an upper bound: untouched pages cost nothing
    # Edge (lo, hi) as int64 hi << 32 | lo is the int32 pair (lo, hi) in little-endian memory: one write per block.
    out = edges.view(np.int64).reshape(-1) if sys.byteorder == "little" else None
    bounds = np.searchsorted(owner, np.arange(0, k + EDGE_BLOCK, EDGE_BLOCK))
    filled = 0
    for b0, b1 in zip(bounds[:-1], bounds[1:]):
        i = rank[b0:b1]  # sorted positions of this block's incidences
        ai = after[i]
        if ai.sum() == 0:
            continue
        i = i[np.argsort(-ai, kind="stable")]  # most partners first: those with after >= d are a prefix
        count = np.bincount(ai)[::-1].cumsum()[::-1]  # count[d]: incidences with after >= d
        keys = np.empty(int(ai.sum()), np.int64)
        lo = cid[i] << 32
        at = 0
        for d in range(1, len(count)):
            m = count[d]
            np.bitwise_or(lo[:m], cid[i[:m] + d], out=keys[at : at + m])
            at += m
        keys.sort()
        keep = np.empty(keys.size, bool)
        keep[0] = True
        np.not_equal(keys[1:], keys[:-1], out=keep[1:])  # two tets sharing a face meet at three particles
        if repeated:
            keep &= (keys >> 32) != (keys & 0xFFFFFFFF)
        keys = keys[keep]
        if out is not None:
            out[filled : filled + keys.size] = (keys << 32) | (keys >> 32)
        else:
            edges[filled : filled + keys.size, 0] = keys >> 32
            edges[filled : filled + keys.size, 1] = keys & 0xFFFFFFFF
        filled += keys.size
    return edges[:filled], high


def color_constraints(
    elements,
    num_particles: int,
    balance_ratio: float | None = 1.1,
    max_valence: int = DEFAULT_MAX_VALENCE,
    algorithm=None,
) -> tuple[np.ndarray, int]:
    """Colors ``k`` constraints so that no two of one color share a particle.

    Returns ``(colors (k,) int32, num_colors)``. ``balance_ratio`` is the target largest/smallest color
    group ratio handed to ``wp.utils.graph_coloring_balance`` (``None`` skips balancing; so do sets above
    ``BALANCE_LIMIT``, where its cost grows with the square of their size: BENCHMARKS.md, Build time).
    ``algorithm`` is a ``wp.utils.GraphColoringAlgorithm`` (default MCS).
    """
    elements = _check_elements(elements, num_particles)
    k = elements.shape[0]
    if k == 0:
        return np.empty(0, np.int32), 0
    def color():
        return _color(elements, num_particles, balance_ratio, max_valence, algorithm)

    if k > MEMO_MAX_CONSTRAINTS:
        return color()
    # a sweep's points that differ only in numbers color the same sets
    colors, n = _MEMO.get((elements,), (num_particles, balance_ratio, max_valence, algorithm), color)
    return colors.copy(), n


# color_constraints remembers the colorings of the last 32 sets of at most MEMO_MAX_CONSTRAINTS (the coloring is
# deterministic: the same elements give the same colors)
MEMO_MAX_CONSTRAINTS = 200_000
_MEMO = ArrayMemo(32)


def _color(elements: np.ndarray, num_particles: int, balance_ratio, max_valence: int, algorithm) -> tuple[np.ndarray, int]:
    k = elements.shape[0]
    edges, high = constraint_graph_edges(elements, num_particles, max_valence)
    if edges.shape[0] == 0:
        colors = np.zeros(k, np.int32)
    else:
        if algorithm is None:
            algorithm = wp.utils.GraphColoringAlgorithm.MCS
        colors = np.zeros(k, np.int32)
        n = _assign_in_batches(elements, edges, colors, algorithm)
        if balance_ratio is not None and n > 1 and k <= BALANCE_LIMIT:
            edges_wp = wp.array(edges, dtype=wp.int32, device="cpu", copy=False)  # no copy of ~10^7 edges
            wp.utils.graph_coloring_balance(edges_wp, wp.array(colors, dtype=wp.int32, device="cpu", copy=False), n, float(balance_ratio))
    if high.size:
        colors = _repair_high_valence(elements, colors, high, num_particles)
    return colors, int(colors.max()) + 1


# Constraints per call of Warp's coloring when a set falls apart into independent groups (see _independent_batches).
ASSIGN_BATCH = 1 << 13


def _independent_batches(elements: np.ndarray) -> np.ndarray:
    """Starts of runs of consecutive constraint ids, of about ASSIGN_BATCH or more each, whose constraints share
    no particle with those of other runs (and the end, k); [0, k] when the set has no such cut.

    A cut before constraint c needs every particle of the constraints before c below every particle of those
    from c on: the constraints of different objects (contiguous particle ranges, added one object after the
    other) are then cut apart; an air set, which joins everything, has no cut."""
    k = elements.shape[0]
    if k <= ASSIGN_BATCH:
        return np.array([0, k])
    lo = np.where(elements >= 0, elements, np.iinfo(np.int64).max).min(axis=1)
    hi = elements.max(axis=1)
    below = np.maximum.accumulate(hi)[:-1]  # the top particle of constraints 0..c-1, for c = 1..k-1
    above = np.minimum.accumulate(lo[::-1])[::-1][1:]  # the lowest of constraints c..k-1
    cuts = 1 + np.flatnonzero(below < above)
    if cuts.size == 0:
        return np.array([0, k])
    bucket = cuts // ASSIGN_BATCH
    cuts = cuts[np.concatenate(([bucket[0] > 0], bucket[1:] != bucket[:-1]))]  # the first cut past each multiple
    return np.concatenate(([0], cuts, [k]))


def _assign_in_batches(elements: np.ndarray, edges: np.ndarray, colors: np.ndarray, algorithm) -> int:
    """Warp's ``graph_coloring_assign`` of the graph ``edges`` into ``colors`` (k,) int32, in place: one
    call per independent run of _independent_batches. The same colors as one call: MCS colors each connected
    component on its own (components in the order of their first node, each from that node; a node gets the
    smallest color none of its neighbours has), and a run keeps its components, their order and each node's
    neighbour order (edges are sorted by first node). One call scans all earlier nodes again for each new
    component: quadratic in a scene of 10^4-10^5 bodies (BENCHMARKS.md, *2D build time*)."""
    runs = _independent_batches(elements)
    if len(runs) == 2:
        edges_wp = wp.array(edges, dtype=wp.int32, device="cpu", copy=False)
        colors_wp = wp.array(colors, dtype=wp.int32, device="cpu", copy=False)
        return wp.utils.graph_coloring_assign(edges_wp, colors_wp, algorithm)
    first = edges[:, 0]
    cut = np.searchsorted(first, runs)
    n = 1
    for (s, e), (a, b) in zip(zip(runs[:-1], runs[1:]), zip(cut[:-1], cut[1:])):
        if b == a:  # no edges: every node colored 0
            colors[s:e] = 0
            continue
        local = wp.array(edges[a:b] - np.int32(s), dtype=wp.int32, device="cpu")
        part = wp.array(colors[s:e], dtype=wp.int32, device="cpu", copy=False)
        n = max(n, wp.utils.graph_coloring_assign(local, part, algorithm))
    return n


def _repair_high_valence(elements, colors, high, num_particles):
    """Makes the constraints of each high-valence particle distinct: all but the first constraint of each
    repeated (particle, color) pair are recolored greedily."""
    part, cid = _incidences(elements)
    sel = np.isin(part, high)
    p, c = part[sel], cid[sel]
    key = p * (int(colors.max()) + 2) + colors[c]
    order = np.lexsort((c, key))
    key, c = key[order], c[order]
    dup = np.zeros(key.size, bool)
    dup[1:] = key[1:] == key[:-1]
    changed = np.unique(c[dup])
    if changed.size == 0:
        return colors
    new, _ = recolor_changed(elements, colors, changed, num_particles)
    return new


def recolor_priority(ids) -> np.ndarray:
    """Order key of recolor_changed (smaller first): a bijective multiplicative hash of the id."""
    return (np.asarray(ids, dtype=np.uint64) * np.uint64(2654435761)) & np.uint64(0xFFFFFFFF)


def recolor_changed(elements, colors, changed_ids, num_particles: int) -> tuple[np.ndarray, int]:
    """Recolors the constraints ``changed_ids`` (whose particles changed), keeping every other color.

    Each changed constraint gets the smallest color not used by any of its neighbours (a new color
    when all are taken; a negative color of an unchanged neighbour counts as none). The result is that
    of deterministic parallel rounds (Jones-Plassmann: a changed constraint is colored once no uncolored
    changed neighbour has a higher ``recolor_priority``), which equals coloring them one by one in
    priority order, as done here; the priority is a hash of the id, so that neighbouring ids do not
    form long chains of rounds.
    Returns ``(new colors (k,) int32, num_colors)``; the input is not modified.
    """
    elements = _check_elements(elements, num_particles)
    k, a = elements.shape
    colors = np.array(colors, dtype=np.int32, copy=True)
    if colors.shape != (k,):
        raise InputError(f"colors must have shape ({k},), got {colors.shape}")
    changed = np.asarray(changed_ids, dtype=np.int64).ravel()
    if changed.size and (changed.min() < 0 or changed.max() >= k):
        raise InputError(f"changed constraint ids must lie in [0, {k})")
    is_changed = np.zeros(k, bool)
    is_changed[changed] = True
    changed = np.flatnonzero(is_changed)  # unique, sorted
    if changed.size == 0:
        return colors, (int(colors.max()) + 1 if k else 0)

    # The changed constraints' particles get rows 0..t-1 (padding, -1, reads slot num_particles: not touched).
    ce = elements[changed]
    touched = np.zeros(num_particles + 1, bool)
    touched[ce] = True
    touched[num_particles] = False
    tp = np.flatnonzero(touched)
    t = tp.size
    row_of = np.full(num_particles + 1, t, np.int64)
    row_of[tp] = np.arange(t)
    # The colors that unchanged constraints hold at the touched particles: the one pass over all elements.
    flat = elements.ravel()
    at = np.flatnonzero(touched[flat])
    owner = at // a
    held = colors[owner]
    keep = (held >= 0) & ~is_changed[owner]
    held_sets = _color_sets(row_of[flat[at[keep]]], held[keep], t)
    order = np.argsort(recolor_priority(changed))
    new = _greedy_in_order(held_sets, row_of[ce].ravel().tolist(), a, order.tolist())
    colors[changed] = new
    return colors, int(colors.max()) + 1


def _color_sets(rows: np.ndarray, held: np.ndarray, t: int) -> list:
    """The colors ``held`` (>= 0) at rows 0..t-1 (pairs rows[i], held[i]) as Python ints, bit c for color c,
    and one empty set more (row t)."""
    width = int(held.max()) + 1 if held.size else 1
    has = np.zeros((t + 1, -(-width // 64) * 64), bool)
    has[rows, held] = True
    words = np.packbits(has, axis=1, bitorder="little")
    if width <= 64:
        return words.view("<u8").ravel().tolist()
    return [int.from_bytes(row.tobytes(), "little") for row in words]


def _greedy_in_order(held_sets: list, rows: list, a: int, order: list) -> list:
    """Colors constraints one by one in ``order``: each the smallest color held by no constraint at its
    particles, ``rows[r * a : r * a + a]`` (indices into ``held_sets``, which is updated; the last one,
    padding, stays empty). Flat lists of ints: nested lists would keep the garbage collector busy."""
    pad = len(held_sets) - 1
    new = [0] * len(order)
    for r in order:
        particles = rows[r * a : r * a + a]
        used = 0
        for p in particles:
            used |= held_sets[p]
        c = (~used & (used + 1)).bit_length() - 1  # the lowest zero bit
        new[r] = c
        bit = 1 << c
        for p in particles:
            held_sets[p] |= bit
        held_sets[pad] = 0
    return new


def color_groups(colors, num_colors: int) -> tuple[np.ndarray, np.ndarray]:
    """One permutation for a solver: ``order`` (k,) int32 constraint ids sorted by color (ids ascending
    within a color) and ``offsets`` (num_colors+1,) int32, so color c is ``order[offsets[c]:offsets[c+1]]``.
    ``np.split(order, offsets[1:-1])`` gives the per-color arrays of ``wp.utils.graph_coloring_get_groups``."""
    colors = np.asarray(colors)
    order = np.argsort(_narrow(colors), kind="stable").astype(np.int32)
    counts = np.bincount(colors, minlength=num_colors) if colors.size else np.zeros(num_colors, np.int64)
    offsets = np.zeros(num_colors + 1, np.int32)
    np.cumsum(counts, out=offsets[1:])
    return order, offsets


def _narrow(colors: np.ndarray) -> np.ndarray:
    """Colors (>= 0) in the narrowest unsigned type that holds them: numpy's stable sort of 8- and 16-bit
    integers is a radix sort (and a stable sort's permutation is the same in any type)."""
    top = int(colors.max()) if colors.size else 0
    if colors.size and colors.min() >= 0 and top < 1 << 16:
        return colors.astype(np.uint8 if top < 1 << 8 else np.uint16)
    return colors


def validate_coloring(elements, colors) -> bool:
    """True when no two constraints of one color share a particle (and every color is >= 0)."""
    elements = np.asarray(elements)
    if elements.ndim == 1:
        elements = elements.reshape(-1, 1)
    colors = np.asarray(colors)
    if colors.shape != (elements.shape[0],):
        return False
    if colors.size == 0:
        return True
    if colors.min() < 0:
        return False
    part, cid = _incidences(elements.astype(np.int64))
    # A (particle, color) pair must be used by one constraint only.
    key = part * (int(colors.max()) + 1) + colors[cid]
    order = np.lexsort((cid, key))
    key, cid = key[order], cid[order]
    same = (key[1:] == key[:-1]) & (cid[1:] != cid[:-1])
    return not bool(same.any())


def color_balance(colors, num_colors: int) -> float:
    """Largest / smallest color group size (inf when a color is empty)."""
    counts = np.bincount(np.asarray(colors), minlength=num_colors)
    return float(counts.max() / counts.min()) if counts.min() > 0 else float("inf")
