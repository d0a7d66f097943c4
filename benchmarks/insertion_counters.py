"""The conforming air's insertion and first Delaunay mesh, counted per inserted point: new tets, insphere and orient
calls (the walk's orients apart), on the inputs that ``benchmarks/compare_air.py record`` captured.

    python benchmarks/insertion_counters.py /tmp/main_sizes.pkl                  # this checkout's order
    python benchmarks/insertion_counters.py /tmp/main_sizes.pkl --order given    # the surfaces' own order (main's)
    PYTHONPATH=/tmp/old python benchmarks/insertion_counters.py /tmp/main_sizes.pkl   # an older checkout

``--order`` (this checkout only): ``brio`` (geometry/insertion.brio_order, the default), ``given`` (each surface's
vertices in their order: a sleeve ring by ring), ``random`` (one permutation) or ``morton``. The counts are by
wrapping the predicates (``indexed_predicates_3d`` as insertion.py and delaunay3d.py call it), so the same
script counts an older checkout. Prints one row per recorded call (``--match``: only names containing it) and
writes JSON with ``--out``.
"""

from __future__ import annotations

import argparse
import pickle
import time
from collections import Counter

import numpy as np


def _orders():
    from airmesh_warp.geometry import insertion
    from airmesh_warp.geometry.delaunay3d import _morton_order

    return {
        "brio": insertion.brio_order,
        "given": lambda points, ids: np.asarray(ids),
        "random": lambda points, ids: np.asarray(ids)[np.random.default_rng(insertion.BRIO_SEED).permutation(len(ids))],
        "morton": lambda points, ids: np.asarray(ids)[_morton_order(points[ids])],
    }


def counting(counts: Counter):
    """Wraps the predicates and the insertion so that ``counts`` receives their calls; returns the undo."""
    from airmesh_warp.geometry import conforming_air as ca
    from airmesh_warp.geometry import delaunay3d, insertion

    saved = []

    def patch(owner, name, value):
        saved.append((owner, name, getattr(owner, name)))
        setattr(owner, name, value)

    def counted_predicates(prefix, real):
        def predicates(P, tie_break=False):
            orient, insphere = real(P, tie_break)

            def o(*a):
                counts[prefix + "orient"] += 1
                return orient(*a)

            def i(*a):
                counts[prefix + "insphere"] += 1
                return insphere(*a)

            return o, i

        return predicates

    patch(insertion, "indexed_predicates_3d", counted_predicates("", insertion.indexed_predicates_3d))
    patch(delaunay3d, "indexed_predicates_3d", counted_predicates("delaunay_", delaunay3d.indexed_predicates_3d))
    mesh = insertion.InsertionMesh
    insert, locate = mesh.insert, mesh._locate

    def counted_insert(self, q, start):
        before = len(self.T)
        t = time.perf_counter()
        out = insert(self, q, start)
        counts["insert_s"] += time.perf_counter() - t
        counts["points"] += 1
        counts["new_tets"] += len(self.T) - before
        return out

    def counted_locate(self, q, start):
        before = counts["orient"]
        out = locate(self, q, start)
        counts["walk_orient"] += counts["orient"] - before
        return out

    patch(mesh, "insert", counted_insert)
    patch(mesh, "_locate", counted_locate)
    delaunay = ca.delaunay_tets

    def counted_delaunay(points, stats=None, tie_break=False):
        s = {}
        out = delaunay(points, stats=s, tie_break=tie_break)
        for k in ("points", "walk_steps", "cavity_tets"):
            counts["delaunay_" + k] += s[k]
        return out

    patch(ca, "delaunay_tets", counted_delaunay)

    def undo():
        for owner, name, value in reversed(saved):
            setattr(owner, name, value)

    return undo


def per_point(c: Counter) -> dict:
    n, d = max(c["points"], 1), max(c["delaunay_points"], 1)
    return {"points": c["points"], "new_tets": round(c["new_tets"] / n, 1), "insphere": round(c["insphere"] / n, 1),
            "orient": round(c["orient"] / n, 1), "walk_orient": round(c["walk_orient"] / n, 1),
            "insert_ms": round(1000.0 * c["insert_s"] / n, 3),
            "delaunay_points": c["delaunay_points"], "delaunay_cavity": round(c["delaunay_cavity_tets"] / d, 1),
            "delaunay_walk": round(c["delaunay_walk_steps"] / d, 1), "delaunay_insphere": round(c["delaunay_insphere"] / d, 1),
            "delaunay_orient": round(c["delaunay_orient"] / d, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("records", nargs="+")
    parser.add_argument("--order", default=None, help="brio, given, random or morton (this checkout only)")
    parser.add_argument("--delaunay-order", default=None, help="the first surface's Delaunay order instead of Morton's: brio or random (this checkout only)")
    parser.add_argument("--match", default="")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    import warp as wp

    from airmesh_warp.geometry import conforming_air as ca

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    if args.order is not None:
        ca.brio_order = _orders()[args.order]
    if args.delaunay_order is not None:
        from airmesh_warp.geometry import delaunay3d

        order = _orders()[args.delaunay_order]
        delaunay3d._morton_order = lambda p: order(p, np.arange(len(p)))
    rows = []
    for path in args.records:
        with open(path, "rb") as f:
            cases = pickle.load(f)
        for case in cases:
            if args.match not in case["name"]:
                continue
            counts = Counter()
            undo = counting(counts)
            try:
                surfaces = [ca.Surface(**s) for s in case["surfaces"]]
                t = time.perf_counter()
                try:
                    ca.conforming_air(case["points"], surfaces, case["margin"])
                except ca.InputError:
                    pass
                seconds = time.perf_counter() - t
            finally:
                undo()
            rows.append({"name": case["name"], "order": args.order or "checkout", "air_s": round(seconds, 3), **per_point(counts)})
            print(rows[-1], flush=True)
    if args.out:
        from airmesh_warp.tools.bench import write_rows_json

        write_rows_json(args.out, "cpu", rows)  # with the commit and the device


if __name__ == "__main__":
    main()
