"""The new tets of marked 2-3 flips and the float64 volumes of tets, on the host (``remesh3d_round.py``, which
builds the edge removals' new tets from the rings the kernels of ``kernels.remesh3d`` walked and the fans they
picked).
"""

from __future__ import annotations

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
