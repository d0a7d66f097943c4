"""The command line and the USD stage, as docs/CONTRACT.md fixes them."""

import json
import subprocess
import sys

import numpy as np
import pytest
from pxr import Usd, UsdGeom

from airmesh_warp import Simulation, load_scene
from airmesh_warp.tools.cli import main

SMALL = ["--set", "bodies=3", "--frames", "4", "--substeps", "4"]


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def bound_surface(prim):
    """The UsdPreviewSurface shader of the material bound to ``prim``."""
    from pxr import UsdShade

    material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
    assert material, f"{prim.GetPath()} has no bound material"
    shader = material.ComputeSurfaceSource()[0]
    assert shader.GetIdAttr().Get() == "UsdPreviewSurface"
    return shader


def error_lines(err):
    lines = [l for l in err.splitlines() if l.strip()]
    return [l for l in lines if l.startswith("error:")], lines


def test_scenes_lists_every_builtin(capsys):
    code, out, _ = run_cli(capsys, "scenes")
    assert code == 0
    rows = [l.split("\t") for l in out.splitlines()]
    names = {r[0] for r in rows}
    assert {"stack_compress_2d", "pile_2d", "box_rotate_2d", "mixer_2d"} <= names
    assert all(r[1] in ("2d", "3d") and r[2] for r in rows)


def test_scene_parameters(capsys):
    code, out, _ = run_cli(capsys, "scenes", "pile_2d")
    assert code == 0
    params = {l.split("\t")[0].strip(): l.split("\t") for l in out.splitlines()[1:]}
    assert params["bodies"][1] == "20" and params["drop_speed"][2] == "m/s"
    assert "substeps" in params and "min_area_fraction" in params


def test_run_writes_the_contract_stage(tmp_path, capsys):
    out_path = tmp_path / "pile.usda"
    code, out, _ = run_cli(capsys, "run", "pile_2d", *SMALL, "--out", str(out_path), "--json")
    assert code == 0
    summary = json.loads(out)
    for key in ("frames", "wall_s", "ms_per_frame", "max_inverted", "intersections", "out"):
        assert key in summary
    assert summary["frames"] == 4 and summary["intersections"] == 0 and summary["max_inverted"] == 0

    stage = Usd.Stage.Open(str(out_path))
    assert stage.GetDefaultPrim().GetPath() == "/World"
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 60 and stage.GetFramesPerSecond() == 60
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == 4
    data = stage.GetRootLayer().customLayerData
    assert data["airmesh:scene"] == "pile_2d" and data["airmesh:dimension"] == 2
    assert data["airmesh:parameters"]["bodies"] == 3 and "flip_quality" in data["airmesh:parameters"]
    for path in ("/World", "/World/Objects", "/World/Colliders"):
        assert stage.GetPrimAtPath(path).GetTypeName() == "Xform"
    world = stage.GetPrimAtPath("/World")
    for attr in ("airmesh:invertedCount", "airmesh:minQuality", "airmesh:flips"):
        assert len(world.GetAttribute(attr).GetTimeSamples()) == 5
    objects = stage.GetPrimAtPath("/World/Objects").GetChildren()
    assert len(objects) == 3
    air = stage.GetPrimAtPath("/World/Air")
    assert air.GetTypeName() == "Mesh"
    assert air.GetAttribute("primvars:airmesh:quality").IsValid()
    # every prim a bound UsdPreviewSurface: each object its own colour, the air transparent
    looks = {p.GetName(): bound_surface(p) for p in [*objects, *stage.GetPrimAtPath("/World/Colliders").GetChildren(), air]}
    assert len({tuple(looks[p.GetName()].GetInput("diffuseColor").Get()) for p in objects}) == 3
    assert looks["Air"].GetInput("opacity").Get() < 1

    # the points at time f are the simulated state at frame f
    scene = load_scene("pile_2d")
    sim = Simulation(scene, scene.resolve({"bodies": "3", "frames": 4, "substeps": 4}), device="cpu")
    air_points = UsdGeom.Mesh(air).GetPointsAttr()
    for f in range(5):
        np.testing.assert_allclose(np.array(air_points.Get(f)), sim.positions(), atol=1e-6)
        for prim, obj in zip(objects, sim.model.objects):
            assert prim.GetAttribute("airmesh:kind").Get() == obj.kind
            np.testing.assert_allclose(np.array(UsdGeom.Mesh(prim).GetPointsAttr().Get(f)), sim.positions()[obj.indices], atol=1e-6)
        if f < 4:
            sim.step_frame()


def test_no_air_and_usdc(tmp_path, capsys):
    out_path = tmp_path / "box.usdc"
    code, out, _ = run_cli(capsys, "run", "box_rotate_2d", "--frames", "2", "--no-air", "--out", str(out_path))
    assert code == 0 and out.startswith("frames=2 ") and "intersections=0" in out
    stage = Usd.Stage.Open(str(out_path))
    assert not stage.GetPrimAtPath("/World/Air").IsValid()
    assert stage.GetPrimAtPath("/World/Objects/box").GetTypeName() == "Mesh"


def overlapping_scene(tmp_path):
    path = tmp_path / "overlap.toml"
    path.write_text(
        'name = "overlap"\n[container]\nbounds = [0, 0, 2, 2]\n'
        '[[box]]\nname = "a"\ncenter = [1.0, 1.0]\nsize = [0.5, 0.5]\n'
        '[[box]]\nname = "b"\ncenter = [1.2, 1.1]\nsize = [0.5, 0.5]\n'
    )
    return str(path)


@pytest.mark.parametrize(
    "argv, says",
    [
        (["run", "no_such_scene"], "unknown scene"),
        (["run", "pile_2d", "--set", "no_such_key=1"], "no_such_key"),
        (["run", "pile_2d", "--set", "bodies=many"], "bodies"),
        (["run", "pile_2d", "--frames", "-3"], "frames"),
        (["run", "pile_2d", "--solver", "magic"], "solver"),
        (["run", "pile_2d", "--set", "min_area_fraction=-1"], "min_area_fraction"),
        (["run", "pile_2d", "--device", "cuda:7"], "device"),
        (["run", "pile_2d", "--out", "a_file/x.usdc"], "a_file"),
        (["run", "pile_2d", "--out", "OUT.txt"], "OUT.txt"),
        (["scenes", "no_such_scene"], "unknown scene"),
    ],
)
def test_bad_input_is_one_error_line_exit_2_no_file(tmp_path, capsys, monkeypatch, argv, says):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("a file, not a directory")
    code, out, err = run_cli(capsys, *argv)
    errors, lines = error_lines(err)
    assert code == 2
    assert len(errors) == 1 and says in errors[0], err
    assert "Traceback" not in err
    assert not any(p.suffix in (".usdc", ".usda", ".usd", ".txt") for p in tmp_path.rglob("*"))


def test_overlapping_objects_name_both(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, "run", overlapping_scene(tmp_path), "--out", str(tmp_path / "o.usdc"))
    errors, _ = error_lines(err)
    assert code == 2 and len(errors) == 1 and "'a'" in errors[0] and "'b'" in errors[0]
    assert not (tmp_path / "o.usdc").exists()


def test_scene_file_runs(tmp_path, capsys):
    path = tmp_path / "two.toml"
    path.write_text(
        'name = "two"\nsummary = "two boxes"\n[container]\nbounds = [0, 0, 2, 2]\nspacing = 0.25\n'
        '[[box]]\nname = "a"\ncenter = [0.6, 0.5]\nsize = [0.3, 0.3]\n'
        '[[blob]]\nname = "b"\ncenter = [1.3, 0.8]\nradius = 0.2\n'
        '[[strand]]\nname = "rope"\npoints = [[0.2, 0.3], [0.6, 0.3], [1.0, 0.3], [1.4, 0.3], [1.8, 0.3]]\npinned = [0, 4]\n'
        '[parameters]\nframes = 40\n'
    )
    code, out, _ = run_cli(capsys, "run", str(path), "--json", "--out", str(tmp_path / "two.usda"))
    summary = json.loads(out)
    assert code == 0 and summary["frames"] == 40
    assert summary["intersections"] == 0 and summary["max_inverted"] == 0, "the box lands on the rope, not through it"
    stage = Usd.Stage.Open(str(tmp_path / "two.usda"))
    rope = stage.GetPrimAtPath("/World/Objects/rope")
    assert rope.GetTypeName() == "BasisCurves" and rope.GetAttribute("airmesh:kind").Get() == "strand"


def test_non_finite_stops_with_exit_1_and_a_valid_stage(tmp_path, capsys):
    out_path = tmp_path / "boom.usda"
    code, _, err = run_cli(capsys, "run", "pile_2d", "--set", "bodies=2", "--set", "gravity=-3e38", "--frames", "20", "--out", str(out_path))
    assert code == 1
    assert "non-finite at frame" in err
    stage = Usd.Stage.Open(str(out_path))
    assert stage.GetEndTimeCode() < 20
    points = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Air")).GetPointsAttr().Get(stage.GetEndTimeCode())
    assert np.all(np.isfinite(np.array(points)))


def test_module_entry_point():
    out = subprocess.run([sys.executable, "-m", "airmesh_warp", "scenes"], capture_output=True, text=True, cwd="/", check=True)
    assert "pile_2d\t2d\t" in out.stdout


def test_preview_filmstrip(tmp_path, capsys):
    mpl_image = pytest.importorskip("matplotlib.image")
    png = tmp_path / "strip.png"
    code, _, _ = run_cli(capsys, "run", "box_rotate_2d", "--frames", "10", "--out", str(tmp_path / "b.usdc"), "--preview", str(png))
    assert code == 0 and png.stat().st_size > 10_000
    pixels = mpl_image.imread(str(png))
    assert pixels.shape[1] > 2 * pixels.shape[0], "several frames side by side"
    assert pixels[..., :3].std() > 0.05, "the image shows something"


def test_container_is_periodic_and_piston_has_no_zero_area_face(tmp_path, capsys):
    out_path = tmp_path / "stack.usda"
    code, _, _ = run_cli(capsys, "run", "stack_compress_2d", "--set", "layers=2", "--set", "segments=8",
                         "--frames", "1", "--out", str(out_path))
    assert code == 0
    stage = Usd.Stage.Open(str(out_path))
    wall = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Colliders/container"))
    assert wall.GetWrapAttr().Get() == UsdGeom.Tokens.periodic
    p = np.array(wall.GetPointsAttr().Get(0))
    assert list(wall.GetCurveVertexCountsAttr().Get()) == [len(p)]
    assert len(np.unique(p, axis=0)) == len(p), "no point repeated"
    piston = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Colliders/piston"))
    x = np.array(piston.GetPointsAttr().Get(0), dtype=np.float64)
    tri = x[np.array(piston.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    areas = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    lo, hi = x.min(axis=0), x.max(axis=0)
    assert areas.min() > 1e-6 * (hi - lo)[0] * (hi - lo)[1], "every face has area, counter-clockwise"
    assert areas.sum() == pytest.approx((hi - lo)[0] * (hi - lo)[1], rel=1e-5), "the faces cover the piston"


class _Terminal:
    """stderr as a terminal (Progress writes only to one)."""

    def __init__(self):
        self.text = ""

    def isatty(self):
        return True

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_notes_the_build_then_counts_frames(monkeypatch):
    from airmesh_warp.tools.common import Progress

    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    p = Progress(2, "frames", True)
    p.note("building x ...")
    p.note("built x in 1.0 s\n")
    p.update(1)
    p.close()
    building, built, bar = term.text.split("\r", 3)[1:]
    assert (building, built) == ("building x ...", "built x in 1.0 s\n")
    assert bar.startswith("[###############") and "1/2 frames" in bar
    quiet = Progress(2, "frames", False)
    quiet.note("building x ...")
    quiet.update(1)
    assert term.text.count("building") == 1  # --quiet: nothing more


def test_bad_input_in_the_build_starts_its_own_line(monkeypatch, tmp_path, capsys):
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    (tmp_path / "sq.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n")
    bad = tmp_path / "bad.toml"  # two cloths in one place: check_apart fails in the build, after "building ..."
    bad.write_text('dimension = 3\n[[cloth]]\nname = "a"\nmesh = "sq.obj"\n[[cloth]]\nname = "b"\nmesh = "sq.obj"\n')
    assert main(["run", str(bad), "--out", str(tmp_path / "o.usdc")]) == 2
    error = [line for line in term.text.replace("\r", "\n").splitlines() if "error" in line]
    assert len(error) == 1 and error[0].startswith("error: ") and "building" in term.text
    assert not (tmp_path / "o.usdc").exists()
