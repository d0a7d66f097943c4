"""The new tets of marked 3D flips, built on the host from the current tets (``remesh3d.py``).

The kernels (``kernels.remesh3d``) mark a flip and pick its fan; these functions rebuild the same tets by the
same ring walk, and say which flips cannot be made (their ring is not one, or a new edge or face is in the
mesh already).
"""

from __future__ import annotations

import numpy as np

from .kernels import remesh3d as kr3
from .remesh3d_adjacency import ORIENTED_FACE, edge_keys

BOUNDARY_FLATNESS = float(kr3.BOUNDARY_FLATNESS)


def parity_even(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Per row: whether p (m, 4), a reordering of t (m, 4), is an even permutation of it."""
    s = np.argmax(t[:, None, :] == p[:, :, None], axis=2)
    inv = np.zeros(len(t), np.int64)
    for i in range(4):
        for j in range(i + 1, 4):
            inv += s[:, i] > s[:, j]
    return inv % 2 == 0


def _other_two(tets: np.ndarray, old: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(m, n, 2): the two vertices other than u, w of each tet old (m, n), in the tet's order."""
    t = tets[old]
    return t[(t != u[:, None, None]) & (t != w[:, None, None])].reshape(len(old), old.shape[1], 2)


def six_volumes(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Six times the signed volume of each tet t (m, 4) at positions p (float64: the same sums as np.cross)."""
    a = p[t[:, 0]]
    b, c, d = (p[t[:, i]] - a for i in (1, 2, 3))
    cross = np.stack([b[:, 1] * c[:, 2] - b[:, 2] * c[:, 1], b[:, 2] * c[:, 0] - b[:, 0] * c[:, 2], b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0]], 1)
    return np.einsum("ij,ij->i", cross, d)


def new23(tets: np.ndarray, old: np.ndarray, base: int):
    """(new (m, 3, 4), new edge keys) of the 2-3 flips of the faces shared by the tet pairs ``old`` (m, 2)."""
    t0, t1 = tets[old[:, 0]], tets[old[:, 1]]
    r = np.arange(len(old))
    i0 = np.argmin((t0[:, :, None] == t1[:, None, :]).any(2), axis=1)
    i1 = np.argmin((t1[:, :, None] == t0[:, None, :]).any(2), axis=1)
    f = t0[r[:, None], ORIENTED_FACE[i0]]
    d, e = t0[r, i0], t1[r, i1]
    new = np.stack([np.stack([f[:, a], f[:, b], e, d], 1) for a, b in ((0, 1), (1, 2), (2, 0))], axis=1)
    return new, edge_keys(d, e, base)


def new_removal(tets: np.ndarray, adj, n: int, old: np.ndarray, edges: np.ndarray, choice: np.ndarray, p: np.ndarray,
                open_ring: bool = False):
    """(new (m, 2(s-2), 4), key, ok) of the removals of the edges ``edges`` (m, 2) in the n tets ``old`` (m, n)
    (in the adjacency's order) onto the fans
    ``choice`` (kernels.remesh3d.mark_edge_removals, the same ring walk), s the
    ring's size (n closed, n + 1 open). ``ok``: the ring is closed (open), the fan's new edges (its
    diagonals; closed n = 3: its face; open: also the chord) are not in the mesh yet, and an open one is
    flat enough at ``p`` (BOUNDARY_FLATNESS); ``key``: a new edge or face of it, to keep two flips of a
    batch from making the same."""
    if open_ring:
        return _new_open_removal(tets, adj, n, old, edges, choice, p)
    u, w = edges[:, 0], edges[:, 1]
    m = len(old)
    r = np.arange(m)
    pairs = _other_two(tets, old, u, w)
    ring = np.zeros((m, n), np.int64)
    ring[:, 0], ring[:, 1] = pairs[:, 0, 0], pairs[:, 0, 1]
    used = np.zeros((m, n), bool)
    used[:, 0] = True
    ok = np.ones(m, bool)
    for step in range(2, n):
        prev = ring[:, step - 1]
        has = (pairs == prev[:, None, None]).any(2) & ~used
        ok &= has.sum(1) == 1
        nxt = np.argmax(has, axis=1)
        used[r, nxt] = True
        pr = pairs[r, nxt]
        ring[:, step] = np.where(pr[:, 0] == prev, pr[:, 1], pr[:, 0])
    last = pairs[r, np.argmin(used, axis=1)]
    ok &= (used.sum(1) == n - 1) & (np.sort(last, 1) == np.sort(ring[:, [0, n - 1]], 1)).all(1)
    srt = np.sort(ring, 1)
    ok &= (srt[:, 1:] != srt[:, :-1]).all(1)
    even = parity_even(tets[old[:, 0]], np.stack([ring[:, 0], ring[:, 1], w, u], 1))
    top, bottom = np.where(even, u, w), np.where(even, w, u)
    fan = ring[r[:, None], (choice[:, None] + np.arange(n)) % n]  # the ring from the fan's apex
    new = []
    for j in range(1, n - 1):
        a, b, c = fan[:, 0], fan[:, j], fan[:, j + 1]
        new += [np.stack([a, b, c, top], 1), np.stack([b, a, c, bottom], 1)]
    new = np.stack(new, axis=1) if m else np.zeros((0, 2 * (n - 2), 4), np.int64)
    if n == 3:
        key = adj.face_keys_of(fan)
        ok &= ~adj.has_face(key)
    else:
        diagonals = [edge_keys(fan[:, 0], fan[:, j], adj.base) for j in range(2, n - 1)]
        for d in diagonals:
            ok &= ~adj.has_edge(d)
        key = diagonals[0]
    return new, key, ok


def _new_open_removal(tets, adj, n, old, edges, choice, p):
    u, w = edges[:, 0], edges[:, 1]
    m = len(old)
    r = np.arange(m)
    size = n + 1
    pairs = _other_two(tets, old, u, w)
    flat = pairs.reshape(m, 2 * n)
    seen = (flat[:, :, None] == flat[:, None, :]).sum(2)  # occurrences of each entry
    ok = (seen == 1).sum(1) == 2  # exactly two ends
    r0 = flat[r, np.argmax(seen == 1, axis=1)]  # the first end in edge_tets order, as on the device
    ring = np.zeros((m, size), np.int64)
    ring[:, 0] = r0
    used = np.zeros((m, n), bool)
    first = np.zeros(m, np.int64)
    for step in range(1, size):
        prev = ring[:, step - 1]
        has = (pairs == prev[:, None, None]).any(2) & ~used
        ok &= has.sum(1) == 1
        nxt = np.argmax(has, axis=1)
        if step == 1:
            first = nxt
        used[r, nxt] = True
        pr = pairs[r, nxt]
        ring[:, step] = np.where(pr[:, 0] == prev, pr[:, 1], pr[:, 0])
    srt = np.sort(ring, 1)
    ok &= (srt[:, 1:] != srt[:, :-1]).all(1)
    first_tets = tets[old[r, first]]
    even = parity_even(first_tets, np.stack([ring[:, 0], ring[:, 1], w, u], 1))
    top, bottom = np.where(even, u, w), np.where(even, w, u)
    old_c = np.abs(six_volumes(p, tets[old].reshape(-1, 4))).reshape(m, n).sum(1)
    bulge = six_volumes(p, np.stack([u, w, ring[:, 0], ring[:, n]], 1))
    ok &= np.abs(bulge) <= BOUNDARY_FLATNESS * old_c
    fan = ring[r[:, None], (choice[:, None] + np.arange(size)) % size]
    new = []
    for j in range(1, size - 1):
        a, b, c = fan[:, 0], fan[:, j], fan[:, j + 1]
        new += [np.stack([a, b, c, top], 1), np.stack([b, a, c, bottom], 1)]
    new = np.stack(new, axis=1) if m else np.zeros((0, 2 * (size - 2), 4), np.int64)
    chord = edge_keys(ring[:, 0], ring[:, n], adj.base)
    ok &= ~adj.has_edge(chord)
    for j in range(2, size - 1):
        ok &= ~adj.has_edge(edge_keys(fan[:, 0], fan[:, j], adj.base))
    return new, chord, ok
