"""Host-to-device writes into arrays that already exist, without building a Warp array for each write.

Remeshing rewrites a dozen small device arrays after every round of flips, in place so that captured
graphs keep pointing at them. ``dst.assign(wp.array(host, device="cpu"))`` spends some 50 us building the
temporary Warp array each time, far more than the copy at these sizes (BENCHMARKS.md, *2D remeshing on the
host*); ``upload`` writes through the destination's own memory on the CPU, and through one host staging
array per destination on a GPU. ``Packed`` lays several arrays out in one buffer, so that writing all of
them is one upload (on a GPU each upload from pageable memory waits for the device). ``new_array`` makes a
new array the same way as ``upload`` writes one: a batched sweep finalizes every point's small arrays on the
CPU before merging them.
"""

from __future__ import annotations

import weakref

import numpy as np
import warp as wp

_staging: "weakref.WeakKeyDictionary[wp.array, wp.array]" = weakref.WeakKeyDictionary()


def upload(dst: wp.array, host: np.ndarray) -> None:
    """``dst[...] = host`` in place (the same shape as ``dst.numpy()``; numpy casts the dtype)."""
    upload_rows(dst, host, dst.shape[0])


def upload_rows(dst: wp.array, host: np.ndarray, rows: int) -> None:
    """``dst[:rows] = host`` in place (``host``: the shape of ``dst.numpy()[:rows]``), e.g. a frame's substeps of
    an array sized for more; no Warp array is built for the slice or the host data."""
    if dst.device.is_cpu:
        dst.numpy()[:rows] = host  # a view of dst's memory
        return
    stage = _staging.get(dst)
    if stage is None:
        # pageable, not pinned: the copy has read it when wp.copy returns, so the next upload may rewrite it
        stage = _staging[dst] = wp.empty(dst.shape, dtype=dst.dtype, device="cpu")
    stage.numpy()[:rows] = host
    wp.copy(dst, stage, count=rows * (dst.size // dst.shape[0]) if dst.shape[0] else 0)


def new_array(host: np.ndarray, dtype, device) -> wp.array:
    """``wp.array(host, dtype=dtype, device=device)``, a copy of the same values; on the CPU an empty array
    written through its own memory, which skips most of wp.array's checks of the input (a third of the time)."""
    device = wp.get_device(device)
    if not device.is_cpu:
        return wp.array(host, dtype=dtype, device=device)
    host = np.asarray(host)
    shape = host.shape[: host.ndim - len(getattr(dtype, "_shape_", ()))]  # a vector dtype takes the last axis
    out = wp.empty(shape, dtype=dtype, device=device)
    out.numpy()[...] = host
    return out


def _words(dtype) -> int:
    """4-byte words of one element of ``dtype`` (a 4-byte scalar or a vector of them)."""
    words, rem = divmod(wp.types.type_size_in_bytes(dtype), 4)
    assert rem == 0 and wp.types.type_size_in_bytes(getattr(dtype, "_wp_scalar_type_", dtype)) == 4, dtype
    return words


class Packed:
    """Device arrays of 4-byte scalars or vectors of them, laid out one after another in one int32 buffer
    with room for ``capacity[name]`` elements each: ``write`` fills them all with one copy, and ``views[name]``
    is part ``name``'s first ``len(values)`` elements (its count, separate from its capacity). A part that
    outgrows its capacity reallocates the buffer (by a quarter more): its arrays are then new ones, as they are
    where a count changed (``generation`` tells which buffer they view)."""

    def __init__(self, dtypes: dict, capacity: dict, device, staged: bool | None = None):
        """``staged``: write through a host staging array and one copy (default: off the CPU; tests set it on
        the CPU, where the buffer's own memory is written otherwise)."""
        self.dtypes, self.device = dict(dtypes), wp.get_device(device)
        self.staged = not self.device.is_cpu if staged is None else staged
        self.generation = 0
        self._allocate({name: int(capacity[name]) for name in self.dtypes})

    def _allocate(self, capacity: dict) -> None:
        self.capacity, self.offsets, at = capacity, {}, 0
        for name, dtype in self.dtypes.items():
            self.offsets[name] = at
            at += _words(dtype) * capacity[name]
        self.buffer = wp.zeros(max(at, 1), dtype=wp.int32, device=self.device)
        # the host side of the one copy: a staging array, or the buffer's own memory on the CPU
        self._stage = wp.empty(self.buffer.shape, dtype=wp.int32, device="cpu") if self.staged else self.buffer
        self._host = self._stage.numpy()
        self.views: dict = {}
        self.generation += 1

    def host(self, name: str) -> np.ndarray:
        """Part ``name``'s values as last written, on the host (on the CPU the buffer itself): no read back."""
        dtype, at, w = self.dtypes[name], self.offsets[name], _words(self.dtypes[name])
        n = self.views[name].shape[0]
        values = self._host[at : at + w * n].view(wp.dtype_to_numpy(getattr(dtype, "_wp_scalar_type_", dtype)))
        return values.reshape(n, w) if w > 1 else values

    def _view(self, name: str, count: int) -> wp.array:
        # built from the pointer (a few us; slicing, reshaping and viewing a Warp array take ten times that),
        # holding the buffer as Warp's own views do
        view = wp.array(ptr=self.buffer.ptr + 4 * self.offsets[name], dtype=self.dtypes[name], shape=(count,), device=self.device)
        view._ref = self.buffer
        return view

    def write(self, values: dict) -> None:
        """Every part set to its host values (numpy casts them to the part's dtype), in one copy."""
        assert values.keys() == self.dtypes.keys()
        counts = {name: len(v) for name, v in values.items()}
        if any(counts[name] > self.capacity[name] for name in counts):
            self._allocate({name: max(self.capacity[name], int(counts[name] * 1.25) + 16) for name in counts})
        end = 0
        for name, v in values.items():
            dtype, at, w = self.dtypes[name], self.offsets[name], _words(self.dtypes[name])
            scalar = getattr(dtype, "_wp_scalar_type_", dtype)
            host = self._host[at : at + w * counts[name]].view(wp.dtype_to_numpy(scalar))
            host[...] = np.asarray(v).reshape(-1)
            end = max(end, at + w * counts[name])
            old = self.views.get(name)
            if old is None or old.shape[0] != counts[name]:
                self.views[name] = self._view(name, counts[name])
        if self.staged and end:
            wp.copy(self.buffer, self._stage, count=end)  # pageable: read when wp.copy returns, as upload's
