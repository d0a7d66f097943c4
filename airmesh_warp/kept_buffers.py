"""Warp CPU buffers kept across calls, and kernel launches recorded once on them: for host code that hands a
few small arrays to a kernel many times (the 3D remesher's rounds), where building a Warp array (~5-50 us)
or packing a launch (~12 us) each call would cost more than the kernel. On the CPU a buffer is also a numpy
view of the same memory, so the host writes and reads it without copies through Warp.
"""

from __future__ import annotations

import numpy as np
import warp as wp


class KeptBuffers:
    """Named CPU buffers, grown by a quarter when too small, and recorded launches on them."""

    def __init__(self):
        self.device = wp.get_device("cpu")
        self._buffers: dict = {}  # name -> (wp.array, its numpy view)
        self._launches: dict = {}

    def buffer(self, name: str, n: int, dtype, tail: tuple = ()):
        """(wp.array, numpy view) of at least n rows of shape ``tail`` each (a vector dtype adds its own)."""
        entry = self._buffers.get(name)
        if entry is None or entry[0].shape[0] < n:
            arr = wp.zeros((max(int(n * 1.25), 16), *tail), dtype=dtype, device=self.device)
            entry = self._buffers[name] = (arr, arr.numpy())
        return entry

    def put(self, name: str, host: np.ndarray, dtype, tail: tuple = ()) -> wp.array:
        """The buffer ``name`` with ``host`` in its first rows (numpy casts the dtype)."""
        arr, view = self.buffer(name, len(host), dtype, tail)
        view[: len(host)] = host
        return arr

    def run(self, kernel, dim: int, params: list) -> None:
        """wp.launch(kernel, dim, params), recorded once per set of arrays; numbers set anew each call."""
        if dim <= 0:
            return
        key = (kernel, *(id(p) for p in params if isinstance(p, wp.array)))
        cmd = self._launches.get(key)
        if cmd is None:
            if len(self._launches) > 64:  # buffers replaced as they grew: let the old launches go
                self._launches.clear()
            cmd = self._launches[key] = wp.launch(kernel, dim=dim, inputs=params, device=self.device, record_cmd=True)
        else:
            for i, p in enumerate(params):
                if not isinstance(p, wp.array):
                    cmd.set_param_at_index(i, p)
            cmd.set_dim(dim)
        cmd.launch()
