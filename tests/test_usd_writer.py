"""The USD stage writer follows docs/CONTRACT.md's "USD stage" section."""

from __future__ import annotations

import os

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdShade

from airmesh_warp.errors import InputError
from airmesh_warp.usd_writer import PrimSpec, StageWriter, check_writable

PARAMS = {"gravity": -9.81, "substeps": 4, "use_air": True, "solver": "gs", "big": 2**40}


def _scene_2d(n_frames=4, write_air=True):
    """Two triangles (solid), a strand and a static wall, plus a moving piston."""
    n = 12
    objects = [
        PrimSpec("box", "solid", np.array([0, 1, 2, 3]), np.array([[0, 1, 2], [0, 2, 3]]), None),
        PrimSpec("box", "solid", np.array([4, 5, 6]), np.array([[0, 1, 2]]), None),  # same name
        PrimSpec("hair 1", "strand", np.array([7, 8, 9]), None, [np.array([0, 1, 2])]),
    ]
    colliders = [
        PrimSpec("wall", "collider", np.array([10, 11]), None, [np.array([0, 1])], animated=False),
        PrimSpec("piston", "collider", np.array([9, 10]), None, [np.array([0, 1])], animated=True),
    ]
    rng = np.random.default_rng(0)
    frames = [rng.random((n, 3)) * np.array([1, 1, 0]) for _ in range(n_frames + 1)]
    air0 = np.array([[0, 1, 4], [1, 5, 4], [2, 3, 6]])
    air1 = np.array([[0, 1, 5], [1, 4, 5], [2, 3, 6], [3, 6, 7]])
    # Topology: frame 0, unchanged at 1 (given but equal), changed at 2, not given at 3, back at 4.
    air_by_frame = {0: air0, 1: air0, 2: air1, 4: air0}
    return objects, colliders, frames, air_by_frame


def _write(path, n_frames=4, write_air=True, save=True):
    objects, colliders, frames, air = _scene_2d(n_frames)
    w = StageWriter(
        path, fps=30, scene_name="two_boxes", dimension=2, parameters=PARAMS,
        objects=objects, colliders=colliders, write_air=write_air, version="0.1.0",
    )
    for f, pos in enumerate(frames):
        elems = air.get(f)
        k = len(elems) if elems is not None else None
        w.add_frame(
            f, pos, inverted_count=f, min_quality=0.5 - 0.1 * f, flips=2 * f,
            air_elements=elems,
            air_quality=np.linspace(0, 1, k) if k else None,
        )
    if save:
        w.save()
    return w, frames


@pytest.mark.parametrize("ext", [".usda", ".usdc", ".usd"])
def test_metadata_and_layout(tmp_path, ext):
    path = tmp_path / f"out{ext}"
    _write(path)
    assert sorted(os.listdir(tmp_path)) == [f"out{ext}"]  # no temp file left behind
    stage = Usd.Stage.Open(str(path))
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 30
    assert stage.GetFramesPerSecond() == 30
    assert stage.GetStartTimeCode() == 0
    assert stage.GetEndTimeCode() == 4
    data = stage.GetRootLayer().customLayerData
    assert data["airmesh:version"] == "0.1.0"
    assert data["airmesh:scene"] == "two_boxes"
    assert data["airmesh:dimension"] == 2
    assert data["airmesh:parameters"] == PARAMS
    assert isinstance(data["airmesh:parameters"]["use_air"], bool)
    if ext == ".usda":
        text = path.read_text()
        assert text.startswith("#usda")
    else:
        assert path.read_bytes()[:8] == b"PXR-USDC"

    for p in ("/World", "/World/Objects", "/World/Colliders"):
        prim = stage.GetPrimAtPath(p)
        assert prim.GetTypeName() == "Xform", p
    objs = [c.GetName() for c in stage.GetPrimAtPath("/World/Objects").GetChildren()]
    assert objs == ["box", "box_1", "hair_1"]
    kinds = {
        c.GetPath().pathString: (c.GetTypeName(), c.GetAttribute("airmesh:kind").Get())
        for c in stage.Traverse()
        if c.HasAttribute("airmesh:kind")
    }
    assert kinds == {
        "/World/Objects/box": ("Mesh", "solid"),
        "/World/Objects/box_1": ("Mesh", "solid"),
        "/World/Objects/hair_1": ("BasisCurves", "strand"),
        "/World/Colliders/wall": ("BasisCurves", "collider"),
        "/World/Colliders/piston": ("BasisCurves", "collider"),
        "/World/Air": ("Mesh", "air"),
    }
    attr = stage.GetPrimAtPath("/World/Objects/box").GetAttribute("airmesh:kind")
    assert attr.GetTypeName() == Sdf.ValueTypeNames.Token
    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Objects/hair_1"))
    assert curves.GetTypeAttr().Get() == UsdGeom.Tokens.linear
    assert list(curves.GetCurveVertexCountsAttr().Get()) == [3]
    assert curves.GetWidthsAttr().Get()[0] > 0
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Objects/box"))
    assert mesh.GetDoubleSidedAttr().Get() is True
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
    assert list(mesh.GetFaceVertexIndicesAttr().Get()) == [0, 1, 2, 0, 2, 3]
    assert mesh.GetDisplayColorAttr().Get() is not None


def test_time_samples_and_points(tmp_path):
    path = tmp_path / "out.usdc"
    _, frames = _write(path)
    stage = Usd.Stage.Open(str(path))
    world = stage.GetPrimAtPath("/World")
    n = len(frames)
    for name, typ, expect in (
        ("airmesh:invertedCount", Sdf.ValueTypeNames.Int, lambda f: f),
        ("airmesh:minQuality", Sdf.ValueTypeNames.Float, lambda f: np.float32(0.5 - 0.1 * f)),
        ("airmesh:flips", Sdf.ValueTypeNames.Int, lambda f: 2 * f),
    ):
        a = world.GetAttribute(name)
        assert a.GetTypeName() == typ
        assert a.GetTimeSamples() == list(range(n))
        for f in range(n):
            assert a.Get(f) == pytest.approx(expect(f))

    box = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Objects/box"))
    hair = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Objects/hair_1"))
    air = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Air"))
    for geom, idx in ((box, [0, 1, 2, 3]), (hair, [7, 8, 9]), (air, list(range(12)))):
        assert geom.GetPointsAttr().GetTimeSamples() == list(range(n))
        assert geom.GetExtentAttr().GetTimeSamples() == list(range(n))
        for f in range(n):
            got = np.array(geom.GetPointsAttr().Get(f))
            np.testing.assert_array_equal(got, frames[f][idx].astype(np.float32))
            ext = np.array(geom.GetExtentAttr().Get(f))
            assert np.all(ext[0] <= got.min(axis=0)) and np.all(ext[1] >= got.max(axis=0))

    wall = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Colliders/wall"))
    assert wall.GetPointsAttr().GetNumTimeSamples() == 0  # static: a default value from frame 0
    np.testing.assert_array_equal(
        np.array(wall.GetPointsAttr().Get()), frames[0][[10, 11]].astype(np.float32)
    )
    piston = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Colliders/piston"))
    assert piston.GetPointsAttr().GetTimeSamples() == list(range(n))


def test_air_topology_written_only_when_changed(tmp_path):
    path = tmp_path / "out.usda"
    _write(path)
    stage = Usd.Stage.Open(str(path))
    air = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Air"))
    idx = air.GetFaceVertexIndicesAttr()
    assert idx.GetTimeSamples() == [0, 2, 4]
    assert air.GetFaceVertexCountsAttr().GetTimeSamples() == [0, 2, 4]
    assert list(idx.Get(0)) == [0, 1, 4, 1, 5, 4, 2, 3, 6]
    assert list(idx.Get(1)) == list(idx.Get(0))  # held
    assert len(idx.Get(3)) == 12
    assert list(air.GetFaceVertexCountsAttr().Get(3)) == [3, 3, 3, 3]
    assert air.GetDoubleSidedAttr().Get() is True
    assert air.GetDisplayOpacityAttr().Get()[0] < 1
    q = UsdGeom.PrimvarsAPI(air).GetPrimvar("airmesh:quality")
    assert q.GetInterpolation() == UsdGeom.Tokens.uniform
    assert q.GetTypeName() == Sdf.ValueTypeNames.FloatArray
    assert q.GetAttr().GetTimeSamples() == [0, 1, 2, 4]  # given at those frames
    assert len(q.Get(2)) == 4 and len(q.Get(0)) == 3


def test_tetmesh_3d(tmp_path):
    path = tmp_path / "out.usdc"
    tets0 = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    tets1 = np.array([[0, 1, 2, 4], [0, 2, 3, 4]])
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], float)
    obj = PrimSpec("cube", "sheet", np.array([0, 1, 2]), np.array([[0, 1, 2]]), None)
    w = StageWriter(path, fps=24, scene_name="s", dimension=3, parameters={}, objects=[obj],
                    colliders=[], write_air=True, version="x")
    w.add_frame(0, pts, inverted_count=0, min_quality=1.0, flips=0, air_elements=tets0,
                air_quality=np.ones(2))
    w.add_frame(1, pts + 0.1, inverted_count=1, min_quality=0.1, flips=0)
    w.add_frame(2, pts + 0.2, inverted_count=0, min_quality=0.3, flips=1, air_elements=tets1)
    w.save()
    stage = Usd.Stage.Open(str(path))
    assert stage.GetRootLayer().customLayerData["airmesh:dimension"] == 3
    prim = stage.GetPrimAtPath("/World/Air")
    assert prim.GetTypeName() == "TetMesh"
    tm = UsdGeom.TetMesh(prim)
    assert tm.GetTetVertexIndicesAttr().GetTimeSamples() == [0, 2]
    assert [tuple(t) for t in tm.GetTetVertexIndicesAttr().Get(1)] == [(0, 1, 2, 3), (1, 2, 3, 4)]
    assert [tuple(t) for t in tm.GetTetVertexIndicesAttr().Get(2)] == [(0, 1, 2, 4), (0, 2, 3, 4)]
    surf = tm.GetSurfaceFaceVertexIndicesAttr().Get(0)
    assert len(surf) == 6  # 8 faces, the shared one removed
    ref = UsdGeom.TetMesh.ComputeSurfaceFaces(tm, 0)
    assert sorted(tuple(sorted(f)) for f in surf) == sorted(tuple(sorted(f)) for f in ref)
    assert stage.GetPrimAtPath("/World/Objects/cube").GetTypeName() == "Mesh"
    assert not UsdGeom.Mesh(stage.GetPrimAtPath("/World/Objects/cube")).GetDoubleSidedAttr().HasAuthoredValue()
    assert stage.GetEndTimeCode() == 2


def test_no_air(tmp_path):
    path = tmp_path / "out.usdc"
    _write(path, write_air=False)
    stage = Usd.Stage.Open(str(path))
    assert not stage.GetPrimAtPath("/World/Air")


def test_end_time_is_last_frame_added(tmp_path):
    path = tmp_path / "out.usdc"
    w, _ = _write(path, n_frames=2, save=False)
    w.save()
    assert Usd.Stage.Open(str(path)).GetEndTimeCode() == 2
    with pytest.raises(ValueError):
        w.add_frame(2, np.zeros((12, 3)), inverted_count=0, min_quality=0, flips=0)


def test_save_twice_overwrites_atomically(tmp_path):
    path = tmp_path / "out.usdc"
    objects, colliders, frames, air = _scene_2d(3)
    w = StageWriter(path, fps=60, scene_name="s", dimension=2, parameters={}, objects=objects,
                    colliders=colliders, write_air=True, version="v")
    w.add_frame(0, frames[0], inverted_count=0, min_quality=1, flips=0, air_elements=air[0])
    w.save()
    assert Usd.Stage.Open(str(path)).GetEndTimeCode() == 0
    w.add_frame(1, frames[1], inverted_count=0, min_quality=1, flips=0)
    w.save()
    assert sorted(os.listdir(tmp_path)) == ["out.usdc"]
    assert Usd.Stage.Open(str(path)).GetEndTimeCode() == 1


def test_nothing_written_before_save_and_discard_leaves_nothing(tmp_path):
    path = tmp_path / "out.usda"
    w, _ = _write(path, save=False)
    assert os.listdir(tmp_path) == []
    w.discard()
    assert os.listdir(tmp_path) == []
    # A writer that saved and then discards removes its own file.
    w2, _ = _write(path)
    assert os.listdir(tmp_path) == ["out.usda"]
    w2.discard()
    assert os.listdir(tmp_path) == []


def test_save_failure_leaves_no_temp(tmp_path, monkeypatch):
    path = tmp_path / "out.usdc"
    w, _ = _write(path, save=False)

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(InputError, match="disk full"):  # bad output path: exit 2 in the CLI, one line
        w.save()
    assert os.listdir(tmp_path) == []


def test_save_creates_missing_directory(tmp_path):
    path = tmp_path / "out" / "deeper" / "s.usdc"
    check_writable(path)
    assert os.listdir(tmp_path) == []  # the check creates nothing
    _write(path)
    assert path.exists()


@pytest.mark.parametrize("name", ["out.abc", "out", "out.usdz", "out.USDX"])
def test_bad_extension(tmp_path, name):
    path = tmp_path / name
    with pytest.raises(InputError, match=str(name)):
        check_writable(path)
    with pytest.raises(InputError, match=str(name)):
        _write(path)
    assert os.listdir(tmp_path) == []


def test_upper_case_extension_ok(tmp_path):
    path = tmp_path / "OUT.USDA"
    _write(path)
    assert Usd.Stage.Open(str(path)).GetEndTimeCode() == 4


def test_unwritable_directory(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(InputError, match="file.txt"):
        check_writable(blocker / "out.usdc")
    with pytest.raises(InputError):
        check_writable(tmp_path)  # a directory, not a file
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK) and os.geteuid() == 0:
            pytest.skip("running as root: permissions do not stop writes")
        with pytest.raises(InputError, match="ro"):
            check_writable(ro / "out.usdc")
        with pytest.raises(InputError):
            _write(ro / "out.usdc")
        assert os.listdir(ro) == []
    finally:
        ro.chmod(0o700)
    assert sorted(os.listdir(tmp_path)) == ["file.txt", "ro"]


def test_bad_parameter_value(tmp_path):
    with pytest.raises(InputError, match="weird"):
        StageWriter(tmp_path / "o.usda", fps=60, scene_name="s", dimension=2,
                    parameters={"weird": object()}, objects=[], colliders=[], write_air=False,
                    version="v")


def test_parameter_numpy_and_sequence_values(tmp_path):
    path = tmp_path / "o.usda"
    params = {"f": np.float32(0.5), "i": np.int64(3), "b": np.bool_(False), "v": (1.0, 2.5),
              "n": [1, 2], "s": ["a", "b"], "d": {"x": 1}}
    w = StageWriter(path, fps=60, scene_name="s", dimension=2, parameters=params, objects=[],
                    colliders=[], write_air=False, version="v")
    w.add_frame(0, np.zeros((0, 3)), inverted_count=0, min_quality=1.0, flips=0)
    w.save()
    stage = Usd.Stage.Open(str(path))  # keep the stage alive: the layer handle is weak
    got = stage.GetRootLayer().customLayerData["airmesh:parameters"]
    assert got["f"] == 0.5 and got["i"] == 3 and got["b"] is False
    assert list(got["v"]) == [1.0, 2.5] and list(got["n"]) == [1, 2] and list(got["s"]) == ["a", "b"]
    assert got["d"] == {"x": 1}


def test_unwritable_directory_reported_even_as_root(tmp_path, monkeypatch):
    import tempfile

    def denied(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    with pytest.raises(InputError, match="not writable"):
        check_writable(tmp_path / "out.usdc")
    assert os.listdir(tmp_path) == []


def test_closed_outline_is_a_periodic_curve_without_a_repeated_point(tmp_path):
    path = tmp_path / "out.usda"
    loop = PrimSpec("container", "collider", np.array([0, 1, 2, 3]), None, [np.array([0, 1, 2, 3, 0])],
                    animated=False, closed=True)
    strand = PrimSpec("rope", "strand", np.array([4, 5]), None, [np.array([0, 1])])
    w = StageWriter(path, fps=24, scene_name="s", dimension=2, parameters={}, objects=[strand],
                    colliders=[loop], write_air=False, version="x")
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.2, 0.5, 0], [0.8, 0.5, 0]], float)
    w.add_frame(0, pts, inverted_count=0, min_quality=1.0, flips=0)
    w.save()
    stage = Usd.Stage.Open(str(path))
    wall = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Colliders/container"))
    assert wall.GetWrapAttr().Get() == UsdGeom.Tokens.periodic
    assert list(wall.GetCurveVertexCountsAttr().Get()) == [4]
    np.testing.assert_array_equal(np.array(wall.GetPointsAttr().Get()), pts[:4].astype(np.float32))
    rope = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Objects/rope"))
    assert rope.GetWrapAttr().Get() == UsdGeom.Tokens.nonperiodic


def _surface_input(prim, name):
    """The value of input ``name`` of the UsdPreviewSurface bound to ``prim``."""
    material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
    assert material, f"{prim.GetPath()} has no bound material"
    shader = material.ComputeSurfaceSource()[0]
    assert shader.GetIdAttr().Get() == "UsdPreviewSurface"
    return shader.GetInput(name).Get()


def test_materials_distinct_per_object_transparent_air_neutral_colliders(tmp_path):
    path = tmp_path / "out.usda"
    _write(path)
    stage = Usd.Stage.Open(str(path))
    objects = stage.GetPrimAtPath("/World/Objects").GetChildren()
    colors = [tuple(_surface_input(p, "diffuseColor")) for p in objects]
    assert len(colors) == 3 and len(set(colors)) == 3, "every object its own colour"
    for p, c in zip(objects, colors):  # displayColor agrees, for viewers without materials
        assert tuple(UsdGeom.Gprim(p).GetDisplayColorAttr().Get()[0]) == pytest.approx(c)
    for p in stage.GetPrimAtPath("/World/Colliders").GetChildren():
        r, g, b = _surface_input(p, "diffuseColor")
        assert max(r, g, b) - min(r, g, b) < 0.1, "colliders are neutral grey"
        assert (r, g, b) not in colors
    air = stage.GetPrimAtPath("/World/Air")
    assert _surface_input(air, "opacity") < 1
    assert all(_surface_input(p, "opacity") == 1 for p in objects)


def test_3d_air_surface_mesh_matches_the_tetmesh_surface(tmp_path):
    path = tmp_path / "out.usda"
    tets0 = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    tets1 = np.array([[0, 1, 2, 4], [0, 2, 3, 4]])
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], float)
    w = StageWriter(path, fps=24, scene_name="s", dimension=3, parameters={}, objects=[],
                    colliders=[], write_air=True, version="x")
    w.add_frame(0, pts, inverted_count=0, min_quality=1.0, flips=0, air_elements=tets0)
    w.add_frame(1, pts + 0.1, inverted_count=0, min_quality=1.0, flips=0, air_elements=tets1)
    w.save()
    stage = Usd.Stage.Open(str(path))
    tm = UsdGeom.TetMesh(stage.GetPrimAtPath("/World/Air"))
    surface = stage.GetPrimAtPath("/World/AirSurface")
    assert surface.GetTypeName() == "Mesh"
    mesh = UsdGeom.Mesh(surface)
    for f in (0, 1):
        faces = np.array(mesh.GetFaceVertexIndicesAttr().Get(f)).reshape(-1, 3)
        assert set(mesh.GetFaceVertexCountsAttr().Get(f)) == {3}
        assert [tuple(x) for x in faces] == [tuple(x) for x in tm.GetSurfaceFaceVertexIndicesAttr().Get(f)]
        ref = UsdGeom.TetMesh.ComputeSurfaceFaces(tm, f)
        assert sorted(tuple(sorted(x)) for x in faces) == sorted(tuple(sorted(x)) for x in ref)
        np.testing.assert_array_equal(np.array(mesh.GetPointsAttr().Get(f)), np.array(tm.GetPointsAttr().Get(f)))
    assert _surface_input(surface, "opacity") < 1
