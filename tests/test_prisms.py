"""The prism-at-a-time air sweep (gs on GPUs, layered 3D air): the clusters, their coloring, the sweep."""

import numpy as np
import pytest

from airmesh_warp.prisms import air_prisms, group_prisms
from airmesh_warp.scenes_api import load_scene
from airmesh_warp.simulation import Simulation


def small_drop(**overrides):
    scene = load_scene("layers_drop_3d")
    return Simulation(scene, scene.resolve({"layers": 3, "resolution": 8, **overrides}), device="cpu")


def test_prisms_cover_every_tet_once_with_its_own_corners():
    sim = small_drop()
    tets = sim.model.air.elements
    vertices, members, local = group_prisms(tets)
    assert (np.count_nonzero(vertices >= 0, axis=1) == 6).mean() > 0.99  # the layered air is prisms
    ids = members[members >= 0]
    assert np.array_equal(np.sort(ids), np.arange(len(tets)))
    cluster_of = np.empty(len(tets), np.int64)
    cluster_of[members[members >= 0]] = np.nonzero(members >= 0)[0]
    np.testing.assert_array_equal(np.take_along_axis(vertices[cluster_of], local, axis=1), tets)


def test_prisms_of_a_color_share_no_moving_vertex():
    sim = small_drop()
    m = sim.model
    pr = air_prisms(m.air.elements, m.inv_mass_np, "cpu")
    vertices, order = pr.vertices.numpy(), pr.order.numpy()
    moving = m.inv_mass_np > 0.0
    for c in range(pr.num_colors):
        v = vertices[order[pr.offsets[c]:pr.offsets[c + 1]]].ravel()
        v = v[(v >= 0)]
        v = v[moving[v]]
        assert len(np.unique(v)) == len(v), c
    assert pr.num_colors < m.air.num_colors  # the point of it: fewer launches a sweep


@pytest.mark.parametrize("prisms", [True, False])
def test_per_color_sweeps_stay_clean(prisms):
    """The GPU's per-color gs launches (forced here on the CPU), a prism or a tet at a time: the drop stays
    intersection-free with no inverted tet, and the prism sweep ends close to the tet sweep."""
    runs = {}
    for use in {prisms, False}:
        sim = small_drop(air_prisms=use)
        sim.solver.per_color_launches = True
        sim.solver.invalidate_graphs()
        for _ in range(30):
            m = sim.step_frame()
            assert m.inverted == 0 and m.intersections == 0, (use, m.frame)
        runs[use] = sim.positions()
        assert (sim.solver._prisms is not None) == use
    if prisms:
        assert np.abs(runs[True] - runs[False]).max() < 0.05  # another Gauss-Seidel order, the same motion
