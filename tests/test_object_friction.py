"""object_friction: Coulomb friction between free objects in pressed air (kernels/friction.py, contact kind 1).

The physics is checked on an inclined plane, independently of the implementation: a small body resting on a
larger free one tilted at theta stays where mu > tan(theta) and slides down it at g (sin - mu cos) where
mu < tan(theta). The larger body rests on a kinematic ramp and is held there by collider_friction (kind 2,
well above tan(theta)), so that every pressed air element of the small body is of the two free bodies only.
Without viscous friction (air_friction 0: a pull toward the mean by a fraction per substep damps the sliding
whatever mu is, and by an amount that depends on the substep count) and without damping. The exact
intersection check and the inverted-element count run every frame.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from airmesh_warp import Simulation
from airmesh_warp.builder import SceneBuilder
from airmesh_warp.scene import SceneDef
from airmesh_warp.shapes import box_surface, match_vertices, square_sheet

TAN = 0.3  # the slope: theta = atan(0.3), 16.7 degrees
THETA = math.atan(TAN)
DOWNHILL = -np.array([math.cos(THETA), math.sin(THETA), 0.0])  # both ramps rise along +x
G = 9.81


def incline_2d() -> SceneBuilder:
    """A 0.15 x 0.05 m box on a 0.6 x 0.05 m plank (both rigid, 1:4 in mass) on a kinematic ramp, 2 mm apart.
    The plank has no vertex but its corners, so the box slides without catching on one (docs/LIMITS.md); it is
    at most 4 box widths long, so that the air triangles of the box's bottom edge and a plank corner stay
    contacts (friction.owners_gap: within CONTACT_GAP_RATIO of the triangle's smallest height)."""
    c, s = math.cos(THETA), math.sin(THETA)
    b = SceneBuilder("incline_2d")
    b.set_container(0.0, 0.0, 2.0, 1.0, spacing=0.1)
    x0, y0, length = 0.2, 0.1, 1.6
    b.add_collider("ramp", [(x0, y0), (x0 + length * c, y0), (x0 + length * c, y0 + length * s)], spacing=0.1)
    u, n = np.array([c, s]), np.array([-s, c])

    def rect(along, size, height, lift):
        o = np.array([x0, y0]) + u * along + n * lift
        return [o, o + u * size, o + u * size + n * height, o + n * height]

    gap = 0.002
    b.add_rigid_polygon("plank", rect(0.2, 0.6, 0.05, gap), density=100.0)
    b.add_rigid_polygon("box", rect(0.6, 0.15, 0.05, 2 * gap + 0.05), density=100.0)
    return b


def incline_3d() -> SceneBuilder:
    """Two 0.2 m cloth squares (6 x 6 vertices, the over one 1/5 the under one's density) 5 mm apart on the
    tilted top face of a kinematic box, the air layered from that face through both (conforming by
    construction; the layers stay flat, so sliding shears the air tets without changing their volumes)."""
    c, s = math.cos(THETA), math.sin(THETA)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    b = SceneBuilder("incline_3d", dimension=3)
    res, width, gap = 6, 0.2, 0.005
    flat, tris = square_sheet((0.0, 0.0, 0.0), width, res)
    cell = width / (res - 1)
    plane_pts, plane_tris = box_surface((0.0, -0.5 * cell, 0.0), (width, cell, width), (res - 1, 1, res - 1))
    face = match_vertices(plane_pts, flat, 1e-6 * width)
    plane = b.add_surface_collider("plane", plane_pts @ rot.T, plane_tris)
    under = b.add_sheet("under", (flat + [0.0, gap, 0.0]) @ rot.T, tris, 1.0, 1e-7, 1e-5)
    over = b.add_sheet("over", (flat + [0.0, 2 * gap, 0.0]) @ rot.T, tris, 0.2, 1e-7, 1e-5)
    b.add_air_layers([plane.start + face, under.indices, over.indices], tris)
    return b


SCENES = {
    2: SceneDef("incline_2d", 2, "a box on a plank on a ramp", (), lambda p: incline_2d(), {}),
    3: SceneDef("incline_3d", 3, "a cloth square on another on a tilted plane", (), lambda p: incline_3d(), {}),
}
SETTINGS = {2: {"min_area_fraction": 0.05}, 3: {"min_area_fraction": 0.05, "remesh_interval": 0, "quality_floor": 0.0, "iterations": 8}}


def simulation(dimension: int, mu: float, **settings) -> Simulation:
    scene = SCENES[dimension]
    values = scene.resolve({"object_friction": mu, "collider_friction": 2.0, "air_friction": 0.0, "damping": 0.0, "substeps": 8,
                            "adaptive_substeps": False, **SETTINGS[dimension], **settings})
    return Simulation(scene, values, device="cpu")


def slide(dimension: int, mu: float, frames: int, **settings) -> np.ndarray:
    """How far the small body moved down the slope relative to the large one, per frame (frame 0: 0) [m];
    every frame clean by the exact check."""
    sim = simulation(dimension, mu, **settings)
    under, over = sim.model.objects

    def along():
        x = sim.positions()
        return float((x[over.indices].mean(axis=0) - x[under.indices].mean(axis=0)) @ DOWNHILL)

    start, out = along(), [0.0]
    for _ in range(frames):
        m = sim.step_frame()
        assert m.intersections == 0 and m.inverted == 0
        out.append(along() - start)
    return np.array(out)


def acceleration(path: np.ndarray, first: int = 4) -> float:
    """The least-squares acceleration of path (one entry a frame at 60 fps) from frame ``first`` on (the first
    frames settle the 2 or 5 mm gaps onto the air's minimum)."""
    t = np.arange(len(path))[first:] / 60.0
    return float(np.linalg.lstsq(np.c_[np.ones_like(t), t, 0.5 * t * t], path[first:], rcond=None)[0][2])


@pytest.mark.parametrize("dimension", [2, 3])
@pytest.mark.parametrize("substeps", [8, 16])
def test_above_tan_theta_it_stays(dimension, substeps):
    """mu = 0.5 > tan(theta) = 0.3: the small body stays on the large one, at either substep count, up to a creep
    of one substep's lag: the friction takes back each substep's g sin(theta) dt after the positions moved with it,
    so a body held creeps at about g sin(theta) dt (measured 1.4x that for the cloth, 2.8x for the box, whose top
    corners touch nothing; halving with dt). Checked: under 4 g sin(theta) dt over 20 frames once settled
    (7.8 mm at 8 substeps; sliding freely it would go 157 mm)."""
    path = slide(dimension, 0.5, 24, substeps=substeps)
    lag = G * math.sin(THETA) / (60.0 * substeps)
    assert abs(path[-1] - path[4]) < 4.0 * lag * 20 / 60.0, path


@pytest.mark.parametrize("dimension", [2, 3])
def test_without_friction_it_slides_at_g_sin_theta(dimension):
    """mu = 0 (and no viscous friction): g sin(theta) within 2 %, so the other measurements mean friction."""
    assert acceleration(slide(dimension, 0.0, 20)) == pytest.approx(G * math.sin(THETA), rel=0.02)


@pytest.mark.parametrize("dimension", [2, 3])
@pytest.mark.parametrize("substeps", [8, 16])
@pytest.mark.parametrize("mu", [0.1, 0.2])
def test_below_tan_theta_it_slides_at_g_sin_minus_mu_cos(dimension, mu, substeps):
    """mu < tan(theta): the small body slides at g (sin - mu cos) within 5 %, at either substep count (gs, the
    default solver; measured within 3 %: the bound is the net push of the air between the two bodies,
    constraints.record_push. With the sum of the pushes' lengths instead, collider_friction's bound, a box
    on a longer plank felt 1.7 mu and the cloth 1.06-1.2 mu: docs/LIMITS.md)."""
    expected = G * (math.sin(THETA) - mu * math.cos(THETA))
    assert acceleration(slide(dimension, mu, 24 if dimension == 2 else 20, substeps=substeps)) == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("dimension", [2, 3])
@pytest.mark.parametrize("solver", ["gs", "serial", "jacobi", "vgs"])
def test_the_net_push_is_the_load(dimension, solver):
    """The bound's load, independently: resting on the slope (mu 0.5), the small body's net pushes (the air's moves
    of its vertices summed as vectors over the elements of the two bodies, the last substep's) times their masses
    add up to its weight's normal part over a substep, M g cos(theta) dt^2, within 3 % (measured 1.001 and 1.007,
    with every solver). Before, jacobi recorded its corrections before averaging them (3D: 6.8 times the load) and
    vgs's own distances held the box (its air: 0.74 of the load): docs/LIMITS.md. The small body touches no
    kinematic vertex, so collider_friction's push (the same sum over elements with one) records nothing of it."""
    sim = simulation(dimension, 0.5, solver=solver)
    for _ in range(12):
        sim.step_frame()
    over = sim.model.objects[1].indices
    mass = 1.0 / sim.model.inv_mass_np[over]
    dt = 1.0 / (60.0 * 8)
    weight = mass.sum() * G * math.cos(THETA) * dt * dt
    net = float((mass * np.linalg.norm(sim.solver._net_push.numpy()[over], axis=1)).sum())
    assert net == pytest.approx(weight, rel=0.03)
    assert not sim.solver._push.numpy()[over].any()


# the solvers besides gs (tested above at both substep counts): each jacobi path records the net push its own way
SOLVERS = [{"solver": "serial"}, {"solver": "jacobi"}, {"solver": "jacobi", "deterministic": True}, {"solver": "jacobi", "jacobi_gather": True},
           {"solver": "vgs"}]
FIRST_OF_EACH = [{"solver": "serial"}, {"solver": "jacobi"}, {"solver": "vgs"}]


@pytest.mark.parametrize("dimension", [2, 3])
@pytest.mark.parametrize("mu, path", [(0.2, p) for p in SOLVERS] + [(0.1, p) for p in FIRST_OF_EACH], ids=str)
def test_every_solver_slides_at_g_sin_minus_mu_cos(dimension, mu, path):
    """Each solver slides the small body at g (sin - mu cos) within 5 % at 8 substeps (measured within 3 %), 3D vgs
    within 7 % (+6 % at mu 0.2: the friction it feels is 3 % short of mu; its frictionless slide at 16 substeps is
    1.3 % fast). Before, 3D jacobi stuck at mu 0.1 and 2D vgs slid at 2.16 times the rate at mu 0.2 (docs/LIMITS.md)."""
    expected = G * (math.sin(THETA) - mu * math.cos(THETA))
    rel = 0.07 if dimension == 3 and path["solver"] == "vgs" else 0.05
    assert acceleration(slide(dimension, mu, 24 if dimension == 2 else 20, **path)) == pytest.approx(expected, rel=rel)


@pytest.mark.parametrize("dimension", [2, 3])
@pytest.mark.parametrize("path", FIRST_OF_EACH, ids=str)
def test_every_solver_holds_it_above_tan_theta(dimension, path):
    """mu = 0.5 > tan(theta): with each solver the small body stays, up to the creep of one substep's lag
    (test_above_tan_theta_it_stays)."""
    path_ = slide(dimension, 0.5, 24, **path)
    lag = G * math.sin(THETA) / (60.0 * 8)
    assert abs(path_[-1] - path_[4]) < 4.0 * lag * 20 / 60.0, path_


PATHS = {
    2: [{"solver": "gs", "gs_launch": "colors"}, {"solver": "gs", "gs_launch": "block"}, {"solver": "gs", "gs_launch": "colors", "remesh_on": "device"},
        {"solver": "jacobi"}, {"solver": "jacobi", "deterministic": True}, {"solver": "jacobi", "jacobi_gather": True}, {"solver": "vgs"},
        {"solver": "serial"}],
    3: [{"solver": "gs"}, {"solver": "jacobi"}, {"solver": "jacobi", "deterministic": True}, {"solver": "jacobi", "jacobi_gather": True},
        {"solver": "vgs"}],
}


def _final(dimension: int, mu: float, frames: int = 8, **settings) -> np.ndarray:
    sim = simulation(dimension, mu, **settings)
    for _ in range(frames):
        sim.step_frame()
    return sim


@pytest.mark.parametrize("dimension, path", [(d, p) for d in PATHS for p in PATHS[d]], ids=lambda v: str(v))
def test_every_solver_path_honours_it(dimension, path):
    """Each solver path (gs per color and as one block, 2D device flips, jacobi scattered, stored and gathered, vgs,
    serial) applies the Coulomb part between the objects: the box or cloth ends elsewhere than without it; and
    object_friction alone (no collider_friction) has the air record its pushes: between the bodies, and against
    the kinematic ramp or plane for the body on it."""
    with_it, without = _final(dimension, 0.5, **path), _final(dimension, 0.0, **path)
    if path.get("gs_launch") == "block":
        assert with_it.solver.block is not None
    over = with_it.model.objects[1].indices
    assert np.abs(with_it.positions()[over] - without.positions()[over]).max() > 2e-3
    alone = _final(dimension, 0.5, frames=6, collider_friction=0.0, **path)  # object_friction alone makes the air record its pushes
    under = with_it.model.objects[0].indices
    assert alone.solver.coulomb and np.abs(alone.solver._push.numpy()[under]).max() > 0.0
    assert np.abs(alone.solver._net_push.numpy()[over]).max() > 0.0


def test_replicas_of_a_batch_honour_it():
    """A batch (replicas.py, one merged solver: object_friction is in the batch key) runs each replica's own
    arithmetic with the friction: bit for bit its single run on the CPU, and not the run without it."""
    scene = SCENES[2]
    base = {"object_friction": 0.5, "collider_friction": 2.0, "air_friction": 0.0, "damping": 0.0, "substeps": 8, "adaptive_substeps": False}
    values = [scene.resolve({**base, "min_area_fraction": f}) for f in (0.05, 0.04)]
    batch = Simulation(scene, values, device="cpu")
    batch.run(8)
    assert batch.model.num_replicas == 2
    for rep, v in zip(batch.replicas, values):
        single = Simulation(scene, v, device="cpu")
        single.run(8)
        assert np.array_equal(rep.positions(), single.positions())
    frictionless = Simulation(scene, {**values[0], "object_friction": 0.0}, device="cpu")
    frictionless.run(8)
    assert np.abs(batch.replicas[0].positions() - frictionless.positions()).max() > 5e-3


@pytest.mark.parametrize("extra", [{}, {"chebyshev_rho": 0.5}, {"chebyshev_rho": 0.5, "chebyshev_air": "continue"}], ids=str)
def test_jacobi_launches_what_it_counts(monkeypatch, extra):
    """jacobi with object_friction takes each air sweep's net push in its apply (one launch more per accelerated
    sweep with chebyshev_rho): launches_per_substep counts the launches (and the Chebyshev copies) a substep issues."""
    import warp as wp

    sim = simulation(3, 0.3, solver="jacobi", **extra)
    issued = []
    real_launch, real_copy = wp.launch, wp.copy
    monkeypatch.setattr(wp, "launch", lambda kernel, *a, **k: (issued.append(kernel.key), real_launch(kernel, *a, **k))[1])
    monkeypatch.setattr(wp, "copy", lambda *a, **k: (issued.append("copy"), real_copy(*a, **k))[1])
    sim.solver.substep(sim.state, 1.0 / 480.0)
    monkeypatch.setattr(wp, "launch", real_launch)
    monkeypatch.setattr(wp, "copy", real_copy)
    sweeps = sim.solver.settings.iterations + sim.solver.settings.air_passes
    assert issued.count("apply_air_deltas") + issued.count("take_net_pushes") >= sweeps
    assert len(issued) == sim.solver.launches_per_substep()


def ramp_slide(dimension: int, mu: float, frames: int | None = None, **settings) -> float:
    """The large body's acceleration down the kinematic ramp or plane at collider_friction mu (the small one held
    on it by object_friction 2) [m/s^2]; every frame clean. 2D: 14 frames, before the plank's lower end meets the
    next ramp vertex (95 mm down, frame 15 at mu 0), where a sliding body stops dead at the default
    remesh_lookahead 0 (docs/LIMITS.md, "Sliding contact: locking at wall vertices")."""
    frames = frames or (14 if dimension == 2 else 20)
    sim = simulation(dimension, 2.0, collider_friction=mu, **settings)
    under = sim.model.objects[0]
    start, path = sim.positions()[under.indices].mean(axis=0) @ DOWNHILL, [0.0]
    for _ in range(frames):
        m = sim.step_frame()
        assert m.intersections == 0 and m.inverted == 0
        path.append(float(sim.positions()[under.indices].mean(axis=0) @ DOWNHILL - start))
    return acceleration(np.array(path))


@pytest.mark.parametrize("dimension", [2, 3])
@pytest.mark.parametrize("mu", [0.1, 0.2])
@pytest.mark.parametrize("solver", ["gs", "jacobi"])
def test_collider_friction_slides_at_g_sin_minus_mu_cos(dimension, mu, solver):
    """The large body on the kinematic ramp (2D) or plane (3D) slides at g (sin - mu cos) within 5 % at
    collider_friction mu (measured within 4 %; 3D jacobi at mu 0.2 within 14 %, so 15 % there). The bound is the
    air's net push against kinematic geometry (constraints.record_push) and the Coulomb parts of the two kinds
    are averaged apart (friction.coulomb_sum): with the sum of the moves' lengths over all elements, averaged
    together with the parts between the two cloths, the 3D under cloth felt 0.75-0.8 mu (2.075 and 1.432 m/s^2,
    docs/LIMITS.md)."""
    expected = G * (math.sin(THETA) - mu * math.cos(THETA))
    rel = 0.15 if (dimension, mu, solver) == (3, 0.2, "jacobi") else 0.05
    assert ramp_slide(dimension, mu, solver=solver) == pytest.approx(expected, rel=rel)


@pytest.mark.parametrize("dimension, mu", [(2, 0.1), (3, 0.2)])
def test_jacobi_collider_friction_takes_the_load_it_applies(dimension, mu):
    """collider_friction's push (the sum of the air's moves' lengths) in jacobi is the part of each sweep the apply
    moves a vertex by, as the net push is: recorded before the average it counted the load many times, and the
    bodies stuck on the ramp (0.0 m/s^2, where gs slides at 1.49 and 1.43). Now within 15 % of gs (2D 1.451
    against 1.488, 3D 1.612 against 1.432; the bound itself is gs's, 0.6-1.5 mu: docs/LIMITS.md)."""
    gs, jacobi = ramp_slide(dimension, mu, solver="gs"), ramp_slide(dimension, mu, solver="jacobi")
    assert gs > 0.5 and jacobi == pytest.approx(gs, rel=0.15), (gs, jacobi)
