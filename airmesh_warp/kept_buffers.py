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
        self._rows: dict = {}  # name -> the view of its first rows that rows() gave last
        self._launches: dict = {}

    def buffer(self, name: str, n: int, dtype, tail: tuple = ()):
        """(wp.array, numpy view) of at least n rows of shape ``tail`` each (a vector dtype adds its own)."""
        entry = self._buffers.get(name)
        if entry is None or entry[0].shape[0] < n:
            arr = wp.zeros((max(int(n * 1.25), 16), *tail), dtype=dtype, device=self.device)
            entry = self._buffers[name] = (arr, arr.numpy())
            self._rows.pop(name, None)  # a view rows() gave shows the old buffer: put copies it into this one
        return entry

    def put(self, name: str, host: np.ndarray, dtype, tail: tuple = ()) -> wp.array:
        """The buffer ``name`` with ``host`` in its first rows (numpy casts the dtype); nothing copied where ``host``
        is the view ``rows`` gave last for ``name`` (those rows already: a kernel's output handed on)."""
        arr, view = self.buffer(name, len(host), dtype, tail)
        if host is not self._rows.get(name):
            view[: len(host)] = host
            self._rows.pop(name, None)  # that view now shows these rows
        return arr

    def rows(self, name: str, n: int, dtype, tail: tuple = ()):
        """(wp.array, the view of its first n rows) of the buffer ``name``; put of that view copies nothing."""
        arr, view = self.buffer(name, n, dtype, tail)
        rows = self._rows[name] = view[:n]
        return arr, rows

    def run(self, kernel, dim: int, params: list) -> None:
        """wp.launch(kernel, dim, params), recorded once per set of arrays; the numbers and dim set anew only where
        they changed (each set costs a few us of Warp's packing: a round's launches are most of their cost)."""
        if dim <= 0:
            return
        key = (kernel, *(id(p) for p in params if isinstance(p, wp.array)))
        entry = self._launches.get(key)
        if entry is None:
            if len(self._launches) > 64:  # buffers replaced as they grew: let the old launches go
                self._launches.clear()
            cmd = wp.launch(kernel, dim=dim, inputs=params, device=self.device, record_cmd=True)
            numbers = [(i, p) for i, p in enumerate(params) if not isinstance(p, wp.array)]
            entry = self._launches[key] = [cmd, numbers, dim]
        else:
            cmd, numbers, last_dim = entry
            for j, (i, held) in enumerate(numbers):
                p = params[i]
                if type(p) is not type(held) or p != held:
                    cmd.set_param_at_index(i, p)
                    numbers[j] = (i, p)
            if dim != last_dim:
                cmd.set_dim(dim)
                entry[2] = dim
        cmd.launch()


class RecordedLaunches:
    """Kernel launches on ``device`` recorded once and replayed while they get the same arguments: the same array
    objects (held here, so that no other array takes their id), equal numbers and the same dim. A frame's fixed
    launches (metrics, the 2D check) then cost a replay (a few us of host time) instead of packing their
    arguments (~12-40 us each). Other arguments (structs, whose fields may change in place) are packed each time.
    Unlike KeptBuffers.run (CPU only, a record per set of arrays, for the remesher's buffers) it keeps one record
    per kernel on any device, so arrays a frame replaced (the air after flips) are let go with it."""

    def __init__(self, device):
        self.device = device
        self._recorded: dict = {}  # kernel -> (dim, arguments, wp.Launch)

    def launch(self, kernel, dim: int, inputs: list, outputs: list = ()) -> None:
        if dim <= 0:  # wp.launch would do nothing
            return
        params = (*inputs, *outputs)
        kept = self._recorded.get(kernel)
        if kept is not None and kept[0] == dim and len(kept[1]) == len(params) and all(map(_same, kept[1], params)):
            kept[2].launch()
            return
        if not all(isinstance(p, (wp.array, bool, int, float)) for p in params):
            self._recorded.pop(kernel, None)
            wp.launch(kernel, dim=dim, inputs=list(inputs), outputs=list(outputs), device=self.device)
            return
        cmd = wp.launch(kernel, dim=dim, inputs=list(inputs), outputs=list(outputs), device=self.device, record_cmd=True)
        self._recorded[kernel] = (dim, params, cmd)
        cmd.launch()


def _same(kept, given) -> bool:
    """The same array object, or a number of the same type and value."""
    if isinstance(kept, wp.array):
        return kept is given
    return type(kept) is type(given) and kept == given

