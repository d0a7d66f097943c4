"""The 3D remesher's adjacency on hash tables (remesh3d_hash.py, kernels/remesh3d_hash.py) against the sorted
entries (remesh3d_adjacency.TetAdjacency) and a brute-force adjacency from scratch, after rounds of real flips;
the adjacency that moves between them (remesh3d_switching.py) against the sorted entries."""

from collections import defaultdict

import numpy as np
import pytest
import warp as wp

from airmesh_warp.kernels import remesh3d_hash as kh
from airmesh_warp.remesh3d import TetRemesher, _six_volumes
from airmesh_warp.errors import InputError
from airmesh_warp.kept_buffers import KeptBuffers
from airmesh_warp.remesh3d_adjacency import EDGES, ORIENTED_FACE, TetAdjacency
from airmesh_warp.remesh3d_hash import HashedAdjacency, table_keys
from airmesh_warp.remesh3d_switching import SwitchingAdjacency

from test_remesh3d import moved, slide_case


def _slide(remesher, x, tets, top, values, steps=20):
    """The slide's passes; each pass's (tets, rest, flips)."""
    rest, frac, out = _six_volumes(x, tets), np.full(len(tets), 0.05), []
    for s in range(1, steps + 1):
        p = moved(x, top, values, 0.1 * s / 30)
        r = remesher.remesh(wp.array(p.astype(np.float32), dtype=wp.vec3, device="cpu"), rest, frac)
        rest, frac = r.rest, r.fraction
        out.append((r.tets, r.rest, r.flips))
    return out


def _lists(adjacency):
    """The candidate lists in key order: pair keys and tets, ring keys, ends, degrees and tets."""
    return [adjacency.pair_keys, adjacency.pairs, adjacency.ring_keys, adjacency.ring_edges, adjacency.ring_degree, adjacency.ring_tets]


def _brute_force(tets, surface):
    """From scratch: each face's and each edge's set of tets, and the protected faces and edges."""
    faces, edges = defaultdict(set), defaultdict(set)
    for i, t in enumerate(tets.tolist()):
        for f in ORIENTED_FACE:
            faces[tuple(sorted(t[j] for j in f))].add(i)
        for a, b in EDGES:
            edges[tuple(sorted((t[a], t[b])))].add(i)
    guarded_faces = {tuple(sorted(f)) for f in surface.tolist()}
    guarded_edges = {tuple(sorted((f[a], f[b]))) for f in surface.tolist() for a, b in ((0, 1), (1, 2), (2, 0))}
    return faces, edges, guarded_faces, guarded_edges


def test_hashed_adjacency_flips_and_lists_as_the_sorted_entries():
    """The slide remeshed with either adjacency: the same tets and rest values after every pass, and the same
    candidate lists, each key's tets in the same order (which fixes the flips)."""
    x, tets, surface, top, values = slide_case()
    hashed, sorted_ = (TetRemesher(tets, surface, "cpu", flip_quality=0.3, adjacency=kind) for kind in ("hashed", "sorted"))
    assert isinstance(hashed.adjacency, HashedAdjacency) and not isinstance(sorted_.adjacency, HashedAdjacency)
    runs = [_slide(r, x, tets, top, values) for r in (hashed, sorted_)]
    assert sum(f for _, _, f in runs[0]) > 20 and hashed.adjacency.edits > 0
    for (t0, r0, f0), (t1, r1, f1) in zip(*runs):
        assert f0 == f1 and np.array_equal(t0, t1) and np.array_equal(r0, r1)
    for a, b in zip(_lists(hashed.adjacency), _lists(sorted_.adjacency)):
        assert np.array_equal(a, b)


def _check_tables(remesher, surface):
    """The tables and candidate lists of ``remesher`` against the brute-force adjacency of its tets now."""
    a, now = remesher.adjacency, remesher.tets
    faces, edges, guarded_faces, guarded_edges = _brute_force(now, surface)
    base = a.base
    pairs = {tuple(sorted(p)) for p in a.pairs.tolist()}
    assert pairs == {tuple(sorted(s)) for f, s in faces.items() if len(s) == 2 and f not in guarded_faces}
    rings = {(tuple(e), frozenset(t[:n])) for e, n, t in zip(a.ring_edges.tolist(), a.ring_degree.tolist(), a.ring_tets.tolist())}
    assert rings == {(e, frozenset(s)) for e, s in edges.items() if 2 <= len(s) <= 6 and e not in guarded_edges}
    face_key = lambda f: (f[0] * base + f[1]) * base + f[2]  # noqa: E731
    edge_key = lambda e: e[0] * base + e[1]  # noqa: E731
    assert a.has_face(np.array([face_key(f) for f in faces], np.int64)).all()
    assert a.has_edge(np.array([edge_key(e) for e in edges], np.int64)).all()
    other = np.sort(np.random.default_rng(5).integers(0, base, (400, 3)), axis=1).tolist()
    assert not a.has_face(np.array([face_key(f) for f in other if tuple(f) not in faces], np.int64)).any()
    assert not a.has_edge(np.array([edge_key(f[:2]) for f in other if f[0] < f[1] and tuple(f[:2]) not in edges], np.int64)).any()
    # every key with tets is a face or edge of the mesh, with those tets
    t = a.tables
    for rows, brute, key_of in ((t.face_rows, faces, face_key), (t.edge_rows, edges, edge_key)):
        r = rows.numpy()
        k = table_keys(r)
        held = {int(k[s]): set(r[s, kh.FIRST : kh.FIRST + r[s, kh.COUNT]].tolist()) for s in np.flatnonzero(r[:, kh.COUNT] > 0)}
        assert held == {key_of(f): s for f, s in brute.items()}


def test_hashed_tables_are_the_adjacency_from_scratch():
    """After rounds of flips, every face and edge of the tets is in the tables with its tets, no other key has
    tets, the candidates are the unprotected interior faces and the unprotected edges in 2 to 6 tets, and the
    lookups find exactly the faces and edges of the mesh."""
    x, tets, surface, top, values = slide_case()
    remesher = TetRemesher(tets, surface, "cpu", flip_quality=0.3, adjacency="hashed")
    _slide(remesher, x, tets, top, values)
    _check_tables(remesher, surface)


def test_rows_outgrown_within_a_round_keep_each_keys_order():
    """A round that puts one tet more into an edge whose row is full (the row as wide as the widest edge at the
    build): the tets that found the row full spill, the tables are built again with wider rows, and their lists
    and keys are those of the sorted entries after the same round (each key's tets in order)."""
    x, tets, surface, top, values = slide_case()
    base = len(x)
    a, b = tets[:, EDGES[:, 0]], tets[:, EDGES[:, 1]]
    keys, degree = np.unique(np.minimum(a, b) * base + np.maximum(a, b), return_counts=True)
    u, w = divmod(int(keys[degree.argmax()]), base)
    far = [v for v in range(base) if v not in set(tets[(tets == u).any(1) | (tets == w).any(1)].ravel())][:2]
    hashed, sorted_ = HashedAdjacency(surface, base, 6, KeptBuffers()), TetAdjacency(surface, base, 6, KeptBuffers())
    hashed.widths = (2, int(degree.max()))
    for adjacency in (hashed, sorted_):
        adjacency.rebuild(tets)
    assert hashed.widths[1] == degree.max()
    more = np.vstack([tets, [[u, w, far[0], far[1]]]])
    none = np.zeros(0, np.int64)
    assert hashed.update(more, np.array([len(tets)]), none, np.zeros((0, 4), np.int64), len(tets)) is None
    sorted_.update(more, np.array([len(tets)]), none, np.zeros((0, 4), np.int64), len(tets))
    assert hashed.widths[1] > degree.max()
    for p, q in zip(_lists(hashed), _lists(sorted_)):
        assert np.array_equal(p, q)
    r = hashed.tables.edge_rows.numpy()
    slot = np.flatnonzero(table_keys(r) == u * base + w)[0]
    assert r[slot, kh.COUNT] == degree.max() + 1 and r[slot, kh.FIRST + degree.max()] == len(tets)


def test_tables_built_again_keep_each_keys_order():
    """Tables built again from their own entries within a pass (every round: rebuild_fraction 0) make the flips
    that edited tables make: each key's tets keep their order."""
    x, tets, surface, top, values = slide_case()
    edited = _slide(TetRemesher(tets, surface, "cpu", flip_quality=0.3, adjacency="hashed"), x, tets, top, values)
    rebuilt = TetRemesher(tets, surface, "cpu", flip_quality=0.3, adjacency="hashed")
    rebuilt.adjacency.rebuild_fraction = 0.0
    for (t0, r0, f0), (t1, r1, f1) in zip(edited, _slide(rebuilt, x, tets, top, values)):
        assert f0 == f1 and np.array_equal(t0, t1) and np.array_equal(r0, r1)
    assert rebuilt.adjacency.edits == 0


def test_switching_adjacency_moves_both_ways_with_the_same_flips():
    """The switching adjacency (remesh3d_switching: sorted entries for large rounds, hash tables for runs of
    small ones), made to move often, makes the sorted entries' flips; its lists at the end are theirs."""
    x, tets, surface, top, values = slide_case()
    switching = TetRemesher(tets, surface, "cpu", flip_quality=0.3)
    assert isinstance(switching.adjacency, SwitchingAdjacency)
    a = switching.adjacency
    a.small_rounds_to_move = 1
    a.sorted.rebuild_fraction = 0.02  # more rounds count as large: moves back to the sorted entries
    sorted_ = TetRemesher(tets, surface, "cpu", flip_quality=0.3, adjacency="sorted")
    runs = [_slide(r, x, tets, top, values) for r in (switching, sorted_)]
    assert a.moves >= 4 and a.hashed.edits > 0
    for (t0, r0, f0), (t1, r1, f1) in zip(*runs):
        assert f0 == f1 and np.array_equal(t0, t1) and np.array_equal(r0, r1)
    for p, q in zip(_lists(a), _lists(sorted_.adjacency)):
        assert np.array_equal(p, q)


def test_unknown_adjacency_is_an_input_error():
    x, tets, surface, top, values = slide_case()
    with pytest.raises(InputError, match="adjacency must be one of"):
        TetRemesher(tets, surface, "cpu", adjacency="tree")
