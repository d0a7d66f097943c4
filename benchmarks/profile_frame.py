"""Where a frame's host time goes: cProfile of one scene's frames at its defaults (after two warm-up frames).

    python benchmarks/profile_frame.py SCENE [--device cuda:0] [--frames 60] [--top 30] [--set KEY=VALUE]
                                       [--activity] [--reads]

``--activity`` (CUDA) times the same frames again with Warp's activity timing instead (no profiler): the
device time of each kernel, graph and copy a frame against the frame's wall time, which tells a launch- or
host-bound frame (device busy a small part of the wall time) from a device-bound one, and the wall time of the
frame's exact checks (``record_checks``, on the frames the scene checks) against the rest of the frame. ``--reads`` counts, a
frame, the host's reads of device arrays by call site (``wp.array.numpy`` and ``Readback.result``) and its
uploads (``transfer.upload`` / ``upload_rows``, ``transfer.Packed.write``): each is a wait for the device on CUDA (on the CPU
they cost nothing, but they are where a CUDA frame would wait).
"""

import argparse
import cProfile
import pstats
import time
import traceback
from collections import Counter, defaultdict

import sys

import warp as wp

wp.config.log_level = wp.LOG_WARNING

from airmesh_warp import Simulation  # noqa: E402
from airmesh_warp.params import parse_set_options  # noqa: E402
from airmesh_warp.scenes_api import load_scene  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--device", default=None)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--activity", action="store_true", help="also the device time of each activity a frame (CUDA)")
    ap.add_argument("--reads", action="store_true", help="also the host's reads of device arrays a frame, by call site")
    args = ap.parse_args()
    scene = load_scene(args.scene)
    sim = Simulation(scene, scene.resolve(parse_set_options(args.set)), device=args.device)
    for _ in range(2):
        sim.step_frame()
    profile = cProfile.Profile()
    profile.enable()
    for _ in range(args.frames):
        sim.step_frame()
    wp.synchronize()
    profile.disable()
    pstats.Stats(profile).sort_stats("tottime").print_stats(args.top)
    if args.activity and wp.get_device(sim.device).is_cuda:
        print_activity(sim, args.frames)
    if args.reads:
        print_reads(sim, args.frames)


def print_reads(sim, frames: int) -> None:
    """The host's reads of device arrays (numpy() of a wp.array, Readback.result) and uploads (transfer.upload,
    Packed.write) a frame, by call site."""
    from airmesh_warp import readback, transfer

    sites = Counter()

    def counted(original, kind, skip=()):
        def read(*args, **kwargs):
            caller = traceback.extract_stack(limit=2)[0]
            where = caller.filename.rsplit("/", 1)[-1]
            if where not in skip:  # Readback.result's own reads are of pinned host buffers on CUDA; upload's of its staging
                sites[(kind, f"{original.__qualname__} in {caller.name} ({where}:{caller.lineno})")] += 1
            return original(*args, **kwargs)
        return read

    numpy, result = wp.array.numpy, readback.Readback.result
    packed = getattr(transfer, "Packed", None)
    uploads = {name: getattr(transfer, name) for name in ("upload", "upload_rows") if hasattr(transfer, name)}
    bound = [(m, name, f) for mod_name, m in list(sys.modules.items()) if mod_name.startswith("airmesh_warp")
             for name, f in uploads.items() if getattr(m, name, None) is f]
    wp.array.numpy = counted(numpy, "read", ("readback.py", "transfer.py"))
    readback.Readback.result = counted(result, "read", ("readback.py",))
    for m, name, f in bound:  # upload's own call of upload_rows is no second upload
        setattr(m, name, counted(f, "upload", ("transfer.py",)))
    if packed is not None:
        write = packed.write
        packed.write = counted(write, "upload")
    try:
        for _ in range(frames):
            sim.step_frame()
    finally:
        wp.array.numpy, readback.Readback.result = numpy, result
        for m, name, f in bound:
            setattr(m, name, f)
        if packed is not None:
            packed.write = write
    for kind, title in (("read", "host reads of device arrays"), ("upload", "uploads")):
        mine = Counter({site: n for (k, site), n in sites.items() if k == kind})
        print(f"{title} a frame ({frames} frames): {sum(mine.values()) / frames:.1f}")
        for site, n in mine.most_common(20):
            print(f"{n / frames:8.2f}  {site}")


def print_activity(sim, frames: int) -> None:
    """Device time a frame per activity (kernel, graph, copy) against the frames' wall time."""
    from airmesh_warp import simulation

    record_checks, checked = simulation.record_checks, [0.0]

    def timed_checks(*args):  # the exact checks of a checked frame (they end reading their counts back)
        t = time.perf_counter()
        try:
            return record_checks(*args)
        finally:
            wp.synchronize_device(sim.device)
            checked[0] += time.perf_counter() - t

    wp.synchronize()
    wp.timing_begin()
    simulation.record_checks = timed_checks
    t0 = time.perf_counter()
    try:
        for _ in range(frames):
            sim.step_frame()
        wp.synchronize()
    finally:
        simulation.record_checks = record_checks
    wall = (time.perf_counter() - t0) * 1e3 / frames
    results = wp.timing_end()
    busy, calls = defaultdict(float), defaultdict(int)
    for r in results:
        busy[r.name] += r.elapsed
        calls[r.name] += 1
    total = sum(busy.values()) / frames
    print(f"wall {wall:.3f} ms/frame (under activity timing); device activity {total:.3f} ms/frame ({100 * total / wall:.0f} %)")
    check = checked[0] * 1e3 / frames
    print(f"exact checks (record_checks) {check:.3f} ms/frame; the rest of the frame {wall - check:.3f} ms/frame")
    print(f"{'activity':60s} {'calls/frame':>11s} {'ms/frame':>9s}")
    for name in sorted(busy, key=busy.get, reverse=True)[:25]:
        print(f"{name[:60]:60s} {calls[name] / frames:11.1f} {busy[name] / frames:9.4f}")


if __name__ == "__main__":
    main()
