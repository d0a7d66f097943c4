"""A cloth draped over a ball from files (scenes/data/drape_on_ball.toml): the default air reaches the ball's far
side, so the drape does not pass through it; a margin that leaves the ball bare is warned about at build. Two
cloths over it, a pinned curtain it swings into."""

import os

import numpy as np
import pytest

pytest.importorskip("meshio")  # a dependency, but not staged on the GPU machines (shared/gpu)

import airmesh_warp.scenes as scenes
from airmesh_warp import Simulation, load_scene
from airmesh_warp.air_coverage import default_margin, uncovered_colliders
from airmesh_warp.geometry.conforming_air import Surface
from airmesh_warp.tools.cli import main

DATA = os.path.join(os.path.dirname(scenes.__file__), "data")


def test_drape_on_ball_is_clean_every_frame_and_hangs_below_the_equator():
    """At its defaults (no [air] margin) by the exact check every frame; with margin 0.08 the lead's 24 x 24 cloth
    entered the ball from frame 16 (docs/LIMITS.md). By frame 20 the corners hang below the ball's centre."""
    scene = load_scene(os.path.join(DATA, "drape_on_ball.toml"))
    sim = Simulation(scene, scene.resolve({"frames": 20}), device="cpu")
    cloth = sim.model.objects[0]
    for _ in range(20):
        m = sim.step_frame()
        assert m.intersections == 0 and m.inverted == 0, m
    x = sim.positions()[cloth.indices]
    n = int(round(np.sqrt(len(x))))
    corners = x[[0, n - 1, n * (n - 1), n * n - 1]]
    assert (corners[:, 1] < 0.0).all(), corners  # below the equator: the air does not prop the cloth up
    assert np.linalg.norm(x, axis=1).min() > 0.1  # outside the ball (radius 0.1 m at the origin)


def _grid_triangles(n):
    """The triangles of an n x n grid of vertices (row-major), two per square."""
    a = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    return np.concatenate([np.c_[a, a + 1, a + n], np.c_[a + 1, a + n + 1, a + n]])


def _sheet_over_ball(n=6, size=0.4, y=0.13, radius=0.1):
    xs = np.linspace(-size / 2, size / 2, n)
    gx, gz = np.meshgrid(xs, xs)
    cloth = np.c_[gx.ravel(), np.full(n * n, y), gz.ravel()]
    tris = _grid_triangles(n)
    octa = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float) * radius
    ball = np.array([[0, 4, 2], [4, 1, 2], [1, 5, 2], [5, 0, 2], [4, 0, 3], [1, 4, 3], [5, 1, 3], [0, 5, 3]]) + n * n
    return np.vstack([cloth, octa]), [Surface("cloth 'c'", 0, n * n, tris, True), Surface("collider 'b'", n * n, 6, ball, False)]


def test_default_margin_reaches_the_farthest_collider_vertex():
    points, surfaces = _sheet_over_ball()
    edge = 0.1 * np.sqrt(2.0)
    assert default_margin(points, surfaces) == pytest.approx(0.13 + 0.1 + edge, abs=1e-5)  # the bottom vertex, plus an edge
    assert default_margin(points[:36], surfaces[:1]) == 0.05  # cloth alone


def test_uncovered_collider_triangles_under_the_cloth_are_reported():
    points, surfaces = _sheet_over_ball()
    top = np.array([[36 + 0, 36 + 4, 36 + 2, 0]])  # a stand-in air tet on one of the ball's upper faces only
    rows = uncovered_colliders(points, surfaces, top, margin=0.1)
    assert [(r["what"], r["count"], r["total"]) for r in rows] == [("collider 'b'", 4, 8)]  # the lower four: under the cloth, beyond 0.1 m of it
    assert rows[0]["farthest"] == pytest.approx(0.13 + 0.1 / 3, abs=1e-5)  # a lower face's centroid, below the cloth
    beside = points.copy()
    beside[36:, 0] += 0.5  # the ball beside the cloth's extent: a body's part the cloth does not cover, no warning
    assert uncovered_colliders(beside, surfaces, top, margin=0.1) == []


def test_a_margin_that_leaves_the_ball_bare_warns_on_stderr(tmp_path, capsys):
    text = open(os.path.join(DATA, "drape_on_ball.toml")).read().replace("[parameters]", "[air]\nmargin = 0.08\n\n[parameters]")
    for name in ("drape_cloth.obj", "drape_ball.obj"):
        (tmp_path / name).write_text(open(os.path.join(DATA, name)).read())
    (tmp_path / "drape.toml").write_text(text)
    assert main(["run", str(tmp_path / "drape.toml"), "--frames", "0", "--quiet", "--device", "cpu", "--out", str(tmp_path / "d.usda")]) == 0
    out, err = capsys.readouterr()
    assert len(out.splitlines()) == 1 and out.startswith("frames=0 ")
    (line,) = err.splitlines()
    assert line.startswith("warning: collider 'ball': ") and "beyond [air] margin 0.08 m" in line and "raise [air] margin" in line


def test_the_shipped_garment_files_do_not_warn(capsys, tmp_path):
    """Their arm's bare triangles (its ends beyond the sleeves: 17-22 %) lie beside the cloth, not under it."""
    assert main(["run", os.path.join(DATA, "garment_on_body_3d.toml"), "--frames", "0", "--quiet", "--device", "cpu",
                 "--out", str(tmp_path / "g.usda")]) == 0
    assert capsys.readouterr().err == ""


def _curtain_files(tmp_path, n=12, z=0.15):
    """A 0.6 m curtain of n x n vertices hanging in the plane z (its top row, ids 0..n-1, pinned) in front of the
    shipped ball, which swings 0.4 m into it and back within 0.75 s (3.4 m/s at most)."""
    import meshio

    xs = np.linspace(-0.3, 0.3, n)
    gx, gy = np.meshgrid(xs, xs[::-1])
    tris = _grid_triangles(n)
    meshio.write_points_cells(str(tmp_path / "curtain.obj"), np.c_[gx.ravel(), gy.ravel(), np.full(n * n, z)], [("triangle", tris)])
    (tmp_path / "drape_ball.obj").write_text(open(os.path.join(DATA, "drape_ball.obj")).read())
    (tmp_path / "curtain.toml").write_text(
        f'dimension = 3\n[[cloth]]\nname = "curtain"\nmesh = "curtain.obj"\npinned = {list(range(n))}\n'
        '[[collider]]\nname = "ball"\nmesh = "drape_ball.obj"\nmotion = { sway = [0.0, 0.0, 0.4], period = 0.75, ramp = 0.3 }\n')
    return tmp_path / "curtain.toml"


def test_a_pinned_curtain_that_a_ball_swings_into_is_clean_every_frame(tmp_path):
    """Air tets of pinned cloth vertices and collider vertices only constrain nothing and the moving ball inverted
    them (16 x 16: up to 12 inverted tets in 24 of 90 frames, docs/LIMITS.md): they are dropped at build."""
    scene = load_scene(str(_curtain_files(tmp_path)))
    sim = Simulation(scene, scene.resolve({"frames": 45}), device="cpu")
    moving = sim.model.inv_mass_np > 0.0
    assert moving[sim.model.air.elements].any(axis=1).all()  # every air tet has a vertex that moves
    ball, curtain, reach = sim.model.colliders[0], sim.model.objects[0], []
    for _ in range(45):
        m = sim.step_frame()
        assert m.intersections == 0 and m.inverted == 0, m
        x = sim.positions()
        reach.append((x[ball.start : ball.start + ball.count, 2].mean(), x[curtain.indices, 2].max()))
    ball_z, curtain_z = np.max(reach, axis=0)
    assert ball_z > 0.3 and curtain_z > ball_z + 0.1  # the ball swung through the curtain's plane, pushing it out


def _two_cloth_files(tmp_path, n_under=12, n_over=10, turn=0.4):
    """The shipped ball under a 0.6 m cloth of n_under x n_under vertices (y = 0.15) and a 0.5 m one of n_over x
    n_over above it (y = 0.18), turned ``turn`` rad about +Y; no [air] margin."""
    import meshio

    c, s = np.cos(turn), np.sin(turn)
    for name, n, size, y, (u, w) in (("under", n_under, 0.6, 0.15, (1.0, 0.0)), ("over", n_over, 0.5, 0.18, (c, s))):
        xs = np.linspace(-size / 2, size / 2, n)
        gx, gz = np.meshgrid(xs, xs)
        points = np.c_[u * gx.ravel() - w * gz.ravel(), np.full(n * n, y), w * gx.ravel() + u * gz.ravel()]
        meshio.write_points_cells(str(tmp_path / f"{name}.obj"), points, [("triangle", _grid_triangles(n))])
    (tmp_path / "drape_ball.obj").write_text(open(os.path.join(DATA, "drape_ball.obj")).read())
    (tmp_path / "two.toml").write_text('dimension = 3\n[[cloth]]\nname = "under"\nmesh = "under.obj"\n[[cloth]]\nname = "over"\n'
                                       'mesh = "over.obj"\n[[collider]]\nname = "ball"\nmesh = "drape_ball.obj"\n')
    return tmp_path / "two.toml"


def test_two_cloths_over_the_ball_hang_past_its_bottom_clean_every_frame(tmp_path):
    """A cloth under a second one hangs less far than alone (docs/LIMITS.md, "A drape over a ball": the pressed
    air's friction between the cloths and air tets at their minimum between them hold it), but past the ball's
    bottom (y = -0.1) and clean by the exact check every frame."""
    scene = load_scene(str(_two_cloth_files(tmp_path)))
    sim = Simulation(scene, scene.resolve({"frames": 40}), device="cpu")
    under, over = sim.model.objects
    for _ in range(40):
        m = sim.step_frame()
        assert m.intersections == 0 and m.inverted == 0, m
    x = sim.positions()
    assert x[under.indices, 1].min() < -0.15 and x[over.indices, 1].min() < -0.1, (x[under.indices, 1].min(), x[over.indices, 1].min())
    assert np.linalg.norm(x[np.r_[under.indices, over.indices]], axis=1).min() > 0.1  # outside the ball (radius 0.1 m)
