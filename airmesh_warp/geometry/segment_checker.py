"""The exact 2D segment check with its broad phase and a certified filter on the device.

:class:`SegmentIntersectionChecker` gives the same pairs as ``intersections.find_segment_intersections``
for fixed segments, owners and groups, called with new positions: the device (``kernels/intersect2d.py``)
queries a refitted ``wp.Bvh`` of the segments' boxes and drops the pairs a float64 separating-axis filter
with a certified error bound proves apart; only the others (pairs that touch or nearly do) come back to the
host, whose exact predicates decide them. With the solver's device positions only the count crosses to the
host when the filter decides every pair; when some are left, those pairs and the positions (one copy) do.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..kept_buffers import RecordedLaunches
from ..kernels import intersect2d as k2
from ..readback import Readback
from .intersections import _segments_intersect
from .predicates import coordinates_safe


class SegmentIntersectionChecker:
    """``segments`` (m, 2) vertex ids, ``owner`` (m,), ``thin_owners`` (owners whose own segments are tested
    against each other where they share no vertex: strands), ``group`` (m,) in 0..groups-1 (the replicas of a
    batch: pairs only within a group; default one group). ``prefilter=False``: every box-overlapping pair goes
    to the host (the reference path of the tests)."""

    def __init__(self, segments, owner, thin_owners=(), group=None, groups: int = 1, device=None, prefilter: bool = True):
        seg = np.asarray(segments, np.int64).reshape(-1, 2)
        own = np.asarray(owner, np.int64).reshape(-1)
        self.segments = seg
        self._max_id = int(seg.max(initial=-1))
        self.groups = int(groups)
        self.group = np.zeros(len(seg), np.int64) if group is None else np.asarray(group, np.int64).reshape(-1)
        self.device = wp.get_device(device)
        self.prefilter = 1 if prefilter else 0
        d = self.device
        thin = np.zeros(int(own.max(initial=-1)) + 1, np.int32)
        thin[[t for t in thin_owners if 0 <= t < len(thin)]] = 1
        self._seg = wp.array(seg.astype(np.int32), dtype=wp.int32, device=d)
        self._owner = wp.array(own.astype(np.int32), dtype=wp.int32, device=d)
        self._thin = wp.array(np.append(thin, 0), dtype=wp.int32, device=d)
        self._group = wp.array(self.group.astype(np.int32), dtype=wp.int32, device=d)
        self._wanted = wp.ones(self.groups, dtype=wp.int32, device=d)
        self._wanted_now = np.ones(self.groups, bool)
        self.lowers = wp.empty(len(seg), dtype=wp.vec3, device=d)
        self.uppers = wp.empty(len(seg), dtype=wp.vec3, device=d)
        self.count = wp.zeros(1 + self.groups, dtype=wp.int32, device=d)  # [pairs, then a non-finite flag per group]
        self.pairs = wp.empty((1024, 2), dtype=wp.int32, device=d)
        self._read = Readback([self.count], d)
        self._started = None  # (positions, wanted groups) of a query start() issued and finish() has not read
        self.bvh = None
        self._launches = RecordedLaunches(d)  # the same two launches every frame: replayed
        self.last_undecided = 0  # pairs the filter left to the host in the last call

    def find(self, points: wp.array, wanted=None) -> np.ndarray:
        """(k, 2) int64 intersecting pairs ``(i, j)``, ``i < j``, rows sorted, among the segments of the
        ``wanted`` groups (default all). ``points``: a device ``wp.array`` of ``wp.vec3`` (float32).
        Raises ValueError where a wanted segment has a coordinate that is not finite."""
        self.start(points, wanted)
        return self.finish(wanted)

    def start(self, points: wp.array, wanted=None) -> None:
        """Issues the device part of ``find`` and the read of its count; returns at once (``finish`` reads it,
        for these groups or fewer, provided ``points`` did not change in between)."""
        d, m = self.device, len(self.segments)
        x = points if points.device == d else points.to(d)
        if self._max_id >= x.shape[0]:
            raise ValueError(f"segment vertex index out of range [0, {x.shape[0]})")
        self._started = (x, self._wanted_mask(wanted))
        if m < 2:
            return
        want = self._started[1]
        if not np.array_equal(want, self._wanted_now):
            self._wanted.assign(want.astype(np.int32))
            self._wanted_now = want
        self._read.before_write()
        self.count.zero_()
        self._launches.launch(k2.segment_boxes, m, [x, self._seg, self._group, self._wanted, self.lowers, self.uppers, self.count])
        if self.bvh is None:
            self.bvh = wp.Bvh(self.lowers, self.uppers)
        else:
            self.bvh.refit()
        self._collect(x)
        self._read.start()

    @property
    def pending(self) -> bool:
        """Whether ``start`` issued a query that ``finish`` has not read."""
        return self._started is not None

    def cancel(self) -> None:
        """Forgets the query ``start`` issued (its positions are no longer the ones to check)."""
        self._started = None

    def _wanted_mask(self, wanted) -> np.ndarray:
        if wanted is None:
            return np.ones(self.groups, bool)
        mask = np.zeros(self.groups, bool)
        mask[np.asarray(wanted, np.intp)] = True
        return mask

    def _collect(self, x: wp.array) -> None:
        inputs = [self.bvh.id, self.lowers, self.uppers, self._seg, self._owner, self._thin, x, self.prefilter, self.pairs.shape[0]]
        self._launches.launch(k2.collect_undecided_segment_pairs, len(self.segments), inputs + [self.count, self.pairs])

    def finish(self, wanted=None) -> np.ndarray:
        """The pairs of the query ``start`` issued, among the ``wanted`` groups (a subset of the started ones:
        a replica that failed since is left out, whatever its positions hold)."""
        if self._started is None:
            raise RuntimeError("SegmentIntersectionChecker.finish without start")
        (x, started), self._started = self._started, None
        want = self._wanted_mask(wanted)
        if (want & ~started).any():
            raise ValueError("finish asks for groups that start did not check")
        if len(self.segments) < 2:
            return np.zeros((0, 2), np.int64)
        count = self._read.result()[0]
        if count[1:][want].any():
            raise ValueError("points contain a non-finite coordinate")
        total = int(count[0])
        if total > self.pairs.shape[0]:  # the buffer was too small: again with room for all (exact the second time)
            self.pairs = wp.empty((total + total // 4 + 1024, 2), dtype=wp.int32, device=self.device)
            self.count.zero_()
            self._collect(x)
            total = int(self.count.numpy()[0])
        self.last_undecided = total
        if total == 0:
            return np.zeros((0, 2), np.int64)
        cand = self.pairs[:total].numpy().astype(np.int64)
        cand = cand[want[self.group[cand[:, 0]]]]
        xy = x.numpy()[:, :2].astype(np.float64)  # float32 -> float64: exact
        s, t = self.segments[cand[:, 0]], self.segments[cand[:, 1]]
        a, b, c, e = xy[s[:, 0]], xy[s[:, 1]], xy[t[:, 0]], xy[t[:, 1]]
        box = np.all((np.minimum(a, b) <= np.maximum(c, e)) & (np.minimum(c, e) <= np.maximum(a, b)), axis=1)
        hit = np.zeros(len(cand), bool)
        hit[box] = _segments_intersect(a[box], b[box], c[box], e[box], coordinates_safe(np.concatenate((a, b, c, e))))
        pairs = cand[hit]
        return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]

    def count_by_group(self, points: wp.array | None, wanted=None) -> np.ndarray:
        """(groups,) the intersecting pairs within each group (0 for the groups not wanted); ``points`` None:
        those of the query ``start`` issued."""
        pairs = self.find(points, wanted) if points is not None else self.finish(wanted)
        return np.bincount(self.group[pairs[:, 0]], minlength=self.groups) if len(pairs) else np.zeros(self.groups, np.int64)
