"""A batch's per-replica frame bookkeeping as arrays (batch_frame.py) against the per-replica loops it replaced."""

from types import SimpleNamespace

import numpy as np

from airmesh_warp.batch_frame import ReplicaTable, column, last_inverted, live_replicas, metrics_of
from airmesh_warp.frame_metrics import FrameMetrics


def _replicas(rng, n):
    floors = rng.choice([0.0, 0.02, 0.05, 0.1], n)
    return [SimpleNamespace(index=r, error=None if rng.random() < 0.8 else RuntimeError("bad"),
                            settings=SimpleNamespace(quality_floor=float(floors[r]), check_intersections=bool(rng.random() < 0.6)),
                            history=[FrameMetrics(0, int(rng.integers(0, 5)), 0.5, 0.0, 0.0, -1, 0, 0.0, 0.0) for _ in range(int(rng.integers(1, 4)))])
            for r in range(n)]


def test_the_tables_decisions_equal_the_per_replica_loops():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 64):
        reps = _replicas(rng, n)
        table = ReplicaTable(reps)
        live = [rep.index for rep in reps if rep.error is None]
        assert live_replicas(reps) == live
        which = sorted(rng.choice(n, int(rng.integers(0, n + 1)), replace=False).tolist())
        assert table.checked(which).tolist() == [r for r in which if reps[r].settings.check_intersections]
        # qualities at, above and below the floors (float32 values, as read back)
        metrics = {r: FrameMetrics(1, 0, float(np.float32(rng.choice([0.0, 0.02, 0.049, 0.05, 0.3]))), 0.0, 0.0, -1, 0, 0.0, 0.0) for r in range(n)}
        below = [r for r in live if 0.0 < reps[r].settings.quality_floor and metrics[r].min_quality < reps[r].settings.quality_floor]
        assert table.below_floor(live, metrics) == below
        assert column(metrics, live, "min_quality", np.float64).tolist() == [metrics[r].min_quality for r in live]
        start = {r: reps[r].history[-1].inverted for r in live}
        assert {r: int(v) for r, v in enumerate(last_inverted(reps, live)) if r in start} == start


def test_no_floor_means_no_replica_below_it():
    reps = _replicas(np.random.default_rng(0), 5)
    for rep in reps:
        rep.settings.quality_floor = 0.0
    metrics = {r: FrameMetrics(1, 0, 0.0, 0.0, 0.0, -1, 0, 0.0, 0.0) for r in range(5)}
    assert ReplicaTable(reps).below_floor(list(range(5)), metrics) == []


def test_metrics_of_equals_one_frame_metrics_per_replica():
    """The same values and types (Python int and float from the read-back's int32 / float32) as one FrameMetrics each."""
    rng = np.random.default_rng(1)
    R = 9
    floats = rng.random((R, 3)).astype(np.float32)
    ints = rng.integers(0, 7, (R, 3)).astype(np.int32)
    flips = rng.integers(0, 40, R).astype(np.int64)
    which = [0, 2, 3, 8]
    made = metrics_of(5, which, ints[which, 0].tolist(), floats[which], flips[which], 0.25)
    fm, im = floats.tolist(), ints.tolist()
    for r in which:
        expect = FrameMetrics(5, im[r][0], fm[r][0], fm[r][1], fm[r][2], -1, int(flips[r]), 0.25, 0.0)
        assert made[r] == expect
        assert [type(v) for v in vars(made[r]).values()] == [type(v) for v in vars(expect).values()]
    assert list(made) == which
    assert metrics_of(5, [], [], floats[:0], flips[:0], 0.0) == {}
