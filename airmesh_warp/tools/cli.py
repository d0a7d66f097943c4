"""The ``airmesh`` command line (see docs/CONTRACT.md): ``scenes``, ``scenes NAME``, ``run SCENE``."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time

from .. import __version__
from ..errors import InputError
from ..intersection_report import warning_line
from ..params import parse_set_options
from ..quiet import init_warp_quietly
from ..runner import record_run
from ..scenes_api import list_scenes, load_scene
from ..simulation import Simulation
from ..usd_writer import check_writable
from . import bench, sweep
from .common import Progress, resolve_device
from .preview import Filmstrip


_COMMAND_MODULES = (bench, sweep)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one "error:" line and status 2, as for every other bad input
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="airmesh", description="Air meshes for robust collision handling, in NVIDIA Warp.")
    p.add_argument("--version", action="version", version=f"airmesh {__version__}")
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
    r.add_argument("--solver", help="gs, jacobi, serial or vgs")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any scene or solver parameter")
    r.add_argument("--out", help="output .usda, .usdc or .usd (default out/<scene>.usdc)")
    r.add_argument("--no-air", action="store_true", help="do not write the air mesh prim")
    r.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    r.add_argument("--quiet", action="store_true", help="no progress on stderr")
    r.add_argument("--preview", metavar="PATH.png", help="write a filmstrip of the run (needs matplotlib)")
    s.set_defaults(handler=lambda args: _cmd_scenes(args.name))
    r.set_defaults(handler=_cmd_run)
    # Further commands live in their own modules, each with add_parser(subparsers) that sets its handler.
    for module in _COMMAND_MODULES:
        module.add_parser(sub)
    return p


def _cmd_scenes(name: str | None) -> int:
    if name is None:
        for scene in list_scenes():
            print(f"{scene.name}\t{scene.dimension}d\t{scene.summary}")
        return 0
    scene = load_scene(name)
    print(f"{scene.name} ({scene.dimension}d): {scene.summary}")
    for p in scene.parameters().values():
        print(f"  {p.name}\t{p.default}\t{p.unit or '-'}\t{p.meaning}")
    return 0


class _Interrupt:
    """Ctrl-C during ``airmesh run``: the SIGINT handler records it and raises KeyboardInterrupt (once);
    the run also asks ``hit`` after every frame and before its stage replaces the output, so that an
    interrupt swallowed by some ``__del__`` (Warp's arrays print "Exception ignored ... KeyboardInterrupt")
    still stops the run. Such swallowed interrupts are not printed."""

    def __init__(self):
        self.hit = False
        self._old_handler = None
        self._old_hook = None

    def __enter__(self):
        def handler(signum, frame):
            first = not self.hit
            self.hit = True
            if first:
                raise KeyboardInterrupt

        def hook(unraisable):
            if self.hit and isinstance(unraisable.exc_value, KeyboardInterrupt):
                return
            self._old_hook(unraisable)

        try:
            self._old_handler = signal.signal(signal.SIGINT, handler)
        except ValueError:  # not the main thread: leave signals alone
            self._old_handler = None
        self._old_hook = sys.unraisablehook
        sys.unraisablehook = hook
        return self

    def __exit__(self, *exc):
        if self._old_handler is not None:
            signal.signal(signal.SIGINT, self._old_handler)
        sys.unraisablehook = self._old_hook
        return False

    def __call__(self) -> bool:
        return self.hit


def _cmd_run(args) -> int:
    with _Interrupt() as interrupt:
        return _run(args, interrupt)


def _run(args, interrupt) -> int:
    scene = load_scene(args.scene)
    overrides = parse_set_options(args.set)
    for key in ("frames", "fps", "substeps", "iterations", "solver"):
        if getattr(args, key) is not None:
            overrides[key] = getattr(args, key)
    values = scene.resolve(overrides)
    out = args.out or os.path.join("out", f"{scene.name}.usdc")
    check_writable(out)  # before the (possibly long) build, so that a bad path fails at once
    preview = None
    if args.preview:
        preview = Filmstrip(args.preview, values["frames"])
    device = resolve_device(args.device)

    t0 = time.perf_counter()
    progress = Progress(values["frames"], "frames", not args.quiet)
    progress.note(f"building {scene.name} ...")  # a garment's conforming air can take a minute at real sizes
    try:
        sim = Simulation(scene, values, device=device)
    except BaseException:  # bad input: its error line starts a line of its own
        progress.close()
        raise
    progress.note(f"built {scene.name} in {time.perf_counter() - t0:.1f} s\n")

    def on_frame(s: Simulation, m) -> None:
        if preview is not None:
            preview.offer(s, m)
        progress.update(m.frame)

    try:
        summary = record_run(sim, out, write_air=not args.no_air, on_frame=on_frame, interrupted=interrupt)
    finally:
        progress.close()
    summary.wall_s = time.perf_counter() - t0
    if preview is not None:
        preview.save(sim)
    if summary.status != "ok":
        print(f"error: {summary.error}; the stage keeps frames 0 to {summary.failed_frame - 1}", file=sys.stderr)
    warning = warning_line(summary, scene.dimension)
    if warning is not None:
        print(warning, file=sys.stderr)
    if args.json:
        print(json.dumps(summary.as_dict()))
    else:
        print(summary.line())
    return 0 if summary.status == "ok" else 1


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        init_warp_quietly()  # no banner on stdout, no "no CUDA driver" warning on stderr: bad input gets one line
        return args.handler(args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Ctrl-C: a stage is written to a temporary and renamed into place only when complete
        kept = "; the output file is as it was" if args.command == "run" else ""
        print(f"error: interrupted (Ctrl-C){kept}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `airmesh scenes | head`: the reader left; not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
