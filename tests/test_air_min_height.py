"""The air's minimum capped at a height (air_min_height): the fractions it gives, and a cloth dropped on a floor
coming to rest within it instead of at a tenth of its drop."""

import numpy as np
from floor_scenes import cloth_on_floor_file, grid

from airmesh_warp.model import air_min_fractions


def test_the_cap_lowers_only_the_fractions_of_two_parts_far_apart():
    """A tenth of rest, or less where that would keep two parts more than min_height apart (their gap at rest:
    friction.owners_gap, tested in test_contact_gap.py); one part's own air keeps its tenth."""
    x = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.005], [0, 0, 0.3]], float)  # a 1 cm corner, 5 mm and 0.3 m over it
    two, one = [0, 0, 0, 1, 1], [0, 0, 0, 1, 0]  # the particles' parts: the far one of the other part, or the corner's

    def fraction(tet, owner, min_height):
        return air_min_fractions(x, np.array([tet]), np.array(owner, np.int32), 0.1, min_height)[0]

    assert fraction([0, 1, 2, 3], two, 0.002) == 0.1  # a tenth of 5 mm is below 2 mm already
    np.testing.assert_allclose(fraction([0, 1, 2, 4], two, 0.002), 0.002 / 0.3, rtol=1e-6)  # 0.3 m away: within 2 mm
    assert fraction([0, 1, 2, 4], one, 0.002) == 0.1
    assert fraction([0, 1, 2, 4], two, 0.0) == 0.1  # off


def flat_cloth_scene(tmp_path, n=8, size=0.4, height=0.3):
    """A level cloth 0.3 m over a floor slab (a scene file with the garment defaults)."""
    return cloth_on_floor_file(tmp_path, "flat_drop", *grid(n, size, height), 45)


def test_a_cloth_dropped_on_a_floor_comes_to_rest_on_it(tmp_path):
    """At a tenth of its rest volume the air between a cloth and a floor's far corners held the cloth a tenth of
    its drop above the floor (3 cm from 0.3 m); capped at air_min_height = 2 mm it lies at 2 mm."""
    from airmesh_warp import Simulation, load_scene

    scene = load_scene(flat_cloth_scene(tmp_path))
    cap = 0.002
    assert scene.resolve({})["air_min_height"] == 0.0  # off by default: see docs/LIMITS.md for its price
    tops = {}
    for h in (0.0, cap):
        sim = Simulation(scene, scene.resolve({"frames": 45, "air_min_height": h}), device="cpu")
        sim.run(45)
        assert all(m.intersections == 0 and m.inverted == 0 for m in sim.history)
        tops[h] = float(sim.positions()[sim.model.objects[0].indices, 1].max())
    assert tops[0.0] > 0.02  # before: resting at 3 cm
    assert tops[cap] < 1.01 * cap, tops  # at the cap: 2.0000001 mm
