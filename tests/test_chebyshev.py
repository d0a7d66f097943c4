"""chebyshev_rho: the Chebyshev-accelerated Jacobi (Wang 2015): its blend and weights against float64, and a
run with it off (or with every weight 1) the same bit for bit as plain Jacobi."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp import Simulation, load_scene
from airmesh_warp.kernels import integrate as ik


@wp.kernel
def eval_blend(x_new: wp.array(dtype=wp.vec3), x_older: wp.array(dtype=wp.vec3), omega: wp.array(dtype=wp.float32), out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = ik.chebyshev_blend(x_new[i], x_older[i], omega[i])


def test_the_blend_matches_float64():
    rng = np.random.default_rng(5)
    n = 1000
    x_new, x_older = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    omega = rng.uniform(1.0, 2.0, n)
    f32 = [a.astype(np.float32) for a in (x_new, x_older, omega)]
    out = wp.zeros(n, dtype=wp.vec3, device="cpu")
    wp.launch(eval_blend, dim=n, inputs=[wp.array(f32[0], dtype=wp.vec3), wp.array(f32[1], dtype=wp.vec3), wp.array(f32[2], dtype=wp.float32)],
              outputs=[out], device="cpu")
    new64, older64, omega64 = (a.astype(np.float64) for a in f32)  # the float32 inputs, in float64
    reference = omega64[:, None] * (new64 - older64) + older64
    np.testing.assert_allclose(out.numpy(), reference, rtol=0.0, atol=1e-6)


def test_the_weights_follow_the_recurrence():
    """1 for the plain sweeps, 2 / (2 - rho^2), then 4 / (4 - rho^2 omega) toward 2 / (1 + sqrt(1 - rho^2))."""
    rho = 0.95
    omegas = ik.chebyshev_omegas(200, rho, 3)
    assert omegas[:3] == [1.0, 1.0, 1.0]
    assert omegas[3] == pytest.approx(2.0 / (2.0 - rho**2), rel=1e-15)
    assert omegas[4] == pytest.approx(4.0 / (4.0 - rho**2 * omegas[3]), rel=1e-15)
    assert omegas[-1] == pytest.approx(2.0 / (1.0 + np.sqrt(1.0 - rho**2)), rel=1e-12)


def _positions(frames=3, **settings):
    scene = load_scene("layers_drop_3d")
    values = scene.resolve({"layers": 3, "resolution": 6, "solver": "jacobi", "check_intersections": False, "frames": frames,
                            **settings})
    sim = Simulation(scene, values, device="cpu")
    sim.run(frames)
    return sim.positions(), sim


def test_off_and_unit_weights_are_plain_jacobi_bit_for_bit():
    """rho = 0 launches no Chebyshev kernel; rho > 0 with every sweep plain (start past the last) computes the
    same floats as plain Jacobi through the Chebyshev kernels."""
    plain, sim = _positions()
    assert sim.solver._chebyshev is None
    unit, sim = _positions(chebyshev_rho=0.9, chebyshev_start=100, chebyshev_air="restart")
    assert sim.solver._chebyshev is not None
    assert np.array_equal(plain, unit)
    accelerated, _ = _positions(chebyshev_rho=0.9, chebyshev_start=1)
    assert not np.array_equal(plain, accelerated)  # the setting reaches the solver


def test_a_small_drop_with_the_tried_setting_stays_clean():
    """jacobi 8x4+8 with chebyshev_rho 0.9, chebyshev_start 2 (clean in every run of session 15, BENCHMARKS.md):
    no inverted air tet, no intersecting pair and no layer out of order by the exact check, every frame."""
    _, sim = _positions(frames=30, layers=4, resolution=10, substeps=8, iterations=4, air_passes=8, chebyshev_rho=0.9,
                        chebyshev_start=2, check_intersections=True)
    assert len(sim.history) == 31
    assert [(m.inverted, m.intersections, m.order_violations) for m in sim.history] == [(0, 0, 0)] * 31
