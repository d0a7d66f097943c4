"""A batch's frame hooks: those of one BatchedHook class run for all replicas at once, the others one by one.

A frame hook is called after each frame with the run it belongs to (a batch: its replica). Hooks of one
class that read the same thing of every replica (a scene's piston measures the gaps of its middle column)
can do that reading with one numpy pass over the merged positions instead of one slice per replica:
``BatchedHook.batched`` returns such a pass. Each replica's hooks keep their order; hooks of different
replicas are independent (each sees only its own replica), so they may run class by class.
"""

from __future__ import annotations

from itertools import chain
from typing import Callable

import numpy as np


class BatchedHook:
    """A frame hook (``__call__(run)``) that can also be run for several replicas at once."""

    def __call__(self, run) -> None:
        raise NotImplementedError

    @classmethod
    def batched(cls, hooks: list, reps: list) -> Callable[[np.ndarray], None] | None:
        """A function of a frame's end positions (the merged model's (n, 3) host copy) that does what
        ``hooks[k](reps[k])`` does for every k, or None (a subclass whose calls it cannot replay): then
        they are called one by one."""
        return None


class BatchHooks:
    """The frame hooks of a batch's replicas, grouped once per set of replicas and hooks."""

    def __init__(self):
        self._key, self._steps = None, []

    def run(self, reps: list, positions: np.ndarray) -> None:
        # grouped again where the replicas or their hooks (by identity) changed; made by C loops, not one tuple a replica
        hooks = [rep.frame_hooks for rep in reps]
        key = (tuple(map(id, reps)), tuple(map(len, hooks)), tuple(map(id, chain.from_iterable(hooks))))
        if key != self._key:
            self._key, self._steps = key, self._group(reps)
        for step in self._steps:
            step(positions)

    @staticmethod
    def _group(reps: list) -> list[Callable[[np.ndarray], None]]:
        """Per hook slot k (each replica's k-th hook), one step per BatchedHook class, one for the others."""
        steps = []
        for k in range(max((len(rep.frame_hooks) for rep in reps), default=0)):
            classes: dict = {}
            for rep in reps:
                if k < len(rep.frame_hooks):
                    hook = rep.frame_hooks[k]
                    cls = type(hook) if isinstance(hook, BatchedHook) else None
                    classes.setdefault(cls, []).append((hook, rep))
            for cls, members in classes.items():
                step = cls.batched([h for h, _ in members], [r for _, r in members]) if cls is not None and len(members) > 1 else None
                steps.append(step or _one_by_one(members))
        return steps


def _one_by_one(members: list) -> Callable[[np.ndarray], None]:
    def step(positions) -> None:
        for hook, rep in members:
            hook(rep)
    return step
