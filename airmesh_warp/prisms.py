"""The layered air's prisms, colored for the prism-at-a-time ``gs`` sweep on GPUs (kernels/prisms.py).

``layered_tets`` writes each prism's three tets one after another; every consecutive triple over six
vertices is taken as a prism, any other tet (explicit air tets, an unlayered region) as a cluster of its
own. Prisms are colored over their moving vertices only: fixed and kinematic vertices are read, never
written, so two prisms of a color may share them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .coloring import color_constraints, color_groups
from .kernels import prisms as kp


@dataclass
class AirPrisms:
    order: wp.array  # prism ids, color by color
    offsets: list[int]  # color c is order[offsets[c]:offsets[c+1]]
    vertices: wp.array  # (P,) vec6i, -1 where a cluster has fewer vertices
    tets: wp.array  # (P,) vec3i tet ids, -1 where a cluster has fewer tets
    local: wp.array  # (T,) vec4i: each tet's corners as positions in its cluster's vertices
    num_prisms: int

    @property
    def num_colors(self) -> int:
        return len(self.offsets) - 1


def group_prisms(tets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (P, 6), tets (P, 3), local (T, 4)) int32 of the clusters: the consecutive triples over six
    vertices, and every other tet alone."""
    tets = np.asarray(tets, dtype=np.int64)
    t = len(tets)
    n3 = t // 3
    triples = tets[: 3 * n3].reshape(n3, 12)
    srt = np.sort(triples, axis=1)
    distinct = 1 + np.count_nonzero(srt[:, 1:] != srt[:, :-1], axis=1)
    is_prism = distinct == 6
    alone = np.concatenate([(3 * np.flatnonzero(~is_prism)[:, None] + np.arange(3)).ravel(), np.arange(3 * n3, t)])
    prism_ids = np.flatnonzero(is_prism)
    ps = srt[prism_ids]
    keep = np.ones(ps.shape, bool)
    keep[:, 1:] = ps[:, 1:] != ps[:, :-1]
    pv = ps[keep].reshape(-1, 6)
    sv = np.sort(tets[alone], axis=1)
    vertices = np.full((len(prism_ids) + len(alone), 6), -1, np.int64)
    vertices[: len(prism_ids)] = pv
    vertices[len(prism_ids):, :4] = sv
    members = np.full((len(vertices), 3), -1, np.int64)
    members[: len(prism_ids)] = 3 * prism_ids[:, None] + np.arange(3)
    members[len(prism_ids):, 0] = alone
    cluster_of = np.empty(t, np.int64)
    valid = members >= 0
    cluster_of[members[valid]] = np.nonzero(valid)[0]
    # each corner's position in its cluster's vertex row (rows sorted; -1 padding sorts first, so search
    # the row with padding as a large number)
    rows = np.where(vertices >= 0, vertices, np.iinfo(np.int64).max)[cluster_of]  # (T, 6), ascending
    local = (rows[:, None, :] < tets[:, :, None]).sum(axis=2)
    return vertices.astype(np.int32), members.astype(np.int32), local.astype(np.int32)


def air_prisms(tets: np.ndarray, inv_mass: np.ndarray, device) -> AirPrisms:
    vertices, members, local = group_prisms(tets)
    moving = np.where((vertices >= 0) & (inv_mass[np.maximum(vertices, 0)] > 0.0), vertices, -1)
    colors, num_colors = color_constraints(moving, len(inv_mass), balance_ratio=None)
    order, offsets = color_groups(colors, num_colors)
    return AirPrisms(
        order=wp.array(order, dtype=wp.int32, device=device),
        offsets=[int(o) for o in offsets],
        vertices=wp.array(vertices, dtype=kp.vec6i, device=device),
        tets=wp.array(members, dtype=wp.vec3i, device=device),
        local=wp.array(local, dtype=wp.vec4i, device=device),
        num_prisms=len(vertices),
    )
