"""The new tets of marked 3D flips, built on the host from the current tets (``remesh3d.py``).

The kernels (``kernels.remesh3d``) mark a flip, walk its ring and pick its fan; these functions build the new
tets from them and say which flips cannot be made (a new edge or face is in the mesh already, or an open ring
is not flat enough by the float64 test).
"""

from __future__ import annotations

import functools

import numpy as np

from .kernels import remesh3d as kr3
from .remesh3d_adjacency import ORIENTED_FACE, edge_keys

BOUNDARY_FLATNESS = float(kr3.BOUNDARY_FLATNESS)


def six_volumes(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Six times the signed volume of each tet t (m, 4) at positions p (float64: the same sums as np.cross)."""
    a = np.take(p, t[:, 0], axis=0)  # np.take: rows several times faster than p[t[:, 0]] here
    b, c, d = (np.take(p, t[:, i], axis=0) - a for i in (1, 2, 3))
    cross = np.stack([b[:, 1] * c[:, 2] - b[:, 2] * c[:, 1], b[:, 2] * c[:, 0] - b[:, 0] * c[:, 2], b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0]], 1)
    return np.einsum("ij,ij->i", cross, d)


def new23(tets: np.ndarray, old: np.ndarray, base: int):
    """(new (m, 3, 4), new edge keys) of the 2-3 flips of the faces shared by the tet pairs ``old`` (m, 2)."""
    t0, t1 = np.take(tets, old[:, 0], axis=0), np.take(tets, old[:, 1], axis=0)
    r = np.arange(len(old))
    i0 = np.argmin((t0[:, :, None] == t1[:, None, :]).any(2), axis=1)
    i1 = np.argmin((t1[:, :, None] == t0[:, None, :]).any(2), axis=1)
    f = t0[r[:, None], ORIENTED_FACE[i0]]
    d, e = t0[r, i0], t1[r, i1]
    new = np.stack([np.stack([f[:, a], f[:, b], e, d], 1) for a, b in ((0, 1), (1, 2), (2, 0))], axis=1)
    return new, edge_keys(d, e, base)


def new_removal(adj, n: int, old: np.ndarray, edges: np.ndarray, ring: np.ndarray, choice: np.ndarray, top: np.ndarray,
                tets: np.ndarray, p: np.ndarray, open_ring: bool = False):
    """(new (m, 2(s-2), 4), key, ok) of the removals of the edges ``edges`` (m, 2) in the n tets ``old`` (m, n)
    onto the fans ``choice`` of their rings ``ring`` (m, >= s) with tops ``top``, as
    kernels.remesh3d.mark_edge_removals found them (s the ring's size: n closed, n + 1 open). ``ok``: the
    fan's new edges (its diagonals; closed n = 3: its face; open: also the chord) are not in the mesh yet, and
    an open one is flat enough at ``p`` (BOUNDARY_FLATNESS, in float64); ``key``: a new edge or face of it, to
    keep two flips of a batch from making the same."""
    u, w = edges[:, 0], edges[:, 1]
    m = len(old)
    size = n + 1 if open_ring else n
    ring = ring[:, :size].astype(np.int64)
    top = top.astype(np.int64)
    fan = np.take_along_axis(ring, (choice[:, None] + np.arange(size)) % size, axis=1)  # the ring from the fan's apex
    # the fan, its top and its bottom side by side: the new tets are columns of it (_fan_columns)
    new = np.take(np.concatenate([fan, top[:, None], (u + w - top)[:, None]], axis=1), _fan_columns(size), axis=1)
    # every new edge a flip makes (its diagonals, an open ring's chord) looked up at once
    diagonals = edge_keys(fan[:, :1], fan[:, 2 : size - 1], adj.base)
    lookups = [diagonals.ravel()]
    if open_ring:
        chord = edge_keys(ring[:, 0], ring[:, n], adj.base)
        lookups.append(chord)
    there = adj.has_edge(np.concatenate(lookups))
    ok = ~there[: diagonals.size].reshape(m, size - 3).any(1)
    if open_ring:
        old_c = np.abs(six_volumes(p, np.take(tets, old, axis=0).reshape(-1, 4))).reshape(m, n).sum(1)
        bulge = six_volumes(p, np.stack([u, w, ring[:, 0], ring[:, n]], 1))
        ok &= np.abs(bulge) <= BOUNDARY_FLATNESS * old_c
        key = chord
        ok &= ~there[diagonals.size :]
    elif n == 3:
        key = adj.face_keys_of(fan)
        ok &= ~adj.has_face(key)
    else:
        key = diagonals[:, 0]
    return new, key, ok


@functools.cache
def _fan_columns(size: int) -> np.ndarray:
    """(2 (size - 2), 4) columns of [fan (size), top, bottom]: the tets (f0, fj, fj+1, top), (fj, f0, fj+1,
    bottom) of the fan triangles j = 1 .. size - 2."""
    top, bottom = size, size + 1
    columns = np.array([t for j in range(1, size - 1) for t in ((0, j, j + 1, top), (j, 0, j + 1, bottom))], np.int64).reshape(-1, 4)
    columns.setflags(write=False)  # shared by every call
    return columns
