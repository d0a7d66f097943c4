"""How far a scene file's conforming air reaches: the default ``[air] margin`` derived from the scene, the
build's warning about colliders whose triangles the air leaves uncovered.

The air reaches only ``margin`` from the cloth (geometry/conforming_air.py): a collider triangle farther away
is a face of no air tet, and cloth that later reaches it is not kept out (a drape over a ball went through
the ball's lower half at margin 0.08: docs/LIMITS.md, "A drape over a ball"). Without an explicit margin the
air therefore spans every gap that can close: out to the collider vertex farthest from the cloth.
"""

from __future__ import annotations

import sys

import numpy as np

from .geometry.conforming_air import Surface, _distances
from .geometry.tetrahedralize import check_conforming

# A scene without colliders (cloth alone): the margin of the README's example, air around the cloth only.
CLOTH_ONLY_MARGIN = 0.05


def _longest_edge(s: Surface, points: np.ndarray) -> float:
    t = s.triangles
    return float(np.linalg.norm(points[t] - points[np.roll(t, 1, axis=1)], axis=2).max())


def default_margin(points: np.ndarray, surfaces: list[Surface]) -> float:
    """The margin [m] within which every collider vertex lies from the cloth, plus the longest collider edge
    (every point of a collider triangle is within an edge of one of its vertices), and at least
    CLOTH_ONLY_MARGIN: the air then reaches every collider triangle the cloth could close on."""
    p = np.asarray(points, dtype=np.float64)
    colliders = [s for s in surfaces if not s.free]
    if not colliders:
        return CLOTH_ONLY_MARGIN
    extent = float(np.ptp(p, axis=0).max())
    far = max(float(_distances(p, surfaces, p[s.start : s.start + s.count], 2.0 * extent + 1.0).max()) + _longest_edge(s, p)
              for s in colliders)
    return max(CLOTH_ONLY_MARGIN, far)


def uncovered_colliders(points: np.ndarray, surfaces: list[Surface], air_tets: np.ndarray, margin: float, up: int = 1) -> list[dict]:
    """Per collider: its triangles that are faces of no air tet and lie beyond ``margin`` of the cloth, where
    cloth can fall onto them (their centroids within the cloth's extent across gravity, axis ``up``). Triangles beside the cloth's extent (a body's parts that a garment does not cover, such as the
    arm's ends beyond the sleeves of garment_on_body_3d) and holes within the margin (tets cut as caps or flat,
    faces that only the box's corners reached) are not counted. Each row: what, count, total, nearest, farthest
    (their centroids' distances to the cloth [m])."""
    p = np.asarray(points, dtype=np.float64)
    cloth = np.concatenate([p[s.start : s.start + s.count] for s in surfaces if s.free])
    across = [a for a in range(3) if a != up]
    lo, hi = cloth[:, across].min(axis=0), cloth[:, across].max(axis=0)
    rows = []
    for s in surfaces:
        if s.free:
            continue
        centroids = p[s.triangles].mean(axis=1)
        bare = np.zeros(len(s.triangles), bool)
        bare[check_conforming(air_tets, s.triangles)] = True
        bare &= ((centroids[:, across] >= lo) & (centroids[:, across] <= hi)).all(axis=1)
        if not bare.any():
            continue
        d = _distances(p, surfaces, centroids[bare], 1e3)
        beyond = d > margin
        if beyond.any():
            rows.append({"what": s.what, "count": int(beyond.sum()), "total": len(s.triangles),
                         "nearest": float(d[beyond].min()), "farthest": float(d[beyond].max())})
    return rows


def warn_uncovered(rows: list[dict], margin: float, explicit: bool) -> None:
    """One ``warning:`` line on stderr per row of uncovered_colliders (stdout keeps its one summary line)."""
    for r in rows:
        advice = "raise [air] margin" + (f" to at least {r['farthest']:.2g} m (or leave it out: the default covers every collider)" if explicit else "")
        print(f"warning: {r['what']}: {100.0 * r['count'] / r['total']:.0f} % of its triangles ({r['count']} of {r['total']}) have no air "
              f"(beyond [air] margin {margin:g} m of the cloth: {r['nearest']:.2g}-{r['farthest']:.2g} m from it); cloth that reaches "
              f"them is not kept out: {advice}", file=sys.stderr)
