"""Edge-flip remeshing of the 2D air mesh (host side).

The device marks flip candidates (``kernels.remesh.mark_flip_candidates``, float32); the host re-checks
the marked flips in float64, picks a set of non-conflicting flips (no two share a triangle; greedy by
gain, ties by edge id) and rewrites the two triangles of each flip in place, so triangle ids stay
stable and a solver only has to refresh the constraints listed in ``RemeshResult.changed_triangles``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .errors import InputError
from .kernels import remesh as kr
from .params import SolverSettings
from .transfer import upload

# the flip thresholds of ``airmesh run`` (declared, with why, in params.SolverSettings)
DEFAULT_FLIP_QUALITY = SolverSettings.flip_quality
DEFAULT_FLIP_HYSTERESIS = SolverSettings.flip_hysteresis
DEFAULT_MAX_ROUNDS = 16

_QUALITY_SCALE = 4.0 * np.sqrt(3.0)


@dataclass
class RemeshResult:
    flips: int  # flips applied
    changed_triangles: np.ndarray  # (m,) int64 sorted ids of triangles whose vertices changed
    rounds: int  # candidate-marking passes run (the last finds nothing unless max_rounds stopped it)
    milliseconds: float  # wall time of the remesh call
    min_quality: float  # min triangle quality after remeshing (inf for an empty mesh; nan when not measured)
    flip_pairs: np.ndarray = field(default_factory=lambda: np.empty((0, 2), np.int64))  # (flips, 2) t0, t1 per flip, in order


def _quality64(p1, p2, p3):
    """triangle_quality in float64 on (n, 2) arrays."""
    e1 = p2 - p1
    e2 = p3 - p2
    e3 = p1 - p3
    area = 0.5 * (e1[:, 0] * (p3 - p1)[:, 1] - e1[:, 1] * (p3 - p1)[:, 0])
    l2 = (e1 * e1).sum(1) + (e2 * e2).sum(1) + (e3 * e3).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(l2 > 0.0, _QUALITY_SCALE * area / np.where(l2 > 0.0, l2, 1.0), 0.0)
    return q


def _cross64(p1, p2, p3):
    return (p2[:, 0] - p1[:, 0]) * (p3[:, 1] - p1[:, 1]) - (p2[:, 1] - p1[:, 1]) * (p3[:, 0] - p1[:, 0])


def _edge_structure(triangles: np.ndarray):
    """Unique undirected edges of a triangle soup: (edge_vertices (E,2), edge_triangles (E,2),
    tri_edges (k,3)) with edge_triangles[e, 0] holding half-edge edge_vertices[e,0] -> [e,1].
    Raises InputError for a half-edge used twice (inconsistent orientation) or an edge in > 2 triangles."""
    k = triangles.shape[0]
    src = triangles.astype(np.int64).ravel()
    dst = np.roll(triangles.astype(np.int64), -1, axis=1).ravel()
    tri = np.repeat(np.arange(k, dtype=np.int64), 3)
    n = int(triangles.max()) + 1 if k else 1
    key = np.minimum(src, dst) * n + np.maximum(src, dst)
    forward = src < dst  # the half-edge runs lo -> hi
    order = np.lexsort((~forward, key))  # per key: forward half-edge first
    skey = key[order]
    start = np.flatnonzero(np.concatenate(([True], skey[1:] != skey[:-1]))) if k else np.empty(0, np.int64)
    sizes = np.diff(np.append(start, skey.size))
    if np.any(sizes > 2):
        bad = skey[start[sizes > 2][0]]
        raise InputError(f"edge ({bad // n}, {bad % n}) is shared by more than two triangles")
    E = start.size
    h0 = order[start]
    edge_vertices = np.stack([src[h0], dst[h0]], axis=1).astype(np.int32)
    edge_triangles = np.full((E, 2), -1, np.int32)
    edge_triangles[:, 0] = tri[h0]
    two = sizes == 2
    h1 = order[start[two] + 1]
    same_dir = (src[h1] == src[h0[two]])
    if np.any(same_dir):
        bad = np.flatnonzero(two)[np.flatnonzero(same_dir)[0]]
        raise InputError(
            f"edge ({edge_vertices[bad, 0]}, {edge_vertices[bad, 1]}) is used in the same direction by two "
            "triangles (inconsistent orientation)"
        )
    edge_triangles[two, 1] = tri[h1]
    tri_edges = np.empty(3 * k, np.int64)
    eid = np.repeat(np.arange(E, dtype=np.int64), sizes)
    tri_edges[order] = eid
    return edge_vertices, edge_triangles, tri_edges.reshape(k, 3), key, n


class Remesher:
    """Edge-flip remesher of a CCW 2D triangulation whose constrained edges never flip.

    ``triangles`` (k, 3) int32 is the current topology; triangle ids stay stable (a flip rewrites its
    two triangles in place). ``triangles_device`` mirrors it on ``device`` after every ``remesh``.
    """

    def __init__(
        self,
        triangles: np.ndarray,
        constrained_edges: np.ndarray | None,
        device=None,
        flip_quality: float = DEFAULT_FLIP_QUALITY,
        flip_hysteresis: float = DEFAULT_FLIP_HYSTERESIS,
        max_rounds: int = DEFAULT_MAX_ROUNDS,
    ):
        triangles = np.asarray(triangles)
        if triangles.ndim != 2 or triangles.shape[1] != 3:
            raise InputError(f"triangles must be a (k, 3) array, got shape {triangles.shape}")
        if triangles.size and not np.issubdtype(triangles.dtype, np.integer):
            raise InputError(f"triangles must hold integer vertex ids, got dtype {triangles.dtype}")
        if triangles.size and triangles.min() < 0:
            raise InputError("triangles hold a negative vertex id")
        t = triangles.astype(np.int64)
        if np.any((t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0])):
            raise InputError("a triangle repeats a vertex")
        if max_rounds < 1:
            raise InputError(f"max_rounds must be >= 1, got {max_rounds}")
        self.device = wp.get_device(device)
        self._constrained_edges = constrained_edges
        self.flip_quality = float(flip_quality)
        self.flip_hysteresis = float(flip_hysteresis)
        self.max_rounds = int(max_rounds)
        self._ahead = None  # lookahead positions, allocated on first use
        self._stale = False  # the device mirrors lag the host topology (adopt)
        self.triangles = np.array(triangles, dtype=np.int32, copy=True, order="C")  # never alias the caller's array
        k = self.triangles.shape[0]
        self.num_triangles = k
        if k:
            ev, et, te, _, n = _edge_structure(self.triangles)
        else:
            ev, et, te, _, n = np.empty((0, 2), np.int32), np.empty((0, 2), np.int32), np.empty((0, 3), np.int64), np.empty(0, np.int64), 1
        self.edge_vertices = ev
        self.edge_triangles = et
        self.tri_edges = te
        self._key_base = max(n, 1)
        self._edge_index = None  # edge key -> id (_index), made at its first use

        self.constrained = np.zeros(ev.shape[0], bool)
        self.missing_constrained_edges = np.empty((0, 2), np.int64)
        if constrained_edges is not None and len(constrained_edges):
            ce = np.asarray(constrained_edges, dtype=np.int64).reshape(-1, 2)
            # edge_id of each, its keys made at once (a batch has thousands of constrained edges)
            lo, hi = np.minimum(ce[:, 0], ce[:, 1]), np.maximum(ce[:, 0], ce[:, 1])
            inside = (lo >= 0) & (hi < self._key_base)
            ids = self._edge_ids(np.where(inside, lo * self._key_base + hi, -1))
            self.constrained[ids[ids >= 0]] = True
            # Constrained edges that are no air-mesh edge (e.g. an object's interior edges) cannot flip anyway.
            self.missing_constrained_edges = ce[ids < 0]
        self.candidate = (et[:, 1] >= 0) & ~self.constrained

        self.triangles_device = wp.array(self.triangles, dtype=wp.vec3i, device=self.device)
        self._ev_dev = wp.array(ev, dtype=wp.vec2i, device=self.device)
        self._et_dev = wp.array(et, dtype=wp.vec2i, device=self.device)
        self._quality_dev = wp.zeros(k, dtype=float, device=self.device)
        # Buffers reused by every remesh call (it runs each substep): on a GPU each allocation, upload and
        # read-back costs far more than the marking kernel itself.
        self._candidates = candidates = np.flatnonzero(self.candidate).astype(np.int32)  # fixed: flips keep edge ids
        self._candidates_dev = wp.array(candidates, dtype=wp.int32, device=self.device)
        self._ids_dev = wp.zeros(max(candidates.size, 1), dtype=wp.int32, device=self.device)
        self._flags_dev = wp.zeros(max(candidates.size, 1), dtype=wp.int32, device=self.device)
        self._gains_dev = wp.zeros(max(candidates.size, 1), dtype=float, device=self.device)
        self._ids_host = np.zeros(max(candidates.size, 1), np.int32)
        self._launches = {}  # recorded launches (_launch)

    def set_triangles(self, triangles: np.ndarray) -> None:
        """Resets the topology to ``triangles`` over the same vertices and constrained edges (an earlier state
        of this remesher: undoes flips). Triangle ids are those of ``triangles``; edge ids may change."""
        fresh = Remesher(triangles, self._constrained_edges, self.device, self.flip_quality, self.flip_hysteresis, self.max_rounds)
        self.__dict__.update(fresh.__dict__)

    def adopt(self, triangles: np.ndarray, edge_vertices: np.ndarray, edge_triangles: np.ndarray, tri_edges: np.ndarray) -> None:
        """Takes over a topology that flips on the device reached from this one (device_flips.py: the same edge
        ids, each flip rewriting its edge in place); the device mirrors follow when the host next remeshes."""
        self._edge_index = None  # made again from the new edges where the host next needs it (a batch flips ~1,000 a frame)
        self.triangles = np.array(triangles, dtype=np.int32, copy=True)
        self.edge_vertices = np.array(edge_vertices, dtype=np.int32, copy=True)
        self.edge_triangles = np.array(edge_triangles, dtype=np.int32, copy=True)
        self.tri_edges = np.array(tri_edges, dtype=np.int64, copy=True)
        self._stale = True

    # ------------------------------------------------------------------ queries
    def edge_id(self, u: int, v: int) -> int:
        """Id of the edge u-v, or -1."""
        lo, hi = (u, v) if u < v else (v, u)
        if hi >= self._key_base or lo < 0:
            return -1
        return self._index().get(lo * self._key_base + hi, -1)

    def _edge_ids(self, keys: np.ndarray) -> np.ndarray:
        """The id of the edge of each key (lo * key_base + hi), -1 where there is none (or the key is -1), at once
        from the sorted keys of the edges (no dict: with the device flips the host rarely needs one)."""
        ev = self.edge_vertices
        edge_keys = np.minimum(ev[:, 0], ev[:, 1]).astype(np.int64) * self._key_base + np.maximum(ev[:, 0], ev[:, 1])
        by_key = np.argsort(edge_keys, kind="stable")
        at = np.minimum(np.searchsorted(edge_keys[by_key], keys), max(len(by_key) - 1, 0))
        if not len(by_key):
            return np.full(len(keys), -1, np.int64)
        found = (edge_keys[by_key[at]] == keys) & (keys >= 0)
        return np.where(found, by_key[at], -1).astype(np.int64)

    def _index(self) -> dict[int, int]:
        """Edge key (lo * key_base + hi) -> edge id, made from ``edge_vertices`` where adopt dropped it."""
        if self._edge_index is None:
            ev = self.edge_vertices
            lo = np.minimum(ev[:, 0], ev[:, 1]).astype(np.int64)
            hi = np.maximum(ev[:, 0], ev[:, 1]).astype(np.int64)
            self._edge_index = dict(zip((lo * self._key_base + hi).tolist(), range(ev.shape[0])))
        return self._edge_index

    def quality(self, positions_device: wp.array) -> wp.array:
        """Per-triangle quality on the device (the array is reused by the next call)."""
        self._check_positions(positions_device)
        if self.num_triangles:
            wp.launch(
                kr.compute_triangle_quality,
                dim=self.num_triangles,
                inputs=[positions_device, self.triangles_device],
                outputs=[self._quality_dev],
                device=self.device,
            )
        return self._quality_dev

    def min_quality(self, positions_device: wp.array) -> float:
        """Min triangle quality: device kernel, min on the host copy (measured faster than an atomic
        min kernel on the CPU device; see benchmarks/bench_remesh.py)."""
        if self.num_triangles == 0:
            return float("inf")
        return float(self.quality(positions_device).numpy().min())

    def validate(self, points2d: np.ndarray) -> list[str]:
        """validate_triangulation of the current topology, adjacency included."""
        return validate_triangulation(
            points2d,
            self.triangles,
            self.edge_vertices[self.constrained],
            adjacency=(self.edge_vertices, self.edge_triangles, self.tri_edges),
        )

    # ------------------------------------------------------------------ flips
    def _check_positions(self, positions_device):
        if not isinstance(positions_device, wp.array) or positions_device.dtype != wp.vec3:
            raise InputError("positions must be a wp.array of wp.vec3")
        if positions_device.device != self.device:
            raise InputError(f"positions live on {positions_device.device}, the remesher on {self.device}")
        if self.num_triangles and positions_device.shape[0] <= int(self.triangles.max()):
            raise InputError(
                f"positions hold {positions_device.shape[0]} particles, triangles reference {int(self.triangles.max())}"
            )
        if self._stale:  # every device use of the topology starts here
            self._sync_device()

    def _quads(self, eids: np.ndarray):
        """(a, b, c, d, t0, t1, s0, s1) of interior edges eids."""
        a = self.edge_vertices[eids, 0].astype(np.int64)
        b = self.edge_vertices[eids, 1].astype(np.int64)
        t0 = self.edge_triangles[eids, 0].astype(np.int64)
        t1 = self.edge_triangles[eids, 1].astype(np.int64)
        T0 = self.triangles[t0]
        T1 = self.triangles[t1]
        s0 = np.argmax(T0 == a[:, None], axis=1)
        s1 = np.argmax(T1 == b[:, None], axis=1)
        r = np.arange(eids.size)
        c = T0[r, (s0 + 2) % 3].astype(np.int64)
        d = T1[r, (s1 + 2) % 3].astype(np.int64)
        return a, b, c, d, t0, t1, s0, s1

    def _check64(self, p: np.ndarray, eids: np.ndarray, ahead: np.ndarray | None = None):
        """float64 legality of flipping eids: (ok mask, gain). ``ahead``: the lookahead positions (the rule of
        kernels.remesh.mark_flip_candidates: positive ahead, and pairs about to invert flip regardless)."""
        a, b, c, d, *_ = self._quads(eids)
        pa, pb, pc, pd = p[a], p[b], p[c], p[d]
        before = np.minimum(_quality64(pa, pb, pc), _quality64(pb, pa, pd))
        after = np.minimum(_quality64(pc, pa, pd), _quality64(pd, pb, pc))
        if ahead is None:
            before_ahead, after_ahead = before, after
        else:
            xa, xb, xc, xd = ahead[a], ahead[b], ahead[c], ahead[d]
            before_ahead = np.minimum(_quality64(xa, xb, xc), _quality64(xb, xa, xd))
            after_ahead = np.minimum(_quality64(xc, xa, xd), _quality64(xd, xb, xc))
        inverting = before_ahead <= 0.0
        convex = (
            (_cross64(pa, pb, pc) > 0.0)
            & (_cross64(pb, pa, pd) > 0.0)
            & (_cross64(pc, pa, pd) > 0.0)
            & (_cross64(pd, pb, pc) > 0.0)
        )
        better = inverting | (after > before * (1.0 + self.flip_hysteresis))
        ok = convex & (after > 0.0) & (after_ahead > 0.0) & better & (c != d)
        gain = np.where(inverting, after_ahead - before_ahead, after - before)
        # The new edge c-d must not exist already (only possible in a folded mesh).
        base = self._key_base
        newkey = np.minimum(c, d) * base + np.maximum(c, d)
        index = self._index()
        exists = np.fromiter((key in index for key in newkey.tolist()), bool, newkey.size)
        return ok & ~exists, gain, newkey

    def _apply(self, eids: np.ndarray):
        """Flips the non-conflicting legal edges eids (no shared triangles) in place."""
        a, b, c, d, t0, t1, s0, s1 = self._quads(eids)
        te = self.tri_edges
        e_bc = te[t0, (s0 + 1) % 3]
        e_ca = te[t0, (s0 + 2) % 3]
        e_ad = te[t1, (s1 + 1) % 3]
        e_db = te[t1, (s1 + 2) % 3]
        self.triangles[t0] = np.stack([c, a, d], axis=1)
        self.triangles[t1] = np.stack([d, b, c], axis=1)
        te[t0] = np.stack([e_ca, e_ad, eids], axis=1)
        te[t1] = np.stack([e_db, e_bc, eids], axis=1)
        et = self.edge_triangles
        # Edge a-d moves from t1 to t0, edge b-c from t0 to t1 (element-wise: two flips may share such an edge).
        col = (et[e_ad, 1] == t1).astype(np.int64)
        et[e_ad, col] = t0
        col = (et[e_bc, 1] == t0).astype(np.int64)
        et[e_bc, col] = t1
        self.edge_vertices[eids] = np.stack([d, c], axis=1)
        et[eids] = np.stack([t0, t1], axis=1)
        base = self._key_base
        old = (np.minimum(a, b) * base + np.maximum(a, b)).tolist()
        new = (np.minimum(c, d) * base + np.maximum(c, d)).tolist()
        index = self._index()
        for ko in old:
            del index[ko]
        for kn, e in zip(new, eids.tolist()):
            index[kn] = e
        return t0, t1

    def _sync_device(self):
        self._stale = False
        upload(self.triangles_device, self.triangles)
        upload(self._ev_dev, self.edge_vertices)
        upload(self._et_dev, self.edge_triangles)

    def flip_edge(self, u: int, v: int, points2d: np.ndarray) -> bool:
        """Flips edge u-v when legal (interior, unconstrained, strictly convex quad in float64);
        quality is not considered. Returns whether it flipped. For tests and tools."""
        e = self.edge_id(u, v)
        if e < 0 or not self.candidate[e]:
            return False
        p = np.asarray(points2d, dtype=np.float64)[:, :2]
        eids = np.array([e], np.int64)
        a, b, c, d, *_ = self._quads(eids)
        pa, pb, pc, pd = p[a], p[b], p[c], p[d]
        convex = (
            (_cross64(pa, pb, pc) > 0.0)
            & (_cross64(pb, pa, pd) > 0.0)
            & (_cross64(pc, pa, pd) > 0.0)
            & (_cross64(pd, pb, pc) > 0.0)
        )
        if not convex[0] or c[0] == d[0] or self.edge_id(int(c[0]), int(d[0])) >= 0:
            return False
        self._apply(eids)
        self._sync_device()
        return True

    def remesh(self, positions_device: wp.array, velocities_device: wp.array | None = None, lookahead: float = 0.0,
               measure_quality: bool = True) -> RemeshResult:
        """Flips edges until no candidate improves or max_rounds; see the module docstring. With velocities
        and ``lookahead`` [s] > 0, flips also look that far ahead at the current velocities: pairs about to
        invert are flipped, and no flip may invert by then (kernels.remesh.mark_flip_candidates).
        measure_quality=False skips the minimum quality afterwards (one read-back less; the simulation measures
        it once a frame)."""
        start = time.perf_counter()
        self._check_positions(positions_device)
        ahead_device = positions_device
        if velocities_device is not None and lookahead > 0.0:
            if self._ahead is None or self._ahead.shape != positions_device.shape:
                self._ahead = wp.zeros(positions_device.shape[0], dtype=wp.vec3, device=self.device)
            ahead_device = self._ahead
            self._launch(kr.predict_ahead, positions_device.shape[0], [positions_device, velocities_device, lookahead], [ahead_device])
        k = self.num_triangles
        pos_host = ahead_host = None  # copied to the host only once a candidate is marked
        ids, ids_dev = self._candidates, self._candidates_dev
        rounds = 0
        pairs = []
        while rounds < self.max_rounds and ids.size:
            rounds += 1
            if rounds > 1:  # whole buffers, launched over the first ids.size: the recorded launch stays valid
                self._ids_host[: ids.size] = ids
                upload(self._ids_dev, self._ids_host)
                ids_dev = self._ids_dev
            inputs = [positions_device, ahead_device, self.triangles_device, self._ev_dev, self._et_dev, ids_dev, self.flip_quality, self.flip_hysteresis]
            self._launch(kr.mark_flip_candidates, ids.size, inputs, [self._flags_dev, self._gains_dev])
            marked = ids[self._flags_dev.numpy()[: ids.size] != 0].astype(np.int64)
            if marked.size == 0:
                break
            if pos_host is None:
                pos_host = positions_device.numpy()[:, :2].astype(np.float64)
                ahead_host = None if ahead_device is positions_device else ahead_device.numpy()[:, :2].astype(np.float64)
            ok, gain, newkey = self._check64(pos_host, marked, ahead_host)
            marked, gain, newkey = marked[ok], gain[ok], newkey[ok]
            if marked.size == 0:
                break
            chosen = self._select(marked, gain, newkey)
            t0, t1 = self._apply(chosen)
            pairs.append(np.stack([t0, t1], axis=1))
            self._sync_device()
            dirty = np.zeros(self.edge_vertices.shape[0], bool)  # masks: cheaper than np.unique
            dirty[self.tri_edges[t0].ravel()] = True
            dirty[self.tri_edges[t1].ravel()] = True
            ids = np.flatnonzero(dirty & self.candidate).astype(np.int32)
        flip_pairs = np.concatenate(pairs) if pairs else np.empty((0, 2), np.int64)
        changed_mask = np.zeros(k, bool)
        changed_mask[flip_pairs.ravel()] = True
        changed_triangles = np.flatnonzero(changed_mask)
        min_q = (self.min_quality(positions_device) if k else float("inf")) if measure_quality else float("nan")
        return RemeshResult(
            flips=int(flip_pairs.shape[0]),
            changed_triangles=changed_triangles,
            rounds=rounds,
            milliseconds=(time.perf_counter() - start) * 1e3,
            min_quality=min_q,
            flip_pairs=flip_pairs,
        )

    def _launch(self, kernel, dim: int, inputs: list, outputs: list) -> None:
        """wp.launch with its arguments packed once per (kernel, arguments) and reused: a remesh launches the
        same kernels on the same arrays every substep, and packing them costs more than running them here."""
        key = (kernel, *inputs, *outputs)  # arrays by identity, numbers by value
        cmd = self._launches.get(key)
        if cmd is None:
            cmd = self._launches[key] = wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=self.device, record_cmd=True)
        cmd.set_dim(dim)
        cmd.launch()

    def _select(self, eids: np.ndarray, gain: np.ndarray, newkey: np.ndarray) -> np.ndarray:
        """Greedy maximal set of flips sharing no triangle, by gain descending then edge id ascending.
        Computed in parallel rounds (an edge wins when it ranks best at both its triangles), which gives
        exactly the sequential greedy result."""
        order = np.lexsort((eids, -gain))
        rank = np.empty(eids.size, np.int64)
        rank[order] = np.arange(eids.size)
        t0 = self.edge_triangles[eids, 0].astype(np.int64)
        t1 = self.edge_triangles[eids, 1].astype(np.int64)
        # Two flips creating the same new edge (folded mesh only): keep the best ranked.
        ko = np.lexsort((rank, newkey))
        dup = np.zeros(eids.size, bool)
        dup[ko[1:]] = newkey[ko[1:]] == newkey[ko[:-1]]
        alive = ~dup
        chosen = np.zeros(eids.size, bool)
        big = np.iinfo(np.int64).max
        best = np.full(self.num_triangles, big, np.int64)
        used = np.zeros(self.num_triangles, bool)
        while alive.any():
            idx = np.flatnonzero(alive)
            best[t0[idx]] = big
            best[t1[idx]] = big
            np.minimum.at(best, t0[idx], rank[idx])
            np.minimum.at(best, t1[idx], rank[idx])
            win = idx[(best[t0[idx]] == rank[idx]) & (best[t1[idx]] == rank[idx])]
            chosen[win] = True
            used[t0[win]] = True
            used[t1[win]] = True
            alive &= ~(used[t0] | used[t1])
        return eids[chosen]


def validate_triangulation(points2d, triangles, constrained_edges=None, adjacency=None) -> list[str]:
    """Problems of a 2D triangulation (an empty list when valid).

    Checks: vertex ids in range and distinct per triangle; every triangle CCW with positive area
    (float64); every edge used by at most two triangles, by two with opposite orientation (each
    half-edge once); constrained edges present. ``adjacency`` = (edge_vertices, edge_triangles,
    tri_edges) of a Remesher is checked against a fresh rebuild when given.
    """
    problems: list[str] = []
    p = np.asarray(points2d, dtype=np.float64)[:, :2]
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if t.size == 0:
        return problems
    if t.min() < 0 or t.max() >= p.shape[0]:
        problems.append(f"vertex ids outside [0, {p.shape[0]})")
        return problems
    rep = (t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0])
    for i in np.flatnonzero(rep)[:5]:
        problems.append(f"triangle {i} repeats a vertex: {t[i].tolist()}")
    area = _cross64(p[t[:, 0]], p[t[:, 1]], p[t[:, 2]])
    for i in np.flatnonzero(~(area > 0.0))[:5]:
        problems.append(f"triangle {i} {t[i].tolist()} is not CCW with positive area (2A = {area[i]:.3e})")
    n = p.shape[0]
    src = t.ravel()
    dst = np.roll(t, -1, axis=1).ravel()
    half = src * n + dst
    hs = np.sort(half)
    dup = hs[1:][hs[1:] == hs[:-1]]
    for h in np.unique(dup)[:5]:
        problems.append(f"half-edge {h // n}->{h % n} used by more than one triangle")
    und = np.sort(np.minimum(src, dst) * n + np.maximum(src, dst))
    start = np.flatnonzero(np.concatenate(([True], und[1:] != und[:-1])))
    sizes = np.diff(np.append(start, und.size))
    for s in start[sizes > 2][:5]:
        problems.append(f"edge {und[s] // n}-{und[s] % n} shared by {sizes[start == s][0]} triangles")
    edge_keys = und[start]
    if constrained_edges is not None and len(constrained_edges):
        ce = np.asarray(constrained_edges, dtype=np.int64).reshape(-1, 2)
        ck = np.minimum(ce[:, 0], ce[:, 1]) * n + np.maximum(ce[:, 0], ce[:, 1])
        missing = ce[~np.isin(ck, edge_keys)]
        for u, v in missing[:5]:
            problems.append(f"constrained edge {u}-{v} missing")
    if adjacency is not None and not problems:
        ev, et, te = (np.asarray(x) for x in adjacency)
        try:
            ev2, et2, te2, _, _ = _edge_structure(t.astype(np.int32))
        except InputError as exc:
            problems.append(str(exc))
            return problems
        if ev.shape != ev2.shape:
            problems.append(f"adjacency has {ev.shape[0]} edges, the triangles {ev2.shape[0]}")
            return problems
        # Each stored edge: t0 holds a->b, t1 holds b->a (or -1 on the boundary), tri_edges points back.
        ts = np.concatenate([t, t[:, :1]], axis=1)
        for col, (x, y) in ((0, (0, 1)), (1, (1, 0))):
            tt = et[:, col].astype(np.int64)
            has = tt >= 0
            tr = ts[tt[has]]
            a = ev[has, x][:, None]
            b = ev[has, y][:, None]
            ok = ((tr[:, :3] == a) & (tr[:, 1:] == b)).any(axis=1)
            for e in np.flatnonzero(has)[~ok][:5]:
                problems.append(f"edge {e} ({ev[e, 0]}, {ev[e, 1]}) does not match its triangle {et[e, col]}")
        if not problems:
            k = t.shape[0]
            tv = np.stack([t, np.roll(t, -1, axis=1)], axis=2)  # (k, 3, 2) half-edge per slot
            evs = ev[te.ravel()].reshape(k, 3, 2)
            same = ((evs == tv) | (evs == tv[:, :, ::-1])).all(axis=2)
            for i in np.flatnonzero(~same.all(axis=1))[:5]:
                problems.append(f"tri_edges of triangle {i} do not match its edges")
            mine = (et[te.ravel()] == np.repeat(np.arange(k), 3)[:, None]).any(axis=1)
            for i in np.flatnonzero(~mine.reshape(k, 3).all(axis=1))[:5]:
                problems.append(f"an edge of triangle {i} does not list the triangle")
            k1 = np.minimum(ev[:, 0], ev[:, 1]).astype(np.int64) * n + np.maximum(ev[:, 0], ev[:, 1])
            if not np.array_equal(np.sort(k1), edge_keys):
                problems.append("adjacency edge set differs from the triangles' edge set")
            interior = (et[:, 1] >= 0).sum()
            if interior != (sizes == 2).sum():
                problems.append("adjacency interior edge count differs from the triangles'")
    return problems
