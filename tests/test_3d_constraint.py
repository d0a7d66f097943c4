"""The 3D air constraint: C = det[p2-p1, p3-p1, p4-p1] (paper eq. 2), its gradients, and one projection."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp.kernels.constraints3d import air_tet_grad1, air_tet_grad2, air_tet_grad3, air_tet_grad4
from airmesh_warp.kernels.geometry import air_tet_c
from projection import project_air_once



@wp.kernel
def air_tet_c_and_gradients(
    p: wp.array(dtype=wp.vec3),
    c: wp.array(dtype=wp.float32),
    grads: wp.array(dtype=wp.vec3),
):
    """C and its four gradients for the tets p[4k:4k+4]."""
    k = wp.tid()
    p1 = p[4 * k]
    p2 = p[4 * k + 1]
    p3 = p[4 * k + 2]
    p4 = p[4 * k + 3]
    c[k] = air_tet_c(p1, p2, p3, p4)
    grads[4 * k] = air_tet_grad1(p1, p2, p3, p4)
    grads[4 * k + 1] = air_tet_grad2(p1, p2, p3, p4)
    grads[4 * k + 2] = air_tet_grad3(p1, p2, p3, p4)
    grads[4 * k + 3] = air_tet_grad4(p1, p2, p3, p4)


def c_np(p):
    return np.linalg.det(np.stack([p[1] - p[0], p[2] - p[0], p[3] - p[0]], axis=1))


def grads_fd(p, h=1e-6):
    g = np.zeros((4, 3))
    for i in range(4):
        for k in range(3):
            a, b = p.copy(), p.copy()
            a[i, k] += h
            b[i, k] -= h
            g[i, k] = (c_np(a) - c_np(b)) / (2 * h)
    return g


def test_air_tet_c_and_gradients_match_float64(device):
    rng = np.random.default_rng(1)
    tets = rng.normal(size=(64, 4, 3))
    c = wp.zeros(64, dtype=wp.float32, device=device)
    g = wp.zeros(256, dtype=wp.vec3, device=device)
    wp.launch(air_tet_c_and_gradients, dim=64, inputs=[wp.array(tets.reshape(-1, 3).astype(np.float32), dtype=wp.vec3, device=device)],
              outputs=[c, g], device=device)
    c, g = c.numpy(), g.numpy().reshape(64, 4, 3)
    for k in range(64):
        assert c[k] == pytest.approx(c_np(tets[k]), rel=1e-4, abs=1e-5)
        np.testing.assert_allclose(g[k], grads_fd(tets[k]), rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(g[k].sum(axis=0), 0.0, atol=1e-5)  # translation invariance


@pytest.mark.parametrize("seed", range(5))
def test_inverted_tet_restored_by_one_projection(device, seed):
    rng = np.random.default_rng(seed)
    regular = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0], [0.5, np.sqrt(3) / 6, np.sqrt(2 / 3)]])
    rest = c_np(regular)
    p = regular + 0.1 * rng.normal(size=(4, 3))
    p[3, 2] = -0.3 - 0.3 * rng.uniform()  # the apex pushed through the base: inverted
    assert c_np(p) < 0.0
    w = rng.uniform(0.5, 2.0, size=4)
    c_min = 0.1 * rest
    q = project_air_once(device, p, w, c_min)
    assert c_np(q) >= c_min * (1.0 - 1e-3)
    assert c_np(q) <= c_min * 1.01  # lifted to c_min, not beyond
    # mass-weighted corrections sum to zero: the projection keeps the momentum
    np.testing.assert_allclose(((q - p) / w[:, None]).sum(axis=0), 0.0, atol=1e-5)


def test_kinematic_vertices_stay_and_satisfied_tet_untouched(device):
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, -0.5]])
    w = np.array([0.0, 0.0, 0.0, 1.0])
    q = project_air_once(device, p, w, 0.05)
    np.testing.assert_array_equal(q[:3], p[:3])
    assert c_np(q) >= 0.05 * (1 - 1e-3)
    p_ok = p.copy()
    p_ok[3, 2] = 0.5
    np.testing.assert_allclose(project_air_once(device, p_ok, np.ones(4), 0.05), p_ok, atol=1e-7)
