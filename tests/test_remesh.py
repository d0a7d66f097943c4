import numpy as np
import pytest
import warp as wp
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from airmesh_warp.errors import InputError
from airmesh_warp.kernels import remesh as kr
from airmesh_warp.remesh import Remesher, _quality64, validate_triangulation

DEVICE = "cpu"


def grid_mesh(n, rng=None, jitter=0.0):
    """(n+1)^2 points on a unit grid, two CCW triangles per cell (random diagonal when rng is given)."""
    idx = np.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    diag = np.zeros(a.size, bool) if rng is None else rng.random(a.size) < 0.5
    t1 = np.where(diag[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    t2 = np.where(diag[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
    x, y = np.meshgrid(np.arange(n + 1, dtype=np.float64), np.arange(n + 1, dtype=np.float64))
    p = np.stack([x.ravel(), y.ravel()], 1)
    if jitter and rng is not None:
        p += rng.uniform(-jitter, jitter, p.shape)
    return np.concatenate([t1, t2]).astype(np.int32), p


def to_device(p2, device=DEVICE):
    p3 = np.zeros((p2.shape[0], 3), np.float32)
    p3[:, :2] = p2
    return wp.array(p3, dtype=wp.vec3, device=device)


def edge_set(tris):
    t = np.asarray(tris, np.int64)
    s = t.ravel()
    d = np.roll(t, -1, axis=1).ravel()
    return set(zip(np.minimum(s, d).tolist(), np.maximum(s, d).tolist()))


def qualities(p, tris):
    t = np.asarray(tris)
    return _quality64(p[t[:, 0]], p[t[:, 1]], p[t[:, 2]])


def float32_points(p):
    return p.astype(np.float32).astype(np.float64)


def shear(p, s):
    q = p.copy()
    q[:, 0] += s * p[:, 1]
    return q


def test_sheared_grid_improves(device):
    tris, p0 = grid_mesh(12)
    p = float32_points(shear(p0, 2.5))
    # a constrained polyline along row 6 and a column segment
    row = np.arange(6 * 13, 7 * 13)
    cons = np.stack([row[:-1], row[1:]], 1)
    assert not validate_triangulation(p, tris, cons)
    r = Remesher(tris, cons, device=device)
    q_before = qualities(p, tris).min()
    res = r.remesh(to_device(p, device))
    assert res.flips > 0 and res.rounds >= 1
    assert r.validate(p) == []
    assert validate_triangulation(p, r.triangles, cons) == []
    assert edge_set(r.triangles) >= set(map(tuple, np.sort(cons, 1).tolist()))
    assert res.min_quality > q_before + 0.1
    assert res.min_quality == pytest.approx(qualities(p, r.triangles).min(), abs=1e-5)
    changed = np.flatnonzero(np.any(r.triangles != tris, axis=1))
    assert set(changed.tolist()) <= set(res.changed_triangles.tolist())
    assert np.array_equal(r.triangles_device.numpy(), r.triangles)
    # Converged: a second call flips nothing.
    again = r.remesh(to_device(p, device))
    assert again.flips == 0 and again.changed_triangles.size == 0


def test_one_round_pairs_do_not_lose_quality():
    tris, p0 = grid_mesh(10)
    p = float32_points(shear(p0, 1.7))
    r = Remesher(tris, None, device=DEVICE, max_rounds=1)
    res = r.remesh(to_device(p))
    assert res.flips > 0 and res.rounds == 1
    fp = res.flip_pairs
    assert len(np.unique(fp.ravel())) == fp.size  # no triangle in two flips
    before = np.minimum(qualities(p, tris[fp[:, 0]]), qualities(p, tris[fp[:, 1]]))
    after = np.minimum(qualities(p, r.triangles[fp[:, 0]]), qualities(p, r.triangles[fp[:, 1]]))
    assert np.all(after > before + r.flip_hysteresis)
    assert r.validate(p) == []


def test_rotated_core_twist():
    # Rotate the points of an inner disc: air triangles around the disc become slivers.
    rng = np.random.default_rng(0)
    tris, p0 = grid_mesh(16, rng=rng)
    c = p0 - 8.0
    rad = np.hypot(c[:, 0], c[:, 1])
    ang = np.clip((6.0 - rad) / 3.0, 0.0, 1.0) * 0.6  # smooth twist, keeps orientation
    rot = np.stack([c[:, 0] * np.cos(ang) - c[:, 1] * np.sin(ang), c[:, 0] * np.sin(ang) + c[:, 1] * np.cos(ang)], 1)
    p = float32_points(rot + 8.0)
    assert validate_triangulation(p, tris) == []
    r = Remesher(tris, None, device=DEVICE, flip_quality=0.6)
    q0 = qualities(p, tris).min()
    res = r.remesh(to_device(p))
    assert r.validate(p) == []
    assert res.flips > 0 and res.min_quality > q0


def test_kernel_flags_match_reference(device):
    rng = np.random.default_rng(5)
    tris, p0 = grid_mesh(8, rng=rng, jitter=0.2)
    p = float32_points(shear(p0, 1.3))
    fq, hy = 0.45, 0.01
    r = Remesher(tris, None, device=device, flip_quality=fq, flip_hysteresis=hy)
    ids = np.flatnonzero(r.candidate).astype(np.int32)
    flags = wp.empty(ids.size, dtype=wp.int32, device=device)
    gains = wp.empty(ids.size, dtype=float, device=device)
    ids_dev = wp.array(ids, dtype=wp.int32, device=device)
    wp.launch(
        kr.mark_flip_candidates,
        dim=ids.size,
        inputs=[to_device(p, device), to_device(p, device), r.triangles_device, r._ev_dev, r._et_dev, ids_dev, fq, hy],
        outputs=[flags, gains],
        device=device,
    )
    a, b, c, d, *_ = r._quads(ids.astype(np.int64))
    before = np.minimum(_quality64(p[a], p[b], p[c]), _quality64(p[b], p[a], p[d]))
    n0, n1 = _quality64(p[c], p[a], p[d]), _quality64(p[d], p[b], p[c])
    after = np.minimum(n0, n1)
    q0, q1 = _quality64(p[a], p[b], p[c]), _quality64(p[b], p[a], p[d])
    ref = (before < fq) & (q0 > 0) & (q1 > 0) & (after > 0) & (after > before + hy)
    margin = np.abs(after - before - hy) > 1e-5  # float32 vs float64 near the threshold
    f = flags.numpy().astype(bool)
    assert ref.any()
    assert np.array_equal(f[margin], ref[margin])
    np.testing.assert_allclose(gains.numpy()[f], (after - before)[f], atol=1e-5)


def test_quality_kernel_matches_host():
    rng = np.random.default_rng(2)
    tris, p0 = grid_mesh(6, rng=rng, jitter=0.2)
    p = float32_points(p0)
    r = Remesher(tris, None, device=DEVICE)
    q = r.quality(to_device(p)).numpy()
    np.testing.assert_allclose(q, qualities(p, tris), atol=1e-6)


def test_never_flips_into_degenerate():
    # Quad a, d, b, c with a on segment c-d: the flip would give a zero-area triangle.
    p = np.array([[0.0, 0.0], [2.0, 0.0], [-1.0, 1.0], [1.0, -1.0]])  # a b c d
    tris = np.array([[0, 1, 2], [1, 0, 3]], np.int32)
    r = Remesher(tris, None, device=DEVICE, flip_quality=1.0, flip_hysteresis=0.0)
    assert r.flip_edge(0, 1, p) is False
    res = r.remesh(to_device(p))
    assert res.flips == 0 and np.array_equal(r.triangles, tris)
    # Convex: flips, and the result is valid.
    p = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 0.3], [2.0, -0.3]])
    r = Remesher(tris, None, device=DEVICE, flip_quality=1.0, flip_hysteresis=0.0)
    res = r.remesh(to_device(p))
    assert res.flips == 1 and r.validate(p) == []


def test_constrained_edge_never_flips():
    tris, p0 = grid_mesh(6)
    p = float32_points(shear(p0, 3.0))
    cons = np.array([[a, c] for a, b, c in tris[: len(tris) // 2]])  # every cell diagonal
    r = Remesher(tris, cons, device=DEVICE)
    res = r.remesh(to_device(p))
    assert res.flips == 0  # the diagonals are the only bad edges
    assert np.array_equal(r.triangles, tris)
    assert not r.flip_edge(int(cons[0, 0]), int(cons[0, 1]), p)


def test_bad_input():
    with pytest.raises(InputError):
        Remesher(np.array([[0, 1, 2], [0, 1, 3]]), None, device=DEVICE)  # half-edge 0->1 twice
    with pytest.raises(InputError):
        Remesher(np.array([[0, 1, 2], [1, 0, 3], [1, 0, 4]]), None, device=DEVICE)
    with pytest.raises(InputError):
        Remesher(np.array([[0, 0, 2]]), None, device=DEVICE)
    r = Remesher(np.array([[0, 1, 2]]), np.array([[5, 6]]), device=DEVICE)
    assert r.missing_constrained_edges.tolist() == [[5, 6]]
    with pytest.raises(InputError):
        r.remesh(wp.zeros(2, dtype=wp.vec3, device=DEVICE))


def test_validate_reports_problems():
    tris, p = grid_mesh(3)
    assert validate_triangulation(p, tris, [[0, 5]]) == []
    assert validate_triangulation(p, tris[:, ::-1]) != []  # CW
    assert validate_triangulation(p, tris, [[0, 15]]) != []  # missing constrained edge
    assert validate_triangulation(p, np.concatenate([tris, tris[:1]])) != []
    r = Remesher(tris, None, device=DEVICE)
    r.edge_triangles[3, 0], r.edge_triangles[4, 0] = r.edge_triangles[4, 0], r.edge_triangles[3, 0]
    assert r.validate(p) != []


def convex_polygon_fan(rng, m):
    ang = np.sort(rng.uniform(0, 2 * np.pi, m))
    rad = rng.uniform(0.5, 1.5)
    p = np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1)
    tris = np.stack([np.zeros(m - 2, int), np.arange(1, m - 1), np.arange(2, m)], 1).astype(np.int32)
    return tris, p


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(["fan", "grid"]),
    size=st.integers(4, 9),
    seed=st.integers(0, 2**31 - 1),
    n_flips=st.integers(0, 40),
    n_cons=st.integers(0, 6),
    shear_s=st.floats(-3.0, 3.0),
    fq=st.floats(0.1, 1.0),
    hy=st.floats(0.0, 0.1),
)
def test_random_flip_sequences_stay_valid(kind, size, seed, n_flips, n_cons, shear_s, fq, hy):
    rng = np.random.default_rng(seed)
    if kind == "fan":
        tris, p = convex_polygon_fan(rng, size + 3)
    else:
        tris, p = grid_mesh(size // 2 + 1, rng=rng, jitter=0.3)
    p = float32_points(p)
    assume(np.all(qualities(p, tris) > 1e-3))
    edges = sorted(edge_set(tris))
    cons = np.array([edges[i] for i in rng.choice(len(edges), min(n_cons, len(edges)), replace=False)]).reshape(-1, 2)
    r = Remesher(tris, cons, device=DEVICE, flip_quality=fq, flip_hysteresis=hy)
    assert r.validate(p) == []
    for _ in range(n_flips):
        e = int(rng.integers(len(r.edge_vertices)))
        u, v = (int(x) for x in r.edge_vertices[e])
        flipped = r.flip_edge(u, v, p)
        assert not (flipped and (min(u, v), max(u, v)) in set(map(tuple, np.sort(cons, 1).tolist())))
        assert r.validate(p) == []
    # An affine map with positive determinant keeps the triangulation valid; remeshing must too.
    q = float32_points(shear(p, shear_s))
    old = r.triangles.copy()
    res = r.remesh(to_device(q))
    assert r.validate(q) == []
    assert validate_triangulation(q, r.triangles, cons) == []
    assert res.min_quality >= qualities(q, old).min() - 1e-6
    assert np.array_equal(r.triangles_device.numpy(), r.triangles)
    assert set(np.flatnonzero(np.any(r.triangles != old, axis=1)).tolist()) <= set(res.changed_triangles.tolist())


def test_edge_ids_at_once_equal_the_edge_index():
    """The constrained edges' ids found at once from the sorted edge keys (_edge_ids) equal the dict's (edge_id),
    -1 for pairs that are no edge (interior diagonals, vertices out of range), also after device flips (adopt)."""
    rng = np.random.default_rng(4)
    tris, _ = grid_mesh(6, rng)
    pairs = np.concatenate([rng.integers(0, 49, (200, 2)), [[0, 1], [48, 47], [-1, 3], [5, 60]]])
    rem = Remesher(tris, pairs, DEVICE)
    for _ in range(2):
        keys = np.where((pairs.min(1) >= 0) & (pairs.max(1) < rem._key_base), pairs.min(1) * rem._key_base + pairs.max(1), -1)
        assert rem._edge_ids(keys).tolist() == [rem.edge_id(int(u), int(v)) if min(u, v) >= 0 else -1 for u, v in pairs]
        flipped = rem.edge_vertices.copy()
        e = int(np.flatnonzero(rem.candidate)[0])
        a, b = rem.edge_vertices[e]
        t0, t1 = rem.edge_triangles[e]
        c = int(np.setdiff1d(rem.triangles[t0], [a, b])[0])
        d = int(np.setdiff1d(rem.triangles[t1], [a, b])[0])
        flipped[e] = (d, c)  # the edge's ids as a device flip leaves them (only the index is read here)
        rem.adopt(rem.triangles, flipped, rem.edge_triangles, rem.tri_edges)
