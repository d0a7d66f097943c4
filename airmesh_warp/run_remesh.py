"""The run loop's remeshing (a part of Simulation): host flips of a whole batch or of one replica, 3D flips,
and putting a frame's start back for a redo, the air topology included."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import warp as wp

from .batch_remesh3d import BatchTetRemeshing
from .coloring import color_groups
from .kernels import metrics as mk
from .model import apply_air_flips, recolor, recolored, restore_air, set_order
from .remesh import Remesher
from .remesh3d import TetRemesher, apply_tet_remesh, pack_air, set_air_tets

# rescue_flips: the air tets below this quality (the conforming air's slivers) are the flip candidates. A frame
# that no substep count resolves is one where the air locks: tets pressed flat in pairs whose volumes cannot both
# reach their minimum (docs/LIMITS.md, "A rig from Blender"); only those are re-split, the rest stays as built.
RESCUE_FLIP_QUALITY = 0.01


class AirRemeshing:
    """Simulation's remeshing methods (they use its model, solver, state, replicas and remeshers)."""

    def _make_remeshers(self, remeshed: list[bool]) -> None:
        """The remeshers of replicas ``remeshed`` (remesh_interval > 0 or a quality floor). Remeshing at an interval
        runs over the whole mesh in 2D (for a batch: the union of the replicas' own flips); a 2D replica of a batch
        remeshed only below its quality floor, and every 3D replica of a batch that remeshes, gets a remesher of
        its own, as its run would (batch_remesh3d.py)."""
        s, R = self.settings, len(self.replicas)
        self.remesher = None
        self._tet_batch = None  # a 3D batch's flips (then also self.remesher)
        self._rescuer = None  # rescue_flips' remesher, made at the first rescue
        self._own_remeshers: dict[int, Remesher] = {}
        self._remeshed = list(remeshed)
        flip = dict(flip_quality=s.flip_quality, flip_hysteresis=s.flip_hysteresis)
        if self.model.dimension == 3 and any(remeshed):
            # flips of air tets (remesh3d.py); the cloth and collider triangles stay air faces
            if R == 1:
                self.remesher = TetRemesher(self.model.air.elements, self.model.check_triangles, self.device, **flip)
            pack_air(self.model.air)  # the arrays flips rewrite, in one buffer: one upload a pass, and host copies
            if R > 1:  # reads the packed air
                self.remesher = self._tet_batch = BatchTetRemeshing(self, remeshed)
            self.solver.air_recolored()
        elif s.remesh_interval > 0 or (R == 1 and remeshed[0]):
            self.remesher = Remesher(self.model.air.elements, self.model.constrained_edges, self.device, **flip)
        elif R > 1 and self.model.dimension == 2:
            for rep in self.replicas:
                if rep.settings.quality_floor > 0.0:
                    self._own_remeshers[rep.index] = Remesher(rep.model.air.elements, rep.model.constrained_edges, self.device, **flip)

    def remesh(self) -> tuple[int, float]:
        """Flips air edges where quality dropped; rewrites the air constraints and their coloring."""
        flips, ms = self._remesh_whole()
        return int(flips.sum()), ms

    def _replica_of_air(self, ids: np.ndarray) -> np.ndarray:
        stops = np.array([rep.span.air[1] for rep in self.replicas])
        return np.searchsorted(stops, ids, side="right")

    def _remesh_whole(self) -> tuple[np.ndarray, float]:
        lookahead = self.settings.remesh_lookahead * self.dt
        if self.model.dimension == 3:
            return self._remesh_tets(lookahead)
        result = self.remesher.remesh(self.state.x, self.state.v, lookahead, measure_quality=False)
        flips = np.zeros(len(self.replicas), np.int64)
        if result.flips == 0:
            return flips, result.milliseconds
        t0 = time.perf_counter()
        np.add.at(flips, self._replica_of_air(result.flip_pairs[:, 0]), 1)
        self._apply_flips(self.remesher.triangles, result.flip_pairs, result.changed_triangles)
        return flips, result.milliseconds + (time.perf_counter() - t0) * 1e3

    def _remesh_tets(self, lookahead: float) -> tuple[np.ndarray, float]:
        """3D flips (a batch: each replica's, batch_remesh3d.py); the air set, its coloring and the solver follow."""
        if self._tet_batch is not None:
            return self._tet_batch.remesh(range(len(self.replicas)), lookahead)
        air = self.model.air
        result = self.remesher.remesh(self.state.x, air.packed.host("rest"), air.min_fraction, self.state.v, lookahead)
        if result.flips == 0:
            return np.zeros(1, np.int64), result.milliseconds
        t0 = time.perf_counter()
        self._keep_start_air()
        apply_tet_remesh(air, result, self.model.num_particles)
        self._air_rewritten(air.elements)
        return np.array([result.flips], np.int64), result.milliseconds + (time.perf_counter() - t0) * 1e3

    def rescuable(self, worse: list[int]) -> list[int]:
        """Those of replicas ``worse`` (a frame unresolved at max_substeps) whose frame may be run again after rescue
        flips (``rescue_flips``): 3D replicas that do not remesh already (those flip at their own settings)."""
        if not (self.settings.rescue_flips and self.model.dimension == 3):
            return []
        if len(self.replicas) == 1:
            return [0] if self.remesher is None else []
        return [r for r in worse if not self._remeshed[r] and self.replicas[r].alive]

    def frame_end(self, metrics: dict, which: list[int]) -> tuple:
        """The state, air and metrics at the end of a frame attempt, to go back to (``back_to``), and the intersecting
        pairs of replicas ``which`` (``rescue_pairs``)."""
        air = self.model.air
        if len(self.replicas) > 1:
            kept = list(self._air_pieces().pieces)
        else:
            kept = (air.elements.copy(), air.rest.numpy().copy(), np.array(air.min_fraction, copy=True), air.colors.copy())
        return (wp.clone(self.state.x), wp.clone(self.state.v), self.state.time, metrics, kept,
                {r: self.rescue_pairs(r) for r in which})

    def rescue_pairs(self, r: int = 0) -> int:
        """Replica r's intersecting pairs now by the exact check (0 where it does not check): a rescue must not add any."""
        rep = self.replicas[r]
        return rep.count_intersections() if rep.settings.check_intersections else 0

    def failed_rescues(self, rescued: dict[int, int], metrics: dict, end: tuple) -> list[int]:
        """The replicas whose rescued run of the frame is not kept (it went non-finite, has no fewer inverted tets
        than ``end``, the frame_end before the rescue, or more intersecting pairs): taken out of ``rescued``."""
        none = int(mk.NO_PARTICLE)
        failed = [r for r in rescued if self._bad[r] != none or metrics[r].inverted >= end[3][r].inverted or self.rescue_pairs(r) > end[5][r]]
        for r in failed:
            del rescued[r]
            self._bad[r] = none
        return failed

    def back_to(self, end: tuple, which: list[int], metrics: dict) -> dict:
        """Puts a frame_end back for replicas ``which`` (the air as it was before the rescue's flips); returns
        ``metrics`` with theirs from it."""
        x, v, t, before, kept, _ = end
        if len(self.replicas) == 1:
            self.state.x.assign(x)
            self.state.v.assign(v)
            elements, rest, fraction, colors = kept
            set_air_tets(self.model.air, elements, rest, fraction, colors)
            self._rescuer.set_tets(elements)
            self._air_rewritten(elements)
        else:
            for r in which:
                p0, p1 = self.replicas[r].span.particles
                wp.copy(self.state.x, x, dest_offset=p0, src_offset=p0, count=p1 - p0)
                wp.copy(self.state.v, v, dest_offset=p0, src_offset=p0, count=p1 - p0)
            self._tet_batch.put_back(kept, which)
        self.state.time = t
        self._ahead.forget()  # the substep bound read with the rescued run's metrics is of its end, not this one
        return {**metrics, **{r: before[r] for r in which}}

    def rescue(self, x: wp.array, v: wp.array, which: list[int]) -> dict[int, int]:
        """3D flips of replicas ``which``'s air tets below RESCUE_FLIP_QUALITY at positions ``x`` and velocities ``v``
        (a frame's start), each new tet with a simulated vertex; the air set, its coloring and the solver follow.
        Returns the flips of each replica that flipped."""
        lookahead = self.settings.remesh_lookahead * self.dt
        if len(self.replicas) > 1:
            return self._air_pieces().rescue(x, v, which, lookahead, RESCUE_FLIP_QUALITY, self.settings.flip_hysteresis)
        air = self.model.air
        if self._rescuer is None:
            moving = self.model.inv_mass_np > 0.0
            self._rescuer = TetRemesher(air.elements, self.model.check_triangles, self.device, flip_quality=RESCUE_FLIP_QUALITY,
                                        flip_hysteresis=self.settings.flip_hysteresis, moving=moving)
            self.solver.air_recolored()
        result = self._rescuer.remesh(x, air.rest.numpy(), air.min_fraction, v, lookahead)
        if result.flips:
            apply_tet_remesh(air, result, self.model.num_particles)
            self._air_rewritten(air.elements)
        return {0: result.flips} if result.flips else {}

    def _air_pieces(self) -> BatchTetRemeshing:
        """A 3D batch's air in pieces: made with its remeshers, or (a batch that does not remesh) at its first rescue."""
        if self._tet_batch is None:
            pack_air(self.model.air)
            self._tet_batch = BatchTetRemeshing(self, self._remeshed)
            self.solver.air_recolored()
        return self._tet_batch

    def _keep_start_air(self) -> None:
        """At a frame's first flip: the air as it was, which a redo of the frame puts back (adaptive_substeps)."""
        if not self.settings.adaptive_substeps or self._start_air is not None:
            return
        air = self.model.air
        if self._tet_batch is not None:
            self._start_air = self._tet_batch.snapshot()
        else:
            rest = air.packed.host("rest") if air.packed is not None else air.rest.numpy()  # 3D: the host's values
            self._start_air = (air.elements, rest.copy(), air.min_fraction, air.colors, list(air.offsets))

    def _remesh_own(self, r: int) -> tuple[int, float]:
        rem = self._own_remeshers.get(r)
        if rem is None:
            return 0, 0.0
        span = self.replicas[r].span
        (p0, p1), (a0, _) = span.particles, span.air
        result = rem.remesh(self.state.x[p0:p1], self.state.v[p0:p1], self.settings.remesh_lookahead * self.dt, measure_quality=False)
        if result.flips == 0:
            return 0, result.milliseconds
        t0 = time.perf_counter()
        tris = self.model.air.elements.copy()
        tris[a0 : a0 + len(rem.triangles)] = rem.triangles + p0
        self._apply_flips(tris, result.flip_pairs + a0, result.changed_triangles + a0)
        return result.flips, result.milliseconds + (time.perf_counter() - t0) * 1e3

    def _apply_flips(self, triangles: np.ndarray, flip_pairs: np.ndarray, changed: np.ndarray) -> None:
        """Rewrites the air constraints after flips and recolors them (a batch: each replica on its own)."""
        air = self.model.air
        self._keep_start_air()
        apply_air_flips(air, triangles.astype(np.int32), flip_pairs, changed, self.state.x.numpy())
        if len(self.replicas) == 1:
            recolor(air, self.model.num_particles, self.device, changed=changed)
        else:
            owner = self._replica_of_air(changed)
            colors = air.colors.copy()
            for r in np.unique(owner):
                (a0, a1), (p0, p1) = self.replicas[r].span.air, self.replicas[r].span.particles
                colors[a0:a1] = recolored(air.elements[a0:a1] - p0, colors[a0:a1], changed[owner == r] - a0, p1 - p0)
            air.colors = colors
            order, offsets = color_groups(colors, int(colors.max()) + 1)
            set_order(air, order)
            air.offsets = [int(o) for o in offsets]
        self._air_rewritten(air.elements, self._replica_of_air(changed))
        if self.device_flips is not None:
            self.device_flips.reset()

    def _air_rewritten(self, elements: np.ndarray, which=None) -> None:
        """The solver and the replicas' own views follow the rewritten air (``which``: replicas changed; all by default)."""
        changed = range(len(self.replicas)) if which is None else np.unique(which).tolist()
        self.solver.topology_changed()  # the incidence rows: sorted again only where elements changed
        if self.air_quality.shape[0] != self.model.air.count:  # 3D flips change the number of air tets
            self.air_quality = wp.zeros(self.model.air.count, dtype=wp.float32, device=self.device)
            if len(self.replicas) == 1:  # a batch's spans: BatchTetRemeshing
                self.replicas[0].span = replace(self.replicas[0].span, air=(0, self.model.air.count))
        if len(self.replicas) > 1 and self.model.dimension == 2:
            # every replica's local ids in one pass (each replica's own view: a slice of it)
            local = elements - self._air_particle_offsets().astype(elements.dtype, copy=False)[:, None]
            views = self._replica_air_views()
            for r in changed:
                air, a0, a1 = views[r]
                air.elements = local[a0:a1]
        for r in changed:
            self.replicas[r].topology_changed = True

    def _replica_air_views(self) -> list:
        """Per replica: its own air set and its span of the batch's air (a batch's air keeps its size: 2D flips only)."""
        if self._air_views is None:
            self._air_views = [(rep.model.air, *rep.span.air) for rep in self.replicas]
        return self._air_views

    def _air_particle_offsets(self) -> np.ndarray:
        """Each air element's replica's first particle (a batch's air keeps its size: 2D flips only)."""
        if self._air_offsets is None:
            reps = self.replicas
            self._air_offsets = np.repeat([rep.span.particles[0] for rep in reps], [rep.span.air[1] - rep.span.air[0] for rep in reps]).astype(np.int32)
        return self._air_offsets

    def _restore(self, start) -> None:
        """Back to the frame's start: positions, velocities, time, and the air topology if the frame flipped
        (with device flips the frame's start air stays kept: any redo may flip again)."""
        x, v, t, _ = start
        if self._segment_checker is not None:  # a check issued for the frame being undone
            self._segment_checker.cancel()
        self.state.x.assign(x)
        self.state.v.assign(v)
        self.state.time = t
        if self._start_air is not None and self._tet_batch is not None:
            self._tet_batch.restore(self._start_air)
        elif self._start_air is not None and self.model.dimension == 3:
            elements, rest, fraction, colors, _ = self._start_air
            set_air_tets(self.model.air, elements, rest, fraction, colors)
            self.remesher.set_tets(elements)
            self._air_rewritten(elements)
        elif self._start_air is not None:
            restore_air(self.model.air, *self._start_air)
            self._air_rewritten(self.model.air.elements)
            for r, rem in self._own_remeshers.items():
                rem.set_triangles(self.replicas[r].model.air.elements)
            if self.remesher is not None:
                self.remesher.set_triangles(self.model.air.elements)
            if self.device_flips is not None:
                self.device_flips.reset()
        if self.device_flips is None:
            self._start_air = None
