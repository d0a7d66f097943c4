"""The conforming air's sliver flips (geometry/slivers.py): the scalar quality against tet_qualities, a rejected
trial's emulated sets against the trial and its rollback, and the flips against the trial-and-rollback
algorithm they replace, tet for tet, on a small cloth over an icosphere (co-spherical vertices: full of slivers)."""

import numpy as np
import pytest

from airmesh_warp.geometry import conforming_air as ca
from airmesh_warp.geometry.conforming_air import SLIVER_QUALITY, Surface, _RecoveryMesh, conforming_air
from airmesh_warp.geometry.measures import tet_qualities
from airmesh_warp.geometry.slivers import SliverMesh, tet_quality
from airmesh_warp.geometry.tetrahedralize import _FACE_LIST, _skey
from airmesh_warp.shapes import square_sheet


def icosphere(radius: float, subdivisions: int):
    t = (1.0 + 5.0**0.5) / 2.0
    v = [np.array(p, float) for p in [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t],
                                      [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
         [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    for _ in range(subdivisions):
        mid, nf = {}, []

        def m(a, b):
            if (min(a, b), max(a, b)) not in mid:
                mid[min(a, b), max(a, b)] = len(v)
                v.append((v[a] + v[b]) / 2.0)
            return mid[min(a, b), max(a, b)]

        for a, b, c in f:
            ab, bc, ca_ = m(a, b), m(b, c), m(c, a)
            nf += [[a, ab, ca_], [b, bc, ab], [c, ca_, bc], [ab, bc, ca_]]
        f = nf
    p = np.array(v)
    return radius * p / np.linalg.norm(p, axis=1, keepdims=True), np.array(f, np.int64)


@pytest.fixture(scope="module")
def sliver_input():
    """_flip_slivers' arguments for a 7 x 7 cloth just over an icosphere of 162 vertices."""
    ball, ball_tris = icosphere(0.1, 2)
    cloth, cloth_tris = square_sheet((0, 0.115, 0), 0.3, 7)
    points = np.vstack([ball, cloth])
    surfaces = [Surface("ball", 0, len(ball), ball_tris, False), Surface("cloth", len(ball), len(cloth), cloth_tris + len(ball), True)]
    captured = []
    flip = ca._flip_slivers
    ca._flip_slivers = lambda *args: captured.append(args) or flip(*args)
    try:
        conforming_air(points, surfaces, 0.05)
    finally:
        ca._flip_slivers = flip
    return captured[0]


def test_tet_quality_is_tet_qualities_to_rounding():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(400, 3))
    tets = rng.integers(0, len(x), size=(2000, 4))
    tets = tets[[len(set(t)) == 4 for t in tets.tolist()]]
    tets[:5, 3] = tets[:5, 2]  # flat on repeated points: 0
    P = [tuple(r) for r in x.tolist()]
    scalar = np.array([tet_quality(P, t) for t in tets.tolist()])
    assert np.abs(scalar - tet_qualities(x, tets)).max() < 1e-13
    regular = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    assert tet_quality([tuple(r) for r in regular], (0, 1, 2, 3)) == pytest.approx(-tet_quality([tuple(r) for r in regular], (0, 1, 3, 2)))
    assert abs(tet_quality([tuple(r) for r in regular], (0, 1, 2, 3))) == pytest.approx(1.0)


def _state(mesh):
    """Everything later flips read, set iteration orders included."""
    return (mesh.T, mesh.alive, mesh.FK, {k: list(s) for k, s in mesh.face.items()}, [list(s) for s in mesh.vert])


def test_a_rejected_trial_leaves_the_sets_of_its_trial_and_rollback(sliver_input):
    points, tets, required = sliver_input[:3]
    protected = {_skey(f) for f in required.tolist()}
    emulated, literal = SliverMesh(points, tets, protected, lambda tv: True), SliverMesh(points, tets, protected, lambda tv: True)
    trials = 0
    for k in range(0, len(tets), 3):
        for a, b, c in _FACE_LIST:
            tv = emulated.T[k]
            if not emulated.alive[k]:
                break
            key = _skey((tv[a], tv[b], tv[c]))
            ts = list(emulated.face.get(key, ()))
            if len(ts) != 2 or key in protected:
                continue
            u, w = [[v for v in emulated.T[j] if v not in key][0] for j in ts]
            sets = [(u, w, tv[a], tv[b]), (u, w, tv[b], tv[c]), (u, w, tv[c], tv[a])]
            oriented = emulated.replacement(ts, sets)
            if oriented is None:
                continue
            before = [emulated.T[j] for j in ts]
            emulated._made_and_undone(ts, oriented)
            first = len(literal.T)
            literal.exchange(ts, oriented)
            for j in range(first, first + len(oriented)):
                literal.remove(j)
            for t in before:
                literal.add(t)
            trials += 1
    assert trials > 20
    assert _state(emulated) == _state(literal)


def _reference_flip_slivers(points, tets, required, free, owner, n):
    """The sliver flips as they were: each trial made, then judged (tet_qualities), then rolled back."""
    mesh = _RecoveryMesh(points, tets, {_skey(f) for f in required.tolist()})

    def allowed(tv):
        return max(tv) < n and any(free[v] for v in tv) and len({owner[v] for v in tv}) > 1

    def improve(k):
        tv = mesh.T[k]
        trials = [(None, f) for f in mesh._faces_of(k)]
        for i, j in [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]:
            trials += [((tv[i], tv[j]), sets) for sets in mesh.edge_removals(tv[i], tv[j])[1]]
        mesh.journal = []
        try:
            for edge, x in trials:
                if not (mesh.flip23(x) if edge is None else mesh.replace(list(mesh.edge_tets(*edge)), x)):
                    continue
                before, added = mesh.journal[-1]
                if all(allowed(t) for t in added) and tet_qualities(points, np.array(added)).min() > tet_qualities(points, np.array(before)).min():
                    return True
                mesh._rollback(0)
            return False
        finally:
            mesh.journal = None

    for _ in range(4):
        alive = [k for k, a in enumerate(mesh.alive) if a and allowed(mesh.T[k])]
        q = tet_qualities(points, np.array([mesh.T[k] for k in alive]))
        slivers = [alive[i] for i in np.argsort(q, kind="stable") if q[i] < SLIVER_QUALITY]
        if not sum(mesh.alive[k] and improve(k) for k in slivers):
            break
    return mesh.tets()


def test_the_sliver_flips_are_the_trial_and_rollback_ones_tet_for_tet(sliver_input):
    points, tets = sliver_input[:2]
    new = ca._flip_slivers(*sliver_input)
    assert len(new) != len(tets) or not np.array_equal(new, tets)  # flips happened
    assert np.array_equal(new, _reference_flip_slivers(*sliver_input))


def test_bench_garments_times_a_scene_files_build():
    """bench_garments' --scene-file rows: a 3D scene file's build, phase by phase (the shipped drape: 418 particles)."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("bench_garments", root / "benchmarks" / "bench_garments.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    row = bench.measure("drape_on_ball.toml", 0, "cpu", str(root / "scenes" / "data" / "drape_on_ball.toml"))
    assert row["size"] == "drape_on_ball.toml" and row["particles"] == 418 and row["air_tets"] > 0
    assert row["slivers_s"] > 0.0 and row["air_s"] > row["slivers_s"]
