"""2-3 / 3-2 flip remeshing of the 3D air mesh (host side), after the design of the 2D ``remesh.py``.

The device marks candidates (``kernels.remesh3d``: every interior air face for a 2-3 flip, every edge in 2 to
6 tets for its removal: the 3-2 and 4-4 flips, rings of 5 and 6, open rings on the air's boundary) where the
flip raises the minimum quality of the tets involved by more than the fraction ``flip_hysteresis`` (or saves
a tet about to invert), and write the ring each edge removal walked. The host builds each marked flip's new
tets (``remesh3d_flips.py``), keeps those whose every new tet is positive by the exact ``orient3d``
(``geometry/predicates.py``) and that create no face or edge the mesh has already, picks a set sharing no
tet (greedy by gain) and rewrites the tets, round after round. The face and edge adjacency is kept up by
edits (``remesh3d_adjacency.py``; on the CPU, during runs of small rounds, hash tables edited by a kernel:
``remesh3d_switching.py``); a round after the first marks only the candidates around the tets the round
before rewrote, the others keep their marks (the positions stay within a pass). An edge candidate keeps the ring
the kernel walked for it as long as it lives (its tets stay as they are), so a marking walks only new ones.

Object surfaces stay in the air mesh: no cloth or collider triangle is ever a flipped face (2-3) and no edge
of one is ever a removed edge (3-2), so every such triangle stays an air face (``check_conforming``).

Ids: a flip's new tets take its old tets' slots; a 2-3 flip's third tet goes to a slot freed by a 3-2 flip of
the same round or to the end, and slots left free are filled by moving the last tets down, so the ids stay
0..k-1. ``TetRemeshResult.source`` maps each new id to the id it had before the pass (-1: a new tet), which is
what the model needs to carry rest volumes and colors over (``apply_tet_remesh``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import warp as wp

from .coloring import color_groups, recolor_changed
from .errors import InputError
from .geometry.predicates import float32_coordinates_safe
from .kept_buffers import KeptBuffers
from .kernels import remesh as kr
from .kernels import remesh3d as kr3
from .kernels import remesh3d_round as krr
from .readback import Readback
from .remesh3d_adjacency import TetAdjacency, put_rows
from .remesh3d_flips import six_volumes
from .remesh3d_hash import HashedAdjacency
from .remesh3d_switching import SwitchingAdjacency
from .remesh3d_round import KINDS, NEW_WIDTH, positive, ring_kind_index, select, shares
from .remesh3d_round import build as build_flips
from .transfer import Packed

DEFAULT_MAX_ROUNDS = 16
# edge removals of edges in this many tets: inside the air (a closed ring; 3: the 3-2 flip, 4: the 4-4 flip)
# and on its boundary (an open ring; 2: the boundary 2-2 flip); the rings have kernels.remesh3d.MAX_RING
# vertices at most
RING_SIZES = (3, 4, 5, 6)
OPEN_RING_SIZES = (2, 3, 4, 5)
_six_volumes = six_volumes  # the name the tests use
# the outputs of each marking kernel, by kernel key (mark_edge_removals: gains, choice, walked, rings, tops; the
# last three also inputs: each candidate's walk, kept with it)
_MARKS = {kr3.mark_face_flips.key: (float,), kr3.mark_edge_removals.key: (float, wp.int32, wp.int32, kr3.vec6i, wp.int32)}
_WALK = 2  # the first of mark_edge_removals' outputs that are also inputs
# what a full marking reads (every tet, every live candidate and its walk so far: mark_edge_removals' walked,
# rings, tops, which it writes back), uploaded as one buffer (_upload_all); what a round after it adds (the tets
# it rewrote, its new candidates, unwalked), another: one upload a round on CUDA, where each is a wait for the device
_CANDIDATES = {"pairs": wp.vec2i, "ring_edges": wp.vec2i, "ring_tets": wp.int32, "ring_degree": wp.int32, "walked": wp.int32,
               "rings": kr3.vec6i, "tops": wp.int32}
_ALL = {"tets": wp.vec4i, **_CANDIDATES}
_NEW = {"changed": wp.int32, "changed_tets": wp.vec4i, **_CANDIDATES}
_TAILS = {"ring_tets": (kr3.MAX_RING,)}  # a ring candidate's tets: a row of MAX_RING ids
_WALKS = ("walked", "rings", "tops")  # the parts that hold mark_edge_removals' outputs from _WALK on


def _unwalked(n: int) -> dict:
    """The walks of n candidates none walked yet (RING_UNWALKED)."""
    return {"walked": np.zeros(n, np.int32), "rings": np.zeros((n, kr3.MAX_RING), np.int32), "tops": np.zeros(n, np.int32)}


@dataclass
class TetRemeshResult:
    flips23: int
    flips32: int
    removals: int  # edge removals of edges in 4 to 6 tets (4-4 flips and larger rings)
    boundary: int  # edge removals on the air region's boundary (open rings)
    tets: np.ndarray  # (k', 4) int32, the air tets after the pass
    source: np.ndarray  # (k',) int64: each tet's id before the pass, -1 for a tet a flip made
    rest: np.ndarray  # (k',) rest value C_rest of each tet (carried, or shared out by the flips)
    fraction: np.ndarray  # (k',) minimum fraction c_min / C_rest of each tet
    rounds: int
    milliseconds: float

    @property
    def flips(self) -> int:
        return self.flips23 + self.flips32 + self.removals + self.boundary

    @property
    def changed(self) -> np.ndarray:
        """Ids (after the pass) of the tets a flip made."""
        return np.flatnonzero(self.source < 0)


class TetRemesher:
    """Flip remesher of a positively oriented air tet mesh whose ``protected`` triangles (cloth and collider
    surfaces, (m, 3) particle ids) must stay faces. ``tets`` (k, 4) is the current topology."""

    # where the device is the CPU (its kernels need a CPU compiler), the face and edge adjacency: "switching"
    # (remesh3d_switching: sorted entries during large rounds, hash tables during runs of small ones), "hashed"
    # (remesh3d_hash alone) or "sorted" (remesh3d_adjacency alone; on other devices always); the same flips
    default_adjacency = "switching"
    ADJACENCIES = ("switching", "hashed", "sorted")

    def __init__(self, tets: np.ndarray, protected: np.ndarray, device=None, flip_quality: float = 0.3,
                 flip_hysteresis: float = 0.05, max_rounds: int = DEFAULT_MAX_ROUNDS, moving: np.ndarray | None = None,
                 adjacency: str | None = None):
        """``moving`` (optional, a bool per particle): a flip is kept only if each of its new tets has a moving
        vertex (a tet of kinematic vertices alone constrains nothing, and a deforming body inverts it).
        ``adjacency``: one of ADJACENCIES (None: ``default_adjacency``)."""
        tets = np.asarray(tets)
        if tets.ndim != 2 or tets.shape[1] != 4 or (tets.size and not np.issubdtype(tets.dtype, np.integer)):
            raise InputError(f"tets must be a (k, 4) integer array, got shape {tets.shape}")
        if max_rounds < 1:
            raise InputError(f"max_rounds must be >= 1, got {max_rounds}")
        self.device = wp.get_device(device)
        self.flip_quality = float(flip_quality)
        self.flip_hysteresis = float(flip_hysteresis)
        self.max_rounds = int(max_rounds)
        self.ear_margin = kr3.EAR_MARGIN  # the marking's shortcut through the ring's ears (kernels.remesh3d.fan_gain)
        self.moving = None if moving is None else np.asarray(moving, dtype=bool)
        prot = np.asarray(protected, dtype=np.int64).reshape(-1, 3)
        base = int(max(tets.max() if tets.size else 0, prot.max() if prot.size else 0)) + 1
        # a round's host work (its flips built, checked, selected and shared out; its tets' keys) by Warp CPU
        # kernels where there is a CPU compiler (a CPU device); elsewhere its numpy path (remesh3d_round)
        self._round_buffers = KeptBuffers() if self.device.is_cpu else None
        adjacency = self.default_adjacency if adjacency is None else adjacency
        if adjacency not in self.ADJACENCIES:
            raise InputError(f"adjacency must be one of {', '.join(self.ADJACENCIES)}, got {adjacency!r}")
        if adjacency == "sorted" or self._round_buffers is None or not HashedAdjacency.supports(base):
            self.adjacency = TetAdjacency(prot, base, kr3.MAX_RING, self._round_buffers)
        elif adjacency == "hashed":
            self.adjacency = HashedAdjacency(prot, base, kr3.MAX_RING, self._round_buffers)
        else:
            self.adjacency = SwitchingAdjacency(prot, base, kr3.MAX_RING, self._round_buffers)
        self._ahead = None
        self._buffers: dict = {}  # per flip kind: gains and choices on the device, grown as needed
        self._quality = self._quality_ahead = None
        self._uploads: dict = {}  # the candidates on the device: Packed buffers "all" (_ALL) and "new" (_NEW): _upload
        self._launches: dict = {}  # recorded launches (_launch)
        self._views: dict = {}  # host views of the kept buffers (_host)
        self._rounds: dict = {}  # FlipRound per buffers and settings (_round)
        # a marking's outputs (and a pass's positions) read back in one copy each, not one wait per buffer;
        # on the CPU views of the buffers cost less (tests set it there to check the same flips)
        self.reads_together = self.device.is_cuda
        self._readbacks: dict = {}  # (arrays, their Readback): _read
        self.set_tets(tets)

    def set_tets(self, tets: np.ndarray) -> None:
        """Resets the topology (an earlier state of this remesher: undoes flips)."""
        self.tets = np.array(tets, dtype=np.int64, copy=True).reshape(-1, 4)
        self.adjacency.rebuild(self.tets)
        self._device_stale = True  # the device's tets and candidate lists are not self.tets' yet

    @property
    def face_pairs(self) -> np.ndarray:
        """The 2-3 flip candidates: (m, 2) the tets of each interior unprotected face."""
        return self.adjacency.pairs

    @property
    def removals(self) -> dict:
        """The edge removal candidates by degree n: (edges (m, 2), their tets (m, n))."""
        a = self.adjacency
        return {n: (a.ring_edges[a.ring_degree == n], a.ring_tets[a.ring_degree == n, :n]) for n in range(2, kr3.MAX_RING + 1)}

    def _upload(self, name: str, values: dict) -> Packed:
        """``values`` written into the first rows of the parts of the Packed buffer ``name`` (_ALL or _NEW) with
        one upload. Its views span each part's room (rows past those written are stale, the kernels launch over
        the rows in use): the same arrays every round until a part outgrows its room, so the recorded launches
        stay valid and no Warp array is built per round (~50 us each here)."""
        packed = self._uploads.get(name)
        if packed is None:
            parts = _ALL if name == "all" else _NEW
            room = {part: max(int(len(values.get(part, ())) * 1.25), 16) for part in parts}
            packed = self._uploads[name] = Packed(parts, room, self.device, tails=_TAILS, whole=True)
        packed.write(values)
        return packed

    def _host(self, buf: wp.array) -> np.ndarray:
        """The host view of a kept buffer or the positions (on the CPU its memory; a copy elsewhere), built once
        per array (wp.array.numpy() costs some 10 us a call here)."""
        if not self.device.is_cpu:
            return buf.numpy()
        view = self._views.get(id(buf))
        if view is None or view[0] is not buf:
            if len(self._views) > 64:  # buffers replaced as they grew: let the old ones go
                self._views.clear()
            view = self._views[id(buf)] = (buf, buf.numpy())
        return view[1]

    def _upload_all(self) -> None:
        """The tets and every live candidate with its walk so far (zero where none is walked) in one upload; the
        rows the device lists hold: ``_live`` (None: the first n)."""
        pl, rl = self.adjacency.pair_list, self.adjacency.ring_list
        self._live = pr, rr = pl.live_rows(), rl.live_rows()
        values = {"tets": self.tets, "pairs": pl.column_at(0, pr), "ring_edges": rl.column_at(0, rr), "ring_tets": rl.column_at(2, rr),
                  "ring_degree": rl.column_at(1, rr)}
        if rl.marks:
            values.update({name: rl.mark_at(j, rr) for j, name in enumerate(_WALKS, _WALK)})
        else:
            values.update(_unwalked(rl.count(rr)))
        self._tets_dev = self._upload("all", values).views["tets"]
        self._device_stale = False

    def _launch(self, kernel, dim: int, inputs: list, outputs: list, moving: int = 1) -> None:
        """wp.launch with its arguments packed once per (kernel, arguments), as remesh.Remesher does: the same
        kernels on the same arrays every round and substep. The first ``moving`` inputs (the positions, which a
        caller may pass as fresh arrays each pass) are no part of the key: they are set anew where they changed
        (packing a launch costs some 150 us here, setting an argument 10)."""
        key = (kernel, *inputs[moving:], *outputs)  # arrays by identity, numbers by value
        entry = self._launches.get(key)
        if entry is None:
            if len(self._launches) > 64:  # a caller passing fresh arrays each call: keep the cache small
                self._launches.clear()
            cmd = wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=self.device, record_cmd=True)
            entry = self._launches[key] = [cmd, list(inputs[:moving]), dim]
        cmd, held, last_dim = entry
        for i in range(moving):
            if held[i] is not inputs[i]:
                cmd.set_param_at_index(i, inputs[i])
                held[i] = inputs[i]
        if dim != last_dim:  # set_dim costs a few us of Warp's checks
            cmd.set_dim(dim)
            entry[2] = dim
        cmd.launch()

    def _qualities(self, x, ahead) -> None:
        """Every tet's quality now (and ahead), read by the marking kernels."""
        k = len(self.tets)
        if self._quality is None or self._quality.shape[0] < k:
            self._quality = wp.zeros(int(k * 1.25) + 16, dtype=float, device=self.device)
            self._quality_ahead = wp.zeros_like(self._quality)
        self._launch(kr3.tet_qualities, k, [x, self._tets_dev], [self._quality])
        if ahead is not x:
            self._launch(kr3.tet_qualities, k, [ahead, self._tets_dev], [self._quality_ahead])

    def _round(self, x, ahead):
        """The marking kernels' FlipRound for the current buffers and settings, one object per combination (so
        that _launch's recorded launches are found again; the positions are its moving arguments)."""
        looking = int(ahead is not x)
        quality_ahead = self._quality_ahead if looking else self._quality
        key = (looking, self._quality, quality_ahead, self._tets_dev, self.flip_quality, self.flip_hysteresis, self.ear_margin)
        r = self._rounds.get(key)
        if r is None:
            if len(self._rounds) > 16:  # fresh buffers: keep the cache small
                self._rounds.clear()
            r = self._rounds[key] = kr3.FlipRound()
            r.looking, r.tets = looking, self._tets_dev
            r.quality, r.quality_ahead = self._quality, quality_ahead
            r.flip_quality, r.flip_hysteresis = self.flip_quality, self.flip_hysteresis
            r.ear_margin = self.ear_margin
        return r

    def _mark(self, kernel, x, ahead, dim, topology, name, walks=()):
        """Launches a marking kernel over ``dim`` candidates; returns its outputs (_MARKS) and ``dim``, which
        _results reads. The ring kernel's ``walks``: the device arrays holding the candidates' walks so far (its
        outputs from _WALK on, also inputs: parts of the candidates' upload)."""
        own = _MARKS[kernel.key][:_WALK]
        bufs = self._buffers.get(name)
        if bufs is None or bufs[0].shape[0] < dim:
            size = max(int(dim * 1.25), 16)
            bufs = self._buffers[name] = [wp.zeros(size, dtype=d, device=self.device) for d in own]
        outputs = [*bufs, *walks]
        if dim:
            self._launch(kernel, dim, [x, ahead, self._round(x, ahead), *topology], outputs, moving=2)
        return outputs, dim

    def _results(self, *marked, arrays: tuple = ()) -> tuple[list, list | None]:
        """The host values of markings' outputs (each ``_mark``'s (buffers, dim)): views of the buffers, or with
        ``reads_together`` one read-back of all those that marked anything and of ``arrays`` (whose values come
        second; None without ``reads_together``)."""
        if not self.reads_together:
            return [[self._host(b)[:dim] for b in bufs] for bufs, dim in marked], None
        read = [b for bufs, dim in marked if dim for b in bufs] + list(arrays)
        values = self._read(read) if read else []
        rest = iter(values)
        empty = lambda b: np.zeros((0, *getattr(b.dtype, "_shape_", ())), wp.dtype_to_numpy(getattr(b.dtype, "_wp_scalar_type_", b.dtype)))  # noqa: E731
        return [[next(rest)[:dim] if dim else empty(b) for b in bufs] for bufs, dim in marked], values[len(values) - len(arrays) :]

    def _read(self, arrays: list) -> list:
        """The host values of ``arrays`` in one read-back (a Readback kept per list of arrays: its host buffers
        are rewritten by the next read of the same arrays, as the arrays themselves are by the next launch)."""
        key = tuple(id(a) for a in arrays)
        entry = self._readbacks.get(key)
        if entry is None or any(a is not b for a, b in zip(entry[0], arrays)):
            if len(self._readbacks) > 16:  # buffers replaced as they grew
                self._readbacks.clear()
            entry = self._readbacks[key] = (list(arrays), Readback(list(arrays), self.device))
        entry[1].start()
        return entry[1].result()

    def _mark_all(self, x, ahead, positions: bool = False):
        """The gains of every candidate (a pass's first round: the positions are new). The lists' live rows are
        marked where they are, compacted or not (the marked rows are put in key order when picked, _marked).
        ``positions``: with ``reads_together``, the positions (and ahead) come back in the marks' read-back, and
        are returned ([x] or [x, ahead]; else None)."""
        a = self.adjacency
        pl, rl = a.pair_list, a.ring_list
        if self._device_stale:
            self._upload_all()
        pr, rr = self._live
        self._qualities(x, ahead)
        d = self._uploads["all"].views
        (faces, rings), read = self._results(
            self._mark(kr3.mark_face_flips, x, ahead, pl.count(pr), [d["pairs"]], "23"),
            self._mark(kr3.mark_edge_removals, x, ahead, rl.count(rr), [d["ring_edges"], d["ring_tets"], d["ring_degree"]], "rings",
                       [d[name] for name in _WALKS]),
            arrays=(() if not positions else (x,) if ahead is x else (x, ahead)))
        pl.put_marks(pr, faces)
        rl.put_marks(rr, rings)
        return read if positions else None

    def _mark_new(self, x, ahead, changed: np.ndarray, new23: np.ndarray, newr: np.ndarray) -> None:
        """The gains of the candidates a round added (rows ``new23`` and ``newr`` of the adjacency's pair and
        ring lists), after the qualities of the tets ``changed``: the others' gains are those of the round
        before."""
        k = len(self.tets)
        pl, rl = self.adjacency.pair_list, self.adjacency.ring_list
        # the rewritten tets and the new candidates in one upload; the tets put in place on the device
        d = self._upload("new", {"changed": changed, "changed_tets": np.take(self.tets, changed, axis=0), "pairs": pl.take(0, new23),
                                "ring_edges": rl.take(0, newr), "ring_tets": rl.take(2, newr), "ring_degree": rl.take(1, newr),
                                **_unwalked(len(newr))}).views
        if self._uploads["all"].capacity["tets"] >= k and self._quality.shape[0] >= k:
            looking = int(ahead is not x)
            if len(changed):
                self._launch(kr3.put_changed_tets, len(changed), [x, ahead, looking, d["changed"], d["changed_tets"]],
                             [self._tets_dev, self._quality, self._quality_ahead if looking else self._quality], moving=2)
        else:  # more tets than the device's room: all of them (one upload more), every quality anew
            self._tets_dev = self._upload("all", {"tets": self.tets}).views["tets"]
            self._qualities(x, ahead)
        (faces, rings), _ = self._results(
            self._mark(kr3.mark_face_flips, x, ahead, len(new23), [d["pairs"]], "new_23"),
            self._mark(kr3.mark_edge_removals, x, ahead, len(newr), [d["ring_edges"], d["ring_tets"], d["ring_degree"]], "new_rings",
                       [d[name] for name in _WALKS]))
        pl.put_marks(new23, faces)
        rl.put_marks(newr, rings)
        self._device_stale = True  # the full candidate lists are not on the device

    def _marked(self):
        """The marked candidates: rows of the pair list (key order) and of the ring list (by kind in
        remesh3d_round.KINDS order, each in key order: ties of gain go to the smaller key)."""
        rl = self.adjacency.ring_list
        pairs, rings = self.adjacency.pair_list.marked(), rl.marked()
        if rings.size:
            kind = ring_kind_index(rl.take(1, rings), rl.take_mark(_WALK, rings) == kr3.RING_OPEN)
            rings = rings[np.argsort(kind, kind="stable")]
        return pairs, rings

    def remesh(self, x: wp.array, rest: np.ndarray, fraction: np.ndarray, v: wp.array | None = None,
               lookahead: float = 0.0) -> TetRemeshResult:
        """Flips until no candidate improves or ``max_rounds``. ``rest``, ``fraction``: per tet C_rest and
        c_min / C_rest; a flip shares its old tets' total rest among its new tets in proportion to their
        volumes now (so all of them are as compressed as the flipped region is), takes the mean fraction,
        and caps each new minimum at half the tet's volume now (as 2D flips do). With velocities and
        ``lookahead`` [s] > 0, tets about to invert by then flip, and no flip may invert by then."""
        t_start = time.perf_counter()
        source = np.arange(len(self.tets), dtype=np.int64)
        rest = np.asarray(rest, np.float64).copy()
        fraction = np.asarray(fraction, np.float64).copy()
        ahead = x
        if v is not None and lookahead > 0.0:
            if self._ahead is None or self._ahead.shape != x.shape:
                self._ahead = wp.zeros(x.shape[0], dtype=wp.vec3, device=self.device)
            ahead = self._ahead
            wp.launch(kr.predict_ahead, dim=x.shape[0], inputs=[x, v, lookahead], outputs=[ahead], device=self.device)
        p = None
        a = self.adjacency
        counts = np.zeros(len(KINDS), np.int64)
        rounds = 0
        changed, kept = None, None  # kept: the candidate rows the last round added (set with changed)
        while rounds < self.max_rounds:
            rounds += 1
            positions = None  # with reads_together: read back with the pass's first marks
            if changed is None:
                positions = self._mark_all(x, ahead, positions=p is None)
            else:
                self._mark_new(x, ahead, changed, *kept)
            pairs, rings = self._marked()
            if pairs.size == 0 and rings.size == 0:
                break
            if p is None:
                if positions is not None:
                    x32, ahead32 = positions[0], positions[-1]
                else:  # on the CPU views of the arrays
                    x32 = self._host(x)
                    ahead32 = x32 if ahead is x else self._host(ahead)
                frames = self._frames(((x, x32, "p"),) if ahead is x else ((x, x32, "p"), (ahead, ahead32, "p_ahead")))
                p = frames[0][0]
            flips = build_flips(a, self.tets, p, pairs, rings, self._round_buffers, frames[0][3], self._tets_dev, frames[0][2])
            keep = flips.ok & positive(frames, flips, self._round_buffers)
            if self.moving is not None:
                keep &= self._with_moving_vertices(flips)
            if not keep.all():  # (a large round's flips often all pass: no copies of the batch then)
                flips = flips.take(np.flatnonzero(keep))
            picked = select(flips, len(self.tets), self._round_buffers)  # ascending rows
            chosen = flips if len(picked) == len(flips.gain) else flips.take(picked)
            if len(chosen.gain) == 0:
                break
            source, rest, fraction, changed, gone = self._apply(p, chosen, source, rest, fraction, frames[0][3])
            counts += np.bincount(chosen.kind, minlength=len(KINDS))
            kept = a.update(self.tets, changed, *gone)  # the rows of the new candidates (_mark_new marks them)
            self._device_stale = True
            if kept is None:
                changed = None  # new candidate lists: the next round marks them all
        c = counts.tolist()
        return TetRemeshResult(c[KINDS.index("23")], c[KINDS.index(3)], sum(c[KINDS.index(n)] for n in RING_SIZES[1:]),
                               sum(c[KINDS.index(-n)] for n in OPEN_RING_SIZES), self.tets.astype(np.int32),
                               source, rest, fraction, rounds, (time.perf_counter() - t_start) * 1e3)

    def _frames(self, positions) -> list:
        """Per (positions, their host values (float32), a buffer name): the points in float64, coordinate-major
        (None: made where the exact path needs them, remesh3d_round.positive), whether the predicates may skip their
        range test on them, and (on the CPU) a float64 device buffer of them, once a pass, for the round's kernels
        (there one launch, kernels.remesh3d_round.points_float64, makes the points and their safety test)."""
        kept = self._round_buffers
        frames = []
        for x, x32, name in positions:
            if kept is None:
                q = x32.astype(np.float64)
                frames.append((q, np.ascontiguousarray(q.T), float32_coordinates_safe(x32), None))
                continue
            q_dev, q = kept.buffer(name, len(x32), wp.vec3d)
            unsafe, unsafe_view = kept.buffer(name + "_unsafe", 1, wp.int32)
            unsafe_view[0] = 0
            self._launch(krr.points_float64, len(x32), [x], [q_dev, unsafe])  # x: a moving argument (fresh arrays a pass)
            safe = bool(unsafe_view[0] == 0) or float32_coordinates_safe(x32)  # that test fails: the general one
            frames.append((q[: len(x32)], None, safe, q_dev))
        return frames

    def _with_moving_vertices(self, flips) -> np.ndarray:
        """Whether each of the flips' new tets has a moving vertex (``moving``)."""
        made = np.arange(NEW_WIDTH) < flips.new_count[:, None]
        has = np.ones(made.shape, bool)
        has[made] = self.moving[flips.new[made]].any(axis=1)
        return has.all(axis=1)

    def _apply(self, p, chosen, source, rest, fraction, p_dev=None):
        """Writes the chosen flips (a remesh3d_round.Flips batch) into self.tets by the slot rule of the module
        docstring (in place where the count does not grow: no copy of every tet a round); returns the carried
        source ids, rest values and fractions (``source``, ``rest``, ``fraction`` are the pass's own and may be
        written), the ids rewritten, and (the ids whose tets went, those tets, the count before) for the
        adjacency (TetAdjacency.update)."""
        old_ids = chosen.old[chosen.old >= 0]  # flip by flip, in order
        new_tets, new_rest, new_frac = shares(p, chosen, rest, fraction, self._round_buffers, p_dev)
        k = len(self.tets)
        free = np.sort(old_ids)
        n_new = len(new_tets)
        if n_new == len(free):  # the count stays (4-4 flips, open 2-rings): each new tet takes an old one's slot
            gone_tets = np.take(self.tets, free, axis=0)
            put_rows(self.tets, free, new_tets)
            source[free], rest[free], fraction[free] = -1, new_rest, new_frac
            return source, rest, fraction, free, (free.copy(), gone_tets, k)
        slots = free[:n_new] if n_new <= len(free) else np.concatenate([free, np.arange(k, k + n_new - len(free))])
        spare = free[n_new:]
        k_new = k + n_new - len(free)
        holes = spare[spare < k_new]
        changed = np.concatenate([slots, holes])
        gone = np.concatenate([changed[changed < k], np.arange(k_new, k)])  # ids whose tets go
        gone_tets = np.take(self.tets, gone, axis=0)
        grow = max(k_new - k, 0)
        if grow:
            tets = np.concatenate([self.tets, np.zeros((grow, 4), np.int64)])
            src = np.concatenate([source, np.full(grow, -1, np.int64)])
            rst = np.concatenate([rest, np.zeros(grow)])
            frc = np.concatenate([fraction, np.zeros(grow)])
        else:
            tets, src, rst, frc = self.tets, source, rest, fraction
        put_rows(tets, slots, new_tets)
        src[slots], rst[slots], frc[slots] = -1, new_rest, new_frac
        if len(spare):
            # the spare slots below k_new take the live tets at k_new and above (the largest spare slots are
            # above every slot a new tet took, so none of those moves)
            moving = np.ones(k - k_new, bool)  # the ids k_new.. not spare, ascending (np.setdiff1d sorts: 4x this)
            moving[spare[spare >= k_new] - k_new] = False
            movers = k_new + np.flatnonzero(moving)
            put_rows(tets, holes, np.take(tets, movers, axis=0))
            src[holes], rst[holes], frc[holes] = src[movers], rst[movers], frc[movers]
        self.tets = tets[:k_new]
        return src[:k_new], rst[:k_new], frc[:k_new], changed, (gone, gone_tets, k)


def apply_tet_remesh(air, result: TetRemeshResult, num_particles: int) -> None:
    """Rewrites the model's air constraint set after a pass (host and device copies): elements, rest, c_min,
    and the coloring, recolored only where tets are new (the others keep their color and particles). Device
    arrays are reallocated when the tet count changed (the solver must then be told: topology_changed)."""
    colors = np.where(result.source >= 0, air.colors[np.maximum(result.source, 0)], 0).astype(np.int32)
    colors, num_colors = recolor_changed(result.tets, colors, result.changed, num_particles)
    set_air_tets(air, result.tets, result.rest, result.fraction, colors)


# the air set's device arrays that 3D flips rewrite together: views of one buffer (pack_air), one upload a pass
AIR_PARTS = {"elements_wp": wp.vec4i, "rest": wp.float32, "c_min": wp.float32, "order": wp.int32, "natural": wp.int32}
# the solver's arrays of the same air in the same buffer (its incidence rows and color ranges: ConstraintSet.write_packed)
LAYOUT_PARTS = {"rows_start": wp.int32, "rows_codes": wp.int32, "ranges": wp.int32}


def pack_air(air) -> None:
    """The air set's device arrays moved into one buffer with room for more tets and the solver's rows and
    ranges (``air.packed``; their values read back once, here), so that a pass writes them with one upload
    (set_air_tets, then Solver.topology_changed) and the host keeps their values."""
    room = int(air.count * 1.25) + 16  # rows_start: sized by the solver's first put (ConstraintSet.write_packed)
    air.packed = Packed({**AIR_PARTS, **LAYOUT_PARTS}, {**dict.fromkeys(AIR_PARTS, room), "rows_start": 16, "rows_codes": 4 * room,
                                                       "ranges": 64}, air.rest.device)
    _put_air(air, {"elements_wp": air.elements, "rest": air.rest.numpy(), "c_min": air.c_min.numpy(), "order": air.order_host})
    air.packed.write()


def _put_air(air, values: dict) -> None:
    air.packed.put({**values, "natural": np.arange(len(values["elements_wp"]))})
    air.take_views()


def set_air_tets(air, tets: np.ndarray, rest: np.ndarray, fraction: np.ndarray, colors: np.ndarray,
                 c_min: np.ndarray | None = None) -> None:
    """Puts tets (with their rest values, minimum fractions, colors and c_min: by default fraction * rest) into the air set: in place, into
    ``air.packed`` (pack_air, done here at the first call), which the solver's topology_changed (to be called
    next) uploads with its rows and ranges (on the CPU the buffer itself is written here); where the count
    changed the arrays are new views of that buffer (a new buffer where it outgrew its room)."""
    tets = np.ascontiguousarray(tets, dtype=np.int32)
    k = len(tets)
    order, offsets = color_groups(colors, int(colors.max()) + 1 if k else 0)
    c_min = (np.asarray(fraction, np.float64) * rest).astype(np.float32) if c_min is None else np.asarray(c_min, np.float32)
    if air.packed is None:
        pack_air(air)
    air.order_host = order.astype(np.int32)
    _put_air(air, {"elements_wp": tets, "rest": np.asarray(rest, np.float32), "c_min": c_min, "order": air.order_host})
    air.elements = tets
    air.min_fraction = np.asarray(fraction, np.float64)
    air.colors = np.asarray(colors, np.int32)
    air.offsets = [int(o) for o in offsets]
