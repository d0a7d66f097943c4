"""The 3D remesher's face and edge entries against a brute force after every round: random passes (the rescue's
settings among them) that grow and shrink the tet count, with forced moves between the sorted entries and the hash
tables, and undos by set_tets."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp.kept_buffers import KeptBuffers
from airmesh_warp.remesh3d import TetRemesher, _six_volumes
from airmesh_warp.remesh3d_adjacency import EDGES, ORIENTED_FACE, TetAdjacency, edge_keys, packed_face_keys
from airmesh_warp.remesh3d_hash import HashedAdjacency
from airmesh_warp.remesh3d_switching import SwitchingAdjacency

from test_remesh3d import slide_case


def _live_entries(adjacency):
    """(faces, edges): the live (keys, owners) of the adjacency that holds the entries, read without editing it."""
    if isinstance(adjacency, SwitchingAdjacency):
        adjacency = adjacency.active
    if isinstance(adjacency, HashedAdjacency):
        return adjacency.entries()
    out = []
    for entries in (adjacency.faces, adjacency.edges):
        keys, owner, dead = entries.parts()
        if dead is not None:
            keys, owner = keys[~dead], owner[~dead]
        order = np.argsort(keys, kind="stable")
        out.append((keys[order], owner[order]))
    return out


def _check_entries(adjacency, tets):
    """Every face and edge entry of ``tets`` held once, no other, owners below the tet count."""
    k, t = len(tets), np.asarray(tets, np.int64)
    assert adjacency.active.count == k if isinstance(adjacency, SwitchingAdjacency) else adjacency.count == k
    ids = np.arange(k)
    brute = [(packed_face_keys(t[:, ORIENTED_FACE].transpose(1, 0, 2).reshape(-1, 3), adjacency.base), np.tile(ids, 4)),
             (edge_keys(t[:, EDGES[:, 0]], t[:, EDGES[:, 1]], adjacency.base).ravel(), np.repeat(ids, 6))]
    for (keys, owner), (want_keys, want_owner) in zip(_live_entries(adjacency), brute):
        assert len(owner) == 0 or (owner.min() >= 0 and owner.max() < k)
        assert np.all(keys[1:] >= keys[:-1])
        assert np.array_equal(np.sort(keys * k + owner), np.sort(want_keys * k + want_owner))


def _random_tets(rng, count: int, base: int) -> np.ndarray:
    return np.array([rng.choice(base, 4, replace=False) for _ in range(count)], np.int64)


@pytest.mark.parametrize("kept", [False, True])
def test_a_large_round_after_a_round_that_shrank_the_count(kept):
    """A small round that drops the last tets leaves their entries deleted in the sorted base (owners at or past the
    new count); the large round after it merges them away (it raised IndexError in _merge: its stale flags, one per
    tet of the counts before and after the round, were read for those deleted entries too)."""
    rng = np.random.default_rng(0)
    base = 40
    tets = _random_tets(rng, 64, base)
    adjacency = TetAdjacency(np.zeros((0, 3), np.int64), base, 6, KeptBuffers() if kept else None)
    adjacency.rebuild(tets)
    none = np.zeros(0, np.int64)
    assert adjacency.update(tets[:62], none, np.array([62, 63]), tets[62:], 64) is not None  # small: an edit
    assert adjacency.faces.dead > 0 and adjacency.edges.dead > 0
    rewritten = tets[:62].copy()
    rewritten[:20] = _random_tets(rng, 20, base)
    assert adjacency.update(rewritten, np.arange(20), np.arange(20), tets[:20], 62) is None  # large: merged
    _check_entries(adjacency, rewritten)
    whole = TetAdjacency(np.zeros((0, 3), np.int64), base, 6, KeptBuffers() if kept else None)
    whole.rebuild(rewritten)
    for got, want in zip(adjacency.faces.arrays() + adjacency.edges.arrays(), whole.faces.arrays() + whole.edges.arrays()):
        assert np.array_equal(np.sort(got), np.sort(want))


def _stress(seed: int, adjacency: str, passes: int = 16):
    """Random passes of the slide's air mesh (perturbed positions, velocities with a lookahead, moving vertices, the
    rescue's flip quality 0.01 among others), a quarter of them undone by set_tets to an earlier state; the
    adjacency's entries checked after every round and undo. Returns (flips, rounds, tet counts seen)."""
    rng = np.random.default_rng(seed)
    x, tets, surface, _, _ = slide_case(int(rng.choice([4, 5, 6])))
    moving = rng.random(len(x)) < 0.8 if rng.random() < 0.7 else None
    remesher = TetRemesher(tets, surface, "cpu", flip_quality=float(rng.choice([0.01, 0.3, 0.6])), moving=moving, adjacency=adjacency)
    a = remesher.adjacency
    if isinstance(a, SwitchingAdjacency):  # moves often, both ways
        a.small_rounds_to_move = int(rng.choice([1, 2, 3]))
        a.sorted.rebuild_fraction = float(rng.choice([0.02, 0.125, 0.3]))
        if rng.random() < 0.3:
            a.hashed.rebuild_fraction = 0.0
    elif isinstance(a, TetAdjacency):
        a.rebuild_fraction = float(rng.choice([0.02, 0.125, 0.3, np.inf]))
    elif rng.random() < 0.3:
        a.rebuild_fraction = 0.0
    rounds, update = [0], a.update

    def checked_update(now, *args):
        out = update(now, *args)
        rounds[0] += 1
        _check_entries(a, now)
        return out

    a.update = checked_update
    rest, fraction, p, flips, counts, saved = _six_volumes(x, tets), np.full(len(tets), 0.05), x.copy(), 0, set(), []
    for _ in range(passes):
        scale = 0.05 * float(rng.choice([0.02, 0.05, 0.1]))
        p = x + rng.normal(0, scale, x.shape) if rng.random() < 0.5 else p + rng.normal(0, 0.4 * scale, x.shape)
        v = rng.normal(0, 0.1, x.shape).astype(np.float32)
        saved.append((remesher.tets.copy(), rest.copy(), fraction.copy()))
        r = remesher.remesh(wp.array(p.astype(np.float32), dtype=wp.vec3, device="cpu"), rest, fraction,
                            wp.array(v, dtype=wp.vec3, device="cpu"), float(rng.choice([0.0, 0.01])))
        rest, fraction, flips = r.rest, r.fraction, flips + r.flips
        counts.add(len(remesher.tets))
        if rng.random() < 0.25:
            tets_then, rest, fraction = saved[int(rng.integers(len(saved)))]
            remesher.set_tets(tets_then)
            _check_entries(a, remesher.tets)
    return flips, rounds[0], counts


# before the fix above, seed 1 made its IndexError with the sorted entries and seed 6 with the switching adjacency
@pytest.mark.parametrize("adjacency", ["switching", "sorted", "hashed"])
@pytest.mark.parametrize("seed", [1, 6])
def test_entries_are_the_brute_force_after_every_round_of_random_passes(seed, adjacency):
    flips, rounds, counts = _stress(seed, adjacency)
    assert flips > 100 and rounds > 20 and len(counts) > 2  # many flips, counts that grew and shrank
