"""Host-to-device writes into arrays that already exist, without building a Warp array for each write.

Remeshing rewrites a dozen small device arrays after every round of flips, in place so that captured
graphs keep pointing at them. ``dst.assign(wp.array(host, device="cpu"))`` spends some 50 us building the
temporary Warp array each time, far more than the copy at these sizes (BENCHMARKS.md, *2D remeshing on the
host*); ``upload`` writes through the destination's own memory on the CPU, and through one host staging
array per destination on a GPU. ``new_array`` makes a new array the same way: a batched sweep finalizes
every point's small arrays on the CPU before merging them.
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
