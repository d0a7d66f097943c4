"""Whether two checkouts build the same model, array by array: positions, velocities, inverse masses, every
constraint set's elements, rest values, compliances, colors, color order and offsets, incidence rows, ``c_min``,
check segments / triangles. Dump a model with each checkout's interpreter, then diff the two files.

    python benchmarks/compare_build.py dump old.npz --scene layers_drop_3d [--size 1m]   (in the old checkout)
    python benchmarks/compare_build.py dump new.npz --scene layers_drop_3d [--size 1m]   (in this one)
    python benchmarks/compare_build.py dump old.npz --bodies 4651                         (bench_grid_2d, 2D scaling)
    python benchmarks/compare_build.py diff old.npz new.npz                               (exit 1 when they differ)

``--size 1m`` builds layers_drop_3d at the 1M-tet size of bench_build.py (``bench_suites.SHEET_GRIDS``);
``--bodies N`` builds ``airmesh bench scaling``'s body grid (bench_grid_2d) of N bodies (about 21.5 air triangles
each: 4651 for 100k).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np
import warp as wp

from airmesh_warp.incidence import incidence_rows
try:
    from airmesh_warp.params import air_minimum
except ImportError:  # an older checkout on PYTHONPATH (before air_min_height)
    def air_minimum(values):
        return {"min_area_fraction": values["min_area_fraction"]}

SKIPPED = ("objects", "colliders", "device", "layer_checks")  # descriptions of the input, not built arrays


def model_arrays(model) -> dict:
    """Every array (and plain number / list of numbers) of a Model and of its constraint sets, by dotted name."""
    out = {}

    def put(name, value):
        if isinstance(value, wp.array):
            out[name] = value.numpy()
        elif isinstance(value, np.ndarray):
            out[name] = value
        elif isinstance(value, (int, float, str)) or (
            isinstance(value, (list, tuple)) and all(isinstance(e, (int, np.integer, float, str)) for e in value)
        ):
            out[name] = np.asarray(value)
        elif dataclasses.is_dataclass(value):
            for f in dataclasses.fields(value):
                put(f"{name}.{f.name}", getattr(value, f.name))

    for f in dataclasses.fields(model):
        if f.name not in SKIPPED:
            put(f.name, getattr(model, f.name))
    for name in ("check_triangles", "check_triangle_owner"):  # 3D models only
        if hasattr(model, name):
            put(name, getattr(model, name))
    for name in [k[: -len(".elements")] for k in out if k.endswith(".elements")]:  # the solver's rows of each set
        start, codes = incidence_rows(out[name + ".elements"], model.num_particles)
        out[name + ".incidence_start"], out[name + ".incidence_codes"] = start, codes
    return out


def dump(path: str, scene: str, size: str | None, bodies: int | None = None) -> None:
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.tools import bench_suites

    overrides = {"check_intersections": False}
    if size == "1m":
        layers, resolution = bench_suites.SHEET_GRIDS[1_000_000]
        overrides.update(layers=layers, resolution=resolution)
    if bodies is not None:
        overrides["bodies"] = bodies
    from airmesh_warp.scenes.hard_2d import SCENES as HARD_2D
    from airmesh_warp.scenes.hard_3d import SCENES as HARD_3D

    sd = bench_suites.BODY_GRID if bodies is not None else {**BUILTIN, **HARD_2D, **HARD_3D}[scene]
    values = sd.resolve(overrides)
    model = sd.build(values).finalize("cpu", **air_minimum(values))
    arrays = model_arrays(model)
    np.savez(path, **arrays)
    print(f"wrote {path}: {len(arrays)} arrays")


def diff(a_path: str, b_path: str) -> int:
    a, b = np.load(a_path), np.load(b_path)
    names = sorted(set(a.files) | set(b.files))
    differ = [
        k for k in names
        if k not in a.files or k not in b.files or a[k].dtype != b[k].dtype or not np.array_equal(a[k], b[k])
    ]
    print(f"{len(names)} arrays compared: " + ("identical" if not differ else "differ: " + ", ".join(differ)))
    return 1 if differ else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    d = sub.add_parser("dump")
    d.add_argument("out")
    d.add_argument("--scene", default="layers_drop_3d", help="a built-in, hard_2d or hard_3d scene")
    d.add_argument("--size", choices=["1m"], default=None, help="layers_drop_3d only")
    d.add_argument("--bodies", type=int, default=None, help="bench_grid_2d (airmesh bench scaling) of this many bodies")
    c = sub.add_parser("diff")
    c.add_argument("a")
    c.add_argument("b")
    args = ap.parse_args()
    wp.config.quiet = True
    if args.command == "dump":
        if args.size and args.scene != "layers_drop_3d":
            print("error: --size 1m is a size of layers_drop_3d", file=sys.stderr)
            sys.exit(2)
        if args.bodies is not None and (args.bodies < 1 or args.size):
            print("error: --bodies needs a count >= 1 and no --size", file=sys.stderr)
            sys.exit(2)
        dump(args.out, args.scene, args.size, args.bodies)
    else:
        sys.exit(diff(args.a, args.b))


if __name__ == "__main__":
    main()
