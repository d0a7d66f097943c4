"""Per-color launch ranges kept on the device, sized for growth, so that captured graphs survive remeshing.

A ``gs`` sweep on a GPU launches once per color. If each launch had the color's current size, every
recoloring (each remesh) would change the launches and force a new graph capture. Instead the color
boundaries live in a device array that the kernels read (``kernels/constraints.py``), and each color
launches at a fixed capacity with some slack: threads past the color's current count return at once.
Only when a color outgrows its capacity (or a color is added) must the graph be captured again.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .transfer import upload

# Capacity = count * SLACK + PAD (rounded up to a multiple of PAD): recoloring after a few flips moves a
# handful of constraints between colors, far less than this.
SLACK = 1.25
PAD = 64
# Incremental recoloring after flips adds a color now and then (mixer_2d: 14 -> 17 in 12 frames); each spare
# color is one more (empty) launch per sweep.
SPARE_COLORS = 4


class ColorRanges:
    """The launch layout of one colored set (constraints, or the particles of ``vgs``): ``capacity`` (each
    color's launch size), ``ranges`` (the color offsets on the device, padded to the capacity's colors) and
    ``bounds`` (a color's launch arguments)."""

    def __init__(self, offsets, count: int, device, recolored: bool = True):
        """recolored: the set is recolored while stepping (2D air under the remesher): launch with slack and
        spare colors. Otherwise each color launches at exactly its size (every spare is an empty launch)."""
        self.device = device
        self.recolored = recolored
        self.count = int(count)
        self.grown = 0  # how often a capacity had to grow (each time a graph is captured again)
        self._allocate(offsets)

    def _allocate(self, offsets) -> None:
        counts = np.diff(np.asarray(offsets, np.int64))
        if not self.recolored:
            self.capacity = [int(c) for c in counts]
        else:
            cap = np.ceil(counts * SLACK / PAD).astype(np.int64) * PAD + PAD
            self.capacity = [int(c) for c in cap] + [PAD] * (SPARE_COLORS + 2 * self.grown)
        self.ranges = wp.zeros(len(self.capacity) + 1, dtype=wp.int32, device=self.device)
        self._write(offsets)

    def bounds(self, color: int) -> tuple[int, int]:
        """(first, stop) launch arguments of a color: its host offsets where the set is never recolored (no
        device read in the kernel), else (-(color + 1), 0): the kernel reads the color's range in ``ranges``."""
        if self.recolored:
            return -(color + 1), 0
        return self._offsets[color], self._offsets[color + 1]

    def _write(self, offsets) -> None:
        self._offsets = [int(o) for o in offsets] + [self.count] * (len(self.capacity) + 1 - len(offsets))
        host = np.full(len(self.capacity) + 1, self.count, np.int32)  # colors not used now are empty
        host[: len(offsets)] = offsets
        upload(self.ranges, host)

    def update(self, offsets, count: int | None = None) -> bool:
        """Writes the new color offsets in place (``count``: the set's new size, where 3D flips changed it).
        Returns False when a capacity had to grow: launches captured before then are stale."""
        if count is not None:
            self.count = int(count)
        counts = np.diff(np.asarray(offsets, np.int64))
        fits = len(counts) <= len(self.capacity) and all(c <= cap for c, cap in zip(counts, self.capacity))
        if fits:
            self._write(offsets)
            return True
        self.grown += 1
        self._allocate(offsets)
        return False

    @property
    def launches(self) -> int:
        return len(self.capacity)
