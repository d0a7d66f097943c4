"""2-3 / 3-2 flip remeshing of the 3D air mesh (host side), after the design of the 2D ``remesh.py``.

The device marks candidates (``kernels.remesh3d``: every interior air face for a 2-3 flip, every edge in 2 to
6 tets for its removal: the 3-2 and 4-4 flips, rings of 5 and 6, open rings on the air's boundary) where the
flip raises the minimum quality of the tets involved by more than the fraction ``flip_hysteresis`` (or saves
a tet about to invert). The host rebuilds each marked flip's new tets, keeps those whose every new
tet is positive by the exact ``orient3d`` (``geometry/predicates3d.py``) and that create no face or edge the
mesh has already, picks a set sharing no tet (greedy by gain) and rewrites the tets, round after round.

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
from .geometry.predicates import orient3d_np
from .geometry.tetrahedralize import face_keys
from .kernels import remesh as kr
from .kernels import remesh3d as kr3
from .transfer import upload

DEFAULT_MAX_ROUNDS = 16
# edge removals of edges in this many tets: inside the air (a closed ring; 3: the 3-2 flip, 4: the 4-4 flip)
# and on its boundary (an open ring; 2: the boundary 2-2 flip); the rings have kernels.remesh3d.MAX_RING
# vertices at most
RING_SIZES = (3, 4, 5, 6)
OPEN_RING_SIZES = (2, 3, 4, 5)
BOUNDARY_FLATNESS = float(kr3.BOUNDARY_FLATNESS)

# tet slots: the face opposite slot i, ordered so that (face, t[i]) is an even permutation (kernels.remesh3d)
_ORIENTED_FACE = np.array([[1, 3, 2], [0, 2, 3], [0, 3, 1], [0, 1, 2]])
_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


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


def _edge_keys(u: np.ndarray, w: np.ndarray, base: int) -> np.ndarray:
    return np.minimum(u, w) * base + np.maximum(u, w)


def _member(sorted_keys: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Whether each of ``keys`` is in the sorted array ``sorted_keys`` (a binary search: np.isin hashes
    both arrays every call, which was most of a pass's host time)."""
    if len(sorted_keys) == 0:
        return np.zeros(len(keys), bool)
    pos = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
    return sorted_keys[pos] == keys


def _parity_even(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Per row: whether p (m, 4), a reordering of t (m, 4), is an even permutation of it."""
    s = np.argmax(t[:, None, :] == p[:, :, None], axis=2)
    inv = np.zeros(len(t), np.int64)
    for i in range(4):
        for j in range(i + 1, 4):
            inv += s[:, i] > s[:, j]
    return inv % 2 == 0


def _six_volumes(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    a, b, c, d = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]], p[t[:, 3]]
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)


class TetRemesher:
    """Flip remesher of a positively oriented air tet mesh whose ``protected`` triangles (cloth and collider
    surfaces, (m, 3) particle ids) must stay faces. ``tets`` (k, 4) is the current topology."""

    def __init__(self, tets: np.ndarray, protected: np.ndarray, device=None, flip_quality: float = 0.3,
                 flip_hysteresis: float = 0.05, max_rounds: int = DEFAULT_MAX_ROUNDS):
        tets = np.asarray(tets)
        if tets.ndim != 2 or tets.shape[1] != 4 or (tets.size and not np.issubdtype(tets.dtype, np.integer)):
            raise InputError(f"tets must be a (k, 4) integer array, got shape {tets.shape}")
        if max_rounds < 1:
            raise InputError(f"max_rounds must be >= 1, got {max_rounds}")
        self.device = wp.get_device(device)
        self.flip_quality = float(flip_quality)
        self.flip_hysteresis = float(flip_hysteresis)
        self.max_rounds = int(max_rounds)
        prot = np.asarray(protected, dtype=np.int64).reshape(-1, 3)
        self._protected_faces = np.unique(face_keys(prot)) if len(prot) else np.zeros(0, np.int64)
        self._base = int(max(tets.max() if tets.size else 0, prot.max() if prot.size else 0)) + 1
        pe = prot[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        self._protected_edges = np.unique(_edge_keys(pe[:, 0], pe[:, 1], self._base))
        self._ahead = None
        self._buffers: dict = {}  # per flip kind: gains and choices on the device, grown as needed
        self._quality = self._quality_ahead = None
        self._kept: dict = {}  # device buffers of the candidates (_kept_array)
        self._launches: dict = {}  # recorded launches (_launch)
        self._rounds: dict = {}  # FlipRound per positions and buffers (_round)
        self.set_tets(tets)

    def set_tets(self, tets: np.ndarray) -> None:
        """Resets the topology (an earlier state of this remesher: undoes flips)."""
        self.tets = np.array(tets, dtype=np.int64, copy=True).reshape(-1, 4)
        self._build()

    # ------------------------------------------------------------------ adjacency
    def _build(self, changed: np.ndarray | None = None) -> None:
        """Candidates of the current tets: interior unprotected faces (tet pairs) and unprotected edges in 2
        to MAX_RING tets; the sorted face and edge keys, to refuse flips that would duplicate one.
        ``changed``: the ids whose tets a round rewrote (the others kept their ids): their keys replace the
        stale ones in the kept sorted arrays, which then sort as one long run and a short tail (timsort: a
        merge, not a sort of the whole mesh)."""
        t = self.tets
        k = len(t)
        if changed is None:
            ids = np.arange(k, dtype=np.int64)
            fk, fo = self._face_keys_of(ids)
            order = np.argsort(fk)  # quicksort: 3x the stable sort of random keys; a face's two tets in any order
            fk, fo = fk[order], fo[order]
            ek, eo = self._edge_keys_of(ids)
            order = np.argsort(ek)
            ek, eo = ek[order], eo[order]
        else:
            fk, fo = self._merged(self._face_keys, self._face_owner, changed, k, self._face_keys_of)
            ek, eo = self._merged(self._edge_keys_sorted, self._edge_owner, changed, k, self._edge_keys_of)
        self._face_keys, self._face_owner = fk, fo
        same = np.flatnonzero(fk[1:] == fk[:-1])
        keep = ~_member(self._protected_faces, fk[same])
        self.face_pairs = np.stack([fo[same], fo[same + 1]], axis=1)[keep]

        self._edge_keys_sorted, self._edge_owner = ek, eo
        sk = ek
        start = np.flatnonzero(np.concatenate(([True], sk[1:] != sk[:-1]))) if len(sk) else np.zeros(0, np.int64)
        size = np.diff(np.append(start, len(sk)))
        self.removals = {n: self._edges_of_degree(sk, eo, start, size, n) for n in range(2, kr3.MAX_RING + 1)}
        self._tets_dev = self._kept_array("tets", t, wp.vec4i)
        self._pairs_dev = self._kept_array("pairs", self.face_pairs, wp.vec2i)
        # every candidate edge of 2 to MAX_RING tets in one launch: its tets padded with -1, its degree
        ring_edges = [e for e, _ in self.removals.values()]
        self.ring_edges = np.concatenate(ring_edges) if ring_edges else np.zeros((0, 2), np.int64)
        self.ring_degree = np.concatenate([np.full(len(e), n, np.int64) for n, (e, _) in self.removals.items()])
        self.ring_index = np.concatenate([np.arange(len(e)) for e, _ in self.removals.values()])
        padded = np.full((len(self.ring_edges), kr3.MAX_RING), -1, np.int64)
        at = 0
        for n, (e, t) in self.removals.items():
            padded[at : at + len(e), :n] = t
            at += len(e)
        self._ring_dev = (self._kept_array("ring_edges", self.ring_edges, wp.vec2i),
                          self._kept_array("ring_tets", padded, wp.int32),
                          self._kept_array("ring_degree", self.ring_degree, wp.int32))

    def _kept_array(self, name: str, host: np.ndarray, dtype) -> wp.array:
        """``host`` (n, ...) written into the first n rows of a device buffer kept across rounds (grown by a
        quarter when too small; rows past n are stale, the kernels launch over n): the same arrays every
        round, so the recorded launches stay valid and no Warp array is built per round (~50 us each here)."""
        n = len(host)
        buf = self._kept.get(name)
        if buf is None or buf.shape[0] < n:
            size = max(int(n * 1.25), 16)
            shape = size if wp.types.type_is_vector(dtype) or host.ndim == 1 else (size, *host.shape[1:])
            buf = self._kept[name] = wp.zeros(shape, dtype=dtype, device=self.device)
        if n:
            if self.device.is_cpu:
                buf.numpy()[:n] = host
            else:
                buf[:n].assign(wp.array(np.ascontiguousarray(host, dtype=np.int32), dtype=dtype, device="cpu"))
        return buf

    def _edges_of_degree(self, sk, owner, start, size, degree):
        """Unprotected edges (m, 2) in exactly ``degree`` tets, and those tets (m, degree), from the sorted
        edge keys ``sk`` and their tets ``owner``."""
        first = start[size == degree]
        first = first[~_member(self._protected_edges, sk[first])]
        key = sk[first]
        edges = np.stack([key // self._base, key % self._base], axis=1)
        return edges, np.stack([owner[first + j] for j in range(degree)], axis=1).reshape(-1, degree)

    def _face_keys_of(self, ids: np.ndarray):
        """The keys of the four faces of tets ``ids`` and their owners."""
        t = self.tets[ids]
        return (np.concatenate([face_keys(t[:, _ORIENTED_FACE[i]]) for i in range(4)]) if len(ids) else np.zeros(0, np.int64),
                np.tile(ids, 4))

    def _edge_keys_of(self, ids: np.ndarray):
        """The keys of the six edges of tets ``ids`` and their owners."""
        t = self.tets[ids]
        return _edge_keys(t[:, _EDGES[:, 0]].ravel(), t[:, _EDGES[:, 1]].ravel(), self._base), np.repeat(ids, 6)

    @staticmethod
    def _merged(keys, owner, changed, k, keys_of):
        """The sorted (keys, owner) with the entries of tets ``changed`` and of ids >= k (dropped) replaced by
        the current keys of ``changed``."""
        stale = np.zeros(max(int(owner.max()) + 1 if len(owner) else 0, k) + 1, bool)
        stale[changed] = True
        stale[k:] = True
        keep = ~stale[owner]
        new_keys, new_owner = keys_of(changed)
        keys = np.concatenate([keys[keep], new_keys])
        owner = np.concatenate([owner[keep], new_owner])
        order = np.argsort(keys, kind="stable")  # a sorted run and a short tail: a merge
        return keys[order], owner[order]

    def _has_face(self, keys: np.ndarray) -> np.ndarray:
        return _member(self._face_keys, keys)

    def _has_edge(self, keys: np.ndarray) -> np.ndarray:
        return _member(self._edge_keys_sorted, keys)

    # ------------------------------------------------------------------ the new tets of marked flips
    def _new23(self, ids: np.ndarray):
        """(old (m, 2), new (m, 3, 4), new edge keys) of the 2-3 flips of face_pairs[ids]."""
        old = self.face_pairs[ids]
        t0, t1 = self.tets[old[:, 0]], self.tets[old[:, 1]]
        r = np.arange(len(ids))
        i0 = np.argmin((t0[:, :, None] == t1[:, None, :]).any(2), axis=1)
        i1 = np.argmin((t1[:, :, None] == t0[:, None, :]).any(2), axis=1)
        f = t0[r[:, None], _ORIENTED_FACE[i0]]
        d, e = t0[r, i0], t1[r, i1]
        new = np.stack([np.stack([f[:, a], f[:, b], e, d], 1) for a, b in ((0, 1), (1, 2), (2, 0))], axis=1)
        return old, new, _edge_keys(d, e, self._base)

    def _new_removal(self, n: int, ids: np.ndarray, choice: np.ndarray, p: np.ndarray, open_ring: bool = False):
        """(old (m, n), new (m, 2(s-2), 4), key, ok) of the edge removals of removals[n][ids] onto the fans
        ``choice`` (kernels.remesh3d.mark_edge_removals, the same ring walk), s the
        ring's size (n closed, n + 1 open). ``ok``: the ring is closed (open), the fan's new edges (its
        diagonals; closed n = 3: its face; open: also the chord) are not in the mesh yet, and an open one is
        flat enough at ``p`` (BOUNDARY_FLATNESS); ``key``: a new edge or face of it, to keep two flips of a
        batch from making the same."""
        if open_ring:
            return self._new_open_removal(n, ids, choice, p)
        edges, edge_tets = self.removals[n]
        old = edge_tets[ids]
        u, w = edges[ids, 0], edges[ids, 1]
        m = len(ids)
        r = np.arange(m)
        pairs = np.stack([self.tets[old[:, j]][(self.tets[old[:, j]] != u[:, None]) & (self.tets[old[:, j]] != w[:, None])]
                          .reshape(-1, 2) for j in range(n)], axis=1) if m else np.zeros((0, n, 2), np.int64)
        ring = np.zeros((m, n), np.int64)
        ring[:, 0], ring[:, 1] = pairs[:, 0, 0], pairs[:, 0, 1]
        used = np.zeros((m, n), bool)
        used[:, 0] = True
        ok = np.ones(m, bool)
        for step in range(2, n):
            prev = ring[:, step - 1]
            has = (pairs == prev[:, None, None]).any(2) & ~used
            ok &= has.sum(1) == 1
            nxt = np.argmax(has, axis=1)
            used[r, nxt] = True
            pr = pairs[r, nxt]
            ring[:, step] = np.where(pr[:, 0] == prev, pr[:, 1], pr[:, 0])
        last = pairs[r, np.argmin(used, axis=1)]
        ok &= (used.sum(1) == n - 1) & (np.sort(last, 1) == np.sort(ring[:, [0, n - 1]], 1)).all(1)
        srt = np.sort(ring, 1)
        ok &= (srt[:, 1:] != srt[:, :-1]).all(1)
        even = _parity_even(self.tets[old[:, 0]], np.stack([ring[:, 0], ring[:, 1], w, u], 1))
        top, bottom = np.where(even, u, w), np.where(even, w, u)
        fan = ring[r[:, None], (choice[:, None] + np.arange(n)) % n]  # the ring from the fan's apex
        new = []
        for j in range(1, n - 1):
            a, b, c = fan[:, 0], fan[:, j], fan[:, j + 1]
            new += [np.stack([a, b, c, top], 1), np.stack([b, a, c, bottom], 1)]
        new = np.stack(new, axis=1) if m else np.zeros((0, 2 * (n - 2), 4), np.int64)
        if n == 3:
            key = face_keys(fan)
            ok &= ~self._has_face(key)
        else:
            diagonals = [_edge_keys(fan[:, 0], fan[:, j], self._base) for j in range(2, n - 1)]
            for d in diagonals:
                ok &= ~self._has_edge(d)
            key = diagonals[0]
        return old, new, key, ok

    def _new_open_removal(self, n: int, ids: np.ndarray, choice: np.ndarray, p: np.ndarray):
        edges, edge_tets = self.removals[n]
        old = edge_tets[ids]
        u, w = edges[ids, 0], edges[ids, 1]
        m = len(ids)
        r = np.arange(m)
        size = n + 1
        pairs = np.stack([self.tets[old[:, j]][(self.tets[old[:, j]] != u[:, None]) & (self.tets[old[:, j]] != w[:, None])]
                          .reshape(-1, 2) for j in range(n)], axis=1) if m else np.zeros((0, n, 2), np.int64)
        flat = pairs.reshape(m, 2 * n)
        seen = (flat[:, :, None] == flat[:, None, :]).sum(2)  # occurrences of each entry
        ok = (seen == 1).sum(1) == 2  # exactly two ends
        r0 = flat[r, np.argmax(seen == 1, axis=1)]  # the first end in edge_tets order, as on the device
        ring = np.zeros((m, size), np.int64)
        ring[:, 0] = r0
        used = np.zeros((m, n), bool)
        first = np.zeros(m, np.int64)
        for step in range(1, size):
            prev = ring[:, step - 1]
            has = (pairs == prev[:, None, None]).any(2) & ~used
            ok &= has.sum(1) == 1
            nxt = np.argmax(has, axis=1)
            if step == 1:
                first = nxt
            used[r, nxt] = True
            pr = pairs[r, nxt]
            ring[:, step] = np.where(pr[:, 0] == prev, pr[:, 1], pr[:, 0])
        srt = np.sort(ring, 1)
        ok &= (srt[:, 1:] != srt[:, :-1]).all(1)
        first_tets = self.tets[old[r, first]]
        even = _parity_even(first_tets, np.stack([ring[:, 0], ring[:, 1], w, u], 1))
        top, bottom = np.where(even, u, w), np.where(even, w, u)
        old_c = np.abs(_six_volumes(p, self.tets[old].reshape(-1, 4))).reshape(m, n).sum(1)
        bulge = _six_volumes(p, np.stack([u, w, ring[:, 0], ring[:, n]], 1))
        ok &= np.abs(bulge) <= BOUNDARY_FLATNESS * old_c
        fan = ring[r[:, None], (choice[:, None] + np.arange(size)) % size]
        new = []
        for j in range(1, size - 1):
            a, b, c = fan[:, 0], fan[:, j], fan[:, j + 1]
            new += [np.stack([a, b, c, top], 1), np.stack([b, a, c, bottom], 1)]
        new = np.stack(new, axis=1) if m else np.zeros((0, 2 * (size - 2), 4), np.int64)
        chord = _edge_keys(ring[:, 0], ring[:, n], self._base)
        ok &= ~self._has_edge(chord)
        for j in range(2, size - 1):
            ok &= ~self._has_edge(_edge_keys(fan[:, 0], fan[:, j], self._base))
        return old, new, chord, ok

    # ------------------------------------------------------------------ one pass
    def _launch(self, kernel, dim: int, inputs: list, outputs: list) -> None:
        """wp.launch with its arguments packed once per (kernel, arguments), as remesh.Remesher does: the same
        kernels on the same arrays every round and substep."""
        key = (kernel, *inputs, *outputs)  # arrays by identity, numbers by value
        cmd = self._launches.get(key)
        if cmd is None:
            if len(self._launches) > 64:  # a caller passing fresh position arrays each call: keep the cache small
                self._launches.clear()
            cmd = self._launches[key] = wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=self.device, record_cmd=True)
        cmd.set_dim(dim)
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
        """The kernels' FlipRound for these positions and the current buffers, one object per combination (so
        that _launch's recorded launches are found again)."""
        looking = int(ahead is not x)
        quality_ahead = self._quality_ahead if looking else self._quality
        key = (x, ahead, self._quality, quality_ahead, self._tets_dev, self.flip_quality, self.flip_hysteresis)
        r = self._rounds.get(key)
        if r is None:
            if len(self._rounds) > 16:  # fresh position arrays each call: keep the cache small
                self._rounds.clear()
            r = self._rounds[key] = kr3.FlipRound()
            r.x, r.ahead, r.looking, r.tets = x, ahead, looking, self._tets_dev
            r.quality, r.quality_ahead = self._quality, quality_ahead
            r.flip_quality, r.flip_hysteresis = self.flip_quality, self.flip_hysteresis
        return r

    def _mark(self, kernel, x, ahead, dim, topology, name):
        """Launches a marking kernel over ``dim`` candidates; the host copies of its outputs."""
        bufs = self._buffers.get(name)
        if bufs is None or bufs[0].shape[0] < dim:
            size = max(int(dim * 1.25), 16)
            bufs = self._buffers[name] = (wp.zeros(size, dtype=float, device=self.device),
                                          wp.zeros(size, dtype=wp.int32, device=self.device),
                                          wp.zeros(size, dtype=wp.int32, device=self.device))
        outs = [bufs[0]] + (list(bufs[1:]) if kernel is not kr3.mark_face_flips else [])
        if dim:
            self._launch(kernel, dim, [self._round(x, ahead), *topology], outs)
            return bufs[0].numpy()[:dim], bufs[1].numpy()[:dim], bufs[2].numpy()[:dim]
        return np.zeros(0, np.float32), np.zeros(0, np.int32), np.zeros(0, np.int32)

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
        p = p_ahead = None
        counts = {"23": 0, **{n: 0 for n in RING_SIZES}, **{-n: 0 for n in OPEN_RING_SIZES}}
        rounds = 0
        while rounds < self.max_rounds:
            rounds += 1
            self._qualities(x, ahead)
            g23 = self._mark(kr3.mark_face_flips, x, ahead, len(self.face_pairs), [self._pairs_dev], "23")[0]
            gr, cr, opened = self._mark(kr3.mark_edge_removals, x, ahead, len(self.ring_edges), list(self._ring_dev), "rings")
            marked = {"23": np.flatnonzero(g23 > 0.0)}
            hit = np.flatnonzero(gr > 0.0)
            for n in RING_SIZES:
                marked[n] = hit[(self.ring_degree[hit] == n) & (opened[hit] == 0)]
            for n in OPEN_RING_SIZES:
                marked[-n] = hit[(self.ring_degree[hit] == n) & (opened[hit] != 0)]
            if not any(m.size for m in marked.values()):
                break
            if p is None:
                p = x.numpy().astype(np.float64)
                p_ahead = p if ahead is x else ahead.numpy().astype(np.float64)
            kinds = {}
            for kind, m in marked.items():
                if m.size == 0:
                    continue
                if kind == "23":
                    old, new, key = self._new23(m)
                    ok = ~self._has_edge(key)
                    gain = g23[m]
                else:
                    old, new, key, ok = self._new_removal(abs(kind), self.ring_index[m], cr[m], p, open_ring=kind < 0)
                    gain = gr[m]
                ok &= self._positive(p, p_ahead, new)
                kinds[kind] = (old[ok], new[ok], gain[ok], key[ok])
            chosen = dict(zip(kinds, self._select(list(kinds.values()))))
            if not any(c.size for c in chosen.values()):
                break
            groups = [(kinds[kind][0][c], kinds[kind][1][c]) for kind, c in chosen.items()]
            source, rest, fraction, changed = self._apply(p, groups, source, rest, fraction)
            for kind, c in chosen.items():
                counts[kind] += len(c)
            self._build(changed)
        return TetRemeshResult(counts["23"], counts[3], sum(counts[n] for n in RING_SIZES[1:]),
                               sum(counts[-n] for n in OPEN_RING_SIZES), self.tets.astype(np.int32),
                               source, rest, fraction, rounds, (time.perf_counter() - t_start) * 1e3)

    def _positive(self, p, p_ahead, new):
        """Whether every new tet of each flip is positive by the exact orient3d (now, and ahead)."""
        if len(new) == 0:
            return np.zeros(0, bool)
        t = new.reshape(-1, 4)
        s = orient3d_np(p[t[:, 0]], p[t[:, 1]], p[t[:, 2]], p[t[:, 3]]) > 0
        if p_ahead is not p:
            s &= orient3d_np(p_ahead[t[:, 0]], p_ahead[t[:, 1]], p_ahead[t[:, 2]], p_ahead[t[:, 3]]) > 0
        return s.reshape(new.shape[0], new.shape[1]).all(1)

    def _select(self, kinds):
        """Greedy set of flips sharing no tet and creating no edge or face twice, by gain descending (ties: by
        kind, then position), in parallel rounds as the 2D remesher's ``_select`` (same result as one by one).
        ``kinds``: per flip kind (old tets (m, w), new tets, gains, new edge or face keys)."""
        sizes = [len(kind[2]) for kind in kinds]
        m = sum(sizes)
        k = len(self.tets)
        width = max(kind[0].shape[1] for kind in kinds)
        slots = np.full((m, width), k, np.int64)  # slot k: padding
        at = 0
        for (old, _, _, _), n in zip(kinds, sizes):
            if n:
                slots[at : at + n, : old.shape[1]] = old
            at += n
        gain = np.concatenate([kind[2] for kind in kinds]).astype(np.float64)
        order = np.lexsort((np.arange(m), -gain))
        rank = np.empty(m, np.int64)
        rank[order] = np.arange(m)
        alive = np.ones(m, bool)
        # two flips making the same new edge or face (possible only in a folded mesh): the best ranked wins
        at = 0
        for kind, n in zip(kinds, sizes):
            keys, r = kind[3], rank[at : at + n]
            ko = np.lexsort((r, keys))
            if n > 1:
                alive[at + ko[1:]] &= keys[ko[1:]] != keys[ko[:-1]]
            at += n
        chosen = np.zeros(m, bool)
        big = np.iinfo(np.int64).max
        best = np.full(k + 1, big, np.int64)
        used = np.zeros(k + 1, bool)
        while alive.any():
            idx = np.flatnonzero(alive)
            s = slots[idx]
            best[s.ravel()] = big
            np.minimum.at(best, s.ravel(), np.repeat(rank[idx], width))
            best[k] = big
            win = idx[((best[s] == rank[idx][:, None]) | (s == k)).all(1)]
            chosen[win] = True
            used[slots[win].ravel()] = True
            used[k] = False
            alive &= ~used[slots].any(1)
        bounds = np.cumsum([0] + sizes)
        return [np.flatnonzero(chosen[lo:hi]) for lo, hi in zip(bounds[:-1], bounds[1:])]

    def _apply(self, p, groups, source, rest, fraction):
        """Writes the chosen flips (per kind: old tet ids, new tets) into self.tets by the slot rule of the
        module docstring; returns the carried source ids, rest values and fractions, and the ids rewritten."""
        groups = [(o, n) for o, n in groups if len(o)]
        old_ids = np.concatenate([o.ravel() for o, _ in groups])
        new_tets = np.concatenate([n.reshape(-1, 4) for _, n in groups])
        # rest: each flip's total, shared in proportion to the new tets' volumes now (float64), then capped
        shares, fracs = [], []
        for o, n in groups:
            c = np.maximum(_six_volumes(p, n.reshape(-1, 4)).reshape(n.shape[0], n.shape[1]), 0.0)
            total = rest[o].sum(1)
            csum = c.sum(1, keepdims=True)
            w = np.where(csum > 0.0, c / np.where(csum > 0.0, csum, 1.0), 1.0 / n.shape[1])
            share = total[:, None] * w
            frac = np.repeat(fraction[o].mean(1), n.shape[1]).reshape(share.shape)
            with np.errstate(divide="ignore", invalid="ignore"):
                cap = np.where(frac > 0.0, 0.5 * c / frac, np.inf)
            shares.append(np.minimum(share, cap).ravel())
            fracs.append(frac.ravel())
        new_rest = np.concatenate(shares)
        new_frac = np.concatenate(fracs)
        k = len(self.tets)
        free = np.sort(old_ids)
        n_new = len(new_tets)
        slots = free[:n_new] if n_new <= len(free) else np.concatenate([free, np.arange(k, k + n_new - len(free))])
        spare = free[n_new:]
        k_new = k + n_new - len(free)
        grow = max(k_new - k, 0)
        tets = np.concatenate([self.tets, np.zeros((grow, 4), np.int64)])
        src = np.concatenate([source, np.full(grow, -1, np.int64)])
        rst = np.concatenate([rest, np.zeros(grow)])
        frc = np.concatenate([fraction, np.zeros(grow)])
        tets[slots], src[slots], rst[slots], frc[slots] = new_tets, -1, new_rest, new_frac
        holes = spare[spare < k_new]
        if len(spare):
            # the spare slots below k_new take the live tets at k_new and above (the largest spare slots are
            # above every slot a new tet took, so none of those moves)
            movers = np.setdiff1d(np.arange(k_new, k), spare)
            tets[holes], src[holes], rst[holes], frc[holes] = tets[movers], src[movers], rst[movers], frc[movers]
        self.tets = tets[:k_new]
        return src[:k_new], rst[:k_new], frc[:k_new], np.concatenate([slots, holes])


def apply_tet_remesh(air, result: TetRemeshResult, num_particles: int) -> None:
    """Rewrites the model's air constraint set after a pass (host and device copies): elements, rest, c_min,
    and the coloring, recolored only where tets are new (the others keep their color and particles). Device
    arrays are reallocated when the tet count changed (the solver must then be told: topology_changed)."""
    colors = np.where(result.source >= 0, air.colors[np.maximum(result.source, 0)], 0).astype(np.int32)
    colors, num_colors = recolor_changed(result.tets, colors, result.changed, num_particles)
    set_air_tets(air, result.tets, result.rest, result.fraction, colors)


def set_air_tets(air, tets: np.ndarray, rest: np.ndarray, fraction: np.ndarray, colors: np.ndarray) -> None:
    """Puts tets (with their rest values, minimum fractions and colors) into the air set, in place where the
    count is unchanged, else in fresh device arrays."""
    dev = air.rest.device
    tets = np.ascontiguousarray(tets, dtype=np.int32)
    k = len(tets)
    order, offsets = color_groups(colors, int(colors.max()) + 1 if k else 0)
    c_min = (np.asarray(fraction, np.float64) * rest).astype(np.float32)
    host = {"elements_wp": (tets, wp.vec4i), "rest": (np.asarray(rest, np.float32), wp.float32),
            "c_min": (c_min, wp.float32), "order": (order.astype(np.int32), wp.int32)}
    resized = k != air.count
    for name, (values, dtype) in host.items():
        if resized:
            setattr(air, name, wp.array(values, dtype=dtype, device=dev))
        else:
            upload(getattr(air, name), values)
    if resized:
        air.natural = wp.array(np.arange(k, dtype=np.int32), device=dev)
    air.elements = tets
    air.min_fraction = np.asarray(fraction, np.float64)
    air.colors = np.asarray(colors, np.int32)
    air.offsets = [int(o) for o in offsets]
