"""Reading small device arrays back without stalling the device: pinned host buffers filled on a copy stream.

On CUDA, ``start()`` makes a copy stream wait (on the device, not the host) for the work issued so far,
enqueues the copies into pinned host buffers there and records an event; the host goes on issuing work
and reads the values with ``result()``, which waits for that event only, typically a frame later, when
the copies are long done. ``before_write()`` makes the compute stream wait (again on the device) until
the previous copies have read the arrays, so the next frame may overwrite them. On the CPU there is
nothing to overlap: ``result()`` reads the arrays themselves, in program order.
"""

from __future__ import annotations

import numpy as np
import warp as wp


class Readback:
    def __init__(self, arrays: list[wp.array], device):
        self.arrays = arrays
        self.device = wp.get_device(device)
        self.pending = False
        if self.device.is_cuda:
            self.host = [wp.empty(a.shape, dtype=a.dtype, device="cpu", pinned=True) for a in arrays]
            self.stream = wp.Stream(self.device)
            self.copied = wp.Event(self.device)

    def before_write(self) -> None:
        """The compute stream waits (on the device) for the last copies before it overwrites the arrays."""
        if self.device.is_cuda and self.pending:
            wp.get_stream(self.device).wait_event(self.copied)

    def start(self) -> None:
        """Enqueues the copies after the work issued so far; returns at once."""
        self.pending = True
        if not self.device.is_cuda:
            return
        self.stream.wait_stream(wp.get_stream(self.device))
        for host, array in zip(self.host, self.arrays):
            wp.copy(host, array, stream=self.stream)  # into pinned memory: asynchronous to the host
        self.stream.record_event(self.copied)

    def result(self) -> list[np.ndarray]:
        """The arrays' values at ``start()`` (waits for the copies, not for later work)."""
        if not self.device.is_cuda:
            return [a.numpy() for a in self.arrays]
        wp.synchronize_event(self.copied)
        return [h.numpy() for h in self.host]
