"""Per-color launch ranges kept on the device, sized for growth, so that captured graphs survive remeshing.

A ``gs`` sweep on a GPU launches once per color. If each launch had the color's current size, every
recoloring (each remesh) would change the launches and force a new graph capture. Instead the color
boundaries live in a device array that the kernels read (``kernels/constraints.py``), and each color
launches at a fixed capacity with some slack: threads past the color's current count return at once.
Only when a color outgrows its capacity (or a color is added) must the graph be captured again.

``ranges`` holds each color's ``(start, end)`` pair. A ``slotted`` layout (the device flips of 2D air,
device_flips.py) gives each color its own block of ``capacity`` slots in ``slots``: a kernel that recolors a
constraint empties its old slot (-1, which the constraint kernels skip) and appends it to its new color's
block by raising that color's end; ``pos`` is each constraint's slot, ``limits`` each block's end; ``order``
is the set's color-sorted ids on the device (the set's own ``order`` array is this one: the solver points it
here), written with the slots in one upload, as are the incidence rows of ``rows`` (the device flips rewrite
both, and the host lays both out again after them).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .transfer import Packed, upload

# Capacity = (count * SLACK + PAD) * 2^(times grown) (rounded up to a multiple of PAD): recoloring after a few flips moves a
# handful of constraints between colors, far less than this.
SLACK = 1.25
PAD = 64
# Incremental recoloring after flips adds a color now and then (mixer_2d: 14 -> 17 in 12 frames); each spare
# color is one more (empty) launch per sweep.
SPARE_COLORS = 4
# The device flips (a slotted layout) need fewer: a flip takes a new color only where every color is taken
# around it, and the host's layout once a frame turns a used spare into a color and adds spares again.
SLOTTED_SPARE_COLORS = 2


class ColorRanges:
    """The launch layout of one colored set (constraints, or the particles of ``vgs``): ``capacity`` (each
    color's launch size), ``ranges`` (the color offsets on the device, padded to the capacity's colors) and
    ``bounds`` (a color's launch arguments)."""

    def __init__(self, offsets, count: int, device, recolored: bool = True, order=None, group_of=None, rows=None):
        """recolored: the set is recolored while stepping (2D air under the remesher): launch with slack and
        spare colors. Otherwise each color launches at exactly its size (every spare is an empty launch).
        order (the set's color-sorted ids, host): lay the colors out in slots (implies recolored).
        group_of (slotted only: each constraint's group, the replicas of a batch): every color gets a block of
        slots per group, block ``color * groups + group`` (a thread block per replica, block_solver.py).
        rows (slotted only: an Incidence made with ``on_layout``): its device rows, written with the slots."""
        self.device = device
        self.rows = rows
        self.slotted = order is not None
        self.recolored = recolored or self.slotted
        self.count = int(count)
        self.group_of = None if group_of is None else np.asarray(group_of, np.int64)
        self.groups = 1 if group_of is None else int(self.group_of.max(initial=0)) + 1
        if group_of is not None:  # groups are id-contiguous (a batch's replicas): each group's first id, then the count
            assert np.all(np.diff(self.group_of) >= 0), "a slotted layout's groups must be id-contiguous"
            self._group_starts = np.searchsorted(self.group_of, np.arange(self.groups + 1))
        self.grown = 0  # how often a capacity had to grow (each time a graph is captured again)
        self.shared = None  # a Packed that holds ``ranges`` (share)
        self._allocate(offsets, order)

    def _unit_counts(self, offsets, order) -> np.ndarray:
        """Constraints per color, or with groups per (color, group) block, color-major."""
        counts = np.diff(np.asarray(offsets, np.int64))
        if self.groups == 1:
            return counts
        # a color lists its ids ascending and groups are id-contiguous: its count per group by bisection
        order, bounds = np.asarray(order), np.asarray(offsets, np.int64)
        per_group = np.empty((counts.size, self.groups), np.int64)
        for c in range(counts.size):
            per_group[c] = np.diff(np.searchsorted(order[bounds[c] : bounds[c + 1]], self._group_starts))
        return per_group.ravel()

    def _allocate(self, offsets, order=None) -> None:
        counts = self._unit_counts(offsets, order) if self.slotted else np.diff(np.asarray(offsets, np.int64))
        if not self.recolored:
            self.capacity = [int(c) for c in counts]
        else:
            room = 2**self.grown  # each growth doubles the room: a frame rerun until it fits ends
            cap = np.ceil(counts * SLACK * room / PAD).astype(np.int64) * PAD + PAD * room
            spares = SLOTTED_SPARE_COLORS if self.slotted else SPARE_COLORS
            self.capacity = [int(c) for c in cap] + [PAD * room] * ((spares + 2 * self.grown) * self.groups)
        if self.slotted:
            self.base = np.concatenate(([0], np.cumsum(self.capacity))).astype(np.int64)
            self.limits = wp.array(self.base[1:].astype(np.int32), dtype=wp.int32, device=self.device)
            # slots, pos, ranges and the order are rewritten together: one buffer, one upload (_write)
            sizes = {"slots": int(self.base[-1]), "pos": max(self.count, 1), "ranges": 2 * len(self.capacity), "order": self.count}
            if self.rows is not None:
                sizes.update(rows_start=len(self.rows.host[0]), rows_codes=len(self.rows.host[1]))
            self._packed = Packed(dict.fromkeys(sizes, wp.int32), sizes, self.device)
        elif self.shared is None:
            self.ranges = wp.zeros(2 * len(self.capacity), dtype=wp.int32, device=self.device)
        self._write(offsets, order)

    def share(self, packed: Packed) -> None:
        """The ranges (not slotted) from now on part ``ranges`` of ``packed``, put there by each write for the
        packed's owner to upload with its other parts (the 3D air's buffer: Solver.topology_changed); nothing
        where they are there already."""
        assert not self.slotted
        if self.shared is packed:
            return
        self.shared = packed
        self._write(self._offsets)

    def take_views(self) -> None:
        """``ranges`` as the shared packed's view now (after a write that may have moved the buffer)."""
        self.ranges = self.shared.views["ranges"]

    def bounds(self, color: int) -> tuple[int, int]:
        """(first, stop) launch arguments of a color: its host offsets where the set is never recolored (no
        device read in the kernel), else (-(color + 1), 0): the kernel reads the color's range in ``ranges``."""
        if self.recolored:
            return -(color + 1), 0
        return self._offsets[color], self._offsets[color + 1]

    def _write(self, offsets, order=None, used=None) -> None:
        """``used``: _unit_counts(offsets, order) where the caller has it."""
        self._offsets = [int(o) for o in offsets] + [self.count] * (len(self.capacity) + 1 - len(offsets))
        bounds = np.asarray(self._offsets, np.int64)
        if self.slotted:
            # block u (a color, or a color's group): slots base[u] .. base[u] + its count, the rest of it empty;
            # the color-sorted order lists a color's groups one after another (ids ascending, groups id-contiguous)
            counts = np.zeros(len(self.capacity), np.int64)
            used = self._unit_counts(offsets, order) if used is None else used
            counts[: used.size] = used
            starts = np.concatenate(([0], np.cumsum(counts)))[:-1]
            first = np.repeat(self.base[:-1] - starts, counts) + np.arange(self.count)
            slots = np.full(int(self.base[-1]), -1, np.int32)
            slots[first] = order
            pos = np.zeros(max(self.count, 1), np.int32)
            pos[np.asarray(order, np.int64)] = first
            pairs = np.stack([self.base[:-1], self.base[:-1] + counts], axis=1)
            values = {"slots": slots, "pos": pos, "ranges": pairs.ravel(), "order": order}
            if self.rows is not None:
                values.update(rows_start=self.rows.host[0], rows_codes=self.rows.host[1])
            self._packed.write(values)
            self.slots, self.pos, self.ranges, self.order = (self._packed.views[name] for name in ("slots", "pos", "ranges", "order"))
            if self.rows is not None:
                self.rows.start, self.rows.codes = self._packed.views["rows_start"], self._packed.views["rows_codes"]
        elif self.shared is not None:
            self.shared.put({"ranges": np.stack([bounds[:-1], bounds[1:]], axis=1).ravel()})
            self.take_views()
        else:
            upload(self.ranges, np.stack([bounds[:-1], bounds[1:]], axis=1).astype(np.int32).ravel())

    @property
    def launch_count(self) -> int:
        """The size of one launch over the whole layout (the CPU's single ordered launch)."""
        return int(self.base[-1]) if self.slotted else self.count

    def update(self, offsets, count: int | None = None, order=None) -> bool:
        """Writes the new color offsets in place (``count``: the set's new size, where 3D flips changed it;
        ``order``: the color-sorted ids, for a slotted layout). Returns False when a capacity had to grow:
        launches captured before then are stale."""
        if count is not None:
            self.count = int(count)
        counts = self._unit_counts(offsets, order) if self.slotted else np.diff(np.asarray(offsets, np.int64))
        # at once, not block by block (a batch's slotted layout has a block per color and replica)
        fits = len(counts) <= len(self.capacity) and bool(np.all(np.asarray(counts) <= np.asarray(self.capacity[: len(counts)])))
        if self.slotted and self.rows is not None:  # rows of another length (not after 2D flips): a new buffer
            fits = fits and all(len(h) <= self._packed.capacity[name] for h, name in zip(self.rows.host, ("rows_start", "rows_codes")))
        if fits:
            self._write(offsets, order, counts if self.slotted else None)
            return True
        self.grown += 1
        self._allocate(offsets, order)
        return False

    def grow(self, offsets, order=None) -> None:
        """More room in every color (a slotted block filled up between two layouts); captured launches are stale."""
        self.grown += 1
        self._allocate(offsets, order)

    @property
    def launches(self) -> int:
        """The colors (launches per sweep); with groups, ``capacity`` has a block per color and group."""
        return len(self.capacity) // self.groups
