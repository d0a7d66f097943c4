"""Build + set-up of one batch of N points in TREE: bench_sweep's stack_compress_2d points (remesh_on=device), or with
`3d` its layers_slide_3d points (then also 30 frames); Simulation(scene, values_list) timed in parts (thread CPU time),
the collector off unless `gc` is given; min of REPS in one process. JSON on stdout.

    python sweep_share_s14_ab.py TREE N REPS [3d] [gc]
"""
import gc, json, os, sys, time
tree = os.path.abspath(sys.argv[1]); N = int(sys.argv[2]); REPS = int(sys.argv[3])
SLIDE, GC = "3d" in sys.argv[4:], "gc" in sys.argv[4:]
sys.path[:0] = [tree, os.path.join(tree, "benchmarks")]
from bench_sweep_host import _TreeSubpackages
sys.meta_path.insert(0, _TreeSubpackages())
import warp as wp
wp.config.log_level = wp.LOG_WARNING
import airmesh_warp, airmesh_warp.replicas as replicas, airmesh_warp.simulation as simulation, airmesh_warp.scene as scene_mod
assert airmesh_warp.__file__.startswith(tree), airmesh_warp.__file__
from airmesh_warp.scenes_api import load_scene
sc = load_scene("layers_slide_3d" if SLIDE else "stack_compress_2d")
half = N // 2
ov = [{"resolution": 8, "frames": 30, "min_area_fraction": 0.03 + 0.03 * (i % half) / max(half - 1, 1), "quality_floor": [0.02, 0.05][i // half]} for i in range(N)] if SLIDE else [{"layers": 3, "segments": 12, "gs_launch": "auto", "remesh_on": "device", "frames": 30,
       "min_area_fraction": 1e-4 * (100 ** ((i % half) / max(half - 1, 1))), "compliance": [2e-5, 1e-4][i // half]} for i in range(N)]
vals = sc.resolve_each(ov)
spent = {}
def timed(owner, name, what):
    f = getattr(owner, name)
    def call(*a, **k):
        t0 = time.thread_time()
        try: return f(*a, **k)
        finally: spent[what] = spent.get(what, 0.0) + time.thread_time() - t0
    setattr(owner, name, call)
timed(scene_mod.SceneDef, "builder", "builder")
timed(replicas, "finalize_batch", "finalize_merge")
timed(replicas, "merge_models", "merge")
simulation.finalize_batch = replicas.finalize_batch; simulation.merge_models = replicas.merge_models
best = None
simulation.Simulation(sc, vals, device="cpu")  # warm: compiles
for r in range(REPS):
    gc.collect(); spent.clear()
    if not GC:
        gc.disable()
    t0 = time.thread_time(); sim = simulation.Simulation(sc, vals, device="cpu"); spent["init"] = time.thread_time() - t0; gc.enable()
    if SLIDE:
        t0 = time.thread_time(); sim.run(30); spent["frames"] = time.thread_time() - t0
    row = {k: 1e3 * v / N for k, v in spent.items()}
    row["rest_of_setup"] = row["init"] - row["builder"] - row["finalize_merge"]
    best = row if best is None else {k: min(best[k], row[k]) for k in row}
print(json.dumps(best))
