"""3D remeshing (remesh3d.py, kernels/remesh3d.py): the tet quality against float64, flips that keep the air
mesh valid and conforming while one sheet slides past another, and layers_slide_3d with and without flips."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp.geometry.measures import tet_qualities
from airmesh_warp.geometry.tetrahedralize import check_conforming, face_keys, nonpositive_tets, tet_faces
from airmesh_warp.kernels import remesh3d as kr3
from airmesh_warp.model3d import air_tets
from airmesh_warp.remesh3d import TetRemesher, _six_volumes
from airmesh_warp.remesh3d_candidates import Candidates
from airmesh_warp.remesh3d_entries import SortedEntries
from airmesh_warp.scenes import BUILTIN
from airmesh_warp.simulation import Simulation


def quality64(p):
    """The paper's eq. 4 in float64: 6 sqrt(2) V / l_rms^3 for (n, 4, 3) corners."""
    a, b, c, d = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
    v = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0
    s = sum(((x - y) ** 2).sum(1) for x, y in ((b, a), (c, a), (d, a), (c, b), (d, b), (d, c)))
    return 6.0 * np.sqrt(2.0) * v / (s / 6.0) ** 1.5


def test_tet_quality_matches_float64_and_ignores_scale(device):
    rng = np.random.default_rng(3)
    p = rng.uniform(-1.0, 1.0, (64, 4, 3))
    p[0] = [[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0], [0.5, np.sqrt(3) / 6, np.sqrt(2.0 / 3.0)]]  # regular: 1
    out = []
    for scale in (1.0, 1e-3, 1e3):
        q = wp.zeros(len(p), dtype=float, device=device)
        pts = wp.array((scale * p).reshape(-1, 3).astype(np.float32), dtype=wp.vec3, device=device)
        wp.launch(kr3.eval_tet_quality, dim=len(p), inputs=[pts, q], device=device)
        out.append(q.numpy())
    ref = quality64(p)
    assert abs(ref[0] - 1.0) < 1e-12
    np.testing.assert_allclose(tet_qualities(p.reshape(-1, 3), np.arange(4 * len(p)).reshape(-1, 4)), ref, rtol=1e-12)  # the host's
    for q in out:
        np.testing.assert_allclose(q, ref, rtol=2e-4, atol=2e-5)


def slide_case(resolution=6):
    """layers_slide_3d's air mesh with its top sheet moved along the wave by hand: (points, tets, the sheet and
    cover triangles that are air faces, top sheet ids, scene values)."""
    scene = BUILTIN["layers_slide_3d"]
    values = scene.resolve({"resolution": resolution})
    b = scene.builder(values)
    x = b.arrays()[0]
    tets = air_tets(b, x).astype(np.int64)
    in_air = np.zeros(len(x), bool)
    in_air[tets.ravel()] = True
    tris = np.vstack([o.start + o.faces for o in list(b.objects) + list(b.colliders)])
    return x, tets, tris[in_air[tris].all(1)], b.top.indices, values


def moved(x, top, values, shift):
    p = x.copy()
    p[top, 0] += shift
    p[top, 1] = values["gap"] + values["wave"] * np.sin(2.0 * np.pi * p[top, 0] / values["wavelength"])
    return p


def test_flips_keep_a_sliding_layer_valid_and_conforming(device):
    x, tets, surface, top, values = slide_case()
    remesher = TetRemesher(tets, surface, device, flip_quality=0.3)
    rest = _six_volumes(x, tets)
    fraction = np.full(len(tets), 0.05)
    flips = 0
    steps = 60
    for s in range(1, steps + 1):
        p = moved(x, top, values, 0.1 * s / steps)  # 1 cell in all
        r = remesher.remesh(wp.array(p.astype(np.float32), dtype=wp.vec3, device=device), rest, fraction)
        rest, fraction, flips = r.rest, r.fraction, flips + r.flips
        t = remesher.tets
        assert len(nonpositive_tets(p, t)) == 0, f"step {s}"
        assert len(check_conforming(t, surface)) == 0, f"step {s}"
        _, uses = np.unique(face_keys(tet_faces(t)), return_counts=True)
        assert uses.max() <= 2
        assert np.array_equal(r.tets, t) and len(r.rest) == len(t) and np.all(r.rest > 0.0)
    assert flips > 50
    # the adjacency kept up round by round is the one built from scratch
    fresh = TetRemesher(remesher.tets, surface, "cpu")
    assert {tuple(sorted(p)) for p in remesher.face_pairs.tolist()} == {tuple(sorted(p)) for p in fresh.face_pairs.tolist()}
    for n in fresh.removals:
        mine = {(tuple(e), tuple(sorted(t))) for e, t in zip(remesher.removals[n][0].tolist(), remesher.removals[n][1].tolist())}
        assert mine == {(tuple(e), tuple(sorted(t))) for e, t in zip(fresh.removals[n][0].tolist(), fresh.removals[n][1].tolist())}
    np.testing.assert_allclose(rest.sum(), _six_volumes(x, tets).sum(), rtol=1e-9)  # flips share rest out
    # the same slide without flips inverts tets
    assert len(nonpositive_tets(moved(x, top, values, 0.1), tets)) > 0


def test_adjacency_edits_make_the_flips_a_rebuild_makes():
    """Rounds that edit the adjacency and mark only the new candidates flip exactly as rounds that list and
    mark every candidate anew (remesh3d_adjacency.TetAdjacency.rebuild_fraction 0)."""
    x, tets, surface, top, values = slide_case()
    runs = []
    for fraction in (0.0, np.inf):
        remesher = TetRemesher(tets, surface, "cpu", flip_quality=0.3, adjacency="sorted")  # the sorted entries' edits
        remesher.adjacency.rebuild_fraction = fraction
        rest, frac, out = _six_volumes(x, tets), np.full(len(tets), 0.05), []
        for s in range(1, 31):
            p = moved(x, top, values, 0.1 * s / 30)
            r = remesher.remesh(wp.array(p.astype(np.float32), dtype=wp.vec3, device="cpu"), rest, frac)
            rest, frac = r.rest, r.fraction
            out.append((r.tets, r.rest, r.rounds))
        runs.append((out, remesher.adjacency.edits > 0))
    (rebuilt, edited_there), (edited, edited_here) = runs
    assert edited_here and not edited_there
    assert sum(rounds > 1 for _, _, rounds in edited) > 0  # the edits were used
    for (t0, r0, n0), (t1, r1, n1) in zip(rebuilt, edited):
        assert np.array_equal(t0, t1) and np.array_equal(r0, r1) and n0 == n1


def test_kept_ring_walks_are_the_walks_of_the_tets_now():
    """A ring candidate keeps its walk (ring, top, kind) between markings and rounds: after rounds that edit the
    lists, a marking with the kept walks gives what one that walks every candidate again gives."""
    x, tets, surface, top, values = slide_case()
    remesher = TetRemesher(tets, surface, "cpu", flip_quality=0.3, adjacency="sorted")
    remesher.adjacency.rebuild_fraction = np.inf  # every round edits the lists: their candidates live on
    rest, frac = _six_volumes(x, tets), np.full(len(tets), 0.05)
    for s in range(1, 21):
        p = moved(x, top, values, 0.1 * s / 30)
        r = remesher.remesh(wp.array(p.astype(np.float32), dtype=wp.vec3, device="cpu"), rest, frac)
        rest, frac = r.rest, r.fraction
    assert remesher.adjacency.edits > 0
    xs = wp.array(moved(x, top, values, 0.1 * 25 / 30).astype(np.float32), dtype=wp.vec3, device="cpu")  # some to flip
    rl = remesher.adjacency.ring_list
    live = rl.live_rows()
    live = np.arange(rl.n) if live is None else live
    kept_walks = np.count_nonzero(rl.marks[2][live] != kr3.RING_UNWALKED)
    remesher._mark_all(xs, xs)
    kept = [np.take(m, live, axis=0) for m in rl.marks]
    for m in rl.marks[2:]:
        m[:] = 0  # every walk forgotten (RING_UNWALKED)
    remesher._device_stale = True
    remesher._mark_all(xs, xs)
    again = [np.take(m, live, axis=0) for m in rl.marks]
    assert kept_walks > 50 and np.count_nonzero(again[0] > 0) > 0
    np.testing.assert_array_equal(kept[0], again[0])  # gains
    np.testing.assert_array_equal(kept[1], again[1])  # fans chosen
    walked = again[2] != kr3.RING_UNWALKED
    np.testing.assert_array_equal(kept[2][walked], again[2][walked])
    ring = walked & (again[2] != kr3.RING_NONE)
    np.testing.assert_array_equal(kept[3][ring], again[3][ring])
    np.testing.assert_array_equal(kept[4][ring], again[4][ring])


def test_sorted_entries_after_random_edits_are_a_fresh_stable_sort():
    """SortedEntries (a base, its deleted entries marked, and a delta) after random sequences of deletions and
    insertions, merges included: its runs, lookups and merged arrays are those of one list kept by the rule
    (new entries after the kept ones of their key, in the order given)."""
    rng = np.random.default_rng(2)
    for trial in range(40):
        bound = int(rng.integers(5, 60))
        keys = np.sort(rng.integers(0, bound, int(rng.integers(0, 80))))
        entries = SortedEntries(keys, np.arange(len(keys)), bound)
        entries.merge_fraction = [1.0 / 16.0, 0.5, np.inf][trial % 3]
        ref = list(zip(keys.tolist(), range(len(keys))))  # the reference: one list, edited by the rule
        owner = len(keys)
        for _ in range(int(rng.integers(1, 12))):
            gone = [ref[i] for i in rng.choice(len(ref), min(len(ref), int(rng.integers(0, 6))), replace=False)] if ref else []
            new = [(int(k), owner + j) for j, k in enumerate(rng.integers(0, bound, int(rng.integers(0, 6))))]
            owner += len(new)
            entries.edit(*(np.array([e[i] for e in gone], np.int64) for i in (0, 1)), *(np.array([e[i] for e in new], np.int64) for i in (0, 1)))
            ref = [e for e in ref if e not in gone]
            for e in new:  # after the last entry of its key
                at = max([i + 1 for i, r in enumerate(ref) if r[0] <= e[0]], default=0)
                ref.insert(at, e)
            query = np.arange(bound, dtype=np.int64)
            start, size, k, o = entries.runs(query)
            for q in range(bound):
                assert o[start[q] : start[q] + size[q]].tolist() == [r[1] for r in ref if r[0] == q], trial
                assert (k[start[q] : start[q] + size[q]] == q).all()
            probe = rng.integers(0, bound + 3, 300)  # unsorted and past 256: the sorted search path
            assert np.array_equal(entries.has(probe), np.isin(probe, [r[0] for r in ref])), trial
            assert len(entries) == len(ref)
        merged = entries.arrays()
        assert merged[0].tolist() == [r[0] for r in ref] and merged[1].tolist() == [r[1] for r in ref]


def test_candidate_lists_after_random_replacements_are_a_fresh_list():
    """Candidates (a base and a delta, marks carried) after random replacements of keys' rows: its rows, marks
    and marked rows (in key order) are those of a list rebuilt from scratch."""
    rng = np.random.default_rng(4)
    for trial in range(40):
        bound = 50
        keys = np.sort(rng.choice(bound, int(rng.integers(0, 30)), replace=False))
        ref = {int(k): (int(k) * 10, float(rng.uniform(-1, 1))) for k in keys}  # key: (payload, mark)
        lst = Candidates(keys, [keys * 10], bound)
        lst.merge_fraction = [1.0 / 16.0, 0.5, np.inf][trial % 3]
        lst.set_marks([np.array([ref[k][1] for k in keys.tolist()], np.float32)])
        for step in range(int(rng.integers(1, 10))):
            gone = np.unique(rng.integers(0, bound, int(rng.integers(0, 6))))
            new = np.setdiff1d(np.unique(rng.integers(0, bound, int(rng.integers(0, 6)))), np.setdiff1d(list(ref), gone))
            new = new[np.isin(new, gone)] if step % 2 else new  # the remesher's case (new keys among those touched) and any
            for k in gone.tolist():
                ref.pop(k, None)
            rows = lst.replace(np.union1d(gone, new), new, [new * 10 + step])
            marks = rng.uniform(-1, 1, len(new)).astype(np.float32)
            lst.put_marks(rows, [marks])
            for k, m, r in zip(new.tolist(), marks.tolist(), rows.tolist()):
                ref[k] = (k * 10 + step, m)
                assert lst.take(0, np.array([r]))[0] == k * 10 + step
            want = sorted(ref)
            assert len(lst) == len(want)
            hit = lst.marked()
            assert [int(lst.take(0, hit[i : i + 1])[0]) // 10 for i in range(len(hit))] == [k for k in want if ref[k][1] > 0], trial
            np.testing.assert_array_equal(lst.take_mark(0, hit), np.array([ref[k][1] for k in want if ref[k][1] > 0], np.float32))
        k, (payload,), (mark,) = lst.arrays()
        assert k.tolist() == sorted(ref) and payload.tolist() == [ref[x][0] for x in sorted(ref)]
        np.testing.assert_array_equal(mark, np.array([ref[x][1] for x in sorted(ref)], np.float32))


def test_remesh_with_nothing_to_do_changes_nothing():
    x, tets, surface, _, _ = slide_case()
    remesher = TetRemesher(tets, surface, "cpu", flip_quality=0.0)  # below every quality: no candidate
    r = remesher.remesh(wp.array(x.astype(np.float32), dtype=wp.vec3, device="cpu"), np.ones(len(tets)), np.full(len(tets), 0.1))
    assert r.flips == 0 and r.rounds == 1
    assert np.array_equal(r.tets, tets) and np.array_equal(r.source, np.arange(len(tets)))


SLIDE = {"resolution": 6, "frames": 60}


@pytest.mark.parametrize("flips", [True, False, "rescue"])
def test_layers_slide_with_flips_and_lock_without(flips):
    """Flips every substep: the sheet slides, clean. No flips at all: the air locks it. Without remeshing but with
    rescue_flips (the default): the frames that lock beyond max_substeps are run again after flips of their
    slivers, clean at this size (one frame flips)."""
    scene = BUILTIN["layers_slide_3d"]
    off = {**SLIDE, "remesh_interval": 0, "quality_floor": 0.0}
    over = dict(SLIDE) if flips is True else off if flips == "rescue" else {**off, "rescue_flips": False}
    sim = Simulation(scene, scene.resolve(over), device="cpu")
    top = sim.model.objects[1]
    x0 = sim.positions()[top.start : top.start + top.count, 0]
    for _ in range(SLIDE["frames"]):
        sim.step_frame()
    shift = float(np.mean(sim.positions()[top.start : top.start + top.count, 0] - x0))
    inverted = max(m.inverted for m in sim.history)
    pairs = sum(m.intersections for m in sim.history)
    if flips:
        assert inverted == 0 and pairs == 0
        assert sum(m.flips for m in sim.history) > 0
        assert shift > 0.09  # the pull is 0.1 m
        tets = sim.model.air.elements
        assert len(nonpositive_tets(sim.positions(), tets)) == 0
        in_air = np.zeros(sim.model.num_particles, bool)
        in_air[tets.ravel()] = True
        claimed = sim.model.check_triangles[in_air[sim.model.check_triangles].all(1)]
        assert len(claimed) > 0 and len(check_conforming(tets, claimed)) == 0  # still conforming after the flips
    elif flips == "rescue":
        assert inverted == 0 and pairs == 0 and shift > 0.09
        assert 0 < sum(m.flips > 0 for m in sim.history) < 5 and not any(m.unresolved for m in sim.history)
    else:
        # measured at this size: the air locks the sheet and inverts
        assert inverted > 0 and pairs > 0
        assert shift < 0.085


def test_a_redone_frame_puts_the_tets_back():
    """adaptive_substeps redoes a frame from its start: the air tets of before its flips come back, with their
    count, rest values and colors, and the solver runs on them."""
    scene = BUILTIN["layers_slide_3d"]
    sim = Simulation(scene, scene.resolve({"resolution": 6}), device="cpu")
    air = sim.model.air
    saved = (air.elements.copy(), air.rest.numpy().copy(), air.min_fraction.copy(), air.colors.copy(), list(air.offsets))
    start = (wp.clone(sim.state.x), wp.clone(sim.state.v), sim.state.time, 0)
    for _ in range(40):
        sim.step_frame()
    assert sum(m.flips for m in sim.history) > 0 and not np.array_equal(air.elements, saved[0])
    sim._start_air = saved
    sim._restore(start)
    assert np.array_equal(air.elements, saved[0]) and air.count == len(saved[0])
    np.testing.assert_array_equal(air.rest.numpy(), saved[1].astype(np.float32))
    assert np.array_equal(sim.remesher.tets, saved[0])
    m = sim.step_frame()
    assert m.inverted == 0 and m.intersections == 0


def test_lookahead_flips_the_tets_about_to_invert():
    """remesh_lookahead: with flip_quality 0 nothing is worth a flip now, only the tets that would invert at
    the current velocities within the lookahead; their flips leave fewer of them inverted then."""
    x, tets, surface, top, values = slide_case()
    ahead = moved(x, top, values, 0.05)
    tau = 0.01
    v = wp.array(((ahead - x) / tau).astype(np.float32), dtype=wp.vec3, device="cpu")
    xs = wp.array(x.astype(np.float32), dtype=wp.vec3, device="cpu")
    rest, fraction = _six_volumes(x, tets), np.full(len(tets), 0.05)
    assert TetRemesher(tets, surface, "cpu", flip_quality=0.0).remesh(xs, rest, fraction).flips == 0
    remesher = TetRemesher(tets, surface, "cpu", flip_quality=0.0)
    r = remesher.remesh(xs, rest, fraction, v, tau)
    assert r.flips > 0
    assert len(nonpositive_tets(x, remesher.tets)) == 0  # valid now
    assert len(nonpositive_tets(ahead, remesher.tets)) < len(nonpositive_tets(ahead, tets))


def test_marked_rings_and_gains_match_a_float64_search():
    """mark_edge_removals against numpy: each ring it walked has the candidate's tets as (u, w, r_j, r_j+1)
    and its top on the positive side of (r0, r1); its gain is the best of every fan evaluated in float64 (the
    kernel stops fans early), and its fan one of the best."""
    x, tets, surface, top, values = slide_case()
    p = moved(x, top, values, 0.04)
    remesher = TetRemesher(tets, surface, "cpu", flip_quality=0.3)
    xs = wp.array(p.astype(np.float32), dtype=wp.vec3, device="cpu")
    remesher._mark_all(xs, xs)
    a = remesher.adjacency
    gains, choice, walked, rings, tops = a.ring_list.arrays()[2]
    fq, fh = remesher.flip_quality, remesher.flip_hysteresis
    checked = marked = 0
    for i in np.flatnonzero(rings.any(1)):  # the candidates the kernel walked (fresh buffers: the rest are 0)
        n, (u, w) = int(a.ring_degree[i]), a.ring_edges[i]
        s = n + 1 if walked[i] == kr3.RING_OPEN else n
        ring, top_, bottom = rings[i, :s], tops[i], u + w - tops[i]
        sides = [(ring[j], ring[(j + 1) % s]) for j in range(n)]
        assert {frozenset((u, w, *side)) for side in sides} == {frozenset(tets[t]) for t in a.ring_tets[i, :n]}
        assert _six_volumes(p, np.array([[ring[0], ring[1], bottom, top_]]))[0] > 0
        before = quality64(p[tets[a.ring_tets[i, :n]]]).min()
        fan_gains = []
        for c in range(1 if s == 3 else s):
            fan = [ring[(c + j) % s] for j in range(s)]
            new = [t for j in range(1, s - 1) for t in ((fan[0], fan[j], fan[j + 1], top_), (fan[j], fan[0], fan[j + 1], bottom))]
            after = quality64(p[np.array(new)]).min()
            fan_gains.append(after - before if after > 0 and before < fq and after > before * (1 + fh) else 0.0)
        np.testing.assert_allclose(gains[i], max(fan_gains), atol=2e-5)
        if gains[i] > 0:
            marked += 1
            assert fan_gains[choice[i]] >= max(fan_gains) - 2e-5
        checked += 1
    assert checked > 50 and marked > 10


def _decision(before, after, before_ahead, after_ahead, flip_quality, flip_hysteresis):
    """kernels.remesh.flip_decision in float64."""
    if after <= 0.0 or after_ahead <= 0.0:
        return 0.0
    if before_ahead <= 0.0:
        return after_ahead - before_ahead
    if before >= flip_quality:
        return 0.0
    return after - before if after > before * (1.0 + flip_hysteresis) else 0.0


def test_lookahead_gains_take_every_new_tet_ahead():
    """With lookahead, an edge removal of tets about to invert gains the minimum quality of all its new tets ahead
    (against the old ones' ahead), as a float64 search over every fan finds it: not only the last fan triangle's."""
    x, tets, surface, top, values = slide_case()
    now, later = moved(x, top, values, 0.0), moved(x, top, values, 0.1)  # a cell ahead: tets about to invert
    remesher = TetRemesher(tets, surface, "cpu", flip_quality=0.3)
    xs, ahead = (wp.array(q.astype(np.float32), dtype=wp.vec3, device="cpu") for q in (now, later))
    remesher._mark_all(xs, ahead)
    a = remesher.adjacency
    gains, choice, walked, rings, tops = a.ring_list.arrays()[2]
    fq, fh = remesher.flip_quality, remesher.flip_hysteresis
    checked = 0
    for i in np.flatnonzero((walked != kr3.RING_UNWALKED) & (walked != kr3.RING_NONE)):
        n, (u, w) = int(a.ring_degree[i]), a.ring_edges[i]
        old = tets[a.ring_tets[i, :n]]
        before, before_ahead = quality64(now[old]).min(), quality64(later[old]).min()
        if before_ahead > 0.0 or before <= 0.0:
            continue  # not about to invert
        s = n + 1 if walked[i] == kr3.RING_OPEN else n
        ring, top_, bottom = rings[i, :s], tops[i], u + w - tops[i]
        fan_gains = []
        for c in range(1 if s == 3 else s):
            fan = [ring[(c + j) % s] for j in range(s)]
            new = np.array([t for j in range(1, s - 1) for t in ((fan[0], fan[j], fan[j + 1], top_), (fan[j], fan[0], fan[j + 1], bottom))])
            fan_gains.append(_decision(before, quality64(now[new]).min(), before_ahead, quality64(later[new]).min(), fq, fh))
        np.testing.assert_allclose(gains[i], max(fan_gains), atol=2e-5)
        checked += gains[i] > 0
    assert checked > 5


@pytest.mark.parametrize("moving, flips", [(None, 1), ([False, False, False, True, True], 1), ([False, False, False, False, True], 0)])
def test_flips_keep_a_moving_vertex_in_every_new_tet(moving, flips):
    """Three needle tets around the edge d-e that pierces triangle abc: the 3-2 flip makes (a, b, c, d) and (a, b, c, e).
    With ``moving`` (the simulated particles) a flip whose new tet has only fixed vertices is refused: such a tet
    constrains nothing, and a deforming body would invert it (rescue_flips of the garment scenes)."""
    h = np.sqrt(3.0) / 2.0
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, h, 0.0], [0.5, h / 3, -0.8], [0.5, h / 3, 0.8]])
    tets = np.array([[3, 4, 0, 1], [3, 4, 1, 2], [3, 4, 2, 0]])
    tets[_six_volumes(x, tets) < 0] = tets[_six_volumes(x, tets) < 0][:, [1, 0, 2, 3]]
    remesher = TetRemesher(tets, np.zeros((0, 3), np.int64), "cpu", flip_quality=1.0, moving=moving)
    r = remesher.remesh(wp.array(x.astype(np.float32), dtype=wp.vec3, device="cpu"), _six_volumes(x, tets), np.full(3, 0.05))
    assert r.flips32 == flips and r.flips == flips
    assert len(nonpositive_tets(x, r.tets)) == 0
    if moving is not None:
        assert np.asarray(moving)[r.tets].any(axis=1).all()


def test_a_rescue_that_does_not_help_is_put_back():
    """layers_squeeze_3d pressed to 1e-4 of rest (the quick 3d_total_compression): frame 26 stays inverted at
    max_substeps, and the rescue's flips of the pressed layers' tets end that frame worse, so its run is put back:
    the positions and the air are bit for bit those of the run without rescue_flips (kept, the rescue left 13
    inverted tets and 1,006 intersecting pairs over the case against 3 and 0)."""
    scene = BUILTIN["layers_squeeze_3d"]
    runs = []
    for rescue in (True, False):
        sim = Simulation(scene, scene.resolve({"compress_ratio": 1e-4, "min_area_fraction": 1e-5, "layers": 3, "resolution": 8,
                                               "rescue_flips": rescue}), device="cpu")
        for _ in range(27):
            sim.step_frame()
        runs.append((sim.positions(), sim.model.air.elements.copy(), [m.unresolved for m in sim.history], sim._rescuer is not None))
    (x_on, air_on, unresolved_on, tried), (x_off, air_off, unresolved_off, _) = runs
    assert tried and any(unresolved_on) and unresolved_on == unresolved_off
    assert np.array_equal(x_on, x_off) and np.array_equal(air_on, air_off)
