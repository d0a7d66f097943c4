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


def rows_after_edits(rows: tuple[np.ndarray, np.ndarray], before: np.ndarray, after: np.ndarray, room: int):
    """incidence_rows(after, n, room) from ``rows`` = incidence_rows(before, n, room), ``before`` and ``after`` of
    one shape: only the rows of particles in an element that changed are sorted again (a flip's four vertices);
    every other row is the same codes, moved by the change of its start. Where the rows keep their total size
    (2D flips in a batch's replicas), ``rows``' codes array is rewritten in place and returned: the old rows are
    gone. None where most elements changed (a full rebuild is cheaper)."""
    start, codes = rows
    n = start.size - 1
    before, after = np.asarray(before), np.asarray(after)
    k, a = after.shape
    changed = np.unique(np.flatnonzero((before != after).ravel()) // a)  # few: no reduction over every row
    if 2 * changed.size > k:
        return None
    old_ids = before[changed].astype(np.int64).ravel()
    old_ids = old_ids[old_ids >= 0]
    new_ids = after[changed].astype(np.int64).ravel()
    used = new_ids >= 0  # the changed elements' incidences now: particle new_ids, code e * 4 + slot
    new_ids, new_codes = new_ids[used], (changed[:, None] * 4 + np.arange(a)).ravel()[used]
    width = np.diff(start).astype(np.int64)
    degree = width - room * (width > 0) + np.bincount(new_ids, minlength=n) - np.bincount(old_ids, minlength=n)
    touched = np.zeros(n, bool)
    touched[old_ids] = True
    touched[new_ids] = True
    new_start = np.zeros(n + 1, np.int32)
    np.cumsum(degree + room * (degree > 0), out=new_start[1:])
    # touched rows: their codes of unchanged elements (read before any row moves), and the changed elements'
    # incidences, sorted by (particle, code)
    ids = np.flatnonzero(touched)
    part, code = np.repeat(ids, width[ids]), codes[_concatenated_ranges(start[:-1][ids].astype(np.int64), width[ids])].astype(np.int64)
    is_changed = np.zeros(k, bool)
    is_changed[changed] = True
    stays = code >= 0
    stays[stays] = ~is_changed[code[stays] >> 2]
    key = np.concatenate((part[stays], new_ids)) * (4 * k) + np.concatenate((code[stays], new_codes))
    key.sort()
    part, code = key // (4 * k), key % (4 * k)
    # untouched rows keep their codes (padding included): those whose start moved (between a flip's vertices, as
    # a replica's rows keep their total width) move, the others stay where they are
    out = codes if new_start[-1] == start[-1] else np.full(int(new_start[-1]), -1, np.int32)
    shift = (new_start[:-1] - start[:-1]).astype(np.int64)
    moved = ((shift != 0) | (codes is not out)) & ~touched
    src = _concatenated_ranges(start[:-1][moved].astype(np.int64), width[moved])
    out[src + np.repeat(shift[moved], width[moved])] = codes[src]  # the right side is gathered before it is written
    out[_concatenated_ranges(new_start[:-1][ids].astype(np.int64), degree[ids] + room * (degree[ids] > 0))] = -1
    out[new_start[part] + (np.arange(part.size) - np.searchsorted(part, part))] = code
    return new_start, out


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
        self._elements = np.array(elements, copy=True)  # what ``host`` is of (update)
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

    def update(self, elements: np.ndarray) -> None:
        """In place; a fresh ``codes`` array (a view of the same buffer while it has room) where the number of
        incidences changed (3D flips). Where ``elements`` keeps its shape (2D flips), only the rows of the
        particles of changed elements are sorted again (rows_after_edits)."""
        elements = np.asarray(elements)
        rows = None
        if elements.ndim == 2 and self._elements.shape == elements.shape:
            rows = rows_after_edits(self.host, self._elements, elements, self.room)
        self.host = rows if rows is not None else incidence_rows(elements, self.num_particles, self.room)
        self._elements = elements.copy()  # the caller may rewrite its array in place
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
