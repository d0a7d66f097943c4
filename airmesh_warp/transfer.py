"""Host-to-device writes into arrays that already exist, without building a Warp array for each write.

Remeshing rewrites a dozen small device arrays after every round of flips, in place so that captured
graphs keep pointing at them. ``dst.assign(wp.array(host, device="cpu"))`` spends some 50 us building the
temporary Warp array each time, far more than the copy at these sizes (BENCHMARKS.md, *2D remeshing on the
host*); ``upload`` writes through the destination's own memory on the CPU, and through one pinned host
staging array per destination on a GPU. A copy from pageable memory would wait for the device's stream
before it starts (a synchronization per upload, half a dozen a flipping frame); from pinned memory it is
queued in stream order and the host goes on. The staging array is rewritten only once its last copy has
read it (an event per destination, long done by the next upload as a rule).
"""

from __future__ import annotations

import weakref

import numpy as np
import warp as wp

_staging: "weakref.WeakKeyDictionary[wp.array, tuple]" = weakref.WeakKeyDictionary()


def upload(dst: wp.array, host: np.ndarray) -> None:
    """``dst[...] = host`` in place (the same shape as ``dst.numpy()``; numpy casts the dtype), in stream
    order on a GPU: returns before the copy is done."""
    if dst.device.is_cpu:
        dst.numpy()[...] = host  # a view of dst's memory
        return
    entry = _staging.get(dst)
    if entry is None:
        entry = _staging[dst] = (wp.empty(dst.shape, dtype=dst.dtype, device="cpu", pinned=True), wp.Event(dst.device), [False])
    stage, copied, pending = entry
    if pending[0]:
        wp.synchronize_event(copied)  # the last copy out of this staging array has read it
    stage.numpy()[...] = host
    wp.copy(dst, stage)
    wp.get_stream(dst.device).record_event(copied)
    pending[0] = True
