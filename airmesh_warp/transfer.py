"""Host-to-device writes into arrays that already exist, without building a Warp array for each write.

Remeshing rewrites a dozen small device arrays after every round of flips, in place so that captured
graphs keep pointing at them. ``dst.assign(wp.array(host, device="cpu"))`` spends some 50 us building the
temporary Warp array each time, far more than the copy at these sizes (BENCHMARKS.md, *2D remeshing on the
host*); ``upload`` writes through the destination's own memory on the CPU, and through one host staging
array per destination on a GPU.
"""

from __future__ import annotations

import weakref

import numpy as np
import warp as wp

_staging: "weakref.WeakKeyDictionary[wp.array, wp.array]" = weakref.WeakKeyDictionary()


def upload(dst: wp.array, host: np.ndarray) -> None:
    """``dst[...] = host`` in place (the same shape as ``dst.numpy()``; numpy casts the dtype)."""
    if dst.device.is_cpu:
        dst.numpy()[...] = host  # a view of dst's memory
        return
    stage = _staging.get(dst)
    if stage is None:
        # pageable, not pinned: the copy has read it when wp.copy returns, so the next upload may rewrite it
        stage = _staging[dst] = wp.empty(dst.shape, dtype=dst.dtype, device="cpu")
    stage.numpy()[...] = host
    wp.copy(dst, stage)
