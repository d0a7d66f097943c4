"""The 3D scenes end to end at small size on every available device (CPU, CUDA where present): no triangle intersection by the independent check
in any frame, no inverted air tet at any frame end, layers in order; the USD layout; non-conforming air."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.shapes import grid_triangles, square_sheet
from airmesh_warp.errors import InputError
from airmesh_warp.kernel_args import kinematics_of
from airmesh_warp.scenes import BUILTIN
from airmesh_warp.simulation import Simulation

SMALL = {
    "layers_drop_3d": {"layers": 3, "resolution": 10, "frames": 40},
    "layers_squeeze_3d": {"layers": 3, "resolution": 8, "frames": 110},
    "cloth_on_moving_body_3d": {"around": 12, "along": 6, "cap_rings": 3, "frames": 60},
}


@pytest.mark.parametrize("name", sorted(SMALL))
def test_scene_keeps_layers_apart(name, device):
    scene = BUILTIN[name]
    assert scene.dimension == 3
    sim = Simulation(scene, scene.resolve(SMALL[name]), device=device)
    assert sim.model.air.elements.shape[1] == 4
    frames = [sim.step_frame() for _ in range(SMALL[name]["frames"])]
    assert [m.inverted for m in sim.history] == [0] * len(sim.history)
    assert [m.intersections for m in sim.history] == [0] * len(sim.history)
    assert [m.order_violations for m in sim.history] == [0] * len(sim.history)
    assert np.isfinite(sim.positions()).all()
    if name == "layers_squeeze_3d":
        report = sim.frame_hooks[0].report()
        assert report["min_gaps_ratio"] <= 0.01
        assert report["phase"] == "done" and report["recovered"] > 0.5
    assert frames[-1].frame == SMALL[name]["frames"]


def test_usd_layout_of_a_3d_run(tmp_path):
    from pxr import Usd, UsdGeom

    from airmesh_warp.tools.cli import main

    out = tmp_path / "drop.usda"
    code = main(["run", "layers_drop_3d", "--device", "cpu", "--frames", "3", "--out", str(out), "--quiet",
                 "--set", "layers=2", "--set", "resolution=5"])
    assert code == 0
    stage = Usd.Stage.Open(str(out))
    assert stage.GetRootLayer().customLayerData["airmesh:dimension"] == 3
    air = stage.GetPrimAtPath("/World/Air")
    assert air.GetTypeName() == "TetMesh"
    tets = UsdGeom.TetMesh(air).GetTetVertexIndicesAttr().Get(0)
    assert len(tets) == 2 * 16 * 2 * 3  # 2 gaps, 4 x 4 cells of 2 triangles, 3 tets per prism
    assert len(UsdGeom.TetMesh(air).GetPointsAttr().GetTimeSamples()) == 4
    surface = UsdGeom.Mesh(stage.GetPrimAtPath("/World/AirSurface"))  # for tools without TetMesh
    faces = np.array(surface.GetFaceVertexIndicesAttr().Get(0)).reshape(-1, 3)
    ref = UsdGeom.TetMesh.ComputeSurfaceFaces(UsdGeom.TetMesh(air), 0)
    assert len(faces) and sorted(map(tuple, np.sort(faces, axis=1))) == sorted(tuple(sorted(f)) for f in ref)
    sheet = stage.GetPrimAtPath("/World/Objects/sheet_0")
    assert sheet.GetTypeName() == "Mesh" and sheet.GetAttribute("airmesh:kind").Get() == "sheet"
    assert len(UsdGeom.Mesh(sheet).GetPointsAttr().GetTimeSamples()) == 4
    assert stage.GetPrimAtPath("/World/Colliders/sphere").GetTypeName() == "Mesh"


def test_preview_3d(tmp_path):
    from airmesh_warp.tools.cli import main

    png = tmp_path / "p.png"
    code = main(["run", "layers_drop_3d", "--device", "cpu", "--frames", "2", "--out", str(tmp_path / "a.usdc"), "--quiet",
                 "--set", "layers=2", "--set", "resolution=5", "--preview", str(png)])
    assert code == 0 and png.stat().st_size > 1000


def two_sheets():
    b = SceneBuilder("bad_air", dimension=3)
    pts, tris = square_sheet((0.0, 0.0, 0.0), 1.0, 3)
    low = b.add_sheet("low", pts, tris, 1.0, 0.0, 0.0, pinned=range(9))
    high = b.add_sheet("high", pts + [0.0, 0.1, 0.0], tris, 1.0, 0.0, 0.0)
    return b, low, high


def test_layered_air_conforms():
    b, low, high = two_sheets()
    b.add_air_layers([low.indices, high.indices], grid_triangles(3, 3))
    model = b.finalize("cpu")
    assert model.air.count == 8 * 3


def test_non_conforming_air_is_rejected():
    b, low, high = two_sheets()
    # a tet fan over the two sheets' corners: sheet triangles spanned by air vertices cut through its tets
    corners = [0, 2, 6, 8]
    ids = [low.start + c for c in corners] + [high.start + c for c in corners]
    tets = np.array([[ids[0], ids[1], ids[2], ids[4]], [ids[1], ids[3], ids[2], ids[7]], [ids[4], ids[5], ids[6], ids[1]]])
    b.add_air_tets(tets)
    with pytest.raises(InputError, match="conform|flat or inverted"):
        b.finalize("cpu")


def test_early_air_coloring_gives_the_same_model_and_errors(monkeypatch):
    # PARALLEL_COLORING 0: the air coloring starts in a worker before the checks (as at 10^6 tets)
    serial = two_sheets()
    serial[0].add_air_layers([serial[1].indices, serial[2].indices], grid_triangles(3, 3))
    serial = serial[0].finalize("cpu")
    monkeypatch.setattr("airmesh_warp.model3d.PARALLEL_COLORING", 0)
    b, low, high = two_sheets()
    b.add_air_layers([low.indices, high.indices], grid_triangles(3, 3))
    early = b.finalize("cpu")
    for a, c in ((serial.air, early.air), (serial.distances, early.distances)):
        assert np.array_equal(a.elements, c.elements) and np.array_equal(a.colors, c.colors)
        assert np.array_equal(a.order.numpy(), c.order.numpy()) and a.offsets == c.offsets
    b, low, high = two_sheets()
    b.add_air_layers([low.indices, high.indices], grid_triangles(3, 3))
    b.add_air_layers([low.indices, high.indices], grid_triangles(3, 3))
    with pytest.raises(InputError, match="the same tetrahedron twice"):  # raised while the worker colors
        b.finalize("cpu")


def test_3d_remeshing_is_a_setting():
    """Off by default in the 3D scenes that do not need it (docs/LIMITS.md: its cost), on where asked."""
    from airmesh_warp.remesh3d import TetRemesher

    scene = BUILTIN["layers_drop_3d"]
    assert Simulation(scene, scene.resolve({"layers": 1, "resolution": 4}), device="cpu").remesher is None
    sim = Simulation(scene, scene.resolve({"layers": 1, "resolution": 4, "remesh_interval": 2}), device="cpu")
    assert isinstance(sim.remesher, TetRemesher)
    assert BUILTIN["layers_slide_3d"].resolve()["remesh_interval"] == 1


def test_quaternion_motion_moves_a_collider_rigidly():
    from airmesh_warp.motion import axis_angle_quaternion
    from airmesh_warp.shapes import match_vertices
    from airmesh_warp.kernels import integrate as ik
    from airmesh_warp.solver import Solver, SolverSettings

    b = SceneBuilder("turn", dimension=3)
    box = b.add_box_collider("box", (0.0, 0.0, 0.0), (0.4, 0.2, 0.4), segments=(2, 1, 2),
                             motion=lambda t: ((0.0, 0.1 * t, 0.0), axis_angle_quaternion((1, 0, 0), t)))
    pts, tris = square_sheet((0.0, 0.15, 0.0), 0.4, 3)
    sheet = b.add_sheet("s", pts, tris, 1.0, 0.0, 0.0)
    rest = b.points_of(box)
    top = box.start + match_vertices(rest, pts - [0.0, 0.05, 0.0], 1e-9)
    b.add_air_layers([top, sheet.indices], tris)
    model = b.finalize("cpu")
    solver = Solver(model, SolverSettings())
    control = model.control()
    solver.set_kinematics(0.0, 0.5, 1, control)  # the transform at t = 0.5 s
    kin = model.kinematics
    x = model.state().x
    inputs = [kinematics_of(kin, control.kinematic_xforms), 0]
    wp.launch(ik.apply_kinematics, dim=kin.particle.shape[0], inputs=inputs, outputs=[x], device="cpu")
    c, s = np.cos(0.5), np.sin(0.5)
    rot = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_allclose(x.numpy()[box.indices], rest @ rot.T + [0.0, 0.05, 0.0], atol=1e-6)


def test_squeeze_order_check_allows_sheets_slid_along_a_slope():
    """layers_squeeze_3d checks each vertex against the surface of the sheet below (the ``sheets`` kind): pressed
    sheets on a slope that slid along each other are in order although a vertex may be lower than its grid twin
    (the column test flagged these); a vertex pushed through the sheet below is still found."""
    from airmesh_warp.geometry.intersections3d import layer_order_violations
    from airmesh_warp.model3d import layer_order_violations_3d

    scene = BUILTIN["layers_squeeze_3d"]
    sim = Simulation(scene, scene.resolve({"layers": 3, "resolution": 8, "frames": 1}), device="cpu")
    (check,) = sim.model.layer_checks
    assert check.kind == "sheets"
    x = sim.model.rest_positions.astype(np.float64).copy()
    slope, gap, shrink = 0.1, 1e-6, 0.01
    for k, ids in enumerate(check.layers):
        if k:  # each sheet a little narrower than the one below: its vertices slid towards the centre
            x[ids, 0] *= 1.0 - shrink * k
            x[ids, 2] *= 1.0 - shrink * k
        x[ids, 1] = 0.01 + k * gap + slope * x[ids, 0]  # flat sheets tilted along x, gap apart vertically
    assert len(layer_order_violations(x, check.layers)) > 0  # the column test: twins out of order
    assert layer_order_violations_3d(sim.model, x) == 0
    top = check.layers[2]
    x[top[0], 1] -= 10.0 * gap  # through the sheet below
    assert layer_order_violations_3d(sim.model, x) == 1


def test_sheet_order_check_refits_its_kept_meshes_to_the_same_counts():
    """The ``sheets`` check (as ``nested``) keeps each layer's surface mesh on the device and refits it to new positions: over
    moved sheets with vertices pushed through the sheet below, its counts equal those of meshes built anew."""
    from airmesh_warp.model3d import _LayerMeshes, layer_order_violations_3d

    scene = BUILTIN["layers_drop_3d"]
    sim = Simulation(scene, scene.resolve({"layers": 3, "resolution": 6, "frames": 1}), device="cpu")
    (check,) = sim.model.layer_checks
    assert layer_order_violations_3d(sim.model, sim.model.rest_positions) == 0
    kept = check.device_meshes
    rng = np.random.default_rng(3)
    counts = []
    for step in range(4):
        x = sim.model.rest_positions.astype(np.float64).copy()
        x[:, 0] += 0.02 * step * np.sin(x[:, 2] * 7.0)  # the sheets move (a refit, not a rebuild)
        pushed = rng.choice(check.layers[2], size=step + 1, replace=False)
        x[pushed, 1] -= 1.0  # far through every sheet below
        got = layer_order_violations_3d(sim.model, x)
        assert check.device_meshes is kept
        fresh = _LayerMeshes(check, "cpu")
        fresh.set_expected(check.sides)
        assert got == int(fresh.off_side(x).sum())
        # the solver's device positions are used as they are (no host round trip), to the same counts
        assert layer_order_violations_3d(sim.model, wp.array(x.astype(np.float32), dtype=wp.vec3, device="cpu")) == got
        counts.append(got)
    assert counts == [1, 2, 3, 4]
    check.device_meshes = None  # meshes made anew (another device) keep the sides found at the start
    assert any((side < 0).all() for side in check.sides)  # a sheet that starts on the -1 side
    assert layer_order_violations_3d(sim.model, sim.model.rest_positions) == 0


def test_nested_order_check_refits_its_kept_winding_meshes():
    """The ``nested`` check refits its kept closed surfaces (their winding-number data too): vertices of the inner
    layer moved out through the outer one are found, and found no more once they are back."""
    from airmesh_warp.model3d import layer_order_violations_3d

    scene = BUILTIN["cloth_on_moving_body_3d"]
    sim = Simulation(scene, scene.resolve({**SMALL["cloth_on_moving_body_3d"], "frames": 1}), device="cpu")
    (check,) = sim.model.layer_checks
    assert check.kind == "nested"
    x = sim.model.rest_positions.astype(np.float64).copy()
    assert layer_order_violations_3d(sim.model, x) == 0
    kept = check.device_meshes
    inner = check.layers[0]
    x[inner[:3]] *= 3.0  # far outside every layer around it
    assert layer_order_violations_3d(sim.model, x) == 3
    assert layer_order_violations_3d(sim.model, sim.model.rest_positions) == 0
    assert check.device_meshes is kept
