"""Coulomb friction on the inclined plane with every solver, against g (sin theta - mu cos theta), per solver path,
mu and substep count (the scenes and the fit of tests/test_object_friction.py, imported from there rather than
copied; CPU). ``--kind object``: object_friction mu, the small body's acceleration down the slope relative to the
large one [m/s^2]; ``--kind collider``: collider_friction mu, the large body's down the kinematic ramp or plane
(the small one held on it by object_friction 2).

    python benchmarks/bench_object_friction.py [--kind object|collider] [--mu 0,0.1,0.2] [--substeps 8,16] [--label L]

Writes benchmarks/results/object_friction_<L>.json (collider_friction_<L>.json). "unclean": a frame with an intersecting pair or an inverted
element (the tests' exact check), no rate.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import test_object_friction as incline  # noqa: E402

PATHS = [{"solver": "gs"}, {"solver": "serial"}, {"solver": "jacobi"}, {"solver": "jacobi", "deterministic": True},
         {"solver": "jacobi", "jacobi_gather": True}, {"solver": "vgs"}]


def rate(kind: str, dimension: int, mu: float, substeps: int, path: dict) -> float | None:
    try:
        if kind == "collider":
            return incline.ramp_slide(dimension, mu, substeps=substeps, **path)
        return incline.acceleration(incline.slide(dimension, mu, 24 if dimension == 2 else 20, substeps=substeps, **path))
    except AssertionError:
        return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", choices=("object", "collider"), default="object")
    ap.add_argument("--mu", default="0,0.1,0.2")
    ap.add_argument("--substeps", default="8,16")
    ap.add_argument("--label", default="main")
    args = ap.parse_args()
    mus = [float(m) for m in args.mu.split(",")]
    substeps = [int(s) for s in args.substeps.split(",")]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    rows = []
    print(f"commit {commit}; {args.kind}_friction; | dim | path | mu | g (sin - mu cos) | " + " | ".join(f"{s} substeps" for s in substeps) + " |")
    for dimension in (2, 3):
        for path in PATHS:
            name = ", ".join(f"{k}={v}" for k, v in path.items())
            for mu in mus:
                expected = incline.G * (math.sin(incline.THETA) - mu * math.cos(incline.THETA))
                rates = [rate(args.kind, dimension, mu, s, path) for s in substeps]
                rows.append({"dimension": dimension, "path": path, "mu": mu, "expected": expected, "rates": dict(zip(map(str, substeps), rates))})
                cells = " | ".join("unclean" if r is None else f"{r:.3f}" for r in rates)
                print(f"| {dimension}D | {name} | {mu} | {expected:.3f} | {cells} |", flush=True)
    out = os.path.join(HERE, "results", f"{args.kind}_friction_{args.label}.json")
    with open(out, "w") as f:
        json.dump({"commit": commit, "kind": args.kind, "rows": rows}, f, indent=1)
    print("wrote", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
