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
    """``wp.array(host, dtype=dtype, device=device)``, a copy of the same values; on the CPU a numpy copy that the
    Warp array views by its pointer and holds (as Warp's own views of numpy do), which skips Warp's allocation and
    its checks of the input (a third of the time: a batched sweep makes some twenty a point)."""
    device = wp.get_device(device)
    if not device.is_cpu:
        return wp.array(host, dtype=dtype, device=device)
    copy = np.array(host, dtype=wp.dtype_to_numpy(getattr(dtype, "_wp_scalar_type_", dtype)), order="C")
    shape = copy.shape[: copy.ndim - len(getattr(dtype, "_shape_", ()))]  # a vector dtype takes the last axis
    out = wp.array(ptr=copy.ctypes.data, dtype=dtype, shape=shape, device=device)
    out._ref = copy
    return out


def _words(dtype) -> int:
    """4-byte words of one element of ``dtype`` (a 4-byte scalar or a vector of them)."""
    words, rem = divmod(wp.types.type_size_in_bytes(dtype), 4)
    assert rem == 0 and wp.types.type_size_in_bytes(getattr(dtype, "_wp_scalar_type_", dtype)) == 4, dtype
    return words


class Packed:
    """Device arrays of 4-byte scalars or vectors of them, laid out one after another in one int32 buffer
    with room for ``capacity[name]`` rows each: ``write`` fills any of them with one copy, and ``views[name]``
    is part ``name``'s first ``len(values)`` rows (its count, separate from its capacity; with ``whole``, every
    row of its room: the same arrays from one write to the next, e.g. for recorded launches over the rows in
    use). A part that outgrows its capacity reallocates the buffer (by a quarter more, the other parts' rows
    copied over on the device): its arrays are then new ones, as they are where a count changed (``generation``
    tells which buffer they view)."""

    def __init__(self, dtypes: dict, capacity: dict, device, staged: bool | None = None, tails: dict | None = None,
                 whole: bool = False):
        """``staged``: write through a host staging array and one copy (default: off the CPU; tests set it on
        the CPU, where the buffer's own memory is written otherwise). ``tails``: a part's row shape where a row
        is several elements (a 2D array of rows of ``tails[name]``)."""
        self.dtypes, self.device = dict(dtypes), wp.get_device(device)
        self.tails = {name: tuple((tails or {}).get(name, ())) for name in self.dtypes}
        # per part: 4-byte words a row, the numpy scalar type, the host shape of a row (known once: put runs often)
        self._words = {name: _words(d) * int(np.prod(self.tails[name], dtype=np.int64)) for name, d in self.dtypes.items()}
        self._scalar = {name: wp.dtype_to_numpy(getattr(d, "_wp_scalar_type_", d)) for name, d in self.dtypes.items()}
        self._row_shape = {name: (*self.tails[name], _words(d)) if _words(d) > 1 else self.tails[name] for name, d in self.dtypes.items()}
        self.staged = not self.device.is_cpu if staged is None else staged
        self.whole = whole
        self.generation = 0
        self.counts = dict.fromkeys(self.dtypes, 0)
        self.buffer = None
        self._dirty: set = set()  # the parts put since the last copy
        self._allocate({name: int(capacity[name]) for name in self.dtypes})

    def _allocate(self, capacity: dict) -> None:
        """A buffer with these capacities; the rows in use of the buffer before it copied over (on the device,
        and on the host side: parts put and not yet copied go up with the next write)."""
        old, old_host, old_offsets = self.buffer, getattr(self, "_host", None), getattr(self, "offsets", None)
        self.capacity, self.offsets, at = capacity, {}, 0
        for name in self.dtypes:
            self.offsets[name] = at
            at += self._words[name] * capacity[name]
        self.buffer = wp.zeros(max(at, 1), dtype=wp.int32, device=self.device)
        # the host side of the one copy: a staging array, or the buffer's own memory on the CPU
        self._stage = wp.empty(self.buffer.shape, dtype=wp.int32, device="cpu") if self.staged else self.buffer
        self._host = self._stage.numpy()
        self.views: dict = {}
        self.generation += 1
        for name, count in self.counts.items():
            words, dst = self._words[name] * count, self.offsets[name]
            if old is not None and words:
                src = old_offsets[name]
                wp.copy(self.buffer, old, dst, src, words)  # kernels may have written the device's rows
                if self.staged:
                    self._host[dst : dst + words] = old_host[src : src + words]
            if self.whole or (old is not None and words):
                self.views[name] = self._view(name)

    def host(self, name: str) -> np.ndarray:
        """Part ``name``'s values as last written, on the host (on the CPU the buffer itself): no read back."""
        return self._host_rows(name, self.counts[name])

    def _host_rows(self, name: str, n: int) -> np.ndarray:
        at = self.offsets[name]
        return self._host[at : at + self._words[name] * n].view(self._scalar[name]).reshape(n, *self._row_shape[name])

    def _view(self, name: str) -> wp.array:
        # built from the pointer (a few us; slicing, reshaping and viewing a Warp array take ten times that),
        # holding the buffer as Warp's own views do
        rows = self.capacity[name] if self.whole else self.counts[name]
        view = wp.array(ptr=self.buffer.ptr + 4 * self.offsets[name], dtype=self.dtypes[name], shape=(rows, *self.tails[name]),
                        device=self.device)
        view._ref = self.buffer
        return view

    def put(self, values: dict) -> None:
        """Parts set to their host values (numpy casts them to the part's dtype) on the host side, for the next
        ``write`` to copy (on the CPU, unstaged, the buffer itself is written)."""
        counts = {name: len(v) for name, v in values.items()}
        if any(counts[name] > self.capacity[name] for name in counts):
            self._allocate({name: max(c, int(counts.get(name, 0) * 1.25) + 16) if counts.get(name, 0) > c else c
                            for name, c in self.capacity.items()})
        for name, v in values.items():
            count = counts[name]
            host = self._host_rows(name, count)
            host[...] = np.asarray(v).reshape(host.shape)
            self._dirty.add(name)
            changed = self.counts[name] != count
            self.counts[name] = count
            if name not in self.views or (changed and not self.whole):
                self.views[name] = self._view(name)

    def write(self, values: dict | None = None) -> None:
        """``put(values)``, then everything put since the last write copied to the device in one copy."""
        if values:
            self.put(values)
        put = [name for name in self._dirty if self.counts[name]]
        if self.staged and put:
            first = min(self.offsets[name] for name in put)
            stop = max(self.offsets[name] + self._words[name] * self.counts[name] for name in put)
            wp.copy(self.buffer, self._stage, first, first, stop - first)  # pageable: read when wp.copy returns, as upload's
        self._dirty.clear()
