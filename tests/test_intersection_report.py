"""A run whose exact check finds intersecting pairs says so on stderr: what went through what, first at which
frame, and whether those parts had air (intersection_report)."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

meshio = pytest.importorskip("meshio")  # a dependency, but not staged on the GPU machines (shared/gpu)

from airmesh_warp.frame_metrics import RunSummary
from airmesh_warp.intersection_report import intersection_report, warning_line
from airmesh_warp.shapes import square_sheet, sphere_surface
from airmesh_warp.tools.cli import main


def _crossing_3d(cover_both: bool):
    """A cloth triangle piercing a ball triangle; the air covers the cloth's (and the ball's if cover_both)."""
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],            # ball (owner 1): in z = 0
                    [0.2, 0.2, -0.5], [0.2, 0.2, 0.5], [0.6, 0.6, 0.5],  # cloth (owner 0): through it
                    [3, 3, 3], [3, 3, 4]], float)
    tets = [[3, 4, 5, 6]] + ([[0, 1, 2, 7]] if cover_both else [])
    model = SimpleNamespace(dimension=3, check_triangles=np.array([[0, 1, 2], [3, 4, 5]]),
                            check_triangle_owner=np.array([1, 0]), owner_names=["cloth", "ball"],
                            air=SimpleNamespace(elements=np.array(tets)))
    return model, pts


@pytest.mark.parametrize("cover_both", [False, True])
def test_3d_pairs_are_named_objects_first_and_air_coverage_is_told(cover_both):
    model, pts = _crossing_3d(cover_both)
    report = intersection_report(model, pts, frame=7)
    assert (report.frame, report.pairs, report.by_owners) == (7, 1, [("cloth", "ball", 1)])
    assert report.without_air == (0 if cover_both else 1)
    assert report.describe() == "cloth with ball (1 pair)"


def test_2d_segments_and_an_owner_with_itself():
    pts = np.array([[0, 0], [2, 2], [0, 2], [2, 0], [5, 0], [7, 2], [5, 2], [7, 0]], float)
    model = SimpleNamespace(dimension=2, check_segments=np.array([[0, 1], [2, 3], [4, 5], [6, 7]]),
                            check_owner=np.array([0, 1, 2, 2]), thin_owners=[2], owner_names=["a", "b", "strand"],
                            air=SimpleNamespace(elements=np.array([[0, 1, 2], [2, 3, 0], [4, 5, 6]])))
    report = intersection_report(model, pts, frame=0)
    assert report.pairs == 2 and sorted(report.by_owners) == [("a", "b", 1), ("strand", "strand", 1)]
    assert report.without_air == 1  # the strand's (6, 7) is an edge of no air triangle, (4, 5) is one
    assert "strand with itself (1 pair)" in report.describe()


def test_no_warning_without_pairs():
    summary = RunSummary("s", "cpu", "gs", 3, 0.0, 0.0, 0, 0, 0, 1.0, 0.0, frames_checked=4)
    assert warning_line(summary, 3) is None


def _small_drape(tmp_path, margin: float):
    """An 11 x 11 cloth of 0.4 m, 2 cm above a ball of radius 6 cm: with the air cut to ``margin`` of the cloth,
    the ball's underside has none, and the draping cloth reaches it (at frame 48 on this CPU; 29 with the cloth's
    vertices inserted in their own order, before the conforming air's biased randomized order)."""
    cloth, tris = square_sheet((0.0, 0.08, 0.0), 0.4, 11)
    ball, ball_tris = sphere_surface((0.0, 0.0, 0.0), 0.06, 3)
    meshio.write(tmp_path / "cloth.obj", meshio.Mesh(cloth, [("triangle", tris)]))
    meshio.write(tmp_path / "ball.obj", meshio.Mesh(ball, [("triangle", ball_tris)]))
    (tmp_path / "drape.toml").write_text(
        f'name = "drape"\ndimension = 3\n[[cloth]]\nname = "cloth"\nmesh = "cloth.obj"\n'
        f'[[collider]]\nname = "ball"\nmesh = "ball.obj"\n[air]\nmargin = {margin}\n[parameters]\nframes = 60\n')
    return str(tmp_path / "drape.toml")


def test_a_drape_beyond_the_air_is_reported(tmp_path, capsys):
    scene = _small_drape(tmp_path, 0.03)
    assert main(["run", scene, "--quiet", "--device", "cpu", "--json", "--out", str(tmp_path / "d.usda")]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["intersections"] > 0 and summary["frames_intersecting"] > 0
    first = summary["first_intersection"]
    assert first["pairs"] > 0 and first["by_owners"][0][:2] == ["cloth", "ball"] and first["without_air"] > 0
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 2 and lines[0].startswith("warning: collider 'ball': ")  # the build's: its underside has no air
    assert lines[1].startswith("warning: the exact check found intersecting triangles")
    assert f"first at frame {first['frame']}: cloth with ball" in lines[1] and "[air] margin" in lines[1]


def test_cloth_pinned_in_the_world_is_named_with_pin_to():
    """A pair whose cloth triangle has a pinned vertex (mass 0): the warning names pin_to, not the margin."""
    import dataclasses

    model, pts = _crossing_3d(cover_both=False)
    model.inv_mass_np, model.objects = np.array([0, 0, 0, 0.0, 1, 1, 0, 0]), ["cloth"]
    report = intersection_report(model, pts, frame=3)
    assert (report.pinned, report.without_air) == (1, 1)
    summary = RunSummary("s", "cpu", "gs", 3, 0.0, 0.0, 0, 1, 0, 1.0, 0.0, frames_checked=4, frames_intersecting=1,
                         first_intersection=dataclasses.asdict(report))
    line = warning_line(summary, 3)
    assert "all 1 pairs there involve cloth with a pinned vertex, held in the world" in line and "pin_to" in line
    model.inv_mass_np = np.array([0, 0, 0, 1.0, 1, 1, 0, 0])  # the ball's vertices alone pinned: not the cloth
    assert intersection_report(model, pts, frame=3).pinned == 0


def test_cloth_a_collider_carries_is_not_told_as_pinned_in_the_world():
    """A pinned vertex that a moving collider carries (pin_to: a kinematic particle) is not held in the world."""
    import warp as wp

    model, pts = _crossing_3d(cover_both=False)
    model.inv_mass_np, model.objects = np.array([0, 0, 0, 0.0, 1, 1, 0, 0]), ["cloth"]
    model.kinematics = SimpleNamespace(particle=wp.array(np.array([0, 1, 2, 3], np.int32), device="cpu"))
    assert intersection_report(model, pts, frame=3).pinned == 0
