"""A whole run written to USD: what ``airmesh run`` does, as one call for Python users."""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import Callable

from . import __version__
from .errors import InputError, SimulationError
from .intersection_report import IntersectionReport, intersection_report
from .simulation import FrameMetrics, RunSummary, Simulation
from .usd_writer import PrimSpec, StageWriter, check_writable


def prims_of(sim: Simulation) -> tuple[list[PrimSpec], list[PrimSpec]]:
    """The USD prims of a simulation's objects and colliders."""
    objects = [PrimSpec(o.name, o.kind, o.indices, o.faces, None if o.curve is None else [o.curve]) for o in sim.model.objects]
    colliders = [
        PrimSpec(
            c.name, "collider", c.indices, c.faces, None if c.curve is None else [c.curve],
            animated=c.motion is not None or c.animation is not None, closed=c.closed,
        )
        for c in sim.model.colliders
    ]
    return objects, colliders


def record_run(
    sim: Simulation,
    out: str,
    *,
    frames: int | None = None,
    write_air: bool = True,
    on_frame: Callable[[Simulation, FrameMetrics], None] | None = None,
    interrupted: Callable[[], bool] | None = None,
) -> RunSummary:
    """Steps ``frames`` frames (default: the scene's) and writes the stage ``out`` atomically.

    A run that goes non-finite keeps the stage valid up to the last good frame and returns a summary
    with ``status = "non-finite"`` and ``failed_frame``; any other error leaves no file behind (and an
    existing ``out`` as it was). ``interrupted()``, when given, is asked after every frame and once more
    before the stage replaces ``out``: True raises KeyboardInterrupt there (the CLI's Ctrl-C, which an
    ``__del__`` somewhere inside Warp or numpy may have swallowed).
    """
    if sim.model.num_replicas > 1:
        raise InputError("record_run records one run; a batch's replicas are recorded one by one (as airmesh sweep --usd does)")
    check_writable(out)
    frames = sim.settings.frames if frames is None else frames
    objects, colliders = prims_of(sim)
    writer = StageWriter(
        out, fps=sim.settings.fps, scene_name=sim.scene.name, dimension=sim.scene.dimension, parameters=sim.values,
        objects=objects, colliders=colliders, write_air=write_air, version=__version__,
    )
    t0 = time.perf_counter()
    first_hit: list[IntersectionReport] = []

    def record(m: FrameMetrics) -> None:
        air = sim.model.air.elements if sim.topology_changed else None
        sim.topology_changed = False
        positions = sim.positions()
        writer.add_frame(
            m.frame, positions, inverted_count=m.inverted, min_quality=m.min_quality, flips=m.flips,
            air_elements=air, air_quality=sim.air_quality.numpy(), substeps=m.substeps, retries=m.retries,
        )
        if m.intersections > 0 and not first_hit:  # what went through what, once: the run's warning names it
            first_hit.append(intersection_report(sim.model, positions, m.frame))
        if on_frame is not None:
            on_frame(sim, m)
        check_interrupt()

    def check_interrupt() -> None:
        if interrupted is not None and interrupted():
            raise KeyboardInterrupt

    first = len(sim.history) - 1  # frames stepped before this call: the stage starts at this frame
    status, failed = "ok", None
    try:
        record(sim.history[-1])
        for _ in range(frames):
            record(sim.step_frame())
    except SimulationError as exc:
        status, failed = "non-finite", exc
    except BaseException:
        writer.discard()
        raise
    writer.save(before_replace=check_interrupt)
    history = sim.history
    try:  # the summary covers the frames this call recorded, not those stepped before it
        sim.history = history[first:]
        summary = sim.summary(time.perf_counter() - t0, out=out, status=status)
    finally:
        sim.history = history
    summary.failed_frame = None if failed is None else failed.frame
    summary.error = None if failed is None else str(failed)
    if first_hit:
        summary.first_intersection = asdict(first_hit[0])
    return summary
