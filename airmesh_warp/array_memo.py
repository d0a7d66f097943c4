"""Results of a deterministic function of arrays, remembered for the last few inputs.

A sweep builds the same geometry for every point that differs only in numbers (compliances, the air
minimum): its air triangulation and colorings are then computed once (geometry/triangulate.py
``air_triangles``, coloring.py ``color_constraints``). The key is a hash of the arrays' shapes, dtypes and
bytes plus the call's other arguments; the callers hand out copies of what is kept.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from typing import Callable

import numpy as np


class ArrayMemo:
    def __init__(self, size: int):
        self.size = size
        self._items: OrderedDict = OrderedDict()

    def get(self, arrays, extra: tuple, compute: Callable, keep: Callable = lambda result: True):
        """``compute()``, or what it returned before for the same ``arrays`` and ``extra``; a new result is kept
        (the oldest one dropped past ``size``) where ``keep(result)`` says so."""
        h = hashlib.sha1()
        for a in arrays:
            a = np.ascontiguousarray(a)
            h.update(f"{a.shape}{a.dtype.str}".encode())  # dtype.str: str(dtype) costs ten times as much
            h.update(a.tobytes())
        key = (h.hexdigest(), extra)
        hit = self._items.get(key)
        if hit is not None:
            self._items.move_to_end(key)
            return hit
        result = compute()
        if keep(result):
            self._items[key] = result
            if len(self._items) > self.size:
                self._items.popitem(last=False)
        return result
