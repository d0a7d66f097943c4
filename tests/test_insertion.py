"""The conforming air's insertion (geometry/insertion.py) against the face-keyed one it replaced (kept here as the
reference): the same tets, dead ones included, in the same order, and the same conforming air at the garment
tests' size (benchmarks/compare_air.py checks the scenes' sizes against main)."""

import numpy as np
import pytest

from airmesh_warp.geometry import conforming_air as ca
from airmesh_warp.geometry.conforming_air import conforming_air
from airmesh_warp.geometry.delaunay3d import _morton_order
from airmesh_warp.geometry.insertion import InsertionMesh
from airmesh_warp.geometry.predicates import orient3d_np
from airmesh_warp.geometry.tetrahedralize import _FACE_LIST, _FlipMesh, _skey, delaunay_tets

pytest.importorskip("meshio")  # test_garments' scene helpers need it
from test_garments import SMALL, _surfaces  # noqa: E402

from airmesh_warp.scenes.garment_on_body_3d import SCENE  # noqa: E402


class _FaceKeyedInsertion(_FlipMesh):
    """The insertion as it was (main c729187, conforming_air._InsertionMesh): faces looked up by their sorted
    vertices in the flip mesh's dict."""

    def __init__(self, points, tets, protected, tie_break=False):
        super().__init__(points, tets, {_skey(f) for f in np.asarray(protected).tolist()}, tie_break)

    def _across(self, k, key):
        for j in self.face.get(key, ()):
            if j != k:
                return j
        return -1

    def _locate(self, q, start):
        T, FK, orient = self.T, self.FK, self.orient
        k = start
        for _ in range(4 * len(T) + 16):
            moved = False
            tv = T[k]
            for (i, j, m), key in zip(_FACE_LIST, FK[k]):
                if orient(tv[i], tv[m], tv[j], q) < 0:
                    nb = self._across(k, key)
                    if nb >= 0:
                        k, moved = nb, True
                        break
            if not moved:
                break
        signs = [orient(a, c, b, q) for a, b, c in self._faces_of(k)]
        if min(signs) < 0:
            raise RuntimeError("outside")
        if min(signs) > 0:
            return [k]
        near = set().union(*(self.vert[v] for v in T[k]))
        return [j for j in near if all(orient(a, c, b, q) >= 0 for a, b, c in self._faces_of(j))]

    def insert(self, q, start):
        T, FK, protected, insphere, orient = self.T, self.FK, self.protected, self.insphere, self.orient
        seed = self._locate(q, start)
        cavity, stack = set(seed), list(seed)
        outside = set()
        while stack:
            k = stack.pop()
            for key in FK[k]:
                nb = self._across(k, key)
                if nb < 0 or nb in cavity or nb in outside or key in protected:
                    continue
                if insphere(*T[nb], q) > 0:
                    cavity.add(nb)
                    stack.append(nb)
                else:
                    outside.add(nb)
        sees = {}
        while True:
            faces, bad = {}, []
            for k in cavity:
                tv = T[k]
                for (i, j, m), key in zip(_FACE_LIST, FK[k]):
                    if key in faces:
                        if key in protected:
                            bad.append(k if k not in seed else faces[key][0])
                        faces[key] = None
                    else:
                        faces[key] = (k, (tv[i], tv[j], tv[m]))
            boundary = [v for v in faces.values() if v is not None]
            inner = {x for k in cavity for x in T[k]} - {x for _, f in boundary for x in f}
            for k, f in boundary:
                if k not in seed:
                    if f not in sees:
                        sees[f] = orient(f[0], f[2], f[1], q)
                    if sees[f] <= 0:
                        bad.append(k)
            if inner:
                bad += [k for k in cavity if k not in seed and not inner.isdisjoint(T[k])]
            if not bad:
                break
            cavity -= set(bad)
        for k in cavity:
            self.remove(k)
        last = -1
        for _, (a, b, c) in boundary:
            last = self.add((a, c, b, q))
        return last


@pytest.mark.parametrize("tie_break", [False, True])
@pytest.mark.parametrize("grid", [False, True])
def test_insertion_makes_the_face_keyed_ones_tets(grid, tie_break):
    """Points inserted into a Delaunay mesh with protected faces, on random points and on an integer grid (points
    on faces and edges of tets, co-spherical ones): every tet made, in order, and which are alive, the same."""
    rng = np.random.default_rng(3)
    if grid:
        x = np.stack(np.meshgrid(*[np.arange(5.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
        x = x[rng.permutation(len(x))]
    else:
        x = rng.random((300, 3))
    first = 60
    corners = np.array([[a, b, c] for a in (-9.0, 13.0) for b in (-9.0, 13.0) for c in (-9.0, 13.0)])
    points = np.vstack([x, corners])
    ids = np.concatenate([np.arange(first), len(x) + np.arange(8)])
    tets = ids[delaunay_tets(points[ids], tie_break=tie_break).astype(np.int64)]
    faces = tets[:, [[1, 2, 3]]].reshape(-1, 3)
    faces = faces[rng.choice(len(faces), len(faces) // 4, replace=False)]
    # protected: faces in whose plane no later point lies (as a surface's triangles, which no other surface touches)
    later = x[first:]
    apart = [(orient3d_np(*(np.broadcast_to(points[v], later.shape) for v in f), later) != 0).all() for f in faces]
    protected = faces[np.array(apart)]
    meshes = [InsertionMesh(points, tets, protected, tie_break), _FaceKeyedInsertion(points, tets, protected, tie_break)]
    for mesh in meshes:
        last = 0
        for q in range(first, len(x)):
            last = mesh.insert(q, last)
    new, old = meshes
    assert new.T == old.T and new.alive == old.alive
    assert np.array_equal(new.tets(), old.tets())


@pytest.mark.parametrize("overrides", [{}, {"jitter": 0.0}, {"seed": 3, "jitter": 0.3}, {"gap": 0.006, "outer_gap": 0.008}])
def test_conforming_air_as_with_the_face_keyed_insertion(monkeypatch, overrides):
    """The garment tests' sizes (and the exactly round arm, whose ties start cavities on faces and edges): the
    conforming air's tets row for row, its cut faces and its complete mesh's size."""
    p = {**SCENE.resolve(SMALL), **overrides}
    points, surfaces = _surfaces(p)
    new = conforming_air(points, surfaces, p["margin"])
    monkeypatch.setattr(ca, "_InsertionMesh", _FaceKeyedInsertion)
    old = conforming_air(points, surfaces, p["margin"])
    assert np.array_equal(new.tets, old.tets) and np.array_equal(new.cut_faces, old.cut_faces)
    assert (new.complete_tets, new.tie_broken) == (old.complete_tets, old.tie_broken)


def test_brio_order_is_a_fixed_permutation_in_doubling_rounds():
    """The insertion order: a permutation of the ids, the same on every call (a fixed seed: the same tets on every
    run and machine), random rounds of doubling size (each round's points drawn from the whole surface)."""
    from airmesh_warp.geometry.insertion import BRIO_FIRST_ROUND, brio_order

    rng = np.random.default_rng(1)
    points = rng.random((1000, 3))
    ids = np.arange(200, 900)
    order = brio_order(points, ids)
    assert order.dtype == np.int64 and np.array_equal(np.sort(order), ids)
    assert np.array_equal(order, brio_order(points.copy(), ids.copy()))
    assert not np.array_equal(order, brio_order(points, ids, seed=1))
    # the last round is the last half: drawn at random, so not the ids' own last half
    half = order[len(ids) // 2 :]
    assert len(np.intersect1d(half, ids[len(ids) // 2 :])) < 0.75 * len(half)
    few = ids[:BRIO_FIRST_ROUND]  # one round: its Morton order
    assert np.array_equal(brio_order(points, few), few[_morton_order(points[few])])
    assert len(brio_order(points, ids[:0])) == 0 and brio_order(points, ids[:1]).tolist() == [200]



def test_a_flat_grid_that_brio_leaves_goes_in_its_own_order(monkeypatch):
    """An exactly flat 16 x 16 grid over a ball: in the biased randomized order the exact ties of its co-circular
    squares leave some of its triangles, so the grid goes in again in its own order, which builds it with exact signs
    (no tie-broken build), the air that that order alone builds."""
    from test_drape import _sheet_over_ball

    points, surfaces = _sheet_over_ball(n=16, size=0.4, y=0.13)
    built = []

    class Counted(InsertionMesh):
        def __init__(self, *args, **kwargs):
            built.append(1)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(ca, "_InsertionMesh", Counted)
    air = conforming_air(points, surfaces, 0.3)
    assert len(built) == 2 and not air.tie_broken
    monkeypatch.setattr(ca, "brio_order", lambda points, ids: np.asarray(ids))
    own = conforming_air(points, surfaces, 0.3)
    assert np.array_equal(air.tets, own.tets) and np.array_equal(air.cut_faces, own.cut_faces)
