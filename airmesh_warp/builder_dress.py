"""A SceneBuilder's per-point setters: what a scene's dress stage (``SceneDef.dress``) changes in a copy of a geometry.

Each gives the numbers the builder's ``add_*`` would have made for these values, by the same float64 operations
(a scene built in two stages must equal its build in one, bit for bit: tests/test_shared_build.py).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np


def per_row(value, rows: int) -> np.ndarray:
    """``value`` (a number or one per row) as (rows,) float64: np.broadcast_to's, without its cost for a number
    (a sweep adds some twenty blocks a point)."""
    value = np.asarray(value, dtype=np.float64)
    return np.full(rows, value) if value.ndim == 0 else np.broadcast_to(value, (rows,))


def inverse_masses(masses: np.ndarray) -> np.ndarray:
    """1 / mass, 0 where the mass is 0 (a fixed particle)."""
    with np.errstate(divide="ignore"):
        return np.where(masses > 0.0, 1.0 / np.maximum(masses, 1e-300), 0.0)


def _ranges(starts, counts) -> np.ndarray:
    """The particle ids start .. start + count - 1 of each (start, count), joined."""
    counts = np.asarray(counts, np.int64)
    return np.repeat(np.asarray(starts, np.int64) - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())


class Dressing:
    """SceneBuilder's copy and setters (its base class: the records they change are the builder's)."""

    def copy(self):
        """A builder of the same records with lists of its own (the arrays in them shared: none is written in place),
        so that what a scene's per-point stage (``SceneDef.dress``) adds or replaces leaves this one as it was."""
        other = copy.copy(self)
        for name, value in vars(self).items():
            if isinstance(value, (list, set, dict)):
                setattr(other, name, value.copy())
        return other

    def set_compliance(self, name: str, compliance, area_compliance=None) -> None:
        """Strip or blob ``name``'s edge compliance [m/N] (and area compliance [m^2/N]) set anew: the blocks its
        add_* made, with the rows it would have made for these numbers."""
        d, a = self._blocks[name]
        pairs = self.distances[d][0]
        self.distances[d] = (pairs, per_row(compliance, len(pairs)))
        if area_compliance is not None:
            faces = self.areas[a][0]
            self.areas[a] = (faces, per_row(area_compliance, len(faces)))

    def set_motion(self, name: str, motion) -> None:
        """Collider ``name`` moved by ``motion`` (about the pivot it has): a new ColliderInfo in its place."""
        k = next(k for k, c in enumerate(self.colliders) if c.name == name)
        self.colliders[k] = dataclasses.replace(self.colliders[k], motion=motion)

    def set_density(self, density: float, names=None) -> None:
        """The masses of the objects ``names`` (default: every one whose add_* took a density) made from ``density``
        [kg/m^2] as that add_* makes them: a polygon's area / corners each, a mesh's triangles' areas / 3 per corner
        (its pinned particles 0). Only masses change (positions and constraints are the geometry's)."""
        rules = [r for name, r in self._mass_rules.items() if names is None or name in names]
        if not rules:
            return
        inv = np.concatenate(self._inv_mass)
        polygons = [r[1:] for r in rules if r[0] == "polygon"]
        if polygons:
            starts, counts, areas = map(np.array, zip(*polygons))
            inv[_ranges(starts, counts)] = np.repeat(inverse_masses(density * areas / counts), counts)
        meshes = [r[1:] for r in rules if r[0] == "lumped"]
        if meshes:
            starts, counts, corners, corner_areas, pinned = zip(*meshes)
            ids = np.concatenate([s + c for s, c in zip(starts, corners)])
            # the corners' shares summed in the order add_*'s bincount sums them (each particle in one object)
            masses = np.bincount(ids, weights=density * np.concatenate(corner_areas) / 3.0, minlength=len(inv))
            masses[np.concatenate([s + np.asarray(p, np.int64) for s, p in zip(starts, pinned)])] = 0.0
            particles = _ranges(starts, counts)
            inv[particles] = inverse_masses(masses[particles])
        self._inv_mass = [inv]

    def set_velocity(self, velocity, names=None) -> None:
        """The initial velocity [m/s] of the objects ``names`` (default: every object) set anew."""
        objects = [o for o in self.objects if names is None or o.name in names]
        if not objects:
            return
        v = np.vstack(self._velocities)
        v[_ranges([o.start for o in objects], [o.count for o in objects]), : self.dimension] = np.asarray(velocity, dtype=np.float64)
        self._velocities = [v]
