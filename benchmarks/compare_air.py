"""Whether two checkouts build the same conforming air (geometry/conforming_air.py), row for row: record every
``conforming_air`` call's input and result in one checkout, replay the inputs in another and compare.

    PYTHONPATH=/tmp/old python benchmarks/compare_air.py record old.pkl                  # the inputs below, old code
    PYTHONPATH=/tmp/old python benchmarks/compare_air.py record old_tests.pkl --tests    # the tests' calls instead
    python benchmarks/compare_air.py compare old.pkl [old_tests.pkl ...]                 # this checkout: exit 1 if any differs

``record`` builds the built-in garment_on_body_3d at ``--sizes`` (bench_garments.py's; default: default, fine,
fine_x2) and every 3D scene file of ``--scene-file`` (default: scenes/data/*.toml), capturing the points, surfaces
and margin that each build gives conforming_air, and its result (tets, cut faces, the complete mesh's tet count,
the tie-break) or its InputError's message. ``--tests`` runs the test files that build air (TESTS) under pytest
instead and captures their calls. ``compare`` calls this checkout's conforming_air on each recorded input and
prints, per call, whether every array equals the recorded one (``np.array_equal``: the same rows in the same
order) and both builds' seconds.
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import os
import pickle
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TESTS = ["tests/test_garments.py", "tests/test_slivers.py", "tests/test_drape.py", "tests/test_shared_build3d.py",
         "tests/test_blender_files.py", "tests/test_3d_scenes.py"]


def _result(call):
    """(result fields or ("error", message), seconds) of ``call()``."""
    from airmesh_warp.errors import InputError

    t = time.perf_counter()
    try:
        air = call()
        out = {"tets": air.tets, "cut_faces": air.cut_faces, "complete_tets": air.complete_tets, "tie_broken": air.tie_broken}
    except InputError as e:
        out = {"error": str(e)}
    return out, time.perf_counter() - t


@contextlib.contextmanager
def capturing(cases: list, name):
    """Every conforming_air call inside the block appended to ``cases`` (``name()``: the case's name)."""
    from airmesh_warp.geometry import conforming_air as ca

    inner = ca._conforming_air

    def call(points, surfaces, margin):
        surfs = [{f: getattr(s, f) for f in ("what", "start", "count", "triangles", "free", "pinned")} for s in surfaces]
        out, seconds = _result(lambda: inner(points, surfaces, margin))
        cases.append({"name": name(), "points": np.array(points), "surfaces": surfs, "margin": margin, "result": out,
                      "seconds": seconds})
        if "error" in out:
            raise ca.InputError(out["error"])
        return ca.ConformingAir(**out)

    ca._conforming_air = call
    try:
        yield
    finally:
        ca._conforming_air = inner


def record(out: str, sizes: list[str], scene_files: list[str], tests: bool) -> None:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    cases, current = [], [""]
    with capturing(cases, lambda: current[0]):
        if tests:
            import pytest

            class Names:
                @staticmethod
                def pytest_runtest_setup(item):
                    current[0] = item.nodeid

            pytest.main(["-q", "-p", "no:cacheprovider", *TESTS], plugins=[Names()])
        else:
            sys.path.insert(0, HERE)
            from bench_garments import SIZES

            from airmesh_warp import load_scene
            from airmesh_warp.scenes.garment_on_body_3d import SCENE

            builds = [(f"garment_on_body_3d {s}", SCENE, SIZES[s]) for s in sizes]
            builds += [(os.path.basename(f), load_scene(f), {}) for f in scene_files]
            for label, scene, values in builds:
                current[0] = label
                scene.builder(scene.resolve(values))
                print(f"{label}: {len(cases[-1]['result'].get('tets', ()))} tets, {cases[-1]['seconds']:.2f} s", flush=True)
    with open(out, "wb") as f:
        pickle.dump(cases, f)
    print(f"wrote {len(cases)} calls to {out}")


def compare(paths: list[str]) -> int:
    import warp as wp

    from airmesh_warp.geometry import conforming_air as ca

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    differ = 0
    for path in paths:
        with open(path, "rb") as f:
            cases = pickle.load(f)
        for case in cases:
            surfaces = [ca.Surface(**s) for s in case["surfaces"]]
            new, seconds = _result(lambda: ca.conforming_air(case["points"], surfaces, case["margin"]))
            old = case["result"]
            same = new.keys() == old.keys() and all(np.array_equal(new[k], old[k]) for k in old)
            differ += not same
            what = old["error"][:60] if "error" in old else f"{len(old['tets'])} tets, {len(old['cut_faces'])} cut faces"
            print(f"{'same' if same else 'DIFFERENT'}  {case['name']}: {what} (old {case['seconds']:.2f} s, new {seconds:.2f} s)", flush=True)
    print(f"{differ} of the calls differ" if differ else "every call the same")
    return 1 if differ else 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record")
    rec.add_argument("out")
    rec.add_argument("--sizes", default="default,fine,fine_x2")
    rec.add_argument("--scene-file", action="append", default=None, help="a 3D scene file (repeatable; default: scenes/data/*.toml)")
    rec.add_argument("--tests", action="store_true", help="capture the calls of the test files that build air instead")
    cmp = sub.add_parser("compare")
    cmp.add_argument("records", nargs="+")
    args = parser.parse_args()
    if args.command == "record":
        files = args.scene_file if args.scene_file is not None else sorted(glob.glob(os.path.join(HERE, "..", "scenes", "data", "*.toml")))
        record(args.out, [s for s in args.sizes.split(",") if s], files, args.tests)
    else:
        sys.exit(compare(args.records))


if __name__ == "__main__":
    main()
