"""A batch's per-replica bookkeeping of a frame as array operations, not a Python loop per replica.

Each frame a batch decides per replica which are live, which fell below their quality floor, which the exact
check covers and which came out worse (a redo), and it makes and records each one's metrics. The settings these
read are fixed for a run (each replica keeps its own from the Simulation's construction), so they are read once
into arrays (``ReplicaTable``); the metrics read back from the device become every replica's FrameMetrics in
one pass (``metrics_of``); a field of those metrics that a decision needs is read as one array (``column``).
"""

from __future__ import annotations

from itertools import repeat
from operator import attrgetter, itemgetter

import numpy as np

from .frame_metrics import FrameMetrics


class ReplicaTable:
    """The replicas' per-replica settings that a frame reads, as arrays indexed by replica."""

    def __init__(self, replicas: list):
        settings = [rep.settings for rep in replicas]
        self.quality_floor = np.array([s.quality_floor for s in settings], np.float64)
        self.checks = np.array([bool(s.check_intersections) for s in settings], bool)
        self.floored = bool((self.quality_floor > 0.0).any())

    def checked(self, which) -> np.ndarray:
        """Those of replicas ``which`` that run the exact intersection check, in their order."""
        which = np.asarray(which, np.intp)
        return which[self.checks[which]]

    def below_floor(self, live: list[int], metrics: dict) -> list[int]:
        """Those of ``live`` whose frame's minimum quality (``metrics[r].min_quality``) is below their floor."""
        if not self.floored:
            return []
        live = np.asarray(live, np.intp)
        live = live[self.quality_floor[live] > 0.0]
        quality = column(metrics, live.tolist(), "min_quality", np.float64)
        return live[quality < self.quality_floor[live]].tolist()


def column(metrics: dict, which: list[int], name: str, dtype) -> np.ndarray:
    """``[getattr(metrics[r], name) for r in which]`` as an array (the same values: float32 metrics are exact in
    float64), read by C loops."""
    return np.fromiter(map(attrgetter(name), map(metrics.__getitem__, which)), dtype, len(which))


def live_replicas(replicas: list) -> list[int]:
    """The indices of the replicas that have not failed (``Replica.alive``, without a property call each)."""
    return [r for r, error in enumerate(map(attrgetter("error"), replicas)) if error is None]


def last_inverted(replicas: list, live: list[int]) -> np.ndarray:
    """Each replica's inverted air elements at its last recorded frame, indexed by replica (0 where not ``live``)."""
    histories = map(attrgetter("history"), map(replicas.__getitem__, live))
    out = np.zeros(len(replicas), np.int64)
    out[live] = np.fromiter(map(attrgetter("inverted"), map(itemgetter(-1), histories)), np.int64, len(live))
    return out


def metrics_of(frame: int, which: list[int], inverted: list[int], floats: np.ndarray, flips: np.ndarray,
               remesh_share: float) -> dict[int, FrameMetrics]:
    """Replica ``which[k]``'s FrameMetrics of ``frame`` (step_ms 0, intersections -1: set when recorded) from its
    inverted count ``inverted[k]``, its row ``floats[k]`` (min quality, air violation, distance error, float32)
    and its flips ``flips[k]``."""
    quality, air, distance = np.asarray(floats).reshape(-1, 3).T.tolist()  # float32 -> Python float: exact
    flips = np.asarray(flips).tolist()
    made = map(FrameMetrics, repeat(frame), inverted, quality, air, distance, repeat(-1), flips, repeat(remesh_share), repeat(0.0))
    return dict(zip(which, made))
