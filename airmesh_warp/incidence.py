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
    a = elements.shape[1]
    degree = np.bincount(part, minlength=num_particles)
    codes = ((at // a) * 4 + at % a).astype(np.int32)
    start = np.zeros(num_particles + 1, np.int32)
    if room == 0:
        np.cumsum(degree, out=start[1:])
        return start, codes
    width = degree + np.where(degree > 0, room, 0)
    np.cumsum(width, out=start[1:])
    padded = np.full(int(start[-1]), -1, np.int32)
    first = np.cumsum(degree) - degree
    padded[np.repeat(start[:-1].astype(np.int64), degree) + np.arange(part.size) - np.repeat(first, degree)] = codes
    return start, padded


class Incidence:
    """incidence_rows on the device (``start``, ``codes``: views of one buffer, written with one upload) and on
    the host (``host``); ``update`` rewrites them in place (same sizes after edge flips), so captured graphs
    keep pointing at them. ``on_layout``: the device rows are written by a slotted launch layout with its slots
    (launch_ranges.ColorRanges ``rows``, the device flips' layout), after each ``update``; here only the host's."""

    def __init__(self, elements: np.ndarray, num_particles: int, device, room: int = 0, on_layout: bool = False):
        self.num_particles = num_particles
        self.room = room
        self.on_layout = on_layout
        self.host = start, codes = incidence_rows(elements, num_particles, room)
        self.start = self.codes = None
        if not on_layout:
            self._packed = Packed({"start": wp.int32, "codes": wp.int32}, {"start": len(start), "codes": len(codes)}, device)
            self._write()

    def _write(self) -> None:
        start, codes = self.host
        self._packed.write({"start": start, "codes": codes})
        self.start, self.codes = self._packed.views["start"], self._packed.views["codes"]

    def update(self, elements: np.ndarray) -> None:
        """In place; a fresh ``codes`` array (a view of the same buffer while it has room) where the number of
        incidences changed (3D flips)."""
        self.host = incidence_rows(elements, self.num_particles, self.room)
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
