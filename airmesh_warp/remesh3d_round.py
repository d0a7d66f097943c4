"""One round of the 3D remesher on the host (``remesh3d.py``), every flip kind at once: the marked flips' new
tets built, checked, selected and their rest values shared out as one batch of padded rows. With a
``KeptBuffers`` (the CPU device) the steps run as Warp kernels (``kernels.remesh3d_round``: the new tets of the
edge removals, the exact check's float filter, the greedy selection, the rest shares), else through numpy (a
GPU machine's Warp has no CPU compiler); both give the same flips and values.

A batch holds the flips in kind order (``KINDS``: the 2-3 flips, then the closed rings of 3 to 6 tets, then
the open ones of 2 to 5), each kind in key order: the order the remesher breaks ties of gain in and gives the
new tets their slots. A flip's old tets are a row of ``OLD_WIDTH`` ids padded with -1, its new tets a row of
``NEW_WIDTH`` tets (the first ``new_count`` of them made). Sums over a row are those numpy makes over the
row's own width (``row_sums``), so that the rest values are those of one kind at a time, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .geometry.predicates import orient3d_cm
from .kept_buffers import KeptBuffers
from .kernels import remesh3d as kr3
from .kernels import remesh3d_round as krr
from .remesh3d_adjacency import edge_keys
from .remesh3d_flips import BOUNDARY_FLATNESS, new23, six_volumes

# the flip kinds in batch order: "23", closed rings of n tets (n), open rings of n tets (-n)
KINDS = ["23", 3, 4, 5, 6, -2, -3, -4, -5]
OLD_WIDTH = kr3.MAX_RING
NEW_WIDTH = 2 * (kr3.MAX_RING - 2)
_MAX_RING = kr3.MAX_RING
_NO_RANK = np.iinfo(np.int64).max
_THREE = KINDS.index(3)
# the batch's kept buffers on the CPU (_build_by_kernel: kernels.remesh3d_round.build_flips' outputs)
_BATCH = [("kind", wp.int64, ()), ("old", wp.int64, (OLD_WIDTH,)), ("old_count", wp.int64, ()), ("new", wp.int64, (NEW_WIDTH, 4)),
          ("new_count", wp.int64, ()), ("key", wp.int64, ()), ("lookups", wp.int64, (4,)), ("flat", wp.uint8, ()),
          ("ok", wp.uint8, ()), ("filtered", wp.uint8, ())]


def _fan_columns() -> np.ndarray:
    """(NEW_WIDTH, 4) columns of [fan (MAX_RING), top, bottom]: the tets (f0, fj, fj+1, top), (fj, f0, fj+1,
    bottom) of the fan triangles j = 1 .. MAX_RING - 2 (a ring of s vertices makes the first 2 (s - 2))."""
    top, bottom = _MAX_RING, _MAX_RING + 1
    columns = np.array([t for j in range(1, _MAX_RING - 1) for t in ((0, j, j + 1, top), (j, 0, j + 1, bottom))], np.int64)
    columns.setflags(write=False)
    return columns


FAN_COLUMNS = _fan_columns()


def ring_kind_index(degree: np.ndarray, open_ring: np.ndarray) -> np.ndarray:
    """The index in KINDS of edge removals of ``degree`` tets, open or closed."""
    return np.where(open_ring, degree + 3, degree - 2)


def row_sums(rows: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Per row of (m, w) ``rows`` (zero past each row's width), the sum numpy's ``a.sum(1)`` gives for that
    row alone in an array of its own width: in order up to 7 values, pairwise for 8 (numpy's unrolled block)."""
    total = rows[:, 0].copy()
    for j in range(1, min(rows.shape[1], 7)):
        total += rows[:, j]
    if rows.shape[1] >= 8:
        eight = widths == 8
        if eight.any():
            r = rows[eight].T
            total[eight] = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
            total[~eight] += rows[~eight, 7]
        else:
            total += rows[:, 7]
    return total


@dataclass
class Flips:
    """A batch of flips (module docstring), each row one flip."""

    kind: np.ndarray  # (m,) index into KINDS
    old: np.ndarray  # (m, OLD_WIDTH) old tet ids, -1 past old_count
    old_count: np.ndarray  # (m,)
    new: np.ndarray  # (m, NEW_WIDTH, 4) new tets, the first new_count made
    new_count: np.ndarray  # (m,)
    gain: np.ndarray  # (m,)
    key: np.ndarray  # (m,) a new edge or face key of the flip (two flips of a kind must not make the same)
    ok: np.ndarray | None = None  # (m,) its new edges and faces are not in the mesh yet (an open ring: flat)
    filtered: np.ndarray | None = None  # (m,) the float filter's result at the first frame (positive), where built with it

    def take(self, rows: np.ndarray) -> "Flips":
        return Flips(*(np.take(a, rows, axis=0) for a in (self.kind, self.old, self.old_count, self.new, self.new_count,
                                                          self.gain, self.key)))


def build(adj, tets: np.ndarray, p: np.ndarray, pairs: np.ndarray, rings: np.ndarray, kept: KeptBuffers | None = None,
          p_dev: wp.array | None = None, tets_dev: wp.array | None = None, safe: bool = False) -> Flips:
    """The flips of the marked rows ``pairs`` of the adjacency's pair list and ``rings`` of its ring list (in
    KINDS order, then key order), the 2-3 flips by remesh3d_flips.new23. ``kept``: where given, the whole batch is
    built by one kernel on its buffers (_build_by_kernel), with the positions ``p`` in ``p_dev`` (float64) and
    ``tets`` in ``tets_dev`` (the marking's), which also runs positive's float filter at p_dev (``safe``: its
    coordinates_safe) as ``filtered``."""
    if kept is not None:
        return _build_by_kernel(adj, pairs, rings, kept, p_dev, tets_dev, safe)
    pl, rl = adj.pair_list, adj.ring_list
    m23, m = len(pairs), len(pairs) + len(rings)
    kind = np.zeros(m, np.int64)
    old = np.full((m, OLD_WIDTH), -1, np.int64)
    old_count = np.empty(m, np.int64)
    new = np.zeros((m, NEW_WIDTH, 4), np.int64)
    new_count = np.empty(m, np.int64)
    gain = np.empty(m, pl.marks[0].dtype if pl.marks else np.float32)
    key = np.empty(m, np.int64)
    lookups = []
    if m23:
        old23 = pl.take(0, pairs)
        new[:m23, :3], key[:m23] = new23(tets, old23, adj.base)
        old[:m23, :2] = old23
        old_count[:m23], new_count[:m23] = 2, 3
        gain[:m23] = pl.take_mark(0, pairs)
        lookups.append(key[:m23])
    r = slice(m23, m)
    if len(rings):
        degree = rl.take(1, rings)
        open_ring = rl.take_mark(2, rings) == kr3.RING_OPEN
        kind[r] = ring_kind_index(degree, open_ring)
        old[r] = rl.take(2, rings)
        old_count[r] = degree
        edges = rl.take(0, rings)
        u, w = edges[:, 0], edges[:, 1]
        gain[r] = rl.take_mark(0, rings)
        choice = rl.take_mark(1, rings).astype(np.int64)
        ring = rl.take_mark(3, rings).astype(np.int64)
        top = rl.take_mark(4, rings).astype(np.int64)
        size = degree + open_ring
        rows = np.arange(len(rings))[:, None] * _MAX_RING
        flat = ring.ravel()
        fan = np.take(flat, rows + (choice[:, None] + np.arange(_MAX_RING)) % size[:, None])  # from the fan's apex
        new[r] = np.take(np.concatenate([fan, top[:, None], (u + w - top)[:, None]], axis=1), FAN_COLUMNS, axis=1)
        new_count[r] = 2 * (size - 2)
        # every new edge a flip makes (its diagonals f0-f2 .. f0-f(s-2); an open ring's chord r0-rn) looked up at once
        diagonals = edge_keys(fan[:, :1], fan[:, 2 : _MAX_RING - 1], adj.base)
        made = np.arange(_MAX_RING - 3) < (size - 3)[:, None]  # the diagonals the ring's fan has
        at = np.flatnonzero(open_ring)
        chord = edge_keys(ring[at, 0], np.take(flat, rows[at, 0] + degree[at]), adj.base)
        lookups += [diagonals[made], chord]
    there = adj.has_edge(np.concatenate(lookups)) if lookups else np.zeros(0, bool)
    ok = np.ones(m, bool)
    if m23:
        ok[:m23] = ~there[:m23]
    if len(rings):
        made[made] = there[m23 : m23 + np.count_nonzero(made)]  # now: the made diagonals in the mesh already
        ok[r] = ~made.any(1)
        key[r] = diagonals[:, 0]
        if len(at):
            o = old[m23 + at]
            volumes = np.zeros(o.shape)
            live = o >= 0
            volumes[live] = np.abs(six_volumes(p, np.take(tets, o[live], axis=0)))
            old_c = row_sums(volumes, degree[at])
            bulge = six_volumes(p, np.stack([u[at], w[at], ring[at, 0], np.take(flat, rows[at, 0] + degree[at])], 1))
            ok[m23 + at] &= (np.abs(bulge) <= BOUNDARY_FLATNESS * old_c) & ~there[len(there) - len(at) :]
            key[m23 + at] = chord
        at = np.flatnonzero(~open_ring & (degree == 3))
        if len(at):
            face = adj.face_keys_of(fan[at, :3])
            key[m23 + at] = face
            ok[m23 + at] &= ~adj.has_face(face)
    flips = Flips(kind, old, old_count, new, new_count, gain, key)
    flips.ok = ok
    return flips


def _build_by_kernel(adj, pairs, rings, kept: KeptBuffers, p_dev, tets_dev, safe: bool) -> Flips:
    """build's batch by kernels.remesh3d_round.build_flips (one launch for every kind), its arrays views of kept
    buffers named as positive, select and shares name theirs (KeptBuffers.put then copies nothing): valid until
    the next round's build. Its new edges and a 3-2 flip's new face looked up here (``ok``)."""
    pl, rl = adj.pair_list, adj.ring_list
    m23, m = len(pairs), len(pairs) + len(rings)
    gain = kept.rows("gain", m, wp.float32)[1]
    gain[:m23] = pl.take_mark(0, pairs)
    gain[m23:] = rl.take_mark(0, rings)
    pack_faces = adj.base ** 3 < 1 << 62
    # the mesh's sorted edge and face keys where the kernel may search them (else looked up here)
    search = adj.lookup_arrays() if pack_faces else None
    if search is None:
        nothing = kept.buffer("no_keys", 1, wp.int64)[0]
        keys = [nothing, 0, nothing, 0]
    else:
        keys = list(search)
    out = [kept.rows(name, m, dtype, tail) for name, dtype, tail in _BATCH]
    kept.run(krr.build_flips, m, [p_dev, tets_dev, m23, kept.put("pair_rows", pl.take(0, pairs), wp.int64, (2,)),
                                  kept.put("edges", rl.take(0, rings), wp.int64, (2,)), kept.put("degree", rl.take(1, rings), wp.int64),
                                  kept.put("ring_rows", rl.take(2, rings), wp.int64, (OLD_WIDTH,)),
                                  kept.put("walked", rl.take_mark(2, rings), wp.int32), kept.put("choice", rl.take_mark(1, rings), wp.int32),
                                  kept.put("rings", rl.take_mark(3, rings), wp.int32, (_MAX_RING,)), kept.put("tops", rl.take_mark(4, rings), wp.int32),
                                  adj.base, int(kr3.RING_OPEN), int(pack_faces), int(safe), int(search is not None), *keys,
                                  *(buf for buf, _ in out)])
    kind, old, old_count, new, new_count, key, look, flat, found_ok, filtered = (rows for _, rows in out)
    if search is not None:
        flips = Flips(kind, old, old_count, new, new_count, gain, key)
        flips.ok, flips.filtered = found_ok != 0, filtered
        return flips
    made = look >= 0
    hit = np.zeros(look.shape, bool)
    hit[made] = adj.has_edge(look[made])
    ok = ~hit.any(1) & (flat != 0)
    three = np.flatnonzero(kind == _THREE)  # the 3-2 flips: their new face must not be in the mesh
    if len(three):
        if not pack_faces:
            key[three] = adj.face_keys_of(rl.take_mark(3, rings[three - m23])[:, :3])
        ok[three] &= ~adj.has_face(key[three])
    flips = Flips(kind, old, old_count, new, new_count, gain, key)
    flips.ok, flips.filtered = ok, filtered
    return flips


def positive(frames, flips: Flips, kept: KeptBuffers | None = None) -> np.ndarray:
    """Whether every new tet of each flip is positive by the exact orient3d at each of ``frames`` (now, and
    ahead: points (n, 3), coordinate-major points (3, n) (None with ``kept``: made here where the exact path needs them), their
    coordinates_safe, the points as a float64 device array (with ``kept``; else None)). ``kept``: where given, the
    float filter runs as a kernel on its buffers (kernels.remesh3d_round.positive_flips, one thread a flip; at the
    first frame the batch kernel's ``flips.filtered`` where build made it) and only the flips it leaves undecided
    go through the exact predicate here."""
    if kept is not None:
        m = len(flips.gain)
        out = np.ones(m, bool)
        if m == 0:
            return out
        result, result_view = kept.buffer("positive", m, wp.uint8)
        new, count = kept.put("new", flips.new, wp.int64, (NEW_WIDTH, 4)), kept.put("new_count", flips.new_count, wp.int64)
        for i, (points, points_cm, safe, points_dev) in enumerate(frames):
            if i == 0 and flips.filtered is not None:  # the batch kernel's (build)
                res = flips.filtered
            else:
                kept.run(krr.positive_flips, m, [points_dev, new, count, int(safe), result])
                res = result_view[:m]
            out &= res != krr.FLIP_NOT_POSITIVE
            undecided = np.flatnonzero(res == krr.FLIP_UNDECIDED)
            if len(undecided):
                cm = np.ascontiguousarray(points.T) if points_cm is None else points_cm
                out[undecided] &= _positive_exact([(cm, safe)], flips.take(undecided))
        return out
    return _positive_exact([(cm, safe) for _, cm, safe, _ in frames], flips)


def _positive_exact(frames, flips: Flips) -> np.ndarray:
    """positive by orient3d_cm on every new tet (frames: coordinate-major points, coordinates_safe)."""
    made = np.arange(NEW_WIDTH) < flips.new_count[:, None]
    t = flips.new[made]
    s = np.ones(len(t), bool)
    if len(t):
        for points, safe in frames:
            s &= orient3d_cm(*(np.take(points, t[:, i], axis=1) for i in range(4)), safe=safe) > 0
    every = np.ones(made.shape, bool)
    every[made] = s
    return every.all(1)


def select(flips: Flips, k: int, kept: KeptBuffers | None = None) -> np.ndarray:
    """The rows of a greedy set of flips sharing no tet and (within a kind) creating no edge or face twice, by
    gain descending (ties: by row), in parallel rounds as the 2D remesher's ``_select`` (the same result as one
    by one). ``k``: the tet count; ``kept``: where given, the greedy pass runs as one kernel thread on its
    buffers (kernels.remesh3d_round.select_greedy: the same set)."""
    m = len(flips.gain)
    order = None  # by gain descending (ties: by row), where needed
    alive = np.ones(m, bool)
    # two flips of a kind making the same new edge or face (possible only in a folded mesh): the best ranked wins
    if m > 1 and _same_kind_and_key(flips):
        order = np.argsort(-flips.gain.astype(np.float64), kind="stable")
        rank = np.empty(m, np.int64)
        rank[order] = np.arange(m)
        ko = np.lexsort((rank, flips.key, flips.kind))
        same = (flips.key[ko[1:]] == flips.key[ko[:-1]]) & (flips.kind[ko[1:]] == flips.kind[ko[:-1]])
        alive[ko[1:][same]] = False
    if _disjoint(flips.old[alive] if not alive.all() else flips.old, k):
        return np.flatnonzero(alive)  # no two share a tet: the greedy pass takes every one
    if order is None:
        order = np.argsort(-flips.gain.astype(np.float64), kind="stable")
    if kept is not None:
        if m == 0:
            return np.zeros(0, np.int64)
        chosen, chosen_view = kept.buffer("chosen", m, wp.uint8)
        used, used_view = kept.buffer("used", k, wp.uint8)
        chosen_view[:m] = 0
        used_view[:k] = 0
        kept.run(krr.select_greedy, 1, [m, kept.put("order", order, wp.int64), kept.put("alive", alive.view(np.uint8), wp.uint8),
                                         kept.put("old", flips.old, wp.int64, (OLD_WIDTH,)), used, chosen])
        return np.flatnonzero(chosen_view[:m])
    rank = np.empty(m, np.int64)
    rank[order] = np.arange(m)
    slots = np.where(flips.old >= 0, flips.old, k)  # slot k: padding
    width = slots.shape[1]
    chosen = np.zeros(m, bool)
    best = np.full(k + 1, _NO_RANK, np.int64)
    used = np.zeros(k + 1, bool)
    while alive.any():
        idx = np.flatnonzero(alive)
        s = slots[idx]
        best[s.ravel()] = _NO_RANK
        np.minimum.at(best, s.ravel(), np.repeat(rank[idx], width))
        best[k] = _NO_RANK
        win = idx[((best[s] == rank[idx][:, None]) | (s == k)).all(1)]
        chosen[win] = True
        used[slots[win].ravel()] = True
        used[k] = False
        alive &= ~used[slots].any(1)
    return np.flatnonzero(chosen)


def _disjoint(old: np.ndarray, k: int) -> bool:
    """Whether no tet id is in two of the rows ``old`` (-1: padding), ids below k."""
    ids = old[old >= 0]
    return len(ids) <= 1 or int(np.bincount(ids, minlength=k).max()) <= 1


def _same_kind_and_key(flips: Flips) -> bool:
    """Whether two of the flips are of one kind and have one key (else select need not rank them by key): one sort
    of (kind, key) packed in an int64 where the keys fit in 58 bits, not the lexsort of (kind, key, rank)."""
    key = flips.key
    if key.min() < 0 or key.max() >= 1 << 58:
        return True
    packed = np.sort((flips.kind << 58) | key)
    return bool((packed[1:] == packed[:-1]).any())


def shares(p: np.ndarray, flips: Flips, rest: np.ndarray, fraction: np.ndarray, kept: KeptBuffers | None = None,
           p_dev: wp.array | None = None):
    """The new tets of the flips (row by row, in order), each one's rest value and minimum fraction: a flip's
    total rest shared in proportion to its new tets' volumes now (float64), each capped at half its volume
    over the fraction, which is the mean of the old tets' (remesh3d.TetRemesher.remesh). ``kept``: where given,
    one kernel thread a flip on its buffers (kernels.remesh3d_round.flip_shares: the same values; returned as
    views of the buffers, valid until the next call), with the positions in ``p_dev`` (float64)."""
    if kept is not None:
        m = len(flips.gain)
        first = np.cumsum(flips.new_count)
        total = int(first[-1]) if m else 0
        first -= flips.new_count
        new_tets, tets_view = kept.buffer("new_tets", total, wp.int64, (4,))
        share, share_view = kept.buffer("share", total, wp.float64)
        frac, frac_view = kept.buffer("frac", total, wp.float64)
        at = np.maximum(flips.old, 0)  # the old tets' rest and fractions, row by row (padding: read, not used)
        kept.run(krr.flip_shares, m, [p_dev, kept.put("old_rest", np.take(rest, at), wp.float64, (OLD_WIDTH,)),
                                      kept.put("old_fraction", np.take(fraction, at), wp.float64, (OLD_WIDTH,)),
                                      kept.put("old_count", flips.old_count, wp.int64),
                                      kept.put("new", flips.new, wp.int64, (NEW_WIDTH, 4)), kept.put("new_count", flips.new_count, wp.int64),
                                      kept.put("first", first, wp.int64), new_tets, share, frac])
        return tets_view[:total], share_view[:total], frac_view[:total]
    made = np.arange(NEW_WIDTH) < flips.new_count[:, None]
    new_tets = flips.new[made]
    c = np.zeros(made.shape)
    c[made] = np.maximum(six_volumes(p, new_tets), 0.0)
    old = flips.old
    rest_at = np.take(np.append(rest, 0.0), old)  # id -1: the appended 0
    frac_at = np.take(np.append(fraction, 0.0), old)
    total = row_sums(rest_at, flips.old_count)
    mean = row_sums(frac_at, flips.old_count) / flips.old_count
    csum = row_sums(c, flips.new_count)[:, None]
    w = np.where(csum > 0.0, c / np.where(csum > 0.0, csum, 1.0), (1.0 / flips.new_count)[:, None])
    share = total[:, None] * w
    frac = np.broadcast_to(mean[:, None], c.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        cap = np.where(frac > 0.0, 0.5 * c / frac, np.inf)
    return new_tets, np.minimum(share, cap)[made], frac[made]
