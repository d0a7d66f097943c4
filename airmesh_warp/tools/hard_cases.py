"""A catalogue of hard cases (2D, and 3D: the ``3d_`` cases): scene variants with what must hold, run as tests and as a bench suite.

Each case is a function ``case(device, size) -> list[dict]`` (``size``: ``"quick"`` for the tests and
``bench --quick``, ``"full"`` for the real thing) returning one row per variant with the common
columns of :data:`COLUMNS` plus ``ok`` (what must hold, held) and ``detail`` (what was measured).
``SUITES["hard"]`` runs every case; ``airmesh_warp.tools.bench`` imports :data:`SUITES`.

What "must hold" means per case is written in its docstring; the numbers we measured are in
docs/LIMITS.md.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Callable

import numpy as np
import warp as wp

from ..builder import SceneBuilder
from ..errors import InputError
from ..simulation import Simulation
from .hard_cases3d import case_3d_entangled, case_3d_fast_impact, case_3d_many_layers, case_3d_total_compression
from .hard_runs import (  # noqa: F401  (COLUMNS, format_rows, scene_of, simulate: the catalogue's public names)
    COLUMNS,
    finish,
    frames_of,
    object_named,
    scene_named,
    drag_through,
    format_rows,
    longest_run,
    release,
    scene_of,
    settings_applied,
    simulate,
)
from .suite import Suite


# -- the cases ---------------------------------------------------------------------------------------


RECOVERY_FRAMES = 300  # frames after the release before the shapes are judged


def case_total_compression(device, size="quick") -> list[dict]:
    """Strips pressed until the gaps total 1e-4 of their rest height, held, released.

    Must hold: zero intersections by the independent check in every frame, the layer order kept in the
    middle column while pressed, and RECOVERY_FRAMES after the release every strip particle back within
    5 % of one gap of its rest position (the shapes recover), no inverted air triangle at the end.
    """
    hold = 1000 if size == "full" else 40
    fps = 60.0
    o = {"compress_ratio": 1e-4, "min_area_fraction": 1e-5, "hold_time": hold / fps, "layers": 6}
    scene = scene_named("squeeze_2d")
    values = scene.resolve(o)
    # wait + press + hold + release + settle, in frames
    rest_gaps = (values["layers"] + 1) * values["gap"]
    # wait + press + (up to 30 frames of approach) + hold + release + settle
    # (the strips need about 200 frames after the release to come back within 5 % of a gap: damping 2/s)
    frames = int(fps * (values["wait_time"] + rest_gaps / values["press_speed"] + values["hold_time"]
                        + rest_gaps / values["release_speed"])) + 60 + RECOVERY_FRAMES
    order_bad = []
    recovered_at = []

    def check_order(sim):
        x = sim.positions()
        ys = [x[i, 1] for pair in sim.piston_pairs for i in pair]
        order_bad.append(bool(np.any(np.diff(ys) < 0.0)))
        if sim.frame_hooks[0].phase == "done" and not recovered_at:
            s = sim.strip_particles
            if np.abs(x[s, :2] - sim.model.rest_positions[s, :2]).max() < 0.05 * values["gap"]:
                recovered_at.append(sim.frame)

    def setup(sim):
        # the piston (a frame hook of the builder) knows the middle column; we read the same particles
        sim.piston_pairs = sim.frame_hooks[0].layers
        sim.strip_particles = np.concatenate([ob.indices for ob in sim.model.objects])

    sim, row, _ = simulate("squeeze_2d", o, device, frames, "total_compression", setup, check_order)
    piston = sim.frame_hooks[0]
    strips = sim.strip_particles
    err = np.abs(sim.positions()[strips, :2] - sim.model.rest_positions[strips, :2]).max()
    recovered = err < 0.05 * values["gap"]
    ratio = piston.min_gaps / piston.rest_gaps
    row["min_gap_ratio"] = ratio
    reached = ratio <= o["compress_ratio"] * 1.0001
    ok = reached and row["intersections"] == 0 and not any(order_bad) and recovered and row["final_inverted"] == 0
    return [finish(row, ok, f"min gaps {ratio:.4e} of rest (target {o['compress_ratio']:g}, stalled "
                             f"{getattr(piston, 'stalled', False)}), phase {piston.phase}, order flips {sum(order_bad)}, "
                             f"shape error at the end {err / values['gap']:.3f} gap (within 5 % from frame "
                             f"{recovered_at[0] if recovered_at else 'never'})")]


def _shot(device, speed, overrides, frames, case):
    """The shot of ``shot_2d``. Tunneling shows as the bullet and the target swapping order between two
    frames while their centres are closer than a box size in height, or as any particle outside the
    container, at some frame's end."""
    seen = {"passed": False, "outside": False}

    def on_frame(sim):
        x = sim.positions()
        w, h = sim.values["width"], sim.values["height"]
        seen["outside"] |= bool(np.any((x[:, 0] < 0.0) | (x[:, 0] > w) | (x[:, 1] < 0.0) | (x[:, 1] > h)))
        if sim.values["target"]:
            # Squares of side s whose centres are less than s apart in height cannot pass each other
            # without overlapping: an order flip between two frames at such heights is a tunnel.
            b, t = x[object_named(sim, "bullet").indices].mean(axis=0), x[object_named(sim, "target").indices].mean(axis=0)
            close = abs(b[1] - t[1]) < sim.values["size"]
            ahead = bool(b[0] > t[0])
            if close and seen.get("close") and ahead != seen.get("ahead", False):
                seen["passed"] = True
            seen["close"], seen["ahead"] = close, ahead

    sim, row, _ = simulate("shot_2d", overrides, device, frames, case, None, on_frame)
    ok = not seen["passed"] and not seen["outside"] and row["intersections"] == 0
    persist = longest_run(frames_of(sim, "inverted") > 0)
    row["inverted_run"] = persist
    return finish(row, ok, f"speed {speed:g} m/s, passed through {seen['passed']}, left the container {seen['outside']}, "
                            f"inverted frames in a row {persist}, final inverted {row['final_inverted']}")


def case_fast_impact(device, size="quick") -> list[dict]:
    """A box shot at 10, 50 and 100 m/s at a box resting in front of a wall, and boxes dropped at those
    speeds onto a pile. At 100 m/s and the default 8 substeps at 60 fps a box moves 0.21 m per
    substep, past several air triangles of 0.05 m.

    Must hold: no tunneling (the bullet stays in front of the target, everything inside the
    container) and zero intersections by the independent check.
    """
    rows = []
    for speed in (10.0, 50.0, 100.0):
        rows.append(_shot(device, speed, {"speed": speed}, 30 if size == "quick" else 120, f"impact_shot_{speed:g}"))
    bodies = 6 if size == "quick" else 20
    for speed in (10.0, 50.0, 100.0):
        sim, row, _ = simulate("pile_2d", {"drop_speed": speed, "bodies": bodies}, device, 30 if size == "quick" else 120, f"impact_pile_{speed:g}")
        x = sim.positions()
        inside = bool(np.all((x[:, 1] >= 0.0) & (x[:, 0] >= 0.0) & (x[:, 0] <= sim.values["width"])))
        rows.append(finish(row, inside and row["intersections"] == 0,
                            f"drop {speed} m/s, {bodies} bodies, all inside {inside}, final inverted {row['final_inverted']}"))
    return rows


def case_large_steps(device, size="quick") -> list[dict]:
    """One substep of 1/30 s with one iteration on a pile of bodies, with no extra air passes and with
    the default 4.

    Must hold: the state stays finite, and inverted air triangles left over at a frame's end are repaired
    within 5 frames (no run of more than 5 frames with inversions, none in the last frame).
    """
    rows = []
    bodies = 6 if size == "quick" else 20
    frames = 60 if size == "quick" else 300
    for passes in (0, 4):
        o = {"bodies": bodies, "fps": 30.0, "substeps": 1, "iterations": 1, "air_passes": passes}
        sim, row, _ = simulate("pile_2d", o, device, frames, f"large_steps_passes_{passes}")
        persist = longest_run(frames_of(sim, "inverted") > 0)
        row["inverted_run"] = persist
        ok = persist <= 5 and row["final_inverted"] == 0
        rows.append(finish(row, ok, f"air_passes {passes}: longest run of frames with inversions {persist}, "
                                     f"frames with intersections {int(np.sum(frames_of(sim, 'intersections') > 0))}"))
    return rows


def case_mass_ratio(device, size="quick") -> list[dict]:
    """A column of boxes with densities alternating 1:1000, heavy on top and heavy below.

    Must hold: zero intersections, no inverted air triangle at the end, and it comes to rest (max speed at the end below 0.05 m/s).
    """
    rows = []
    frames = 90 if size == "quick" else 300
    for heavy_on_top in (True, False):
        boxes = 4 if size == "quick" else 8
        o = {"heavy_on_top": heavy_on_top, "boxes": boxes, "ratio": 1000.0}
        sim, row, tr = simulate("mass_stack_2d", o, device, frames, f"mass_ratio_1000_{'heavy_top' if heavy_on_top else 'light_top'}")
        x = sim.positions()
        cy = [x[object_named(sim, f"box_{k}").indices, 1].mean() for k in range(boxes)]
        ordered = bool(np.all(np.diff(cy) > 0))
        # The column may topple in its 3-box-wide container, so the order by height is reported, not required.
        ok = row["intersections"] == 0 and row["final_inverted"] == 0 and tr.speed[-1] < 0.05
        rows.append(finish(row, ok, f"order kept {ordered}, end speed {tr.speed[-1]:.3g} m/s, "
                                     f"distance error {sim.history[-1].max_distance_error:.2e}"))
    return rows


def strip_heights_at(sim: Simulation, x_probe: float) -> np.ndarray:
    """Bottom and top surface heights of every strip (bottom row = its first count/2 particles, left to right;
    top row the rest, right to left) at x = x_probe, strip by strip: increasing while the strips keep their
    order in that column. Interpolated at one x, so strips that slide along each other still compare the
    same column (a fixed particle of each would not)."""
    x = sim.positions()
    out = []
    for ob in sim.model.objects:
        p = x[ob.start : ob.start + ob.count]
        m = ob.count // 2
        bottom, top = p[:m], p[m:][::-1]
        out += [np.interp(x_probe, bottom[:, 0], bottom[:, 1]), np.interp(x_probe, top[:, 0], top[:, 1])]
    return np.array(out)


def case_many_layers(device, size="quick") -> list[dict]:
    """Free strips (50 at full size) dropped on each other under gravity, then pressed by a piston.

    Must hold: zero intersections, the strips keep their order in the middle column, finite.
    """
    layers = 12 if size == "quick" else 50
    frames = 150
    sim, row, _ = simulate("layers_2d", {"layers": layers}, device, frames, f"many_layers_{layers}")
    ordered = bool(np.all(np.diff(strip_heights_at(sim, 0.5 * sim.values["width"])) > 0))
    ok = ordered and row["intersections"] == 0
    return [finish(row, ok, f"order kept {ordered}, final inverted {row['final_inverted']}")]


def case_entangled(device, size="quick", hold_frames=(0, 10), depth=2.0) -> list[dict]:
    """Two pinned strands; between two frames the middle third of the lower one is moved through the
    upper one (to ``depth`` separations above its rest height), as if dragged through while ignoring the
    air. It is held there kinematically (inverse mass 0) for ``hold`` frames, then let go.

    The air mesh was built before the crossing, so its triangles between the strands are now inverted;
    restoring them pulls the strand back to its own side (the paper's untangling). Must hold: the order
    is back (every point of strand_0 below strand_1's), no intersection and no inversion, within the run.
    ``detail`` gives the frames the recovery took after the release.
    """
    rows = []
    frames = 90 if size == "quick" else 240
    for hold in hold_frames:
        state = {}

        def setup(sim, hold=hold):
            s0 = object_named(sim, "strand_0")
            n = s0.count
            dragged = s0.start + np.arange(n // 3, n - n // 3)
            state["dragged"] = dragged
            state["w"] = drag_through(sim, dragged, depth * sim.values["separation"], hold)
            state["frames_after_release"] = None
            state["inverted_at_start"] = sim.measure(0, 0.0, 0.0).inverted

        def on_frame(sim, hold=hold):
            release(sim, hold, state["w"])
            if sim.frame < hold:
                return
            x = sim.positions()
            s0, s1 = object_named(sim, "strand_0"), object_named(sim, "strand_1")
            below = bool(np.all(x[s0.indices, 1] < x[s1.indices, 1]))
            m = sim.history[-1]
            good = below and m.inverted == 0 and m.intersections == 0
            if good and state["frames_after_release"] is None:
                state["frames_after_release"] = sim.frame - hold
            elif not good:
                state["frames_after_release"] = None

        sim, row, _ = simulate("strands_2d", {}, device, frames, f"entangled_hold_{hold}", setup, on_frame)
        rec = state["frames_after_release"]
        rows.append(finish(row, rec is not None,
                            f"inverted after the crossing {state['inverted_at_start']}, recovered "
                            f"{'never' if rec is None else f'{rec} frames'} after the release"))
        row["recovery_frames"] = rec
    return rows


def case_long_run(device, size="quick") -> list[dict]:
    """A pile left resting: 100k substeps at full size (12,500 frames of 8 substeps), 3,000 in quick.

    The first fifth settles; afterwards must hold: no dynamic particle moves more than 1 mm from where it
    was when settling ended (no drift, no creeping), and the state stays finite with no inversions.
    """
    substeps_total = 100_000 if size == "full" else 3_000
    values = scene_named("pile_2d").resolve({})
    frames = substeps_total // values["substeps"]
    settle = frames // 5
    bodies = 20 if size == "full" else 6
    mark = {}

    def on_frame(sim):
        if sim.frame == settle:
            mark["x"] = sim.positions().copy()
        if sim.frame == settle + (frames - settle) // 2:
            mark["x_half"] = sim.positions().copy()

    sim, row, tr = simulate("pile_2d", {"bodies": bodies, "check_intersections": size != "full"}, device, frames, "long_run", None, on_frame)
    if size == "full":  # the check is costly every frame for 12,500 frames: run it on the final state
        row["intersections"] = sim.count_intersections()
    dyn = sim.model.inv_mass_np > 0.0
    x = sim.positions()
    drift = float(np.abs(x[dyn, :2] - mark["x"][dyn, :2]).max())
    drift_half = float(np.abs(mark["x_half"][dyn, :2] - mark["x"][dyn, :2]).max())
    ok = drift < 1e-3 and row["intersections"] == 0 and row["max_inverted"] == 0
    row["substeps"] = frames * values["substeps"]
    return [finish(row, ok, f"{frames * values['substeps']} substeps, drift after settling {drift * 1e3:.3f} mm "
                             f"(first half {drift_half * 1e3:.3f} mm), end speed {tr.speed[-1]:.2e} m/s")]


def degenerate_scenes() -> dict[str, tuple[Callable[[], Any], str | None]]:
    """Degenerate inputs: name -> (builds a SceneBuilder, expected InputError fragment or None if handled)."""
    def base(name):
        b = SceneBuilder(name)
        b.set_container(0.0, 0.0, 1.0, 1.0, spacing=0.1)
        return b

    def coincident_bodies():
        b = base("coincident_bodies")
        b.add_rigid_polygon("a", [(0.2, 0.2), (0.4, 0.2), (0.4, 0.4), (0.2, 0.4)])
        b.add_rigid_polygon("b", [(0.4, 0.4), (0.6, 0.4), (0.6, 0.6), (0.4, 0.6)])  # shares the corner (0.4, 0.4)
        return b

    def repeated_vertex():
        b = base("repeated_vertex")
        b.add_rigid_polygon("a", [(0.2, 0.2), (0.4, 0.2), (0.4, 0.2), (0.4, 0.4), (0.2, 0.4)])
        return b

    def collinear_corner():
        b = base("collinear_corner")  # a square with a fifth corner on its bottom edge: a zero-area fan triangle
        b.add_rigid_polygon("a", [(0.2, 0.2), (0.3, 0.2), (0.4, 0.2), (0.4, 0.4), (0.2, 0.4)])
        return b

    def flat_polygon():
        b = base("flat_polygon")
        b.add_rigid_polygon("a", [(0.2, 0.2), (0.3, 0.2), (0.4, 0.2)])
        return b

    def zero_area_blob_triangle():
        b = base("strip_zero_thickness")
        b.add_strip("s", 0.1, 0.9, 0.5, 0.0, 8)
        return b

    def strand_repeated_point():
        b = base("strand_repeated_point")
        b.add_strand("s", [(0.2, 0.5), (0.4, 0.5), (0.4, 0.5), (0.6, 0.5)])
        return b

    def strand_collinear():
        b = base("strand_collinear")
        b.add_strand("s", [(0.2, 0.5), (0.3, 0.5), (0.4, 0.5), (0.6, 0.5)])
        return b

    def strand_on_wall():
        b = base("strand_on_wall")  # a strand lying along the container's bottom wall
        b.add_strand("s", [(0.25, 0.0), (0.45, 0.0)])
        return b

    def sliver_gap():
        b = base("sliver_gap")  # a box 1e-6 m above the floor: the air triangles below it are slivers
        b.add_box("a", (0.5, 0.1 + 1e-6), (0.3, 0.2))
        return b

    def crossing_strands():
        b = base("crossing_strands")
        b.add_strand("s", [(0.2, 0.2), (0.8, 0.8)])
        b.add_strand("t", [(0.2, 0.8), (0.8, 0.2)])
        return b

    def tiny_box():
        b = base("tiny_box")  # 1e-5 m: far below the wall spacing, still a valid body
        b.add_box("a", (0.5, 0.5), (1e-5, 1e-5))
        return b

    return {
        "coincident_bodies": (coincident_bodies, "touch"),
        "repeated_vertex": (repeated_vertex, "coincident"),
        "collinear_corner": (collinear_corner, None),
        "flat_polygon": (flat_polygon, "positive area"),
        "strip_zero_thickness": (zero_area_blob_triangle, "thickness > 0"),
        "strand_repeated_point": (strand_repeated_point, "coincident"),
        "strand_collinear": (strand_collinear, None),
        "strand_on_wall": (strand_on_wall, ""),
        "sliver_gap": (sliver_gap, None),
        "crossing_strands": (crossing_strands, ""),
        "tiny_box": (tiny_box, None),
    }


def case_degenerate(device, size="quick") -> list[dict]:
    """Degenerate geometry: refused with a clear InputError, or handled (runs with no intersection and
    no inversion). Must hold: each input gets the expected outcome."""
    rows = []
    for name, (fn, expect) in degenerate_scenes().items():
        try:
            sim, row, _ = simulate(scene_of(fn, {"gravity": -9.81}), {}, device, 20, f"degenerate_{name}")
        except InputError as exc:
            row = {k: None for k in COLUMNS}
            row.update(case=f"degenerate_{name}", device=str(device), frames=0, finite=True)
            ok = expect is not None and expect.lower() in str(exc).lower()
            rows.append(finish(row, ok, f"refused: {exc}"))
            continue
        ok = expect is None and row["intersections"] == 0 and row["final_inverted"] == 0
        rows.append(finish(row, ok, "handled" if expect is None else f"ran, but '{expect}' refusal was expected"))
    return rows


# Rows (at "quick" size) that fail what they must hold at the current defaults, with what we measured
# (issue 12: the fast impacts and 2 x 4 large steps pass at the adaptive defaults and left this list);
# docs/LIMITS.md has the settings where they pass. The tests run them as non-strict xfails.
KNOWN_FAILURES: dict[str, str] = {
    "total_compression": "the gaps stall near 4e-4 of rest at 8 x 4: the strips thin instead (any min_area_fraction); "
                         "more substeps alone fall short (40: 1.004e-4) or leave the strips wobbling (56, 64); "
                         "32 substeps x 8 iterations pass",
    "large_steps_passes_0": "inversions persist for tens of frames at 1 substep x 1 iteration of 1/30 s without the extra "
                            "air passes, also at the adaptive defaults (up to max_substeps); collider_friction 0.5 passed "
                            "at this size while its bound summed the lengths of all the air's moves of a vertex (the bodies' "
                            "pushes on each other counted as load on the floor; not at full size: 4 inverted, 1,322 pairs); "
                            "with the net push against kinematic geometry (session 19) no friction tried passes (collider "
                            "0.5, 1, 2, with object 0.5 or 1, air_friction 0.3: 25-37 frames in a row inverted)",
    "long_run": "resting bodies still creep a little: ~3-5 mm over 3000 substeps at air_friction 0.1 (7 mm/s without "
                "friction; 1.2 mm at 0.3, 4.4 at 0.5, 15.8 at 8 iterations): the flat air triangles under a box push "
                "it sideways a little every projection; collider_friction 0.5 (Coulomb against the floor) passes here and at full size",
    "3d_total_compression": "the target is reached (9.1e-5 of rest) but with min_area_fraction 1e-5 air tets invert and "
                            "sheets touch in frames 24-54 (8 inverted tets, 90 intersecting pairs over the run); at 5e-5: "
                            "1 inverted tet, no intersection; at 1e-4 it passes; 32 substeps or 32 iterations do not fix it; "
                            "at the adaptive defaults (issue 12) 3 inverted tets, no intersection, 7 frames still inverted "
                            "at max_substeps; 16 or more air passes (the scene has 12) pass at 1e-5; at full size "
                            "resolution 32 with 64 air passes passes, resolution 16 nothing (docs/LIMITS.md)",
}

# The setting at which each known failure passes what it must hold (at "quick" size, measured; the tests
# run each). Failures not listed here have no passing setting yet (docs/LIMITS.md says what was tried).
PASSING_SETTINGS: dict[str, dict] = {
    "total_compression": {"substeps": 32, "iterations": 8},
    "long_run": {"collider_friction": 0.5},
    "3d_total_compression": {"air_passes": 24},
}

CASES: dict[str, Callable[..., list[dict]]] = {
    "total_compression": case_total_compression,
    "fast_impact": case_fast_impact,
    "large_steps": case_large_steps,
    "mass_ratio": case_mass_ratio,
    "many_layers": case_many_layers,
    "entangled": case_entangled,
    "long_run": case_long_run,
    "degenerate": case_degenerate,
    "3d_total_compression": case_3d_total_compression,
    "3d_fast_impact": case_3d_fast_impact,
    "3d_many_layers": case_3d_many_layers,
    "3d_entangled": case_3d_entangled,
}


# -- limits: which settings an impact speed needs ----------------------------------------------------


def impact_sweep(device, speeds=(10.0, 25.0, 50.0, 100.0, 200.0), substeps=(1, 2, 4, 8, 16, 32), iterations=(1, 4), frames=40) -> list[dict]:
    """The shot at a target in front of a wall for each speed x substeps x iterations: does it tunnel,
    do intersections or inversions persist? (docs/LIMITS.md is written from this table.)"""
    rows = []
    for it in iterations:
        for sub in substeps:
            for speed in speeds:
                row = _shot(device, speed, {"speed": speed, "substeps": sub, "iterations": it}, frames,
                            f"shot_{speed:g}_s{sub}_i{it}")
                row.update(speed=speed, substeps=sub, iterations=it, per_substep=speed / (60.0 * sub))
                rows.append(row)
    return rows


def settings_sweep(device, case: str, grid: list[dict], size="quick") -> list[dict]:
    """Runs one catalogue case at each setting of ``grid`` (solver overrides applied to every scene it
    builds), for docs/LIMITS.md: which substeps / iterations make a failing case pass."""
    rows = []
    for overrides in grid:
        with settings_applied(overrides):
            for row in CASES[case](device, size):
                row["settings"] = " ".join(f"{k}={v}" for k, v in overrides.items())
                rows.append(row)
    return rows


def run_hard(device, quick: bool) -> list[dict]:
    rows = []
    for fn in CASES.values():
        rows += fn(device, "quick" if quick else "full")
    return rows


SUITES: dict[str, Suite] = {
    "hard": Suite(
        name="hard",
        description="hard cases: total compression, fast impact, large steps, mass ratios, many layers, "
                    "entangled start, long runs, degenerate geometry (2D); total compression, fast impact, many "
                    "layers, entangled start (3D)",
        run=run_hard,
    ),
}


if __name__ == "__main__":  # python -m airmesh_warp.tools.hard_cases [full] [case ...]
    wp.config.log_level = wp.LOG_WARNING
    args = sys.argv[1:]
    size = "full" if args and args[0] == "full" else "quick"
    names = [a for a in args if a in CASES] or list(CASES)
    for name in names:
        t0 = time.perf_counter()
        print(format_rows(CASES[name]("cpu", size)), flush=True)
        print(f"# {name}: {time.perf_counter() - t0:.1f} s", flush=True)
