"""Which constraints each particle takes part in, as compressed rows (CSR) on the device.

Kernels that run one thread per particle and gather from its constraints (the contact friction, the
particle-colored solver) read them instead of scattering with atomics: their sums are then the same on
every run and device. Row i is ``codes[start[i]:start[i+1]]``, each code ``e * 4 + slot``: constraint e,
particle i at position ``slot`` of it, constraint ids ascending within a row. Rows built with ``room``
end in that many free slots (code -1) each, for the device flips of 2D air (device_flips.py), which rewrite
rows in place.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .coloring import color_constraints, color_groups, sorted_incidences
from .transfer import Packed


def incidence_rows(elements: np.ndarray, num_particles: int, room: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(start (n+1,) int32, codes (m,) int32) of the (k, a) particle ids ``elements`` (entries < 0 ignored);
    ``room``: free slots (-1) at the end of every row of a particle that has a constraint."""
    elements = np.asarray(elements, dtype=np.int64)
    if elements.ndim == 1:
        elements = elements.reshape(-1, 1)
    part, at = sorted_incidences(elements)
    k, a = elements.shape
    # the code e * 4 + slot of each flat position e * a + slot, by lookup (no division per incidence)
    codes = (np.arange(k, dtype=np.int32)[:, None] * 4 + np.arange(a, dtype=np.int32)).ravel()[at]
    degree = np.bincount(part, minlength=num_particles)
    start = np.zeros(num_particles + 1, np.int32)
    if room == 0:
        np.cumsum(degree, out=start[1:])
        return start, codes
    used = degree > 0
    np.cumsum(degree + room * used, out=start[1:])
    padded = np.full(int(start[-1]), -1, np.int32)
    # sorted incidence i lands at start[p] + (i - first incidence of p) = i + room * (rows used before p's)
    padded[np.arange(part.size) + room * (np.cumsum(used) - used)[part]] = codes
    return start, padded


def _concatenated_ranges(first: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """first[0] .. first[0]+sizes[0]-1, first[1] .. : the ranges one after another."""
    total = int(sizes.sum())
    return np.arange(total, dtype=np.int64) + np.repeat(first - (np.cumsum(sizes) - sizes), sizes)


def rows_in_spans(rows: tuple[np.ndarray, np.ndarray], elements: np.ndarray, spans: np.ndarray, room: int):
    """incidence_rows(elements, n, room) where only the groups ``spans`` changed since ``rows`` was made:
    (g, 4) rows (first element, stop, first particle, stop) of groups whose elements use their own particles
    only (a batch's replicas: flips never join two). Only those groups are sorted again, all in one pass; None
    where a group's rows would change size (a particle no longer in use, or one more), which only a full
    rebuild handles."""
    start, codes = rows
    spans = np.asarray(spans, np.int64).reshape(-1, 4)
    e0, e1, p0, p1 = spans.T
    counts, parts = e1 - e0, p1 - p0
    first_element, first_particle = np.cumsum(counts) - counts, np.cumsum(parts) - parts
    sub = np.asarray(elements)[_concatenated_ranges(e0, counts)]
    # each group's particles numbered from its place in the concatenation (padding < 0 stays < 0)
    shift = np.repeat(p0 - first_particle, counts).astype(sub.dtype)[:, None]
    local = sub - shift if sub.size == 0 or sub.min() >= 0 else np.where(sub >= 0, sub - shift, -1)
    sub_start, sub_codes = incidence_rows(local, int(parts.sum()), room)
    width = sub_start[first_particle + parts] - sub_start[first_particle]
    if not np.array_equal(width, start[p1] - start[p0]):
        return None
    new_start, new_codes = start.copy(), codes.copy()
    new_start[_concatenated_ranges(p0, parts)] = sub_start[:-1] + np.repeat(start[p0] - sub_start[first_particle], parts).astype(np.int32)
    # a group's codes e * 4 + slot name its elements from its place in the concatenation: each moves to e0's
    moved = np.repeat((4 * (e0 - first_element)).astype(np.int32), width)
    new_codes[_concatenated_ranges(start[p0].astype(np.int64), width)] = np.where(sub_codes >= 0, sub_codes + moved, -1)
    return new_start, new_codes


class Incidence:
    """incidence_rows on the device (``start``, ``codes``: views of one buffer, written with one upload) and on
    the host (``host``); ``update`` rewrites them in place (same sizes after edge flips), so captured graphs
    keep pointing at them. ``on_layout``: the device rows are written by a slotted launch layout with its slots
    (launch_ranges.ColorRanges ``rows``, the device flips' layout), after each ``update``; here only the host's.
    ``share``: they are parts of another buffer, uploaded by its owner."""

    def __init__(self, elements: np.ndarray, num_particles: int, device, room: int = 0, on_layout: bool = False):
        self.num_particles = num_particles
        self.room = room
        self.on_layout = on_layout
        self.host = start, codes = incidence_rows(elements, num_particles, room)
        self.start = self.codes = None
        self.shared = None  # a Packed of another owner that holds the rows (share)
        if not on_layout:
            self._packed = Packed({"rows_start": wp.int32, "rows_codes": wp.int32}, {"rows_start": len(start), "rows_codes": len(codes)}, device)
            self._write()

    def share(self, packed: Packed) -> None:
        """The device rows from now on parts ``rows_start`` and ``rows_codes`` of ``packed``, put there by each
        update for the packed's owner to upload with its other parts (the 3D air's buffer: the rows go up with
        the tets, Solver.topology_changed); nothing where they are there already."""
        assert not self.on_layout
        if self.shared is packed:
            return
        self.shared = self._packed = packed
        self._write()

    def take_views(self) -> None:
        """``start`` and ``codes`` as the packed's views now (after a write that may have moved the buffer)."""
        self.start, self.codes = self._packed.views["rows_start"], self._packed.views["rows_codes"]

    def _write(self) -> None:
        start, codes = self.host
        values = {"rows_start": start, "rows_codes": codes}
        if self.shared is not None:
            self.shared.put(values)
        else:
            self._packed.write(values)
        self.take_views()

    def update(self, elements: np.ndarray, spans=None) -> None:
        """In place; a fresh ``codes`` array (a view of the same buffer while it has room) where the number of
        incidences changed (3D flips). ``spans``: only these groups' elements changed (rows_in_spans; a batch's
        replicas that flipped), the rest keep their rows."""
        # a few groups are cheaper to sort again than the whole (a batch where most replicas flipped: the whole)
        spans = None if spans is None else np.asarray(spans, np.int64).reshape(-1, 4)
        few = spans is not None and 2 * int(np.sum(spans[:, 3] - spans[:, 2])) <= self.num_particles
        rows = rows_in_spans(self.host, elements, spans, self.room) if few else None
        self.host = rows if rows is not None else incidence_rows(elements, self.num_particles, self.room)
        if not self.on_layout:
            self._write()


def color_particles(rows: list[tuple[np.ndarray, np.ndarray]], moving: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Colors the moving particles so that no two of one color share a constraint (of any of ``rows``, each
    an incidence_rows pair): the particle-colored solver's batches. Returns ``(order, offsets)`` as
    coloring.color_groups does, over the moving particles only (fixed ones are never written)."""
    n = len(moving)
    ids = np.flatnonzero(moving)
    degree = np.zeros(n, np.int64)
    for start, _ in rows:
        degree += np.diff(start)
    width = max(int(degree[ids].max()) if ids.size else 0, 1)
    table = np.full((n, width), -1, np.int64)  # row i: global ids of i's constraints
    fill = np.zeros(n, np.int64)
    base = 0
    for start, codes in rows:
        count = np.diff(start)
        owner = np.repeat(np.arange(n), count)
        slot = fill[owner] + (np.arange(codes.size) - np.repeat(start[:-1], count))
        table[owner, slot] = base + codes // 4
        fill += count
        base += int(codes.max()) // 4 + 1 if codes.size else 0
    colors, num_colors = color_constraints(table[ids], max(base, 1), balance_ratio=None)
    order, offsets = color_groups(colors, num_colors)
    return ids[order].astype(np.int32), offsets
