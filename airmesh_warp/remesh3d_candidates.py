"""The 3D remesher's candidate lists (``remesh3d_adjacency.py``: the faces for 2-3 flips, the edges for their
removal) and their marks, kept so that a round replaces the candidates of the faces and edges it touched
without copying the others (as ``remesh3d_entries.SortedEntries`` keeps the sorted entries).

A list's rows: a base sorted by key (one candidate a key; a folded face's several pairs share one and are
replaced together), then the rows put in since, in the order they came, in spare room at the end of the same
arrays, so that a row is one index into one array. A replaced row stays where it is,
marked dead (``alive``). The marks (the marking kernels' outputs) are columns like the others, zero for a row
put in until the remesher marks it. The rows are compacted into a sorted base again when the dead and new rows
outgrow a fraction of the base, or when the whole list is wanted in key order (``arrays``); a full marking marks
the live rows where they are (``live_rows``, ``put_marks``).
"""

from __future__ import annotations

import numpy as np

from .remesh3d_entries import insert_sorted


def _grown(a: np.ndarray, n: int, size: int) -> np.ndarray:
    """``a``'s first n rows in an array of ``size`` rows (the rest zero)."""
    out = np.zeros((size, *a.shape[1:]), a.dtype)
    out[:n] = a[:n]
    return out


def _taken(a: np.ndarray, rows: np.ndarray, size: int) -> np.ndarray:
    """a's ``rows`` in an array of ``size`` rows (the rest unset: rows past those in use are never read)."""
    out = np.empty((size, *a.shape[1:]), a.dtype)
    np.take(a, rows, axis=0, out=out[: len(rows)])
    return out


def _room(n: int) -> int:
    """The rows an array of n rows in use gets (room for the new rows of the rounds before a compaction)."""
    return n + n // 8 + 16


class Candidates:
    """A candidate list with payload ``columns`` and marks, edited in place (module docstring)."""

    # the dead and new rows together may reach this fraction of the base before the rows are compacted
    merge_fraction = 0.5

    def __init__(self, keys: np.ndarray, columns: list, bound: int):
        self.bound = bound
        self._reset(keys, list(columns), [])

    def _reset(self, keys, columns, marks) -> None:
        self.keys, self.columns, self.marks = keys, columns, marks
        self.n = self.sorted = len(keys)  # rows in use; the first ``sorted`` of them sorted by key
        self.alive = None  # None: every row is live
        self.dead = 0
        # the rows (ascending) whose gain was positive when marked, those below _hits_upto (None: not known):
        # so that a round's marked() need not scan every row
        self._hits, self._hits_upto = None, 0

    def __len__(self) -> int:
        return self.n - self.dead

    def set_marks(self, marks: list) -> None:
        """The marks of every row (after compaction: the rows in key order)."""
        self.compact(with_marks=False)
        self.marks = [_grown(m, self.n, len(self.keys)) for m in marks]
        self._hits = None

    def arrays(self):
        """(keys, columns, marks) of every live row, in key order (compacts the rows)."""
        self.compact()
        return self.keys[: self.n], [c[: self.n] for c in self.columns], [m[: self.n] for m in self.marks]

    def compact(self, with_marks: bool = True):
        """The live rows in key order as a new base; returns where each row went (-1: dead), None where the rows
        were so already."""
        n = self.n
        if self.dead == 0 and self.sorted == n:
            return None
        live = np.ones(n, bool) if self.alive is None else self.alive[:n]
        rows = np.flatnonzero(live[: self.sorted])
        if self.sorted < n:  # the new rows' keys are in no particular order: sorted (stably), then put in
            later = self.sorted + np.flatnonzero(live[self.sorted :])
            later = later[np.argsort(self.keys[later], kind="stable")]  # timsort: one sorted run a round
            keys, rows, _ = insert_sorted(self.keys[rows], [rows], self.keys[later], [later])
        where = np.full(n, -1, np.int64)
        where[rows] = np.arange(len(rows))
        size = _room(len(rows))
        marks = [_taken(m, rows, size) for m in self.marks] if with_marks else []
        self._reset(_taken(self.keys, rows, size), [_taken(c, rows, size) for c in self.columns], marks)
        self.n = self.sorted = len(rows)
        return where

    def replace(self, gone: np.ndarray, keys: np.ndarray, columns: list) -> np.ndarray:
        """Every row whose key is in the sorted unique ``gone`` goes; the rows (keys, columns) come in, marks 0.
        Returns the rows they are now."""
        n, base = self.n, self.sorted
        lo = np.searchsorted(self.keys[:base], gone, side="left")
        size = np.searchsorted(self.keys[:base], gone, side="right") - lo
        at = np.repeat(lo - (np.cumsum(size) - size), size) + np.arange(int(size.sum()))
        if n > base:  # the new rows of earlier rounds
            later = self.keys[base:n]
            pos = np.minimum(np.searchsorted(gone, later), max(len(gone) - 1, 0))
            at = np.concatenate([at, base + np.flatnonzero(gone[pos] == later)]) if len(gone) else at
        if self.alive is None:
            self.alive = np.ones(len(self.keys), bool)
        at = at[self.alive[at]]
        self.alive[at] = False
        self.dead += len(at)
        m = len(keys)
        if n + m > len(self.keys):  # room for the new rows
            size = _room(n + m)
            self.keys, self.alive = _grown(self.keys, n, size), _grown(self.alive, n, size)
            self.columns = [_grown(c, n, size) for c in self.columns]
            self.marks = [_grown(c, n, size) for c in self.marks]
        self.keys[n : n + m] = keys
        self.alive[n : n + m] = True
        for c, new in zip(self.columns, columns):
            c[n : n + m] = new
        for c in self.marks:
            c[n : n + m] = 0
        self.n = n + m
        where = self.compact() if self.n - base + self.dead > self.merge_fraction * base else None
        return np.arange(n, n + m) if where is None else where[n : n + m]

    def take(self, column: int, at: np.ndarray) -> np.ndarray:
        return np.take(self.columns[column], at, axis=0)

    def take_mark(self, column: int, at: np.ndarray) -> np.ndarray:
        return np.take(self.marks[column], at, axis=0)

    def live_rows(self):
        """The live rows in row order; None where they are the first n (no row dead)."""
        if self.dead == 0:
            return None
        return np.flatnonzero(self.alive[: self.n])

    def count(self, rows) -> int:
        """How many ``rows`` (live_rows: None for the first n)."""
        return self.n if rows is None else len(rows)

    def column_at(self, column: int, rows) -> np.ndarray:
        """Column ``column`` at ``rows`` (live_rows; None: a view of the first n)."""
        return self.columns[column][: self.n] if rows is None else self.take(column, rows)

    def mark_at(self, column: int, rows) -> np.ndarray:
        """Mark ``column`` at ``rows`` (as column_at)."""
        return self.marks[column][: self.n] if rows is None else self.take_mark(column, rows)

    def put_marks(self, at, values: list) -> None:
        """The marks of the rows ``at`` (None: the first n, as live_rows gives them); a list without marks yet
        gets them (zero elsewhere) in the values' types."""
        if not self.marks:
            self.marks = [np.zeros((len(self.keys), *v.shape[1:]), v.dtype) for v in values]
        for c, v in zip(self.marks, values):
            if at is None:
                c[: self.n] = v
            else:
                c[at] = v
        if at is None or len(at) == len(self) or self._hits is None or (len(at) and at.min() < self._hits_upto):
            self._hits = None  # a full marking, or rows marked before: found again when asked
        elif len(at):  # rows put in since the hits were found (ascending: replace appends them)
            self._hits = np.concatenate([self._hits, at[values[0] > 0.0]])
            self._hits_upto = int(at.max()) + 1

    def marked(self, column: int = 0) -> np.ndarray:
        """The live rows whose mark ``column`` (a gain) is positive, in key order."""
        n = self.n
        if column != 0:
            rows = np.flatnonzero(self.marks[column][:n] > 0.0)
        else:
            if self._hits is None:
                self._hits, self._hits_upto = np.flatnonzero(self.marks[0][:n] > 0.0), n
            rows = self._hits
        if self.alive is not None:
            rows = rows[self.alive[rows]]
        if self.sorted < n and len(rows) and rows[-1] >= self.sorted:
            rows = rows[np.argsort(self.keys[rows], kind="stable")]
        return rows
