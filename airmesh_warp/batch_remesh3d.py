"""3D flips in a batch: each remeshed replica has a TetRemesher of its own, on its own tets and particles.

The replicas share no vertex, so no flip of one touches another's tets. Each replica's remesher gets what its
run's remesher would: its tets in local ids, its slices of the positions and velocities, its rest values (the
float32 ones the device holds) and fractions; so it flips the same, and its new tets take colors from its own
coloring by ``apply_tet_remesh``'s rule (carried where a tet kept its slot, ``recolor_changed`` for new ones).
The batch's air is then the replicas' tets one after the other, each replica's in its own run's order (the slot
rule of remesh3d.py, applied per replica): ``color_groups`` sorts by color, then id, so the Gauss-Seidel sweep
visits each replica's tets in its own order. A replica's span of the air moves when a replica before it changes
its tet count.

c_min is kept per replica as its run keeps it: recomputed (from the float64 rest shares) only for a replica whose
flips rewrote its set, so a replica that did not flip keeps the values its run has. rescue_flips (run_remesh.py)
flip here too, replica by replica, each on a rescue remesher of its own, and are put back replica by replica.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from .coloring import recolor_changed
from .remesh3d import TetRemesher, TetRemeshResult, set_air_tets


@dataclass(frozen=True)
class AirPiece:
    """One replica's air tets (local particle ids) with what the air set holds of each: never written in place,
    so that a frame's start (``snapshot``) is a list of references."""

    tets: np.ndarray  # (k, 4) int32
    rest: np.ndarray  # (k,) float32: the device's C_rest, what a run's remesher reads back
    fraction: np.ndarray  # (k,) float64: c_min / C_rest
    c_min: np.ndarray  # (k,) float32
    colors: np.ndarray  # (k,) int32

    @classmethod
    def of_pass(cls, before: "AirPiece", result: TetRemeshResult, num_particles: int) -> "AirPiece":
        """The piece after a pass of flips (remesh3d.apply_tet_remesh's colors, set_air_tets' c_min)."""
        colors = np.where(result.source >= 0, before.colors[np.maximum(result.source, 0)], 0).astype(np.int32)
        colors, _ = recolor_changed(result.tets, colors, result.changed, num_particles)
        c_min = (np.asarray(result.fraction, np.float64) * result.rest).astype(np.float32)
        return cls(np.ascontiguousarray(result.tets, np.int32), np.asarray(result.rest, np.float32),
                   np.asarray(result.fraction, np.float64), c_min, np.asarray(colors, np.int32))

    def restored(self) -> "AirPiece":
        """This piece put back by a redo, as a run's redo puts its air back (set_air_tets: c_min from the float32 rest)."""
        return replace(self, c_min=(self.fraction * self.rest.astype(np.float64)).astype(np.float32))


class BatchTetRemeshing:
    """The 3D flips of a batch (a Simulation of several replicas) and its air in pieces: ``remeshed[r]``, whether
    replica r remeshes (remesh_interval > 0 or a quality floor), as its run would. Made with the batch where one
    remeshes, else at its first rescue."""

    def __init__(self, sim, remeshed: list[bool]):
        self.sim = sim
        air = sim.model.air
        rest, c_min = air.packed.host("rest"), air.packed.host("c_min")
        self.pieces: list[AirPiece] = []
        for rep in sim.replicas:
            (a0, a1), p0 = rep.span.air, rep.span.particles[0]
            self.pieces.append(AirPiece((air.elements[a0:a1] - p0).astype(np.int32), rest[a0:a1].copy(), air.min_fraction[a0:a1].copy(),
                                        c_min[a0:a1].copy(), air.colors[a0:a1].astype(np.int32)))
        self.remeshers = {
            rep.index: TetRemesher(self.pieces[rep.index].tets, rep.model.check_triangles, sim.device, flip_quality=rep.settings.flip_quality,
                                   flip_hysteresis=rep.settings.flip_hysteresis)
            for rep, on in zip(sim.replicas, remeshed) if on
        }
        self.rescuers: dict[int, TetRemesher] = {}  # rescue_flips' remeshers, made at a replica's first rescue
        self._flipped: set[int] = set()  # replicas whose air changed since the last snapshot
        self._slices: dict = {}  # (replica, x or v): (the state's array, its slice)

    def _slice(self, array, r: int):
        """Replica r's slice of a state array, made once per array (Warp builds an array object per slice)."""
        key = (r, id(array))
        entry = self._slices.get(key)
        if entry is None or entry[0] is not array:
            p0, p1 = self.sim.replicas[r].span.particles
            entry = self._slices[key] = (array, array[p0:p1])
        return entry[1]

    def remesh(self, which, lookahead: float) -> tuple[np.ndarray, float]:
        """A pass of flips for each of replicas ``which`` that remeshes and is alive; the batch's air, coloring and
        solver follow once. Returns the flips per replica and the time [ms]."""
        sim = self.sim
        flips, ms = np.zeros(len(sim.replicas), np.int64), 0.0
        done = {}
        for r in which:
            rem = self.remeshers.get(r)
            if rem is None or not sim.replicas[r].alive:
                continue
            piece, x, v = self.pieces[r], self._slice(sim.state.x, r), self._slice(sim.state.v, r)
            result = rem.remesh(x, piece.rest, piece.fraction, v, lookahead)
            ms += result.milliseconds
            if result.flips:
                done[r], flips[r] = result, result.flips
        if not done:
            return flips, ms
        t0 = time.perf_counter()
        sim._keep_start_air()  # a snapshot (adaptive substeps) of the pieces before these flips
        for r, result in done.items():
            p0, p1 = sim.replicas[r].span.particles
            self.pieces[r] = AirPiece.of_pass(self.pieces[r], result, p1 - p0)
        self._flipped.update(done)
        self._put(sorted(done))
        return flips, ms + (time.perf_counter() - t0) * 1e3

    def rescue(self, x, v, which, lookahead: float, quality: float, hysteresis: float) -> dict[int, int]:
        """rescue_flips (run_remesh.py) of replicas ``which`` at positions ``x`` and velocities ``v`` (the frame's
        start), each on a remesher of its own, as its run's (tets below ``quality``, each new one with a moving
        vertex). Not undone by ``restore``: the frame is run again on them. Returns the flips per replica that flipped."""
        flips = {}
        for r in which:
            rep, piece = self.sim.replicas[r], self.pieces[r]
            rem = self.rescuers.get(r)
            if rem is None:
                rem = self.rescuers[r] = TetRemesher(piece.tets, rep.model.check_triangles, self.sim.device, flip_quality=quality,
                                                     flip_hysteresis=hysteresis, moving=rep.model.inv_mass_np > 0.0)
            result = rem.remesh(self._slice(x, r), piece.rest, piece.fraction, self._slice(v, r), lookahead)
            if result.flips:
                p0, p1 = rep.span.particles
                self.pieces[r], flips[r] = AirPiece.of_pass(piece, result, p1 - p0), result.flips
        if flips:
            self._put(sorted(flips))
        return flips

    def put_back(self, pieces: list[AirPiece], which: list[int]) -> None:
        """Replicas ``which``'s air as in ``pieces`` (before their rescue), as a run puts a failed rescue back."""
        for r in which:
            self.pieces[r] = pieces[r].restored()
            self.rescuers[r].set_tets(self.pieces[r].tets)
        self._put(sorted(which))

    def snapshot(self) -> list[AirPiece]:
        """The air now, for a redo of the frame (``restore``)."""
        self._flipped = set()
        return list(self.pieces)

    def restore(self, snapshot: list[AirPiece]) -> None:
        """Back to ``snapshot``: the replicas flipped since, each as its run's redo puts its air back."""
        back = sorted(self._flipped)
        self._flipped = set()
        for r in back:
            self.pieces[r] = snapshot[r].restored()
            self.remeshers[r].set_tets(self.pieces[r].tets)
        if back:
            self._put(back)

    def _put(self, changed: list[int]) -> None:
        """The pieces into the batch's air set (one upload), the replicas' spans and own views after them; the
        solver and the metrics follow (``changed``: the replicas whose air changed)."""
        sim, air = self.sim, self.sim.model.air
        reps, pieces = sim.replicas, self.pieces
        offsets = np.repeat([rep.span.particles[0] for rep in reps], [len(p.tets) for p in pieces]).astype(np.int32)
        tets = np.concatenate([p.tets for p in pieces]) + offsets[:, None]
        joined = {name: np.concatenate([getattr(p, name) for p in pieces]) for name in ("rest", "fraction", "c_min", "colors")}
        set_air_tets(air, tets, joined["rest"], joined["fraction"], joined["colors"], c_min=joined["c_min"])
        start = 0
        for rep, piece in zip(reps, pieces):
            rep.span = replace(rep.span, air=(start, start + len(piece.tets)))
            rep.model.air.elements = piece.tets
            start += len(piece.tets)
        sim.model.replica_ranges = [rep.span for rep in reps]
        sim._measure_kernels.air_moved()
        sim._air_rewritten(air.elements, changed)
