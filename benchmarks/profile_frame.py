"""Where a frame's host time goes: cProfile of one scene's frames at its defaults (after two warm-up frames).

    python benchmarks/profile_frame.py SCENE [--device cuda:0] [--frames 60] [--top 30] [--set KEY=VALUE]
"""

import argparse
import cProfile
import pstats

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


if __name__ == "__main__":
    main()
