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

``compare --quality`` (a change that is meant to change the tets, such as another insertion order) prints
instead whether each call still builds (or fails with the same InputError), whether every surface triangle is a
face of the complete mesh (the one before the cut) and every kept tet positive (exact orient3d), and the tets'
number and quality (measures.tet_qualities: min / 1st percentile / median, how many below 0.05 and 0.001), old and new; exit 1 if any call fails
these checks or has a lower minimum quality.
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


def _qualities(points, tets) -> tuple:
    from airmesh_warp.geometry.measures import tet_qualities

    q = tet_qualities(np.asarray(points, dtype=np.float64), np.asarray(tets))
    return len(tets), float(q.min()), float(np.percentile(q, 1)), float(np.median(q)), int((q < 0.05).sum()), int((q < 0.001).sum())


@contextlib.contextmanager
def complete_meshes(out: list):
    """The complete mesh (after the flips, before the cut) of every conforming_air call in the block appended to ``out``."""
    from airmesh_warp.geometry import conforming_air as ca

    inner = ca._flip_slivers

    def call(points, *args):
        tets = inner(points, *args)
        out.append((points, tets))
        return tets

    ca._flip_slivers = call
    try:
        yield
    finally:
        ca._flip_slivers = inner


def _quality_line(case, new, complete) -> tuple[bool, str]:
    """(fails, line) for ``compare --quality``."""
    from airmesh_warp.geometry.predicates import orient3d_np
    from airmesh_warp.geometry.tetrahedralize import check_conforming

    old = case["result"]
    if "error" in old or "error" in new:
        same = old.get("error") == new.get("error")
        return not same, f"{'same error' if same else 'ERROR DIFFERS'}: old {old.get('error', 'built')[:50]!r}, new {new.get('error', 'built')[:50]!r}"
    required = np.concatenate([s["triangles"] for s in case["surfaces"]]).astype(np.int64)
    points, tets = complete[-1]
    missing = len(check_conforming(tets, required))
    p = np.asarray(case["points"], dtype=np.float64)
    t = np.asarray(new["tets"])
    positive = int((orient3d_np(*(p[t[:, k]] for k in range(4))) > 0).sum())
    old_q, new_q = _qualities(p, old["tets"]), _qualities(p, t)
    # a lower minimum beyond rounding (the same tet's vertices in another order round differently)
    fails = missing > 0 or positive < len(t) or new_q[1] < old_q[1] * (1.0 - 1e-9)
    as_sets = [{tuple(sorted(r)) for r in x.tolist()} for x in (np.asarray(old["tets"]), t)]
    line = (f"{'WORSE' if fails else 'ok'}: {missing} surface triangles not faces, {len(t) - positive} tets not positive; "
            f"{len(as_sets[0] - as_sets[1])} old tets not new, {len(as_sets[1] - as_sets[0])} new not old; "
            "tets, min / 1st percentile / median quality, below 0.05, below 0.001: old " + " / ".join(f"{v:.5g}" for v in old_q) + ", new "
            + " / ".join(f"{v:.5g}" for v in new_q))
    return fails, line


def compare(paths: list[str], quality: bool = False) -> int:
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
            complete = []
            with complete_meshes(complete):
                new, seconds = _result(lambda: ca.conforming_air(case["points"], surfaces, case["margin"]))
            old = case["result"]
            if quality:
                fails, line = _quality_line(case, new, complete)
                differ += fails
                print(f"{case['name']}: {line} (old {case['seconds']:.2f} s, new {seconds:.2f} s)", flush=True)
                continue
            same = new.keys() == old.keys() and all(np.array_equal(new[k], old[k]) for k in old)
            differ += not same
            what = old["error"][:60] if "error" in old else f"{len(old['tets'])} tets, {len(old['cut_faces'])} cut faces"
            print(f"{'same' if same else 'DIFFERENT'}  {case['name']}: {what} (old {case['seconds']:.2f} s, new {seconds:.2f} s)", flush=True)
    if quality:
        print(f"{differ} of the calls fail or are worse" if differ else "every call builds as well or better")
    else:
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
    cmp.add_argument("--quality", action="store_true", help="checks and tet quality, old and new, instead of equality")
    args = parser.parse_args()
    if args.command == "record":
        files = args.scene_file if args.scene_file is not None else sorted(glob.glob(os.path.join(HERE, "..", "scenes", "data", "*.toml")))
        record(args.out, [s for s in args.sizes.split(",") if s], files, args.tests)
    else:
        sys.exit(compare(args.records, args.quality))


if __name__ == "__main__":
    main()
