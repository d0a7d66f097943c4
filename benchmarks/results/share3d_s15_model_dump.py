"""The split 3D scenes' finalized models (small sizes, each built in one call) as arrays, with their colliders'
motions and animations at three times and their layer checks, into OUT.npz; run once per tree and compare the two.

    python benchmarks/results/share3d_s15_model_dump.py TREE OUT.npz
"""
import sys, os
tree, out = os.path.abspath(sys.argv[1]), sys.argv[2]
here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # this checkout: its tests' arrays_of
sys.path[:0] = [tree, os.path.join(here, "tests"), os.path.join(here, "benchmarks")]
from bench_sweep_host import _TreeSubpackages
sys.meta_path.insert(0, _TreeSubpackages())
import numpy as np, warp as wp
wp.config.quiet = True
import airmesh_warp
assert airmesh_warp.__file__.startswith(tree)
import airmesh_warp.scenes
assert airmesh_warp.scenes.__file__.startswith(tree), airmesh_warp.scenes.__file__
from test_shared_build import arrays_of
from airmesh_warp.scenes_api import load_scene
SMALL = {"around": 10, "along": 6, "inner_around": 12, "inner_rings": 8, "outer_around": 10, "outer_rings": 7, "period": 0.6, "ramp": 0.1, "margin": 0.045}
CASES = {"garment_on_body_3d": [SMALL, {**SMALL, "density": 0.37, "stretch_compliance": 3e-5, "bend_compliance": 2e-3, "bend": 20.0}],
         "layers_drop_3d": [{"resolution": 8, "layers": 3}, {"resolution": 8, "layers": 3, "density": 0.7, "bend_compliance": 1e-3}],
         "cloth_on_moving_body_3d": [{"around": 12, "along": 6}, {"around": 12, "along": 6, "density": 0.5, "sway": 0.02, "turn": 10.0}],
         "layers_slide_3d": [{"resolution": 8}, {"resolution": 8, "slide": 0.05, "stretch_compliance": 1e-5, "density": 0.3}],
         "impact_drop_3d": [{"resolution": 8, "layers": 2}]}
res = {}
from airmesh_warp.scenes.hard_3d import IMPACT_DROP
for name, cases in CASES.items():
    sc = IMPACT_DROP if name == "impact_drop_3d" else load_scene(name)
    for k, o in enumerate(cases):
        v = sc.resolve(o)
        b = sc.build(v)
        m = b.finalize("cpu", min_area_fraction=v["min_area_fraction"])
        for key, a in arrays_of(m).items():
            res[f"{name}/{k}/{key}"] = np.asarray(a)
        for c in m.colliders:
            for t in (0.0, 0.13, 0.5):
                if c.motion is not None:
                    tr, q = c.motion(t)
                    res[f"{name}/{k}/{c.name}/motion{t}"] = np.concatenate([np.ravel(tr), np.ravel(q)]).astype(np.float64)
                if c.animation is not None:
                    res[f"{name}/{k}/{c.name}/anim{t}"] = np.asarray(c.animation(t))
        for c in m.layer_checks:
            res[f"{name}/{k}/check/{c.name}"] = np.concatenate([np.concatenate(c.layers), c.triangles.ravel() if c.triangles is not None else []])
        res[f"{name}/{k}/extra"] = np.asarray([getattr(b, "pull", None) is not None and b.pull.offset(0.4) or 0.0] + (list(b.lead) if hasattr(b, "lead") else []), np.float64)
np.savez(out, **res)
print(len(res))
