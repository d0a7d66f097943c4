"""3D remeshing in a batch (batch_remesh3d.py): each replica flips, recolors and is redone as its own run (CPU, small)."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp.params import batch_key
from airmesh_warp.scenes import BUILTIN
from airmesh_warp.simulation import Simulation
from airmesh_warp.tools.sweep import load_sweep, run_sweep

SCENE = BUILTIN["layers_slide_3d"]
# fast enough to flip a few hundred times in 10 frames at resolution 6; fixed substeps (adaptive_substeps would give
# the batch the most any replica needs, README: Batching)
BASE = {"resolution": 6, "slide": 0.15, "slide_time": 0.3, "adaptive_substeps": False}


def key(m):
    return (m.inverted, m.min_quality, m.max_air_violation, m.intersections, m.order_violations, m.flips, m.substeps)


def points(remesh_interval: int) -> list[dict]:
    """Replicas that differ in what may differ in a batch: the air minimum, the quality floor (0: a replica that
    never flips when the interval is 0), the check, and the scene (the jitter's seed)."""
    p = {**BASE, "remesh_interval": remesh_interval}
    return [SCENE.resolve({**p}), SCENE.resolve({**p, "min_area_fraction": 0.02, "quality_floor": 0.05, "seed": 2}),
            SCENE.resolve({**p, "quality_floor": 0.0, "check_intersections": False})]


def assert_same_air(rep, sim):
    """The replica's span of the batch's air holds its run's tets, rest values, minimums and colors."""
    assert np.array_equal(rep.model.air.elements, sim.model.air.elements)  # its own view follows the flips
    a0, a1 = rep.span.air
    assert a1 - a0 == sim.model.air.count
    air, own = rep.sim.model.air, sim.model.air
    assert np.array_equal(air.elements[a0:a1] - rep.span.particles[0], own.elements)
    for name in ("rest", "c_min"):
        assert np.array_equal(getattr(air, name).numpy()[a0:a1], getattr(own, name).numpy()), name
    assert np.array_equal(air.colors[a0:a1], own.colors)


def assert_same_run(rep, sim):
    assert rep.alive
    assert np.array_equal(rep.positions(), sim.positions())
    assert [key(m) for m in rep.history] == [key(m) for m in sim.history]
    assert_same_air(rep, sim)
    assert np.array_equal(rep.air_quality.numpy(), sim.air_quality.numpy())


@pytest.mark.parametrize("remesh_interval", [1, 0])
def test_a_3d_batch_remeshes_each_replica_as_its_own_run(remesh_interval):
    """Each replica of a layers_slide_3d batch flips its own tets (at every substep, or below its quality floor
    only), as its run alone does: the same positions and per-frame counts, bit for bit on the CPU."""
    values = points(remesh_interval)
    assert len({batch_key(v) for v in values}) == 1
    frames = 10
    batch = Simulation(SCENE, values, device="cpu")
    batch.run(frames)
    flips = []
    for rep, v in zip(batch.replicas, values):
        sim = Simulation(SCENE, v, device="cpu")
        sim.run(frames)
        assert_same_run(rep, sim)
        flips.append(sum(m.flips for m in sim.history))
    assert flips[0] > 0 and flips[1] > 0 and flips[0] != flips[1]
    assert (flips[2] == 0) == (remesh_interval == 0)
    counts = [rep.span.air[1] - rep.span.air[0] for rep in batch.replicas]
    assert batch.model.air.count == sum(counts) and batch.air_quality.shape[0] == sum(counts)
    assert all(m.intersections == 0 for rep in batch.replicas[:2] for m in rep.history)


def test_a_redone_3d_batch_frame_puts_back_each_replicas_tets_as_its_run():
    """A redo (adaptive_substeps) puts the air of the frame's start back: in a batch, that of each replica that
    flipped since, as its run puts its own back (c_min from the float32 rest); the runs go on the same."""
    values = points(1)[:2]
    batch = Simulation(SCENE, values, device="cpu")
    sims = [Simulation(SCENE, v, device="cpu") for v in values]
    runs = [batch, *sims]

    def frames(n):
        for _ in range(n):
            for run in runs:
                run.step_frame()

    frames(2)
    starts = [(wp.clone(r.state.x), wp.clone(r.state.v), r.state.time, {}) for r in runs]
    saved = [batch._tet_batch.snapshot()]  # what _keep_start_air keeps at a frame's first flip
    for sim in sims:
        air = sim.model.air
        saved.append((air.elements, air.packed.host("rest").copy(), air.min_fraction, air.colors, list(air.offsets)))
    before = list(batch._tet_batch.pieces)
    frames(3)
    assert all(p is not b for p, b in zip(batch._tet_batch.pieces, before))  # both flipped
    for run, start_air in zip(runs, saved):
        run._start_air = start_air
    for run, start in zip(runs, starts):
        run._restore(start)
    for rep, sim, b in zip(batch.replicas, sims, before):
        assert np.array_equal(rep.model.air.elements, b.tets)
        assert_same_air(rep, sim)
    frames(3)
    for rep, sim in zip(batch.replicas, sims):
        assert np.array_equal(rep.positions(), sim.positions())
        assert [key(m) for m in rep.history[-3:]] == [key(m) for m in sim.history[-3:]]
        assert_same_air(rep, sim)
        assert np.array_equal(batch._tet_batch.remeshers[rep.index].tets, sim.remesher.tets)


def test_a_3d_remeshing_sweep_batches_and_gives_the_rows_of_single_runs(tmp_path):
    path = tmp_path / "slide.toml"
    path.write_text('scene = "layers_slide_3d"\nframes = 4\nset = { resolution = 5, slide_time = 0.2 }\n'
                    '[axes]\nmin_area_fraction = [0.05, 0.02]\nquality_floor = [0.02, 0.0]\n')
    a = run_sweep(load_sweep(str(path)), str(tmp_path / "a"), device="cpu", batch=4)
    b = run_sweep(load_sweep(str(path)), str(tmp_path / "b"), device="cpu", batch=1)
    assert {r["batch"] for r in a.rows} == {4} and {r["batch"] for r in b.rows} == {1}
    view = lambda rows: sorted((r["point"], r["status"], r["flips"], r["max_inverted"], r["intersections"], r["min_quality"]) for r in rows)  # noqa: E731
    assert view(a.rows) == view(b.rows)
    assert all(r["status"] == "ok" for r in a.rows) and any(r["flips"] > 0 for r in a.rows)


def test_a_3d_batch_rescues_each_replica_as_its_run():
    """rescue_flips in a batch (replicas that do not remesh, a frame unresolved at max_substeps): each replica
    that must is rescued on its own, and a rescue that leaves no fewer inverted tets or more intersecting pairs is
    put back for that replica alone; the frame's run again is the others' run of the same frame. Here the three
    rescue at frame 4 and some of them put theirs back at frames 5-8 (replica 0 checks intersections, replica 2 does not:
    their runs part there), each as its run alone, bit for bit on the CPU."""
    p = {"resolution": 6, "slide": 0.3, "slide_time": 0.2, "remesh_interval": 0, "quality_floor": 0.0}
    values = [SCENE.resolve(p), SCENE.resolve({**p, "min_area_fraction": 0.04}), SCENE.resolve({**p, "check_intersections": False})]
    frames = 8
    put_back = []
    batch = Simulation(SCENE, values, device="cpu")
    back_to = batch.back_to
    batch.back_to = lambda end, which, metrics: put_back.append(list(which)) or back_to(end, which, metrics)
    batch.run(frames)
    # some rescue put back for part of the batch only, the others' kept (which replicas depends on the CPU's float
    # rounding: [0] and [1] on one machine, [0, 1] and [0, 2] on another)
    assert any(0 < len(which) < len(values) for which in put_back)
    for rep, v in zip(batch.replicas, values):
        sim = Simulation(SCENE, v, device="cpu")
        sim.run(frames)
        assert sum(m.flips for m in sim.history) > 0 and any(m.substeps == 64 for m in sim.history)
        assert np.array_equal(rep.positions(), sim.positions())
        assert [key(m) + (m.unresolved, m.retries) for m in rep.history] == [key(m) + (m.unresolved, m.retries) for m in sim.history]
        assert_same_air(rep, sim)


def test_a_3d_batch_remeshes_on_every_device(device):
    """The same batch on each device (CUDA: the remeshers read their slices of the state back, and the air goes up
    in one buffer): each replica flips and stays clean by the exact check; on CUDA its run alone is not the bitwise
    reference (the kernels' float order differs), so only the counts are checked."""
    values = points(1)[:2]
    batch = Simulation(SCENE, values, device=device)
    batch.run(6)
    for rep in batch.replicas:
        assert rep.alive and sum(m.flips for m in rep.history) > 0
        assert all(m.inverted == 0 and m.intersections == 0 for m in rep.history)
        a0, a1 = rep.span.air
        assert np.array_equal(batch.model.air.elements[a0:a1] - rep.span.particles[0], rep.model.air.elements)
