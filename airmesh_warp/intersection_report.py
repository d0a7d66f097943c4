"""Which objects intersect, and whether the air covered them: the words of a run's intersection warning.

The exact checks count intersecting pairs every frame; a count alone does not tell a user what went through
what, nor that the usual cause in 3D is cloth reaching a surface the air mesh does not cover (the scene file's
``[air] margin``). This runs the host's exact check once, at the first frame that has pairs.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from .geometry.intersections import find_segment_intersections
from .geometry.intersections3d import find_triangle_intersections
from .geometry.tetrahedralize import check_conforming


@dataclass
class IntersectionReport:
    """The intersecting pairs of one frame, by the names of their owners."""

    frame: int
    pairs: int
    by_owners: list[tuple[str, str, int]]  # (owner, other owner, pairs), most pairs first
    without_air: int  # pairs with a triangle (3D) or segment (2D) that is a face (edge) of no air element
    pinned: int = 0  # pairs with an object's element that has a vertex pinned in the world (no collider carries it)

    def describe(self) -> str:
        """'cloth with ball (166 pairs), cloth with itself (57 pairs)'; at most three groups named."""
        named = [f"{a} with {'itself' if a == b else b} ({n} pair{'s' if n != 1 else ''})" for a, b, n in self.by_owners[:3]]
        more = len(self.by_owners) - len(named)
        return ", ".join(named) + (f" and {more} more" if more > 0 else "")


def _covered(elements: np.ndarray, air: np.ndarray, dimension: int) -> np.ndarray:
    """Per boundary element: whether it is a face (3D: tetrahedralize.check_conforming) or an edge (2D) of an
    air element."""
    covered = np.ones(len(elements), bool)
    if dimension == 3:
        covered[check_conforming(air, elements)] = False
        return covered
    a = np.asarray(air, dtype=np.int64)
    edges = np.sort(np.concatenate([a[:, [0, 1]], a[:, [1, 2]], a[:, [2, 0]]]), axis=1)
    e = np.sort(np.asarray(elements, dtype=np.int64), axis=1)
    return np.isin(e[:, 0] * (1 << 31) + e[:, 1], edges[:, 0] * (1 << 31) + edges[:, 1])


def intersection_report(model, positions: np.ndarray, frame: int) -> IntersectionReport:
    """The exact check (host, independent of the air) of one model's boundary at ``positions`` (solver order),
    its pairs grouped by owner name."""
    if model.dimension == 3:
        elements, owner = model.check_triangles, model.check_triangle_owner
        pairs = find_triangle_intersections(positions, elements, owner)
    else:
        elements, owner = model.check_segments, model.check_owner
        pairs = find_segment_intersections(positions, elements, owner, model.thin_owners)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    names = model.owner_names
    owner = np.asarray(owner, dtype=np.int64)
    counts = Counter((min(owner[i], owner[j]), max(owner[i], owner[j])) for i, j in pairs)  # objects come before colliders
    by_owners = [(names[a], names[b], n) for (a, b), n in sorted(counts.items(), key=lambda g: (-g[1], g[0]))]
    covered = _covered(elements, model.air.elements, model.dimension)
    without_air = int(np.sum(~(covered[pairs[:, 0]] & covered[pairs[:, 1]]))) if len(pairs) else 0
    pinned = 0
    if len(pairs) and hasattr(model, "inv_mass_np"):  # objects own the first owner ids, colliders the rest
        fixed = np.asarray(model.inv_mass_np) == 0.0
        kin = getattr(model, "kinematics", None)
        if kin is not None:  # what a collider moves (its own vertices, the pinned ones it carries: held.py) is not fixed
            fixed[kin.particle.numpy()] = False
        held = fixed[np.asarray(elements)].any(axis=1) & (owner < len(model.objects))
        pinned = int(np.sum(held[pairs[:, 0]] | held[pairs[:, 1]]))
    return IntersectionReport(frame, len(pairs), by_owners, without_air, pinned)


def warning_line(summary, dimension: int) -> str | None:
    """The stderr line for a run (a RunSummary) whose exact check found intersecting pairs (None when it found none)."""
    frames = summary.frames_intersecting
    if frames == 0:
        return None
    report = IntersectionReport(**summary.first_intersection) if summary.first_intersection else None
    line = f"warning: the exact check found intersecting {'triangles' if dimension == 3 else 'boundary segments'} in {frames} of {summary.frames_checked} frames checked"
    if report is not None:
        line += f" (first at frame {report.frame}: {report.describe()})"
        if report.pinned and dimension == 3:
            share = "all" if report.pinned == report.pairs else f"{report.pinned} of the"
            return line + (f"; {share} {report.pairs} pairs there involve cloth with a pinned vertex, held in the world: "
                           "a moving collider meets it (pin_to lets the collider carry a cloth's pinned vertices)")
        if report.without_air:
            share = "all" if report.without_air == report.pairs else f"{report.without_air} of the"
            fix = (": beyond the air's margin, or where the build cut the air as flat (a scene file's [air] margin must span the "
                   "gaps that close; a collider's long edges next to cloth left without air are split unless it says refine = false)") if dimension == 3 else ""
            return line + f"; {share} {report.pairs} pairs there involve a part that no air element covers{fix}"
    return line + "; more substeps or iterations (or adaptive_substeps with a higher max_substeps) resolve contacts more firmly"
