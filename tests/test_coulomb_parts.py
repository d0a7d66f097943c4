"""The Coulomb part's formulas (kernels/constraints.py coulomb_part, tangential_part; kernels/friction.py
coulomb_sum) against float64 references on random inputs; the physics (a body on an inclined plane) is
tests/test_object_friction.py's."""

import numpy as np
import warp as wp

from airmesh_warp.kernels import constraints as ck
from airmesh_warp.kernels import friction as fk


@wp.kernel
def eval_parts(rel: wp.array(dtype=wp.vec3), normal: wp.array(dtype=wp.vec3), bound: wp.array(dtype=float),
               tangential: wp.array(dtype=wp.vec3), coulomb: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    tangential[i] = ck.tangential_part(rel[i], normal[i])
    coulomb[i] = ck.coulomb_part(rel[i], normal[i], 1.0, bound[i])


@wp.kernel
def eval_sums(acc_kin: wp.array(dtype=wp.vec3), stick_kin: wp.array(dtype=wp.vec3), n_kin: wp.array(dtype=int),
              acc_obj: wp.array(dtype=wp.vec3), n_obj: wp.array(dtype=int), out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = fk.coulomb_sum(acc_kin[i], stick_kin[i], n_kin[i], acc_obj[i], n_obj[i])


def _vec(a):
    return wp.array(np.asarray(a, np.float32), dtype=wp.vec3, device="cpu")


def _tangential64(rel, normal):
    n = normal / np.linalg.norm(normal, axis=1, keepdims=True)
    return rel - n * (rel * n).sum(1, keepdims=True)


def test_coulomb_part_against_float64():
    """The tangential part of rel and its cap at the bound (mu / dt * load = ``bound``), and a zero normal: 0."""
    rng = np.random.default_rng(19)
    n = 400
    rel, normal = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * rng.uniform(1e-3, 10.0, size=(n, 1))
    normal[:8] = 0.0
    bound = rng.uniform(0.0, 2.0, size=n)
    rel, normal = rel.astype(np.float32).astype(np.float64), normal.astype(np.float32).astype(np.float64)
    bound = bound.astype(np.float32).astype(np.float64)
    out_t, out_c = wp.zeros(n, dtype=wp.vec3, device="cpu"), wp.zeros(n, dtype=wp.vec3, device="cpu")
    wp.launch(eval_parts, dim=n, inputs=[_vec(rel), _vec(normal), wp.array(bound, dtype=float, device="cpu"), out_t, out_c], device="cpu")
    t64 = np.zeros_like(rel)
    t64[8:] = _tangential64(rel[8:], normal[8:])
    length = np.linalg.norm(t64, axis=1)
    c64 = t64 * np.minimum(1.0, bound / np.where(length > 0.0, length, 1.0))[:, None]
    assert np.allclose(out_t.numpy(), t64, atol=2e-6)
    assert np.allclose(out_c.numpy(), c64, atol=2e-6)
    assert not out_c.numpy()[:8].any()


def test_coulomb_sum_against_float64():
    """The mean part of each kind, added; where both kinds contribute, the sum's component along the mean
    tangential velocity relative to the collider is held to that velocity's length (never carried past it)."""
    rng = np.random.default_rng(7)
    m = 500
    n_kin, n_obj = rng.integers(0, 4, size=m), rng.integers(0, 4, size=m)
    stick = rng.normal(size=(m, 3)) * n_kin[:, None]
    acc_kin = stick * rng.uniform(0.0, 1.0, size=(m, 1))  # each part is the stick velocity capped: along it, shorter
    acc_obj = rng.normal(size=(m, 3)) * n_obj[:, None]
    acc_kin, stick, acc_obj = (a.astype(np.float32).astype(np.float64) for a in (acc_kin, stick, acc_obj))
    out = wp.zeros(m, dtype=wp.vec3, device="cpu")
    wp.launch(eval_sums, dim=m, inputs=[_vec(acc_kin), _vec(stick), wp.array(n_kin, dtype=int, device="cpu"), _vec(acc_obj),
                                         wp.array(n_obj, dtype=int, device="cpu"), out], device="cpu")
    kin = acc_kin / np.maximum(n_kin, 1)[:, None]
    ref = kin + acc_obj / np.maximum(n_obj, 1)[:, None]
    reach_vec = stick / np.maximum(n_kin, 1)[:, None]
    reach = np.linalg.norm(reach_vec, axis=1)
    both = (n_obj > 0) & (reach > 0.0)
    towards = np.zeros_like(reach_vec)
    towards[both] = reach_vec[both] / reach[both, None]
    along = (ref * towards).sum(1)
    over = both & (along > reach)
    ref[over] -= towards[over] * (along[over] - reach[over])[:, None]
    got = out.numpy()
    assert np.allclose(got, ref, atol=1e-5)
    assert over.sum() > 20 and (~over & both).sum() > 20  # both branches taken
    assert ((got * towards).sum(1)[both] <= reach[both] + 1e-5).all()
