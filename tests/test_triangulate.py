"""Air triangulation: validity, constrained Delaunay property, region classification and errors."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from airmesh_warp.errors import InputError
from airmesh_warp.geometry.predicates import incircle_many, orient2d, orient2d_many
from airmesh_warp.geometry.triangulate import TriangulationError, triangulate_air

_spec = importlib.util.spec_from_file_location(
    "bench_triangulate", Path(__file__).resolve().parents[1] / "benchmarks" / "bench_triangulate.py"
)
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)
SceneBuilder, box_loop = bench.SceneBuilder, bench.box_loop


# ------------------------------------------------------------------------------------------------
# Verification helpers
# ------------------------------------------------------------------------------------------------


def loop_area(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def owner_loops(points, segments, owner, o):
    """The closed loops of owner o as ordered vertex arrays (follows segment connectivity)."""
    segs = segments[owner == o]
    adj: dict[int, list[int]] = {}
    for a, b in segs.tolist():
        adj.setdefault(a, []).append(b)
        adj.setdefault(b, []).append(a)
    seen, loops = set(), []
    for start in sorted(adj):
        if start in seen:
            continue
        loop, prev, cur = [start], None, start
        seen.add(start)
        while True:
            nxt = [v for v in adj[cur] if v != prev][0] if prev is not None else adj[cur][0]
            if nxt == start:
                break
            loop.append(nxt)
            seen.add(nxt)
            prev, cur = cur, nxt
        loops.append(points[loop])
    return loops


def inside_polygon(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd ray casting (for centroids, which are never on the boundary)."""
    x, y = q[:, 0][:, None], q[:, 1][:, None]
    x0, y0 = poly[:, 0][None, :], poly[:, 1][None, :]
    x1, y1 = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.sum(crosses & (x < xi), axis=1) % 2 == 1


def check_air_mesh(res, points, segments, owner, names, closed, container=0, crossing_check=True):
    pts = np.asarray(points, dtype=np.float64)
    tri = res.triangles.astype(np.int64)
    assert res.triangles.dtype == np.int32 and tri.ndim == 2 and tri.shape[1] == 3
    # 1. Every triangle counter-clockwise (exact).
    assert np.all(orient2d_many(pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]) == 1)
    # 2. Neighbours are symmetric and share the reversed edge.
    k = len(tri)
    for i in range(3):
        t = np.flatnonzero(res.neighbors[:, i] >= 0)
        u = res.neighbors[t, i].astype(np.int64)
        a, b = tri[t, i], tri[t, (i + 1) % 3]
        match = np.zeros(len(t), dtype=bool)
        for j in range(3):
            match |= (tri[u, j] == b) & (tri[u, (j + 1) % 3] == a) & (res.neighbors[u, j] == t)
        assert match.all()
    # 3. Constrained Delaunay: every interior unconstrained edge passes the exact in-circle test.
    for i in range(3):
        t = np.flatnonzero((res.neighbors[:, i] >= 0) & (res.edge_segment[:, i] < 0))
        u = res.neighbors[t, i].astype(np.int64)
        a, b, c = tri[t, i], tri[t, (i + 1) % 3], tri[t, (i + 2) % 3]
        opp = tri[u].copy()
        d = np.where((opp != a[:, None]) & (opp != b[:, None]), opp, -1).max(axis=1)
        assert np.all(incircle_many(pts[a], pts[b], pts[c], pts[d]) <= 0)
    # 4. Conformity: every segment is an edge; thin segments have air on both sides.
    edges: dict[tuple[int, int], int] = {}
    for i in range(3):
        for a, b in zip(tri[:, i].tolist(), tri[:, (i + 1) % 3].tolist()):
            key = (min(a, b), max(a, b))
            edges[key] = edges.get(key, 0) + 1
    for s, (a, b) in enumerate(segments.tolist()):
        key = (min(a, b), max(a, b))
        assert key in edges, f"segment {s} is not an edge"
        want = 1 if int(owner[s]) in closed else 2
        assert edges[key] == want, f"segment {s} has {edges[key]} air triangles"
    # edge_segment labels exactly the segment edges.
    seg_keys = {(min(a, b), max(a, b)): s for s, (a, b) in enumerate(segments.tolist())}
    for i in range(3):
        for t in range(k):
            a, b = int(tri[t, i]), int(tri[t, (i + 1) % 3])
            assert res.edge_segment[t, i] == seg_keys.get((min(a, b), max(a, b)), -1)
    # 5. No air edge crosses a segment (exact, brute force; only for small meshes).
    if crossing_check:
        e = np.asarray(list(edges))
        for a, b in segments.tolist():
            pa, pb = np.repeat(pts[[a]], len(e), 0), np.repeat(pts[[b]], len(e), 0)
            pc, pd = pts[e[:, 0]], pts[e[:, 1]]
            proper = (orient2d_many(pa, pb, pc) * orient2d_many(pa, pb, pd) < 0) & (
                orient2d_many(pc, pd, pa) * orient2d_many(pc, pd, pb) < 0
            )
            assert not proper.any()
    # 6. Areas and region membership.
    solid_loops = [lp for o in sorted(closed) if o != container for lp in owner_loops(pts, segments, owner, o)]
    container_loops = owner_loops(pts, segments, owner, container)
    expected = sum(abs(loop_area(lp)) for lp in container_loops) - sum(abs(loop_area(lp)) for lp in solid_loops)
    assert res.areas().sum() == pytest.approx(expected, rel=1e-9, abs=1e-12)
    cent = pts[tri].mean(axis=1)
    assert inside_polygon(cent, container_loops[0]).all()
    for lp in solid_loops:
        assert not inside_polygon(cent, lp).any()
    # 7. No Steiner points, every vertex used.
    assert set(np.unique(tri).tolist()) == set(range(len(pts)))


def run_and_check(sb: SceneBuilder, **kw):
    args = sb.args()
    res = triangulate_air(*args)
    check_air_mesh(res, args[0], args[1], args[2], args[3], set(args[4]), **kw)
    return res


def basic_scene() -> SceneBuilder:
    sb = SceneBuilder()
    sb.add_loop(box_loop(0, 0, 10, 10, 2), "container")
    sb.add_loop(box_loop(2, 2, 4, 4), "box_1")
    sb.add_loop([(6, 6), (8, 6.5), (7.5, 9), (6.2, 8)], "blob_1")
    sb.add_polyline([(1, 7), (3, 8), (5, 7.5), (5.5, 5)], "strand_1")
    sb.add_polyline([(6, 2), (9, 4)], "rod")
    rng = np.random.default_rng(5)
    for p in rng.uniform(0.5, 9.5, (60, 2)):
        if not (1.5 < p[0] < 4.5 and 1.5 < p[1] < 4.5) and not (5.5 < p[0] < 8.5 and 5.5 < p[1] < 9.5):
            sb.points.append(tuple(p))
    return sb


# ------------------------------------------------------------------------------------------------
# Valid scenes
# ------------------------------------------------------------------------------------------------


def test_basic_scene():
    res = run_and_check(basic_scene())
    assert len(res.triangles) > 50


def test_no_free_points_and_concave_solid():
    sb = SceneBuilder()
    sb.add_loop([(0, 0), (6, 0), (6, 6), (0, 6)], "container")
    # A concave "U" whose notch must stay air, and whose hull-Delaunay edges cross its boundary.
    sb.add_loop([(1, 1), (5, 1), (5, 5), (4, 5), (4, 2), (2, 2), (2, 5), (1, 5)], "u_shape")
    run_and_check(sb)


def test_random_scene_with_many_constraints():
    args = bench.random_scene(1500, seed=3)
    res = triangulate_air(*args)
    check_air_mesh(res, *args[:3], args[3], set(args[4]), crossing_check=False)


def test_regular_grid_with_holes():
    args = bench.grid_scene(400)
    res = triangulate_air(*args)
    check_air_mesh(res, *args[:3], args[3], set(args[4]))


@pytest.mark.parametrize("spacing", [1.0, 0.1, 1 / 3])
def test_plain_grid(spacing):
    sb = SceneBuilder()
    n = 9
    last = n - 1
    ring = [(i, 0) for i in range(last)] + [(last, j) for j in range(last)]
    ring += [(last - i, last) for i in range(last)] + [(0, last - j) for j in range(last)]
    sb.add_loop([(i * spacing, j * spacing) for i, j in ring], "container")
    sb.points.extend((i * spacing, j * spacing) for i in range(1, last) for j in range(1, last))
    res = run_and_check(sb)
    assert len(res.triangles) == 2 * last * last


def test_collinear_points():
    sb = SceneBuilder()
    sb.add_loop([(0, 0), (4, 0), (4, 1), (0, 1)], "container")
    sb.points.extend((0.125 * k, 0.5) for k in range(1, 32))  # a row of collinear points
    sb.points.extend((2.0, 0.0625 * k) for k in range(1, 16) if k != 8)  # and a column through it
    run_and_check(sb)


def test_cocircular_points():
    # Twelve integer points exactly on the circle of radius 5, and its centre.
    ring = [(5, 0), (4, 3), (3, 4), (0, 5), (-3, 4), (-4, 3), (-5, 0), (-4, -3), (-3, -4), (0, -5), (3, -4), (4, -3)]
    sb = SceneBuilder()
    sb.add_loop(ring, "container")
    sb.points.append((0, 0))
    run_and_check(sb)
    sb2 = SceneBuilder()
    sb2.add_loop(ring, "container")  # no centre: every diagonal is co-circular with all others
    res = run_and_check(sb2)
    assert len(res.triangles) == 10


def test_strand_on_both_sides_and_crossing_many_edges():
    sb = SceneBuilder()
    sb.add_loop(box_loop(0, 0, 1, 1), "container")
    rng = np.random.default_rng(9)
    sb.points.extend(map(tuple, rng.uniform(0.05, 0.95, (300, 2))))
    # A long strand across the whole random cloud: its segments cross many Delaunay edges.
    sb.add_polyline([(0.02, 0.5), (0.5, 0.52), (0.98, 0.48)], "long_strand")
    res = run_and_check(sb)
    seg_edges = res.edge_segment >= 0
    assert seg_edges.sum() >= 2 * 2  # each strand segment appears in two air triangles (plus the box)


def test_nested_hole_in_ring_solid():
    sb = SceneBuilder()
    sb.add_loop(box_loop(0, 0, 10, 10), "container")
    ring_owner = sb.add_owner("ring", True)
    for lp in (box_loop(2, 2, 8, 8), box_loop(4, 4, 6, 6)):
        b = len(sb.points)
        sb.points.extend(map(tuple, lp))
        sb.segments.extend((b + i, b + (i + 1) % len(lp)) for i in range(len(lp)))
        sb.owner.extend([ring_owner] * len(lp))
    args = sb.args()
    res = triangulate_air(*args)
    assert res.areas().sum() == pytest.approx(100 - 36 + 4)


def test_float32_input_and_container_owner_argument():
    sb = basic_scene()
    pts, segs, owner, names, closed = sb.args()
    res32 = triangulate_air(pts.astype(np.float32), segs, owner, names, closed, container_owner=0)
    res64 = triangulate_air(pts.astype(np.float32).astype(np.float64), segs, owner, names, closed)
    assert res32.points.dtype == np.float64
    np.testing.assert_array_equal(res32.triangles, res64.triangles)


def test_deterministic():
    args = bench.random_scene(800, seed=11)
    r1, r2 = triangulate_air(*args), triangulate_air(*args)
    np.testing.assert_array_equal(r1.triangles, r2.triangles)
    np.testing.assert_array_equal(r1.neighbors, r2.neighbors)
    np.testing.assert_array_equal(r1.edge_segment, r2.edge_segment)


@st.composite
def boxes_scene(draw):
    cells = draw(st.integers(1, 4))
    sb = SceneBuilder()
    sb.add_loop(box_loop(0.0, 0.0, float(cells), float(cells), draw(st.integers(1, 3))), "container")
    for i in range(cells):
        for j in range(cells):
            if not draw(st.booleans()):
                continue
            x0 = i + draw(st.floats(0.05, 0.4))
            y0 = j + draw(st.floats(0.05, 0.4))
            x1 = i + draw(st.floats(0.6, 0.95))
            y1 = j + draw(st.floats(0.6, 0.95))
            sb.add_loop(box_loop(x0, y0, x1, y1, draw(st.integers(1, 2))), f"box_{i}_{j}")
    seed = draw(st.integers(0, 2**31))
    free = np.random.default_rng(seed).uniform(0.0, float(cells), (draw(st.integers(0, 40)), 2))
    # Keep free points in the cell margins (outside every box's possible extent).
    frac = free % 1.0
    keep = (frac < 0.05).any(1) | (frac > 0.95).any(1)
    pts = free[keep & (free > 0).all(1) & (free < cells).all(1)]
    sb.points.extend(map(tuple, np.unique(pts, axis=0)))
    return sb


@settings(max_examples=40, deadline=None)
@given(boxes_scene())
def test_hypothesis_random_boxes(sb):
    run_and_check(sb)


# ------------------------------------------------------------------------------------------------
# Errors
# ------------------------------------------------------------------------------------------------


def _fails(sb: SceneBuilder, *fragments: str):
    with pytest.raises(TriangulationError) as info:
        triangulate_air(*sb.args())
    msg = str(info.value)
    for f in fragments:
        assert f in msg, msg
    assert isinstance(info.value, InputError)
    return msg


def _container() -> SceneBuilder:
    sb = SceneBuilder()
    sb.add_loop(box_loop(0, 0, 10, 10), "container")
    return sb


# What each case adds to a 10 x 10 container (loops and polylines by name, or bare points), and fragments
# of the one error message it must give.
ERROR_CASES = {
    "coincident_corner": ([("loop", box_loop(1, 1, 3, 3), "box_3"), ("loop", box_loop(3, 3, 5, 5), "blob_1")],
                          ("'blob_1'", "'box_3'", "overlap or touch")),
    "coincident_points": ([("points", [(5, 5), (5, 5)])], ("coincident",)),
    # vertex (3, 2) lies on box_3's right side
    "vertex_on_segment": ([("loop", box_loop(1, 1, 3, 3), "box_3"), ("loop", [(3, 2), (5, 1), (5, 3)], "blob_1")],
                          ("objects 'box_3' and 'blob_1' overlap or touch",)),
    "crossing_solids": ([("loop", box_loop(1, 1, 4, 4), "box_3"), ("loop", box_loop(3, 3, 6, 6), "blob_1")],
                        ("'blob_1'", "'box_3'", "overlap or touch")),
    "strand_through_solid": ([("loop", box_loop(1, 1, 4, 4), "box_3"), ("polyline", [(0.5, 2), (5, 2.5)], "strand_2")],
                             ("'box_3'", "'strand_2'", "overlap or touch")),
    # a loose vertex exactly on the strand
    "segment_through_vertex": ([("points", [(5, 5)]), ("polyline", [(2, 2), (8, 8)], "strand")], ("passes exactly through vertex",)),
    "bowtie_loop": ([("loop", [(2, 2), (6, 6), (6, 2), (2, 6)], "bowtie")], ("'bowtie'", "intersects itself")),
    # segment 6->4 runs back over 2->6
    "folded_loop": ([("loop", [(2, 2), (6, 2), (4, 2), (4, 4)], "folded")], ("'folded'", "intersects itself")),
    "solid_outside": ([("loop", box_loop(12, 12, 14, 14), "far_box")], ("'far_box'", "not inside the container 'container'")),
    "strand_outside": ([("polyline", [(11, 1), (12, 2)], "lost_strand")], ("'lost_strand'", "not inside the container")),
    "point_outside": ([("points", [(-1.0, 5.0)])], ("vertex 4", "not inside the container")),
    "solid_inside_solid": ([("loop", box_loop(1, 1, 6, 6), "big"), ("loop", box_loop(2, 2, 3, 3), "small")], ("'big'", "'small'", "overlap")),
    "strand_inside_solid": ([("loop", box_loop(1, 1, 6, 6), "big"), ("polyline", [(2, 2), (3, 3)], "hair")], ("'hair'", "inside object 'big'")),
    "point_inside_solid": ([("loop", box_loop(1, 1, 6, 6), "big"), ("points", [(2.5, 2.5)])], ("inside object 'big'",)),
    # two boxes on a grid sharing a side's interior points exactly (touching, not crossing)
    "touching_on_grid": ([("loop", box_loop(1, 1, 3, 3), "left"), ("loop", [(3, 1.5), (5, 1.5), (5, 2.5), (3, 2.5)], "right")],
                         ("'left'", "'right'", "touch")),
}


@pytest.mark.parametrize("parts, fragments", list(ERROR_CASES.values()), ids=list(ERROR_CASES))
def test_error_names_what_is_wrong(parts, fragments):
    sb = _container()
    for kind, *args in parts:
        if kind == "points":
            sb.points.extend(args[0])
        else:
            getattr(sb, f"add_{kind}")(*args)
    _fails(sb, *fragments)


def test_collinear_run_folded_back_is_no_self_intersection():
    sb = _container()
    sb.add_loop([(2, 2), (4, 2), (6, 2), (4, 4)], "flat")
    triangulate_air(*sb.args())


def test_error_zero_length_and_duplicate_segment():
    sb = _container()
    sb.points.append((5, 5))
    sb.segments.append((4, 4))
    sb.owner.append(sb.add_owner("dot", False))
    _fails(sb, "zero-length", "'dot'")
    sb = _container()
    sb.add_polyline([(2, 2), (3, 3)], "rod")
    sb.segments.append((5, 4))
    sb.owner.append(1)
    _fails(sb, "duplicate segment", "'rod'")


def test_error_open_loop_and_self_touching():
    sb = _container()
    o = sb.add_owner("open", True)
    b = len(sb.points)
    sb.points.extend([(2, 2), (4, 2), (4, 4)])
    sb.segments.extend([(b, b + 1), (b + 1, b + 2)])
    sb.owner.extend([o, o])
    _fails(sb, "'open'", "not a closed loop")
    sb = _container()
    o = sb.add_owner("eight", True)
    b = len(sb.points)
    sb.points.extend([(5, 5), (3, 4), (3, 6), (7, 4), (7, 6)])
    sb.segments.extend([(b, b + 1), (b + 1, b + 2), (b + 2, b), (b, b + 3), (b + 3, b + 4), (b + 4, b)])
    sb.owner.extend([o] * 6)
    _fails(sb, "'eight'", "touches itself")


def test_error_no_container():
    sb = SceneBuilder()
    sb.add_polyline([(0, 0), (1, 0), (1, 1)], "strand")
    _fails(sb, "no closed container")


def test_orientation_sanity_of_helpers():
    assert orient2d((0, 0), (1, 0), (0, 1)) == 1
    assert loop_area(np.asarray(box_loop(0, 0, 2, 3))) == pytest.approx(6)


def test_near_degenerate_ulp_perturbed_points():
    rng = np.random.default_rng(4)
    sb = SceneBuilder()
    sb.add_loop(box_loop(0, 0, 1, 1), "container")
    # Points on the diagonal y = 0.3 + 0.4 x, each coordinate moved by -1, 0 or +1 ulp.
    x = np.linspace(0.05, 0.95, 120)
    line = np.stack([x, 0.3 + 0.4 * x], 1)
    ulp = rng.integers(-1, 2, line.shape)
    line = np.where(ulp > 0, np.nextafter(line, 2), np.where(ulp < 0, np.nextafter(line, -1), line))
    # Points on a circle, also perturbed by single ulps.
    ang = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    circ = 0.5 + 0.2 * np.stack([np.cos(ang), np.sin(ang)], 1)
    circ = np.nextafter(circ, circ + rng.integers(-1, 2, circ.shape))
    sb.points.extend(map(tuple, np.unique(np.concatenate([line, circ]), axis=0)))
    run_and_check(sb)


@pytest.mark.parametrize("exponent", [-700, 600])
def test_exact_only_mode_for_extreme_scales(exponent):
    """Scaling by a power of two is exact and must not change the mesh, even where the float
    filter is switched off (coordinate differences outside its safe range)."""
    args = list(basic_scene().args())
    ref = triangulate_air(*args)
    args[0] = args[0] * 2.0**exponent
    res = triangulate_air(*args)
    np.testing.assert_array_equal(res.triangles, ref.triangles)


def test_air_triangles_remembers_a_geometry_and_returns_copies():
    """The builders' memo (a sweep builds one geometry per point): the same triangles as triangulate_air,
    a fresh copy each call, and new inputs triangulated anew."""
    from airmesh_warp.geometry import triangulate as tri

    pts = np.array([[0, 0], [4, 0], [4, 4], [0, 4], [1, 1], [2, 1], [2, 2], [1, 2]], np.float64)
    segs = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4]])
    owner = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    ref = tri.triangulate_air(pts, segs, owner, ["box", "body"], [0, 1], container_owner=0).triangles
    first = tri.air_triangles(pts, segs, owner, ["box", "body"], [0, 1], container_owner=0)
    first[:] = -1
    again = tri.air_triangles(pts, segs, owner, ["other", "names"], [0, 1], container_owner=0)
    assert np.array_equal(again, ref)
    moved = pts.copy()
    moved[4:] += 0.5
    assert np.array_equal(tri.air_triangles(moved, segs, owner, ["box", "body"], [0, 1], container_owner=0),
                          tri.triangulate_air(moved, segs, owner, ["box", "body"], [0, 1], container_owner=0).triangles)


def test_hilbert_order_of_few_points_is_the_numpy_one(monkeypatch):
    """hilbert_order's Python-int loop for a few points (a body's corners) gives the order of its numpy loop."""
    from airmesh_warp.geometry import triangulate as tri

    rng = np.random.default_rng(5)
    cases = [rng.random((int(rng.integers(1, tri._SMALL + 1)), 2)) for _ in range(200)]
    cases += [rng.integers(0, 3, (20, 2)).astype(float), np.ones((4, 2)), rng.random((tri._SMALL, 2)) * 1e-9 + 7.0]
    small = [tri.hilbert_order(p) for p in cases]
    monkeypatch.setattr(tri, "_SMALL", 0)
    for p, order in zip(cases, small):
        np.testing.assert_array_equal(order, tri.hilbert_order(p))


@pytest.mark.parametrize("scene", ["random", "grid"])
def test_numpy_region_labels_are_the_flood_fills(scene):
    """_components labels the regions as _Mesh.components' flood fill does (a region's label: the rank of
    its lowest triangle), on a mesh with many holes and strands."""
    from airmesh_warp.geometry import triangulate as tri
    from airmesh_warp.geometry import triangulate_regions as regions

    args = bench.random_scene(1500, seed=4) if scene == "random" else bench.grid_scene(200)
    pts, segs, owner = tri.validated_arrays(*args[:4])
    closed = {int(o) for o in args[4]}
    mesh = tri._Mesh(pts)
    mesh.insert_points(tri.hilbert_order(pts).tolist())
    mesh.insert_segments(segs, owner, tri.check_vertices_and_segments(pts, segs, owner, tri.OwnerNames(args[3]), closed), tri.OwnerNames(args[3]))
    seg_closed = np.isin(owner, sorted(closed))
    flood = np.asarray(mesh.components(seg_closed.tolist()))
    labels = regions._components(np.asarray(mesh.TW), np.asarray(mesh.C), seg_closed)
    assert flood.max() >= 10
    np.testing.assert_array_equal(labels, flood)
