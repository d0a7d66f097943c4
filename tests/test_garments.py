"""Garments from the user's files (issue 13): mesh input, the 3D scene file, its bad input, the conforming
air mesh and the garment_on_body_3d scene at a small size."""

import itertools

import numpy as np
import pytest

meshio = pytest.importorskip("meshio")  # a dependency, but not staged on the GPU machines (shared/gpu)
from pxr import Gf, Usd, UsdGeom, Vt

from airmesh_warp import Simulation, load_scene
from airmesh_warp.errors import InputError
from airmesh_warp.garments import Body, build_garments
from airmesh_warp.geometry.conforming_air import FLAT_QUALITY, Surface, _RecoveryMesh, conforming_air
from airmesh_warp.geometry.intersections3d import count_triangle_intersections
from airmesh_warp.geometry.measures import tet_qualities
from airmesh_warp.geometry.tetrahedralize import check_conforming, delaunay_tets, face_keys, mesh_report, nonpositive_tets, tet_faces
from airmesh_warp.mesh_io import Interpolator, MeshData, read_mesh
from airmesh_warp.scene import SceneDef
from airmesh_warp.scenes import garment_on_body_3d as gob
from airmesh_warp.scenes.garment_on_body_3d import SCENE, garment_meshes, write_example_files
from airmesh_warp.shapes import capsule_surface
from airmesh_warp.tools.cli import main

# margin 0.045, not the default 0.04: at this size the arm's cap ring beyond the sleeves' ends lies 0.046 m from the
# cloth, so at 0.04 it has no air, and the fast bend brings the outer sleeve's end onto it at frame 7-8 in 3 of
# jitter seeds 1-4 (docs/LIMITS.md); at 0.045 all four, and the unjittered arms of both splits, run clean
SMALL = {"around": 10, "along": 6, "inner_around": 12, "inner_rings": 8, "outer_around": 10, "outer_rings": 7, "frames": 40,
         "period": 0.6, "ramp": 0.1, "margin": 0.045}


@pytest.fixture(scope="module")
def small():
    return SCENE.resolve(SMALL)


@pytest.fixture
def files(tmp_path, small):
    """The small scene as files (OBJ sleeves, USD arm, TOML), to be spoiled one way or another."""
    write_example_files(str(tmp_path), small)
    return tmp_path


def run(*argv):
    return main(["run", *argv, "--quiet", "--device", "cpu"])


def one_error(capsys):
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    return lines[0]


# -- mesh input -----------------------------------------------------------------------------------


def test_obj_and_ply_keep_vertex_ids_and_split_quads(tmp_path):
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]], float)
    cells = [("quad", np.array([[0, 1, 2, 3]])), ("triangle", np.array([[1, 4, 2]]))]
    for ext in ("obj", "ply"):
        path = str(tmp_path / f"m.{ext}")
        meshio.write_points_cells(path, pts, cells)
        m = read_mesh(path)
        assert np.allclose(m.points, pts) and m.samples is None
        assert sorted(map(tuple, np.sort(m.triangles, axis=1))) == [(0, 1, 2), (0, 2, 3), (1, 2, 4)]


def _usd_mesh(path, points_by_time, tris, up="Y", meters=1.0, tcps=24.0, prim="/Body"):
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, up)
    UsdGeom.SetStageMetersPerUnit(stage, meters)
    stage.SetTimeCodesPerSecond(tcps)
    mesh = UsdGeom.Mesh.Define(stage, prim)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(tris)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(np.asarray(tris).ravel().tolist()))
    attr = mesh.CreatePointsAttr()
    for code, pts in points_by_time.items():
        value = Vt.Vec3fArray([Gf.Vec3f(*map(float, p)) for p in pts])
        attr.Set(value, Usd.TimeCode.Default() if code is None else Usd.TimeCode(code))
    stage.GetRootLayer().Save()


def test_usd_time_samples_units_and_up_axis(tmp_path):
    tri = np.array([[0, 1, 2]])
    p0 = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1]], float)  # Z-up, centimetres
    path = tmp_path / "b.usda"
    _usd_mesh(path, {10: p0, 22: p0 + [0, 0, 12]}, tri, up="Z", meters=0.01, tcps=24.0)
    m = read_mesh(str(path), "/Body")
    assert np.allclose(m.times, [0.0, 0.5])  # first sample at t = 0, 12 codes at 24 codes/s
    # (x, y, z) in Z-up -> (x, z, -y) in Y-up, times 0.01 m
    assert np.allclose(m.points, [[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]])
    assert np.allclose(m.samples[1] - m.samples[0], [0, 0.12, 0])
    at = Interpolator(m.times, m.samples)
    assert np.allclose(at(0.25), m.samples[0] + [0, 0.06, 0]) and np.allclose(at(9.0), m.samples[1])


def test_animated_collider_follows_its_samples_to_substeps(files, small):
    scene = load_scene(str(files / "garment_on_body_3d.toml"))
    sim = Simulation(scene, scene.resolve({"frames": 3, "adaptive_substeps": False}), device="cpu")
    arm = read_mesh(str(files / "arm.usdc"), "/Arm")
    at = Interpolator(arm.times, arm.samples)
    for _ in range(3):
        sim.step_frame()
    c = sim.model.colliders[0]
    x = sim.positions()[c.start : c.start + c.count]
    assert np.abs(x - at(3.0 / small["fps"])).max() < 1e-6  # 3 frames of 60 fps: between the 30 fps samples


# -- bad input ------------------------------------------------------------------------------------


def _rewrite_obj(path, points=None, tris=None):
    m = read_mesh(str(path))
    meshio.write_points_cells(str(path), m.points if points is None else points, [("triangle", m.triangles if tris is None else tris)])


def test_missing_file_prim_and_not_a_mesh(files, capsys):
    toml = files / "garment_on_body_3d.toml"
    text = toml.read_text()
    out = files / "out.usdc"
    toml.write_text(text.replace("inner_sleeve.obj", "shirt.obj"))
    assert run(str(toml), "--out", str(out)) == 2
    assert "cloth 'inner_sleeve'" in (e := one_error(capsys)) and "shirt.obj' does not exist" in e
    toml.write_text(text.replace('prim = "/Arm"', 'prim = "/Body"'))
    assert run(str(toml), "--out", str(out)) == 2
    assert "collider 'arm'" in (e := one_error(capsys)) and "prim '/Body' does not exist" in e
    (files / "inner_sleeve.obj").write_text("this is not a mesh\n")
    toml.write_text(text)
    assert run(str(toml), "--out", str(out)) == 2
    assert "cloth 'inner_sleeve'" in one_error(capsys)
    assert not out.exists()


@pytest.mark.parametrize("spoil, words", [
    ("degenerate", ["triangle 0", "zero area"]),
    ("nonmanifold", ["non-manifold"]),
    ("flipped", ["not consistently oriented"]),
    ("self_intersecting", ["intersect", "self-intersecting"]),
    ("unused_vertex", ["belongs to no triangle"]),
    ("nan", ["non-finite vertex position"]),
    ("seam", ["vertices 3 and N are at the same point (2 such points)", "Merge by Distance"]),
])
def test_bad_surfaces_are_refused_by_name(files, spoil, words):
    path = files / "outer_sleeve.obj"
    m = read_mesh(str(path))
    pts, tris = m.points.copy(), m.triangles.copy()
    if spoil == "degenerate":
        pts[tris[0, 2]] = 0.5 * (pts[tris[0, 0]] + pts[tris[0, 1]])
    elif spoil == "nonmanifold":
        a, b = tris[0, 0], tris[0, 2]  # an edge inside the sleeve: now in three triangles
        pts = np.vstack([pts, pts[a] + [0.0, 0.0, 0.3]])
        tris = np.vstack([tris, [a, b, len(pts) - 1]])
    elif spoil == "flipped":
        tris[5] = tris[5, [0, 2, 1]]
    elif spoil == "self_intersecting":
        far = np.argmax(pts[:, 0])  # the vertex farthest along the sleeve, pushed through its far side
        pts[far] = pts[far] * [1.0, -1.3, -1.3]
    elif spoil == "unused_vertex":
        pts = np.vstack([pts, [9.0, 9.0, 9.0]])
    elif spoil == "nan":
        pts[3, 1] = np.nan
    elif spoil == "seam":  # vertices 7 and 3 split off one triangle each, as panels not welded: 3's twin is the last
        for v in (7, 3):
            k = int(np.nonzero((tris == v).any(axis=1))[0][0])
            pts = np.vstack([pts, pts[v]])
            tris[k][tris[k] == v] = len(pts) - 1
        words = [w.replace("N", str(len(pts) - 1)) for w in words]
    _rewrite_obj(path, pts, tris)
    with pytest.raises(InputError) as exc:
        scene = load_scene(str(files / "garment_on_body_3d.toml"))
        scene.builder(scene.resolve())
    msg = str(exc.value)
    assert "cloth 'outer_sleeve'" in msg and "outer_sleeve.obj" in msg and all(w in msg for w in words), msg


def test_garments_that_start_intersecting(files, capsys):
    path = files / "outer_sleeve.obj"
    m = read_mesh(str(path))
    _rewrite_obj(path, m.points * [1.0, 0.75, 1.0])  # flattened through the inner sleeve
    out = files / "out.usdc"
    assert run(str(files / "garment_on_body_3d.toml"), "--out", str(out)) == 2
    e = one_error(capsys)
    assert "cloth 'inner_sleeve'" in e and "cloth 'outer_sleeve'" in e and "at the start" in e and not out.exists()
    _rewrite_obj(path, m.points)
    inner = read_mesh(str(files / "inner_sleeve.obj"))
    _rewrite_obj(files / "inner_sleeve.obj", inner.points * [1.0, 0.5, 1.0])  # flattened through the arm
    assert run(str(files / "garment_on_body_3d.toml"), "--out", str(out)) == 2
    e = one_error(capsys)
    assert "cloth 'inner_sleeve'" in e and "collider 'arm'" in e and "arm.usdc" in e


def test_scene_file_keys_are_checked(files):
    toml = files / "garment_on_body_3d.toml"
    text = toml.read_text()
    for bad, word in (("density = 0.2", "density = -1.0"), ("[air]", "[airs]"), ('prim = "/Arm"', 'prim = "/Arm"\nmotion = { sway = [0.1, 0, 0] }')):
        toml.write_text(text.replace(bad, word, 1))
        with pytest.raises(InputError):
            scene = load_scene(str(toml))
            scene.builder(scene.resolve())


# -- the conforming air mesh ----------------------------------------------------------------------


def one_way_split(p) -> np.ndarray:
    """The scene's arm triangles with every quad split from its first corner, all one way (as Blender's quads
    arrive, split by read_mesh), where the scene's capsule alternates the diagonals."""
    return capsule_surface((0.0, 0.0, 0.0), p["radius"], p["half_length"], p["around"], p["along"], 4, one_way=True)[1]


def _surfaces(p, one_way: bool = False):
    arm, arm_tris, sleeves = garment_meshes(p)
    if one_way:
        arm_tris = one_way_split(p)
    parts = [(arm, arm_tris, False)] + [(pts, tris, True) for _, pts, tris in sleeves]
    points, surfaces, start = [], [], 0
    for k, (pts, tris, free) in enumerate(parts):
        surfaces.append(Surface(f"s{k}", start, len(pts), tris + start, free))
        points.append(pts)
        start += len(pts)
    return np.vstack(points), surfaces


@pytest.mark.parametrize("overrides", [
    {"seed": 2}, {"seed": 3, "jitter": 0.3},                               # jittered differently
    {"inner_around": 17, "outer_rings": 9}, {"around": 13, "outer_around": 8},  # other triangulations
    {"gap": 0.006, "outer_gap": 0.008},                                    # a sixth of the arm's edge length
    # the default size with 3 mm gaps: the insertion's cavity reached both sides of the inner sleeve, and
    # destroyed its triangles, until it stopped at protected faces between two cavity tets
    {"around": 20, "along": 16, "inner_around": 24, "inner_rings": 18, "outer_around": 18, "outer_rings": 15,
     "gap": 0.003, "outer_gap": 0.003},
])
def test_conforming_air_is_valid_and_within_the_margin(small, overrides):
    p = {**small, **overrides}
    points, surfaces = _surfaces(p)
    air = conforming_air(points, surfaces, p["margin"])
    tets = air.tets
    assert tets.max() < len(points)  # the air's vertices are the particles: no Steiner vertex
    assert mesh_report(points, tets)["ok"]  # positive, no face shared by three tets, consistently oriented
    required = np.concatenate([s.triangles for s in surfaces])
    missing = check_conforming(tets, required)
    # every surface triangle is an air face, or one the margin cut left without air (shown a face before)
    assert np.isin(face_keys(required[missing]), face_keys(air.cut_faces)).all()
    assert not np.isin(face_keys(air.cut_faces), face_keys(tet_faces(tets))).any()
    free = np.zeros(len(points), bool)
    for s in surfaces:
        free[s.start : s.start + s.count] = s.free
    assert free[tets].any(axis=1).all()  # no tet of kinematic vertices only
    sleeves = np.concatenate([s.triangles for s in surfaces if s.free])
    centroid_gap = np.array([np.min(np.linalg.norm(points[sleeves].mean(axis=1) - c, axis=1)) for c in points[tets].mean(axis=1)])
    assert centroid_gap.max() < p["margin"] + 0.05  # the cut is at the margin (to within a triangle's size)


# -- the scene ------------------------------------------------------------------------------------


def test_example_files_match_the_generator():
    import os

    import airmesh_warp.scenes as scenes

    data = os.path.join(os.path.dirname(scenes.__file__), "data")
    p = SCENE.resolve()
    arm, arm_tris, sleeves = garment_meshes(p)
    for name, pts, tris in sleeves:
        m = read_mesh(os.path.join(data, f"{name}.obj"))
        assert np.allclose(m.points, pts) and np.array_equal(m.triangles, tris)
    m = read_mesh(os.path.join(data, "arm.usdc"), "/Arm")
    assert np.allclose(m.points, arm, atol=1e-7) and np.array_equal(m.triangles, arm_tris)
    assert m.times[-1] >= p["frames"] / p["fps"]


@pytest.mark.parametrize("source", ["builtin", "file"])
def test_garment_on_body_small_is_clean_every_frame(files, small, source):
    scene = SCENE if source == "builtin" else load_scene(str(files / "garment_on_body_3d.toml"))
    values = small if source == "builtin" else scene.resolve({"frames": small["frames"]})
    sim = Simulation(scene, values, device="cpu")
    m = sim.model
    start = sim.positions()
    for _ in range(values["frames"]):
        metrics = sim.step_frame()
        assert metrics.inverted == 0 and metrics.intersections == 0, metrics
    x = sim.positions()
    c = m.colliders[0]
    assert np.abs(x[c.start : c.start + c.count] - start[c.start : c.start + c.count]).max() > 0.02  # the arm moved
    assert count_triangle_intersections(x, m.check_triangles, device="cpu") == 0  # self-intersections as well


def test_thin_gaps_run_clean_every_frame(small):
    """Gaps of 4 / 4 mm on the small size's 38 mm edges (as thin as 2 / 2 mm on the default size's 19 mm; 2 and 3 mm
    do not build at this size: the faceted tubes intersect): at the garment defaults before (air at 5 % of rest, 12
    air passes, margin 0.045) 2 inverted tets and 188 intersecting pairs in 23 of 40 frames, the inner sleeve's end
    through the outer one; at the present defaults (10 %, 24 passes, margin 0.06) clean at every frame."""
    values = SCENE.resolve({**SMALL, "gap": 0.004, "outer_gap": 0.004, "margin": SCENE.resolve()["margin"]})
    sim = Simulation(SCENE, values, device="cpu")
    for _ in range(values["frames"]):
        metrics = sim.step_frame()
        assert metrics.inverted == 0 and metrics.intersections == 0, metrics
    assert count_triangle_intersections(sim.positions(), sim.model.check_triangles, device="cpu") == 0


# -- Blender round trip (what pxr can check without Blender) --------------------------------------


def test_blender_style_input_animated_object_under_an_xform(tmp_path):
    """Blender's USD export: Z-up, an Xform per object holding its animated transform, the Mesh below it."""
    stage = Usd.Stage.CreateNew(str(tmp_path / "blender.usda"))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(24.0)
    xf = UsdGeom.Xform.Define(stage, "/root/Body")
    op = xf.AddTranslateOp()
    op.Set(Gf.Vec3d(0, 0, 0), Usd.TimeCode(1))
    op.Set(Gf.Vec3d(0, 0, 2.4), Usd.TimeCode(25))  # up 2.4 m (Z) over one second
    mesh = UsdGeom.Mesh.Define(stage, "/root/Body/Body")
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3]))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2]))
    mesh.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0), Gf.Vec3f(1, 0, 0), Gf.Vec3f(0, 1, 0)]))
    stage.GetRootLayer().Save()
    m = read_mesh(str(tmp_path / "blender.usda"), "/root/Body/Body")
    assert np.allclose(m.times, [0.0, 1.0])
    assert np.allclose(m.points, [[0, 0, 0], [1, 0, 0], [0, 0, -1]])  # Y-up: Blender's +Y is our -Z
    at = Interpolator(m.times, m.samples)
    assert np.allclose(at(0.5) - m.points, [0, 1.2, 0])  # Blender's +Z is our +Y


def test_output_stage_opens_as_blender_expects(files, small, tmp_path):
    """What Blender's USD importer reads: Mesh prims with time-sampled points under typed parents, an up
    axis and metres, a frame range and rate; the garments animated, the arm too (it is kinematic)."""
    out = tmp_path / "garments.usdc"
    assert run(str(files / "garment_on_body_3d.toml"), "--frames", "3", "--out", str(out)) == 0
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode(), stage.GetTimeCodesPerSecond()) == (0.0, 3.0, small["fps"])
    for path in ("/World/Objects/inner_sleeve", "/World/Objects/outer_sleeve", "/World/Colliders/arm"):
        prim = stage.GetPrimAtPath(path)
        assert prim.IsA(UsdGeom.Mesh) and all(p.GetTypeName() for p in (prim.GetParent(), prim.GetParent().GetParent()))
        points = UsdGeom.Mesh(prim).GetPointsAttr()
        assert points.GetTimeSamples() == [0.0, 1.0, 2.0, 3.0]
        assert not np.allclose(np.asarray(points.Get(0)), np.asarray(points.Get(3)))
    assert stage.GetPrimAtPath("/World/AirSurface").IsA(UsdGeom.Mesh)


def test_static_collider_with_a_scripted_motion_and_pinned_cloth(files, small, capsys):
    """A static OBJ body takes a scripted motion; pinned vertex ids are the file's and stay put."""
    arm, arm_tris, _ = garment_meshes(small)
    meshio.write_points_cells(str(files / "arm.obj"), arm, [("triangle", arm_tris)])
    toml = files / "garment_on_body_3d.toml"
    text = toml.read_text().replace('mesh = "arm.usdc"\nprim = "/Arm"', 'mesh = "arm.obj"\nmotion = { sway = [0.0, 0.005, 0.0], period = 0.5, ramp = 0.0 }')
    toml.write_text(text.replace('mesh = "inner_sleeve.obj"', 'mesh = "inner_sleeve.obj"\npinned = [0, 5]', 1))
    assert main(["scenes", str(toml)]) == 0 and "min_area_fraction" in capsys.readouterr().out
    scene = load_scene(str(toml))
    sim = Simulation(scene, scene.resolve({"frames": 3}), device="cpu")
    inner = sim.model.objects[0]
    assert inner.name == "inner_sleeve" and (sim.model.inv_mass_np[inner.start + np.array([0, 5])] == 0.0).all()
    for _ in range(3):
        assert sim.step_frame().intersections == 0
    x = sim.positions()
    c = sim.model.colliders[0]
    assert np.allclose(x[inner.start + np.array([0, 5])], sim.model.rest_positions[inner.start + np.array([0, 5])], atol=1e-6)
    moved = x[c.start : c.start + c.count] - sim.model.rest_positions[c.start : c.start + c.count]
    assert np.allclose(moved[:, 1], 0.005 * np.sin(2 * np.pi * 3 / 60 / 0.5), atol=1e-6) and np.abs(moved[:, [0, 2]]).max() < 1e-6
    toml.write_text(text.replace('mesh = "inner_sleeve.obj"', 'mesh = "inner_sleeve.obj"\npinned = [100000]', 1))
    with pytest.raises(InputError, match="pinned vertex 100000"):
        scene = load_scene(str(toml))
        scene.builder(scene.resolve())


def test_margin_distances_against_the_exact_distance_to_a_square():
    """The margin's distance kernel (kernels/distance3d.py) against the float64 distance to a unit square."""
    from airmesh_warp.geometry.conforming_air import _distances

    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], float)
    square = Surface("square", 0, 4, np.array([[0, 1, 2], [0, 2, 3]]), True)
    q = np.random.default_rng(0).uniform(-0.5, 1.5, (200, 3))
    outside = np.maximum(np.maximum(-q[:, [0, 2]], q[:, [0, 2]] - 1.0), 0.0)
    exact = np.sqrt(q[:, 1] ** 2 + (outside**2).sum(axis=1))
    got = _distances(pts, [square], q, cap=10.0)
    assert np.abs(got - exact).max() < 1e-6
    assert np.allclose(_distances(pts, [square], q, cap=0.25), np.minimum(exact, 0.25), atol=1e-6)



def test_usd_cloth_and_an_open_collider(files, small):
    """A cloth from a USD prim (read at its first sample); a collider with a hole (a body mesh open at its neck,
    say) is taken: the air's tets of its vertices alone are cut as inside a closed one, and the run is clean."""
    m = read_mesh(str(files / "inner_sleeve.obj"))
    _usd_mesh(files / "inner.usda", {None: m.points}, m.triangles, prim="/Garments/Inner")
    toml = files / "garment_on_body_3d.toml"
    text = toml.read_text()
    toml.write_text(text.replace('mesh = "inner_sleeve.obj"', 'mesh = "inner.usda"\nprim = "/Garments/Inner"', 1))
    scene = load_scene(str(toml))
    b = scene.builder(scene.resolve())
    assert np.allclose(b.points_of(b.objects[0]), m.points, atol=1e-7)  # float32 in USD
    arm, arm_tris, _ = garment_meshes(small)
    meshio.write_points_cells(str(files / "arm.obj"), arm, [("triangle", arm_tris[1:])])
    toml.write_text(text.replace('mesh = "arm.usdc"\nprim = "/Arm"', 'mesh = "arm.obj"'))
    scene = load_scene(str(toml))
    values = scene.resolve({"frames": 6})
    b = scene.builder(values)
    arm_ids = np.arange(b.colliders[0].start, b.colliders[0].start + b.colliders[0].count)
    assert not np.isin(np.concatenate(b.air_tets), arm_ids).all(axis=1).any()
    sim = Simulation(scene, values, device="cpu")
    sim.run(6)
    assert all(m.intersections == 0 and m.inverted == 0 for m in sim.history)


def test_degenerate_cylinder_quads_conform(small):
    """Without jitter the cylinders' quads are exactly planar and co-circular (a Delaunay mesh full of ties,
    where the greedy flips left 16 of the arm's triangles): the lookahead recovers them."""
    p = {**small, "jitter": 0.0}
    points, surfaces = _surfaces(p)
    air = conforming_air(points, surfaces, p["margin"])
    assert mesh_report(points, air.tets)["ok"]
    required = np.concatenate([s.triangles for s in surfaces])
    assert np.isin(face_keys(required[check_conforming(air.tets, required)]), face_keys(air.cut_faces)).all()


@pytest.mark.parametrize("size", ["small", "default"])
def test_round_arm_split_one_way_conforms(small, size):
    """The arm exactly round (jitter 0) with every quad split the same way, as from Blender: the exact signs'
    Delaunay mesh has the other diagonal on whole planar strips of quads, which flips cannot change among its
    ties (24 / 130 triangles failed at the test / default size); with the ties broken symbolically it builds.
    Every air tet is positive on the points and on their float32 values, none flat, and the air conforms."""
    p = {**(small if size == "small" else SCENE.resolve()), "jitter": 0.0}
    points, surfaces = _surfaces(p, one_way=True)
    air = conforming_air(points, surfaces, p["margin"])
    assert mesh_report(points, air.tets)["ok"] and len(nonpositive_tets(points.astype(np.float32), air.tets)) == 0
    assert tet_qualities(points, air.tets).min() > FLAT_QUALITY  # the arm's and the outer sleeve's coplanar end rings
    required = np.concatenate([s.triangles for s in surfaces])
    assert np.isin(face_keys(required[check_conforming(air.tets, required)]), face_keys(air.cut_faces)).all()


def test_round_arm_split_one_way_runs_clean(small):
    """The built-in scene with that arm: every frame of the test size's run without an inverted tet or an
    intersecting pair (exact check), and none at the end, self-intersections included."""
    def build(p):
        arm, arm_tris, garments = gob._garments(p)
        body = Body("arm", MeshData(arm, one_way_split(p), "one-way arm"), animation=gob.ArmAnimation(arm, p))
        return build_garments("round_arm", garments, [body], p["margin"])

    scene = SceneDef(name="round_arm", dimension=3, summary="", params=SCENE.params, build=build, solver_defaults=SCENE.solver_defaults)
    sim = Simulation(scene, scene.resolve({**small, "jitter": 0.0}), device="cpu")
    for _ in range(small["frames"]):
        metrics = sim.step_frame()
        assert metrics.inverted == 0 and metrics.intersections == 0, metrics
    assert count_triangle_intersections(sim.positions(), sim.model.check_triangles, device="cpu") == 0


def test_lookahead_rollback_restores_the_mesh():
    """Undoing two dependent flips (the second replaces a tet the first made) gives back the mesh: the undo
    had removed tets by id, and left a copy of the re-added one alive (faces of three tets)."""
    x = np.random.default_rng(2).random((40, 3))
    tets = delaunay_tets(x).astype(np.int64)
    mesh = _RecoveryMesh(x, tets, set())
    mesh.journal = []
    assert any(mesh.flip23(f) for k in range(len(tets)) for f in mesh._faces_of(k))
    faces_made = [f for tv in mesh.journal[-1][1] for f in itertools.combinations(tv, 3)]
    assert any(mesh.flip23(f) for f in faces_made) and len(mesh.journal) == 2
    mesh._rollback(0)
    assert sorted(map(sorted, mesh.tets().tolist())) == sorted(map(sorted, tets.tolist()))
    assert mesh_report(x, mesh.tets())["ok"]


def test_the_error_names_the_surface_that_failed(small):
    """A sleeve through the arm (the scenes' start check refuses it first; the air mesh alone must fail too):
    the error names the inner sleeve, whose triangles failed, not the outer one inserted after it."""
    p = {**small, "gap": 0.0005, "outer_gap": 0.01}
    points, surfaces = _surfaces(p)
    with pytest.raises(InputError, match=r"cannot conform to s1: its triangle \d+ \[\d+, \d+, \d+\] .*\(\d+ triangles of s1\)"):
        conforming_air(points, surfaces, p["margin"])


def test_flat_grid_sheets_over_a_sphere_conform():
    """Square grids (all quads co-planar and co-circular) of two resolutions over a cube sphere build."""
    from airmesh_warp.shapes import sphere_surface, square_sheet

    body, body_tris = sphere_surface((0, 0, 0), 0.3, 6)
    a, a_tris = square_sheet((0, 0.33, 0), 0.5, 8)
    b, b_tris = square_sheet((0, 0.36, 0), 0.5, 11)
    points = np.vstack([body, a, b])
    n0, n1 = len(body), len(body) + len(a)
    surfaces = [Surface("body", 0, n0, body_tris, False), Surface("a", n0, len(a), a_tris + n0, True),
                Surface("b", n1, len(b), b_tris + n1, True)]
    air = conforming_air(points, surfaces, 0.08)
    assert mesh_report(points, air.tets)["ok"]
    sheets = np.vstack([a_tris + n0, b_tris + n1])
    missing = sheets[check_conforming(air.tets, sheets)]
    assert np.isin(face_keys(missing), face_keys(air.cut_faces)).all()


def test_usdskel_skinned_body_is_baked(tmp_path):
    """Blender's USD export with Armatures writes UsdSkel: a rest-pose Mesh bound to an animated skeleton.
    Its skinning is baked to time-sampled points (in memory; the file stays as it was)."""
    from pxr import UsdSkel

    path = str(tmp_path / "skel.usda")
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)  # unauthored, USD's default is centimetres (0.01)
    stage.SetTimeCodesPerSecond(24.0)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(25)
    UsdSkel.Root.Define(stage, "/Root")
    skel = UsdSkel.Skeleton.Define(stage, "/Root/Skel")
    skel.CreateJointsAttr(Vt.TokenArray(["j0"]))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1)]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1)]))
    anim = UsdSkel.Animation.Define(stage, "/Root/Skel/Anim")
    anim.CreateJointsAttr(Vt.TokenArray(["j0"]))
    translations = anim.CreateTranslationsAttr()
    translations.Set(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0)]), 1)
    translations.Set(Vt.Vec3fArray([Gf.Vec3f(0, 2.4, 0)]), 25)
    anim.CreateRotationsAttr().Set(Vt.QuatfArray([Gf.Quatf(1, 0, 0, 0)]))
    anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)]))
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    mesh = UsdGeom.Mesh.Define(stage, "/Root/Body")
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3]))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2]))
    mesh.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0), Gf.Vec3f(1, 0, 0), Gf.Vec3f(0, 0, 1)]))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    binding.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray([0, 0, 0]))
    binding.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray([1.0, 1.0, 1.0]))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1))
    stage.GetRootLayer().Save()
    before = open(path).read()
    m = read_mesh(path, "/Root/Body")
    assert len(m.times) == 25 and np.isclose(m.times[-1], 1.0)
    assert np.allclose(Interpolator(m.times, m.samples)(0.5) - m.points, [0.0, 1.2, 0.0], atol=1e-6)
    assert open(path).read() == before


def test_batched_replicas_keep_their_own_arm_animation():
    """A batch (replicas.py) numbers the animated arm's per-vertex bodies after the other replica's."""
    from airmesh_warp.scenes.garment_on_body_3d import ArmAnimation

    values = [SCENE.resolve({**SMALL, "bend": bend, "frames": 2, "adaptive_substeps": False}) for bend in (10.0, 40.0)]
    batch = Simulation(SCENE, values, device="cpu")
    batch.run(2)
    x = batch.state.x.numpy()
    arms = [c for c in batch.model.colliders if c.name.endswith("arm")]
    assert len(arms) == 2
    for v, c in zip(values, arms):
        rest = batch.model.rest_positions[c.start : c.start + c.count]
        assert np.abs(x[c.start : c.start + c.count] - ArmAnimation(rest, v)(2.0 / v["fps"])).max() < 1e-6


def test_bench_phase_times_split_the_build_and_restore_the_functions(small):
    """bench_garments' phases: each of conforming_air's steps timed inside the scene script's air, and every wrapped
    function put back after the block."""
    import importlib.util
    from pathlib import Path

    from airmesh_warp.geometry import conforming_air as ca

    spec = importlib.util.spec_from_file_location("bench_garments", Path(__file__).resolve().parents[1] / "benchmarks" / "bench_garments.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    before = [getattr(owner, attr) for _, owner, attr in bench._phases()]
    with bench.phase_times() as seconds:
        SCENE.builder(small)
    assert [getattr(owner, attr) for _, owner, attr in bench._phases()] == before and ca._InsertionMesh.insert is before[1]
    steps = {name: s for name, s in seconds.items() if name != "air"}
    assert all(s > 0.0 for name, s in steps.items() if name != "slivers") and sum(steps.values()) < seconds["air"]


def test_weld_merges_a_seam_and_maps_pinned_ids(files):
    """weld = true: the split vertices merged into their first twins, the file's other ids kept, a pinned id of
    a twin mapped to the vertex it merged into; the scene builds as the unsplit sleeve does."""
    path = files / "outer_sleeve.obj"
    m = read_mesh(str(path))
    pts, tris = m.points.copy(), m.triangles.copy()
    k = int(np.nonzero((tris == 3).any(axis=1))[0][0])
    pts = np.vstack([pts, pts[3]])
    tris[k][tris[k] == 3] = len(pts) - 1
    _rewrite_obj(path, pts, tris)
    toml = files / "garment_on_body_3d.toml"
    toml.write_text(toml.read_text().replace('mesh = "outer_sleeve.obj"\n', f'mesh = "outer_sleeve.obj"\nweld = true\npinned = [{len(pts) - 1}]\n', 1))
    scene = load_scene(str(toml))
    b = scene.builder(scene.resolve())
    outer = b.objects[1]
    assert outer.count == len(m.points) and np.array_equal(b.points_of(outer), m.points)
    assert np.array_equal(np.sort(outer.faces, axis=1), np.sort(m.triangles, axis=1))
    assert b.arrays()[2][outer.start + 3] == 0.0  # the twin's pin is on vertex 3
    toml.write_text(toml.read_text().replace("weld = true", "weld = 1"))
    with pytest.raises(InputError, match="'weld': 1 is not true or false"):
        load_scene(str(toml))
