"""The ``airmesh`` command line (see CONTRACT.md): ``scenes``, ``scenes NAME``, ``run SCENE``."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time

from .errors import InputError, SimulationError


_COMMAND_MODULES: tuple[str, ...] = ()


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one "error:" line and status 2, as for every other bad input
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="airmesh", description="Air meshes for robust collision handling, in NVIDIA Warp.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("scenes", help="list the built-in scenes, or one scene's parameters")
    s.add_argument("name", nargs="?")
    r = sub.add_parser("run", help="simulate a scene and write a USD stage")
    r.add_argument("scene", help="built-in scene name or path to a scene file (.toml or .json)")
    r.add_argument("--device", help="cpu, cuda or cuda:N (default: Warp's default device)")
    r.add_argument("--frames", type=int, help="frames to simulate after frame 0")
    r.add_argument("--fps", type=float, help="frames per second of the animation (default 60)")
    r.add_argument("--substeps", type=int, help="PBD substeps per frame")
    r.add_argument("--iterations", type=int, help="solver iterations per substep")
    r.add_argument("--solver", help="gs, jacobi or serial")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any scene or solver parameter")
    r.add_argument("--out", help="output .usda, .usdc or .usd (default out/<scene>.usdc)")
    r.add_argument("--no-air", action="store_true", help="do not write the air mesh prim")
    r.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    r.add_argument("--quiet", action="store_true", help="no progress on stderr")
    r.add_argument("--preview", metavar="PATH.png", help="write a filmstrip of the run (needs matplotlib)")
    s.set_defaults(handler=lambda args: _cmd_scenes(args.name))
    r.set_defaults(handler=_cmd_run)
    # Further commands live in their own modules, each with add_parser(subparsers) that sets its handler.
    for name in _COMMAND_MODULES:
        importlib.import_module(f"airmesh_warp.{name}").add_parser(sub)
    return p


def _cmd_scenes(name: str | None) -> int:
    from .scenes_api import load_scene, list_scenes

    if name is None:
        for scene in list_scenes():
            print(f"{scene.name}\t{scene.dimension}d\t{scene.summary}")
        return 0
    scene = load_scene(name)
    print(f"{scene.name} ({scene.dimension}d): {scene.summary}")
    for p in scene.parameters().values():
        print(f"  {p.name}\t{p.default}\t{p.unit or '-'}\t{p.meaning}")
    return 0


class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.t0 = total, enabled and sys.stderr.isatty(), time.perf_counter()

    def update(self, frame: int) -> None:
        if not self.enabled or self.total == 0:
            return
        done = frame / self.total
        bar = "#" * int(30 * done)
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / done - elapsed if done > 0 else 0.0
        sys.stderr.write(f"\r[{bar:<30}] {frame}/{self.total} frames, {eta:5.1f} s left ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def _resolve_device(name: str | None):
    import warp as wp

    if name is None:
        return wp.get_device()
    try:
        return wp.get_device(name)
    except Exception:
        raise InputError(f"--device '{name}' is not available here (devices: {', '.join(str(d) for d in wp.get_devices())})") from None


def _cmd_run(args) -> int:
    from . import __version__
    from .params import parse_set_options
    from .scenes_api import load_scene
    from .simulation import Simulation
    from .usd_writer import StageWriter, check_writable

    scene = load_scene(args.scene)
    overrides = parse_set_options(args.set)
    for key in ("frames", "fps", "substeps", "iterations", "solver"):
        if getattr(args, key) is not None:
            overrides[key] = getattr(args, key)
    values = scene.resolve(overrides)
    out = args.out or os.path.join("out", f"{scene.name}.usdc")
    if args.out is None:
        os.makedirs("out", exist_ok=True)
    check_writable(out)
    preview = None
    if args.preview:
        from .preview import Filmstrip

        preview = Filmstrip(args.preview, values["frames"])
    device = _resolve_device(args.device)

    t0 = time.perf_counter()
    sim = Simulation(scene, values, device=device)
    objects, colliders = sim_prims(sim)
    writer = StageWriter(
        out, fps=values["fps"], scene_name=scene.name, dimension=scene.dimension, parameters=values,
        objects=objects, colliders=colliders, write_air=not args.no_air, version=__version__,
    )
    progress = _Progress(values["frames"], not args.quiet)

    def record(s: Simulation, m) -> None:
        positions = s.positions()
        air = s.model.air.elements if s.topology_changed else None
        s.topology_changed = False
        writer.add_frame(
            m.frame, positions, inverted_count=m.inverted, min_quality=m.min_quality, flips=m.flips,
            air_elements=air, air_quality=s.air_quality.numpy(),
        )
        if preview is not None:
            preview.offer(s, m)
        progress.update(m.frame)

    status, code = "ok", 0
    try:
        record(sim, sim.history[0])
        for _ in range(values["frames"]):
            record(sim, sim.step_frame())
    except SimulationError as exc:
        progress.close()
        print(f"error: {exc}; the stage keeps frames 0 to {exc.frame - 1}", file=sys.stderr)
        status, code = "non-finite", 1
    except BaseException:
        writer.discard()
        raise
    else:
        progress.close()
    writer.save()
    if preview is not None:
        preview.save(sim)
    summary = sim.summary(time.perf_counter() - t0, out=out, status=status)
    if args.json:
        print(json.dumps(summary.as_dict()))
    else:
        print(summary.line())
    return code


def sim_prims(sim):
    """The USD prims of a simulation's objects and colliders."""
    from .usd_writer import PrimSpec

    objects = [PrimSpec(o.name, o.kind, o.indices, o.faces, None if o.curve is None else [o.curve]) for o in sim.model.objects]
    colliders = [
        PrimSpec(c.name, "collider", c.indices, c.faces, None if c.curve is None else [c.curve], animated=c.motion is not None)
        for c in sim.model.colliders
    ]
    return objects, colliders


def main(argv: list[str] | None = None) -> int:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # Warp's start-up banner would otherwise land in the summary on stdout
    args = _parser().parse_args(argv)
    try:
        return args.handler(args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
