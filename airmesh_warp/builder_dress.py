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


class DensityPlan:
    """set_density's arrays for a list of mass rules, made once for a geometry and its copies (which share this
    object: ``Dressing.copy`` copies lists, sets and dicts only); made anew for other rules. Its last result is
    kept for the next copy of the same blocks and density."""

    def __init__(self):
        self.rules, self.polygons, self.meshes = [], None, None
        self.last = None  # (density, the inverse-mass blocks it was applied to, the result)

    def of(self, rules: list) -> "DensityPlan":
        if len(rules) == len(self.rules) and all(a is b for a, b in zip(rules, self.rules)):
            return self
        polygons = [r[1:] for r in rules if r[0] == "polygon"]
        meshes = [r[1:] for r in rules if r[0] == "lumped"]
        self.polygons = self.meshes = self.last = None
        if polygons:
            starts, counts, areas = map(np.array, zip(*polygons))
            self.polygons = (_ranges(starts, counts), areas.astype(np.float64), counts, counts)
        if meshes:
            starts, counts, corners, corner_areas, pinned = zip(*meshes)
            self.meshes = (_ranges(starts, counts), np.concatenate([s + c for s, c in zip(starts, corners)]),
                           np.concatenate(corner_areas), np.concatenate([s + np.asarray(p, np.int64) for s, p in zip(starts, pinned)]))
        self.rules = list(rules)
        return self


class Dressing:
    """SceneBuilder's copy and setters (its base class: the records they change are the builder's)."""

    def copy(self):
        """A builder of the same records with lists of its own (the arrays in them shared: none is written in place),
        so that what a scene's per-point stage (``SceneDef.dress``) adds or replaces leaves this one as it was; its
        layer checks its own too (a model's check keeps the device meshes and sides found for it: model3d.layer_meshes)."""
        other = copy.copy(self)
        for name, value in vars(self).items():
            if isinstance(value, (list, set, dict)):
                setattr(other, name, value.copy())
        other.layer_checks = [dataclasses.replace(c, device_meshes=None) for c in self.layer_checks]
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

    def _set_block(self, block: int, compliance) -> None:
        pairs = self.distances[block][0]
        self.distances[block] = (pairs, per_row(float(compliance), len(pairs)))

    def set_sheet_compliance(self, name: str, stretch_compliance, bend_compliance) -> None:
        """Sheet ``name``'s stretch and bend compliances [m/N] set anew: the two blocks its add_sheet made."""
        stretch, bend = self._sheet_blocks[name]
        self._set_block(stretch, stretch_compliance)
        self._set_block(bend, bend_compliance)

    def set_link_compliance(self, compliance) -> None:
        """The compliance [m/N] of every add_links' link set anew."""
        for block in self._link_blocks:
            self._set_block(block, compliance)

    def set_animation(self, name: str, animation) -> None:
        """Collider ``name`` deformed by ``animation(t)`` (its positions at time t): a new ColliderInfo in its place."""
        k = next(k for k, c in enumerate(self.colliders) if c.name == name)
        self.colliders[k] = dataclasses.replace(self.colliders[k], animation=animation)

    def set_motion(self, name: str, motion) -> None:
        """Collider ``name`` moved by ``motion`` (about the pivot it has): a new ColliderInfo in its place."""
        k = next(k for k, c in enumerate(self.colliders) if c.name == name)
        self.colliders[k] = dataclasses.replace(self.colliders[k], motion=motion)

    def set_density(self, density: float, names=None) -> None:
        """The masses of the objects ``names`` (default: every one) made from ``density`` [kg/m^2] as their add_*
        makes them: a box's or polygon's area / corners each, a blob's, strip's or 3D sheet's triangles' areas / 3 per
        corner (its pinned particles 0). Strands keep their masses (no rule is noted for them). Only masses change
        (positions and constraints are the geometry's)."""
        rules = [r for name, r in self._mass_rules.items() if names is None or name in names]
        if not rules:
            return
        plan = self._density_plan.of(rules)
        again = plan.last
        if again is not None and again[0] == density and len(again[1]) == len(self._inv_mass) and all(
                a is b for a, b in zip(again[1], self._inv_mass)):
            self._inv_mass = [again[2]]  # the same numbers for the same blocks (a sweep over other numbers)
            return
        blocks = list(self._inv_mass)
        inv = np.concatenate(blocks)
        if plan.polygons is not None:
            particles, areas, counts, repeats = plan.polygons
            inv[particles] = np.repeat(inverse_masses(density * areas / counts), repeats)
        if plan.meshes is not None:
            particles, corners, corner_areas, pinned = plan.meshes
            # the corners' shares summed in the order add_*'s bincount sums them (each particle in one object)
            masses = np.bincount(corners, weights=density * corner_areas / 3.0, minlength=len(inv))
            masses[pinned] = 0.0
            inv[particles] = inverse_masses(masses[particles])
        self._inv_mass = [inv]  # never written in place (arrays() joins copies), so copies may share it
        plan.last = (density, blocks, inv)

    def set_velocity(self, velocity, names=None) -> None:
        """The initial velocity [m/s] of the objects ``names`` (default: every object) set anew."""
        objects = [o for o in self.objects if names is None or o.name in names]
        if not objects:
            return
        v = np.vstack(self._velocities)
        v[_ranges([o.start for o in objects], [o.count for o in objects]), : self.dimension] = np.asarray(velocity, dtype=np.float64)
        self._velocities = [v]
