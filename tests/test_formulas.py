"""Every formula of the paper as a @wp.func, against float64 numpy references and finite differences."""

import numpy as np
import pytest
import warp as wp

from airmesh_warp.kernels import geometry as g
from airmesh_warp.kernels.constraints import air_triangle_step


@wp.kernel
def eval_triangle_funcs(p: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.float32), grads: wp.array(dtype=wp.vec3)):
    t = wp.tid()
    a = p[3 * t]
    b = p[3 * t + 1]
    c = p[3 * t + 2]
    out[2 * t] = g.air_triangle_c(a, b, c)
    out[2 * t + 1] = g.triangle_quality(a, b, c)
    grads[3 * t] = g.air_triangle_grad1(a, b, c)
    grads[3 * t + 1] = g.air_triangle_grad2(a, b, c)
    grads[3 * t + 2] = g.air_triangle_grad3(a, b, c)


@wp.kernel
def eval_tet_funcs(p: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.float32)):
    t = wp.tid()
    out[2 * t] = g.air_tet_c(p[4 * t], p[4 * t + 1], p[4 * t + 2], p[4 * t + 3])
    out[2 * t + 1] = g.tet_quality(p[4 * t], p[4 * t + 1], p[4 * t + 2], p[4 * t + 3])


@wp.kernel
def eval_air_step(p: wp.array(dtype=wp.vec3), w: wp.array(dtype=wp.float32), c_min: wp.array(dtype=wp.float32), out: wp.array(dtype=wp.float32)):
    t = wp.tid()
    out[t] = air_triangle_step(p[3 * t], p[3 * t + 1], p[3 * t + 2], w[3 * t], w[3 * t + 1], w[3 * t + 2], c_min[t])


def c2d(a, b, c):
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])


def random_triangles(rng, n):
    p = rng.uniform(-1, 1, size=(n, 3, 3))
    p[..., 2] = 0.0
    return p


def test_triangle_c_quality_and_gradients(device):
    rng = np.random.default_rng(0)
    n = 64
    p = random_triangles(rng, n)
    out = wp.zeros(2 * n, dtype=wp.float32, device=device)
    grads = wp.zeros(3 * n, dtype=wp.vec3, device=device)
    wp.launch(eval_triangle_funcs, dim=n, inputs=[wp.array(p.reshape(-1, 3).astype(np.float32), dtype=wp.vec3, device=device)], outputs=[out, grads], device=device)
    out = out.numpy().reshape(n, 2)
    grads = grads.numpy().reshape(n, 3, 3)
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    ref_c = c2d(a, b, c)
    l2 = ((b - a) ** 2).sum(1) + ((c - b) ** 2).sum(1) + ((a - c) ** 2).sum(1)
    ref_q = 4 * np.sqrt(3) * 0.5 * ref_c / l2
    np.testing.assert_allclose(out[:, 0], ref_c, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(out[:, 1], ref_q, rtol=1e-5, atol=1e-6)
    # central finite differences of the float64 reference
    h = 1e-6
    for k in range(3):
        for d in range(2):
            pp, pm = p.copy(), p.copy()
            pp[:, k, d] += h
            pm[:, k, d] -= h
            fd = (c2d(pp[:, 0], pp[:, 1], pp[:, 2]) - c2d(pm[:, 0], pm[:, 1], pm[:, 2])) / (2 * h)
            np.testing.assert_allclose(grads[:, k, d], fd, rtol=1e-4, atol=1e-5)


def test_triangle_quality_is_one_for_equilateral_and_negative_inverted(device):
    s = np.sqrt(3) / 2
    p = np.array([[0, 0, 0], [1, 0, 0], [0.5, s, 0], [0, 0, 0], [0.5, s, 0], [1, 0, 0]], np.float32)
    out = wp.zeros(4, dtype=wp.float32, device=device)
    grads = wp.zeros(6, dtype=wp.vec3, device=device)
    wp.launch(eval_triangle_funcs, dim=2, inputs=[wp.array(p, dtype=wp.vec3, device=device)], outputs=[out, grads], device=device)
    q = out.numpy()[1::2]
    assert q[0] == pytest.approx(1.0, abs=1e-6)
    assert q[1] == pytest.approx(-1.0, abs=1e-6)


def test_tet_c_and_quality(device):
    rng = np.random.default_rng(1)
    n = 32
    p = rng.uniform(-1, 1, size=(n, 4, 3))
    regular = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    if np.linalg.det(np.stack([regular[1] - regular[0], regular[2] - regular[0], regular[3] - regular[0]])) < 0:
        regular = regular[[0, 2, 1, 3]]
    p[0] = regular
    out = wp.zeros(2 * n, dtype=wp.float32, device=device)
    wp.launch(eval_tet_funcs, dim=n, inputs=[wp.array(p.reshape(-1, 3).astype(np.float32), dtype=wp.vec3, device=device)], outputs=[out], device=device)
    out = out.numpy().reshape(n, 2)
    e = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]], axis=1)
    ref_c = np.linalg.det(e.transpose(0, 2, 1))
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    l_rms = np.sqrt(sum(((p[:, i] - p[:, j]) ** 2).sum(1) for i, j in pairs) / 6)
    ref_q = 12 / np.sqrt(2) * (ref_c / 6) / l_rms**3
    np.testing.assert_allclose(out[:, 0], ref_c, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out[:, 1], ref_q, rtol=1e-5, atol=1e-5)
    assert out[0, 1] == pytest.approx(1.0, abs=1e-5)


def test_air_step_solves_the_quadratic_exactly(device):
    """Moving p_i by s*w_i*grad_i lands C exactly on c_min (float64 check of the float32 step)."""
    rng = np.random.default_rng(2)
    n = 200
    p = random_triangles(rng, n)
    w = rng.choice([0.0, 0.5, 1.0, 3.0], size=(n, 3))
    w[:, 0] = np.maximum(w[:, 0], 0.5)  # at least one movable corner
    c0 = c2d(p[:, 0], p[:, 1], p[:, 2])
    c_min = np.abs(c0) * 0.01 + 1e-3
    out = wp.zeros(n, dtype=wp.float32, device=device)
    wp.launch(
        eval_air_step, dim=n,
        inputs=[wp.array(p.reshape(-1, 3).astype(np.float32), dtype=wp.vec3, device=device), wp.array(w.reshape(-1).astype(np.float32), device=device), wp.array(c_min.astype(np.float32), device=device)],
        outputs=[out], device=device,
    )
    s = out.numpy().astype(np.float64)
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    perp = lambda v: np.stack([-v[:, 1], v[:, 0], np.zeros(len(v))], axis=1)
    grads = [perp(c - b), perp(a - c), perp(b - a)]
    q = [p[:, k] + s[:, None] * w[:, k, None] * grads[k] for k in range(3)]
    c1 = c2d(q[0], q[1], q[2])
    active = c0 < c_min
    assert np.all(s[~active] == 0.0)
    # restored to c_min wherever the quadratic has a root (it always has one when the linear term dominates)
    np.testing.assert_allclose(c1[active], c_min[active], rtol=2e-3, atol=2e-5)
