"""The 3D remesher's candidate lists (``remesh3d_adjacency.py``: the faces for 2-3 flips, the edges for their
removal) and their marks, kept as a base plus a small delta as ``remesh3d_entries.SortedEntries`` keeps the
sorted entries: a round replaces the candidates of the faces and edges it touched without copying the others.

A list is sorted by key, one candidate a key (a folded face's several pairs share one, and are replaced
together). Its rows: the base's live rows (``alive``: not replaced since the base was built), then the
delta's, numbered 0..len(base)-1 and len(base) on (an index into both). The marks (the marking kernels'
outputs) are columns like the others, zero for a row put in until the remesher marks it.
"""

from __future__ import annotations

import numpy as np

from .remesh3d_entries import stable_argsort


def gather(base: np.ndarray, delta: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The rows ``at`` of base and delta numbered one after the other (np.take: rows, several times faster than
    a fancy index here)."""
    n = len(base)
    if len(delta) == 0 or len(at) == 0 or at.max() < n:
        return np.take(base, at, axis=0)
    out = np.empty((len(at), *base.shape[1:]), base.dtype)
    in_delta = at >= n
    out[~in_delta] = np.take(base, at[~in_delta], axis=0)
    out[in_delta] = np.take(delta, at[in_delta] - n, axis=0)
    return out


class Candidates:
    """A sorted candidate list with payload ``columns`` and marks, edited as a base plus a delta (module
    docstring)."""

    # the delta and the base's replaced rows together may reach this fraction of the base before a merge
    merge_fraction = 1.0 / 16.0

    def __init__(self, keys: np.ndarray, columns: list, bound: int):
        self.bound = bound
        self._reset(keys, list(columns), [])

    def _reset(self, keys, columns, marks) -> None:
        self.base_keys, self.base, self.base_marks = keys, columns, marks
        self.alive = None  # None: every base row is live
        self.dead = 0
        self.delta_keys = keys[:0]
        self.delta = [c[:0] for c in columns]
        self.delta_marks = [m[:0] for m in marks]

    def __len__(self) -> int:
        return len(self.base_keys) - self.dead + len(self.delta_keys)

    def set_marks(self, marks: list) -> None:
        """The marks of every row (after merge: the base alone)."""
        self.merge()
        self.base_marks = marks
        self.delta_marks = [m[:0] for m in marks]

    def arrays(self):
        """(keys, columns, marks) of every live row, in key order (merges the delta into the base)."""
        self.merge()
        return self.base_keys, self.base, self.base_marks

    def merge(self) -> np.ndarray:
        """The delta merged into the base; returns where each delta row went."""
        at = np.zeros(0, np.int64)
        if self.dead == 0 and len(self.delta_keys) == 0:
            return at
        keep = self.alive
        keys = self.base_keys if keep is None else self.base_keys[keep]
        at = np.searchsorted(keys, self.delta_keys, side="right") + np.arange(len(self.delta_keys))
        from_base = np.ones(len(keys) + len(at), bool)
        from_base[at] = False

        def merged(b, d):
            out = np.empty((len(from_base), *b.shape[1:]), b.dtype)
            out[from_base] = b if keep is None else b[keep]
            out[at] = d
            return out
        self._reset(merged(self.base_keys, self.delta_keys), [merged(b, d) for b, d in zip(self.base, self.delta)],
                    [merged(b, d) for b, d in zip(self.base_marks, self.delta_marks)])
        return at

    def replace(self, gone: np.ndarray, keys: np.ndarray, columns: list) -> np.ndarray:
        """Every row whose key is in the sorted unique ``gone`` goes; the rows (keys, columns) come in, marks 0.
        Returns the rows they are now."""
        lo = np.searchsorted(self.base_keys, gone, side="left")
        size = np.searchsorted(self.base_keys, gone, side="right") - lo
        at = np.repeat(lo - (np.cumsum(size) - size), size) + np.arange(int(size.sum()))
        if len(at):
            if self.alive is None:
                self.alive = np.ones(len(self.base_keys), bool)
            at = at[self.alive[at]]
            self.alive[at] = False
            self.dead += len(at)
        if len(self.delta_keys):
            pos = np.minimum(np.searchsorted(gone, self.delta_keys), max(len(gone) - 1, 0))
            kept = gone[pos] != self.delta_keys if len(gone) else np.ones(len(self.delta_keys), bool)
        else:
            kept = np.zeros(0, bool)
        both = np.concatenate([self.delta_keys[kept], keys])
        order = stable_argsort(both, self.bound)
        n_kept = int(kept.sum())
        self.delta_keys = both[order]
        self.delta = [np.take(np.concatenate([d[kept], c]), order, axis=0) for d, c in zip(self.delta, columns)]
        self.delta_marks = [np.take(np.concatenate([m[kept], np.zeros((len(keys), *m.shape[1:]), m.dtype)]), order, axis=0)
                            for m in self.delta_marks]
        rank = np.empty(len(order), np.int64)
        rank[order] = np.arange(len(order))
        new = rank[n_kept:]  # the delta rows of the new candidates
        if len(self.delta_keys) + self.dead > self.merge_fraction * len(self.base_keys):
            return self.merge()[new]
        return len(self.base_keys) + new

    def take(self, column: int, at: np.ndarray) -> np.ndarray:
        return gather(self.base[column], self.delta[column], at)

    def take_mark(self, column: int, at: np.ndarray) -> np.ndarray:
        return gather(self.base_marks[column], self.delta_marks[column], at)

    def put_marks(self, at: np.ndarray, values: list) -> None:
        """The marks of the rows ``at`` (new rows: in the delta, or in the base after a merge)."""
        n = len(self.base_keys)
        in_delta = at >= n
        for b, d, v in zip(self.base_marks, self.delta_marks, values):
            b[at[~in_delta]] = v[~in_delta]
            d[at[in_delta] - n] = v[in_delta]

    def marked(self, column: int = 0) -> np.ndarray:
        """The live rows whose mark ``column`` (a gain) is positive, in key order."""
        base = np.flatnonzero(self.base_marks[column] > 0.0)
        if self.alive is not None:
            base = base[self.alive[base]]
        delta = np.flatnonzero(self.delta_marks[column] > 0.0)
        if len(delta) == 0:
            return base
        rows = np.concatenate([base, len(self.base_keys) + delta])
        if len(base) == 0:
            return rows
        keys = np.concatenate([self.base_keys[base], self.delta_keys[delta]])
        return rows[np.argsort(keys, kind="stable")]
