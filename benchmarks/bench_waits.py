"""The host's waits on the device a frame (reads of device arrays, uploads) and the CPU ms/frame, per scene, for
the working tree and for another commit, alternated (so that both see the same load on a shared machine).

    python benchmarks/bench_waits.py --ref e896d2a [--scenes a,b] [--frames 30] [--rounds 3] [--label L] [--device D]
    python benchmarks/bench_waits.py --ref-path DIR ...     # the other code as a PYTHONPATH entry (gpu_fastpath.sh)

Each (scene, code) runs in a subprocess: REF's tree comes from ``git archive`` into a temporary directory and is
put first on PYTHONPATH (its ``kernels/`` and ``scenes/`` linked into its package, as the editable install maps
them). The 2D scenes run with remesh_on=device (what CUDA runs), the 3D ones at their defaults. A run times
``--frames`` frames after two warm-up frames (the mean of the frames' step_ms), then counts ``--frames`` more as
profile_frame.py --reads counts them: reads are ``wp.array.numpy`` (outside readback.py and transfer.py) and
``Readback.result`` calls, uploads ``transfer.upload`` / ``upload_rows`` and ``transfer.Packed.write`` calls, and the scripted
colliders' ``wp.array.assign`` from host arrays in ``Solver.set_kinematics`` / ``frame_velocities`` (older code
uploaded them so; upload counters missed them). The 3D remesher reads and writes its buffers through views on
the CPU and per buffer on CUDA; counted as on CUDA: its ``_write`` calls that write rows (an upload each there),
each output buffer older code's ``_mark`` returned (a read each there), and with ``reads_together`` switched on
as CUDA has it (its reads are ``Readback.result`` calls). On the CPU they cost nothing; each is a wait for the device on
CUDA. ``--device cuda:0`` runs the same on a GPU (ms/frame there; the counts are the same).
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
import traceback
from collections import Counter

HERE = os.path.dirname(os.path.abspath(__file__))
SCENES = ["pile_2d", "mixer_2d", "stack_compress_2d", "box_rotate_2d", "layers_slide_3d"]


def one(scene_name: str, frames: int, device: str) -> dict:
    """In the subprocess: the scene's ms/frame, then its reads and uploads a frame."""
    import numpy as np
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from airmesh_warp import Simulation, readback, transfer
    from airmesh_warp.scenes_api import load_scene

    scene = load_scene(scene_name)
    sim = Simulation(scene, scene.resolve({} if "3d" in scene_name else {"remesh_on": "device"}), device=device)
    for _ in range(2):
        sim.step_frame()
    wp.synchronize()
    cpu0 = time.process_time()
    ms = [sim.step_frame().step_ms for _ in range(frames)]
    cpu_ms = (time.process_time() - cpu0) * 1e3 / frames
    counts = Counter()

    def counted(kind, original, skip=(), only=None):
        def wrapped(*args, **kwargs):
            caller = traceback.extract_stack(limit=2)[0]
            if caller.filename.rsplit("/", 1)[-1] not in skip and (only is None or caller.name in only):
                counts[kind] += 1
            return original(*args, **kwargs)
        return wrapped

    functions = {name: getattr(transfer, name) for name in ("upload", "upload_rows") if hasattr(transfer, name)}
    bound = [(m, name, f) for mod_name, m in list(sys.modules.items()) if mod_name.startswith("airmesh_warp")
             for name, f in functions.items() if getattr(m, name, None) is f]
    saved = [(wp.array, "numpy", wp.array.numpy), (readback.Readback, "result", readback.Readback.result), (wp.array, "assign", wp.array.assign)]
    wp.array.assign = counted("uploads", wp.array.assign, only=("set_kinematics", "frame_velocities"))
    wp.array.numpy = counted("reads", wp.array.numpy, ("readback.py", "transfer.py"))
    readback.Readback.result = counted("reads", readback.Readback.result, ("readback.py",))
    if hasattr(transfer, "Packed"):
        saved.append((transfer.Packed, "write", transfer.Packed.write))
        transfer.Packed.write = counted("uploads", transfer.Packed.write)
    for m, name, f in bound:  # upload's own call of upload_rows is no second upload
        setattr(m, name, counted("uploads", f, ("transfer.py",)))
    remesher = type(sim.remesher)
    if remesher.__name__ == "TetRemesher":
        if hasattr(sim.remesher, "reads_together"):
            sim.remesher.reads_together = True  # CUDA's default
        saved += [(remesher, "_mark", remesher._mark)]
        mark = remesher._mark
        if hasattr(remesher, "_write"):  # older code: each kept buffer written apart (newer: Packed.write)
            saved.append((remesher, "_write", remesher._write))
            write = remesher._write

            def writes(self, buf, host):
                counts["uploads"] += int(len(host) > 0)
                return write(self, buf, host)

            remesher._write = writes

        def marks(self, *args, **kwargs):
            out = mark(self, *args, **kwargs)
            if isinstance(out, list):  # older code: the host copies of its outputs, each a read on CUDA
                counts["reads"] += len(out)
            return out

        remesher._mark = marks
    try:
        for _ in range(frames):
            sim.step_frame()
    finally:
        for owner, name, original in saved:
            setattr(owner, name, original)
        for m, name, f in bound:
            setattr(m, name, f)
    return dict(scene=scene_name, ms_per_frame=float(np.mean(ms)), cpu_ms_per_frame=cpu_ms,
                reads_per_frame=counts["reads"] / frames, uploads_per_frame=counts["uploads"] / frames)


def ref_tree(ref: str) -> str:
    """REF's files in a temporary directory, its kernels/ and scenes/ linked into its package."""
    tmp = tempfile.mkdtemp(prefix="bench_waits_")
    archive = os.path.join(tmp, "ref.tar")
    subprocess.check_call(["git", "archive", "-o", archive, ref], cwd=os.path.dirname(HERE))  # the whole tree
    with tarfile.open(archive) as tar:
        tar.extractall(tmp, filter="data")
    for name in ("kernels", "scenes"):
        os.symlink(os.path.join(tmp, name), os.path.join(tmp, "airmesh_warp", name))
    return tmp


def run(scene: str, frames: int, tree: str | None, device: str) -> dict:
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = tree + os.pathsep + env.get("PYTHONPATH", "")
    done = subprocess.run([sys.executable, os.path.abspath(__file__), "--one", scene, "--frames", str(frames), "--device", device], env=env,
                          cwd=tempfile.gettempdir(), capture_output=True, text=True)
    if done.returncode != 0:  # say which code failed and why (the child's output is captured)
        sys.stderr.write(done.stderr[-4000:])
        raise SystemExit(f"error: {scene} failed with the {'new' if tree is None else 'old'} code (exit {done.returncode})")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", help="the commit to compare with (e.g. main's)")
    ap.add_argument("--ref-path", help="instead of --ref: a directory whose airmesh_warp package is the other code")
    ap.add_argument("--out", default=None)
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=3, help="alternations of old and new per scene")
    ap.add_argument("--label", default="run")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(args.one, args.frames, args.device)))
        return
    other = args.ref_path or (ref_tree(args.ref) if args.ref else None)
    codes = [("new", None)] + ([("old", other)] if other else [])
    rows = []
    for scene in args.scenes.split(","):
        runs = {name: [] for name, _ in codes}
        for _ in range(args.rounds):
            for name, tree in codes:
                runs[name].append(run(scene, args.frames, tree, args.device))
        row = dict(scene=scene)
        for name, got in runs.items():
            row[name] = dict(ms_per_frame=statistics.median(r["ms_per_frame"] for r in got), ms_min=min(r["ms_per_frame"] for r in got),
                             cpu_ms_per_frame=statistics.median(r["cpu_ms_per_frame"] for r in got),
                             reads_per_frame=got[0]["reads_per_frame"], uploads_per_frame=got[0]["uploads_per_frame"],
                             ms_runs=[round(r["ms_per_frame"], 3) for r in got])
        rows.append(row)
        line = f"{scene:<18}"
        for name, _ in codes:
            r = row[name]
            line += (f" {name}: reads {r['reads_per_frame']:5.2f} uploads {r['uploads_per_frame']:5.2f} "
                     f"ms {r['ms_per_frame']:7.3f} (min {r['ms_min']:7.3f}) cpu {r['cpu_ms_per_frame']:7.3f} |")
        if other:
            line += (f" new/old ms {row['new']['ms_per_frame'] / row['old']['ms_per_frame']:.3f}"
                     f" (min {row['new']['ms_min'] / row['old']['ms_min']:.3f})")
        print(line, flush=True)
    from airmesh_warp.tools.bench import git_commit

    meta = dict(ref=args.ref or args.ref_path, commit=git_commit(), device=args.device, frames=args.frames, rounds=args.rounds, date=time.strftime("%Y-%m-%d"),
                host=platform.node(), cpu_count=os.cpu_count(), note="CPU; counts are where a CUDA frame would wait")
    out = args.out or os.path.join(HERE, "results", f"waits_{args.label}.json")
    with open(out, "w") as f:
        json.dump(dict(meta=meta, rows=rows), f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
