"""Sorted (key, owner) entries kept as a base plus a small delta, for the 3D remesher's adjacency
(``remesh3d_adjacency.py``): a round deletes and inserts a few entries without copying the others.

The entries, as one sorted list, are the base's live entries (sorted by key; ``alive`` marks those not deleted)
merged with the delta's (sorted by key, inserted since the base was built): within one key the base's entries
come first in their order, then the delta's in the order they were inserted. That is the order an edit of one
sorted list gives (new entries after the kept ones of equal key, in their own order), which fixes the flips the
remesher makes. The delta is merged into the base when it (with the base's deleted entries) outgrows a
fraction of the base, so lookups stay a search of the base and one of a short list.
"""

from __future__ import annotations

import numpy as np


def stable_argsort(keys: np.ndarray, bound: int) -> np.ndarray:
    """np.argsort(keys, kind="stable") for keys in [0, bound), faster (the stable sort is 4x a quicksort
    here): a sort of key * n + index where that fits in int64, else a quicksort with the pairs of equal keys
    put back in order (a run of three equal keys takes the stable sort)."""
    n = len(keys)
    if n < 2:
        return np.arange(n)
    if bound * n < 1 << 62:
        return np.sort(keys * n + np.arange(n)) % n
    order = np.argsort(keys)
    same = keys[order[1:]] == keys[order[:-1]]
    if not same.any():
        return order
    if (same[1:] & same[:-1]).any():
        return np.argsort(keys, kind="stable")
    i = np.flatnonzero(same & (order[1:] < order[:-1]))
    order[i], order[i + 1] = order[i + 1], order[i].copy()
    return order


def ranges(lo: np.ndarray, size: np.ndarray) -> np.ndarray:
    """The positions lo[i] .. lo[i] + size[i] - 1 of every i, in order."""
    total = int(size.sum())
    if len(size) == 0 or total == 0:
        return np.zeros(0, np.int64)
    if size.max() == 1:
        return lo[size == 1]
    return np.repeat(lo - (np.cumsum(size) - size), size) + np.arange(total)


def find(keys, owner, alive, query_keys, query_owner) -> np.ndarray:
    """Where each (key, owner) of the queries is among the live entries of the sorted (keys, owner) (-1: not
    there): every entry of the query's key run compared at once (runs are short: the tets around an edge; a
    walk along them costs a numpy step per entry). ``alive``: None where every entry is live."""
    found = np.full(len(query_keys), -1, np.int64)
    if len(keys) == 0 or len(query_keys) == 0:
        return found
    lo = np.searchsorted(keys, query_keys, side="left")
    size = np.searchsorted(keys, query_keys, side="right") - lo
    at = ranges(lo, size)
    which = np.repeat(np.arange(len(query_keys)), size)
    hit = owner[at] == query_owner[which]
    if alive is not None:
        hit &= alive[at]
    found[which[hit]] = at[hit]
    return found


def insert_sorted(keys, columns, new_keys, new_columns):
    """The sorted ``keys`` (with their ``columns``) and the sorted ``new_keys`` (with theirs) as one sorted
    list, each new row after the rows of its key: (keys, *columns, where each new row went)."""
    at = np.searchsorted(keys, new_keys, side="right") + np.arange(len(new_keys))
    old = np.ones(len(keys) + len(new_keys), bool)
    old[at] = False
    out = []
    for a, b in zip([keys, *columns], [new_keys, *new_columns]):
        c = np.empty((len(old), *a.shape[1:]), a.dtype)
        c[old], c[at] = a, b
        out.append(c)
    return (*out, at)


def merged(keys, owner, new_keys, new_owner, bound: int):
    """The sorted (keys, owner) with the entries (new_keys, new_owner) put in, each after the entries of its key
    and in the order given."""
    order = stable_argsort(new_keys, bound)
    return insert_sorted(keys, [owner], new_keys[order], [new_owner[order]])[:2]


class SortedEntries:
    """Sorted (key, owner) entries with keys in [0, ``bound``), edited in place of a copy (module docstring)."""

    # the delta and the base's deleted entries together may reach this fraction of the base before a merge
    merge_fraction = 0.125

    def __init__(self, keys: np.ndarray, owner: np.ndarray, bound: int):
        """``keys`` sorted; within one key, ``owner`` in the order the entries count as."""
        self.bound = bound
        self._reset(keys, owner)

    def _reset(self, keys, owner) -> None:
        self.base_keys, self.base_owner = keys, owner
        self.keys_dev = None  # a Warp array whose first len(base_keys) values are base_keys (set by its maker)
        self.alive = None  # None: every base entry is live
        self.dead = 0
        self.delta_keys, self.delta_owner = keys[:0], owner[:0]

    def __len__(self) -> int:
        return len(self.base_keys) - self.dead + len(self.delta_keys)

    def arrays(self):
        """(keys, owner): every live entry in order, as one sorted list (merges the delta into the base)."""
        self.merge()
        return self.base_keys, self.base_owner

    def parts(self):
        """(keys, owner, dead): the base's entries then the delta's, not merged, and which of them are deleted
        (None: none). Within one key they come in the sorted list's order (the base's, then the delta's), so
        that a stable sort of them by key is that list (what a large round's re-sort needs: no merge first)."""
        dead = None if self.alive is None else ~self.alive
        if len(self.delta_keys) == 0:
            return self.base_keys, self.base_owner, dead
        keys = np.concatenate([self.base_keys, self.delta_keys])
        owner = np.concatenate([self.base_owner, self.delta_owner])
        if dead is not None:
            dead = np.concatenate([dead, np.zeros(len(self.delta_keys), bool)])
        return keys, owner, dead

    def merge(self) -> None:
        """The delta merged into the base: the base's live entries, each delta entry after those of its key."""
        if self.dead == 0 and len(self.delta_keys) == 0:
            return
        keys, owner = self.base_keys, self.base_owner
        if self.alive is not None:
            keys, owner = keys[self.alive], owner[self.alive]
        self._reset(*insert_sorted(keys, [owner], self.delta_keys, [self.delta_owner])[:2])

    def edit(self, old_keys, old_owner, new_keys, new_owner) -> None:
        """Deletes the entries (old_keys, old_owner), every one of them live, and inserts (new_keys, new_owner),
        each after the live entries of its key and in the order given."""
        if len(old_keys):
            in_delta = find(self.delta_keys, self.delta_owner, None, old_keys, old_owner)
            rest = in_delta < 0
            in_base = find(self.base_keys, self.base_owner, self.alive, old_keys[rest], old_owner[rest])
            if (in_base < 0).any():
                raise RuntimeError("3D remesher: an entry to delete is not in the adjacency")
            if len(in_base):
                if self.alive is None:
                    self.alive = np.ones(len(self.base_keys), bool)
                self.alive[in_base] = False
                self.dead += len(in_base)
            kept = np.ones(len(self.delta_keys), bool)
            kept[in_delta[~rest]] = False
            dk, do = self.delta_keys[kept], self.delta_owner[kept]
        else:
            dk, do = self.delta_keys, self.delta_owner
        self.delta_keys, self.delta_owner = merged(dk, do, new_keys, new_owner, self.bound)
        if len(self.delta_keys) + self.dead > self.merge_fraction * len(self.base_keys):
            self.merge()

    def runs(self, query: np.ndarray):
        """The runs of the sorted unique keys ``query``: (start, size, keys, owner), the live entries of
        query[i] being keys[start[i] : start[i] + size[i]] (all equal to query[i]) and their owners, in order."""
        lo = np.searchsorted(self.base_keys, query, side="left")
        base_at = ranges(lo, np.searchsorted(self.base_keys, query, side="right") - lo)
        if self.alive is not None:
            base_at = base_at[self.alive[base_at]]
        lo = np.searchsorted(self.delta_keys, query, side="left")
        delta_at = ranges(lo, np.searchsorted(self.delta_keys, query, side="right") - lo)
        keys = np.concatenate([self.base_keys[base_at], self.delta_keys[delta_at]])
        owner = np.concatenate([self.base_owner[base_at], self.delta_owner[delta_at]])
        if len(delta_at) and len(base_at):
            order = np.argsort(keys, kind="stable")  # a key's base entries before its delta ones
            keys, owner = keys[order], owner[order]
        start = np.searchsorted(keys, query, side="left")
        return start, np.searchsorted(keys, query, side="right") - start, keys, owner

    def has(self, query: np.ndarray) -> np.ndarray:
        """Whether each of ``query`` (any order) has a live entry."""
        if len(query) == 0:
            return np.zeros(0, bool)
        found = np.zeros(len(query), bool)
        if len(self.delta_keys):
            pos = np.minimum(np.searchsorted(self.delta_keys, query), len(self.delta_keys) - 1)
            found = self.delta_keys[pos] == query
        if len(self.base_keys) == 0:
            return found
        if len(query) > 256 and not (query[1:] >= query[:-1]).all():
            order = np.argsort(query)  # sorted searches walk the base in order (2x faster)
            q = query[order]
        else:
            order, q = None, query
        lo = np.searchsorted(self.base_keys, q, side="left")
        if self.alive is None:
            in_base = self.base_keys[np.minimum(lo, len(self.base_keys) - 1)] == q
        else:
            size = np.searchsorted(self.base_keys, q, side="right") - lo
            live = self.alive[ranges(lo, size)]
            in_base = np.zeros(len(q), bool)
            if len(live):
                which = np.repeat(np.arange(len(q)), size)
                in_base[which[live]] = True
        if order is not None:
            out = np.empty(len(q), bool)
            out[order] = in_base
            in_base = out
        return found | in_base
