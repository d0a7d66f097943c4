"""A catalogue of hard cases (2D, and 3D: the ``3d_`` cases): scene variants with what must hold, run as tests and as a bench suite.

Each case is a function ``case(device, size) -> list[dict]`` (``size``: ``"quick"`` for the tests and
``bench --quick``, ``"full"`` for the real thing) returning one row per variant with the common
columns of :data:`COLUMNS` plus ``ok`` (what must hold, held) and ``detail`` (what was measured).
``SUITES["hard"]`` runs every case; ``airmesh_warp.tools.bench`` imports :data:`SUITES`.

What "must hold" means per case is written in its docstring; the numbers we measured are in
docs/LIMITS.md.
"""

from __future__ import annotations


import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import warp as wp

from ..errors import InputError, SimulationError
from ..scene import SceneDef
from ..simulation import Simulation

COLUMNS = ("case", "device", "frames", "max_inverted", "intersections", "max_speed", "energy_drift", "finite", "ms_per_frame")

try:  # the bench module (another helper's) may define Suite; keep one definition when it does
    from .bench import Suite  # type: ignore  # noqa: F401
except Exception:  # noqa: BLE001 - bench.py absent or importing us back

    @dataclass
    class Suite:
        """A named group of bench cases: ``run(device, quick) -> list[dict]`` (one row per case)."""

        name: str
        description: str
        run: Callable[[str, bool], list[dict]]


def _scene(name: str) -> SceneDef:
    from ..scenes import BUILTIN
    from ..scenes.hard_2d import SCENES
    from ..scenes.hard_3d import SCENES as SCENES_3D

    return BUILTIN[name] if name in BUILTIN else SCENES[name] if name in SCENES else SCENES_3D[name]


# -- running and measuring ---------------------------------------------------------------------------


class Tracker:
    """Per-frame measurements of a run beyond FrameMetrics: speed, energy, finiteness.

    Energy is kinetic plus gravitational, E = sum_i m_i (|v_i|^2 / 2 - g y_i), over dynamic particles;
    ``energy_drift`` is (E_end - E_0) relative to the largest |E| seen (negative: dissipated).
    """

    def __init__(self, sim: Simulation):
        w = sim.model.inv_mass_np
        self.dynamic = w > 0.0
        self.mass = np.where(self.dynamic, 1.0 / np.where(self.dynamic, w, 1.0), 0.0)
        self.gravity = float(sim.values["gravity"])
        self.energy: list[float] = []
        self.speed: list[float] = []
        self.record(sim)

    def record(self, sim: Simulation) -> None:
        x = sim.positions().astype(np.float64)
        v = sim.state.v.numpy().astype(np.float64)
        speed2 = np.sum(v * v, axis=1)
        self.speed.append(float(np.sqrt(speed2[self.dynamic].max())) if self.dynamic.any() else 0.0)
        self.energy.append(float(np.sum(self.mass * (0.5 * speed2 - self.gravity * x[:, 1]))))

    @property
    def energy_drift(self) -> float:
        e = np.array(self.energy)
        scale = max(float(np.max(np.abs(e - e[0]))), abs(e[0]), 1e-30)
        return float((e[-1] - e[0]) / scale)


def simulate(
    scene: str | SceneDef,
    overrides: dict[str, Any],
    device,
    frames: int,
    case: str,
    setup: Callable[[Simulation], None] | None = None,
    on_frame: Callable[[Simulation], None] | None = None,
) -> tuple[Simulation | None, dict, Tracker | None]:
    """Runs a scene for ``frames`` frames and returns (simulation, row, tracker).

    ``setup(sim)`` runs once before the first frame, ``on_frame(sim)`` after each. A SimulationError
    stops the run: the row says ``finite = False`` and names the error; an InputError is re-raised.
    """
    scene_def = _scene(scene) if isinstance(scene, str) else scene
    values = scene_def.resolve({"frames": frames, **overrides})
    sim = Simulation(scene_def, values, device=device)
    if setup is not None:
        setup(sim)
    tracker = Tracker(sim)
    error = None
    try:
        for _ in range(frames):
            sim.step_frame()
            tracker.record(sim)
            if on_frame is not None:
                on_frame(sim)
    except SimulationError as exc:
        error = str(exc)
    h = sim.history[1:] or sim.history
    row = {
        "case": case,
        "device": str(sim.device),
        "frames": len(sim.history) - 1,
        "max_inverted": max(m.inverted for m in sim.history),
        "intersections": sum(max(m.intersections, 0) for m in sim.history),
        "max_speed": max(tracker.speed),
        "energy_drift": tracker.energy_drift,
        "finite": error is None,
        "ms_per_frame": float(np.mean([m.step_ms for m in h])),
        "final_inverted": sim.history[-1].inverted,
        "final_intersections": sim.history[-1].intersections,
        # 3D: vertices out of layer order, summed over frames (0 in 2D)
        "order_violations": sum(max(m.order_violations, 0) for m in sim.history),
        # adaptive_substeps: substeps per frame (mean), frames redone, frames still inverted at max_substeps
        "substeps_mean": float(np.mean([m.substeps for m in h])),
        "retries": sum(m.retries for m in sim.history),
        "unresolved": sum(m.unresolved for m in sim.history),
    }
    if error:
        row["error"] = error
    return sim, row, tracker


def _frames_of(sim: Simulation, key: str) -> np.ndarray:
    return np.array([getattr(m, key) for m in sim.history])


def longest_run(flags) -> int:
    """Length of the longest run of consecutive true values."""
    best = cur = 0
    for f in flags:
        cur = cur + 1 if f else 0
        best = max(best, cur)
    return best


def _finish(row: dict, ok: bool, detail: str) -> dict:
    row["ok"] = bool(ok and row["finite"])
    row["detail"] = detail
    return row


def _object(sim: Simulation, name: str):
    return next(o for o in sim.model.objects if o.name == name)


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
    scene = _scene("squeeze_2d")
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
    return [_finish(row, ok, f"min gaps {ratio:.4e} of rest (target {o['compress_ratio']:g}, stalled "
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
            b, t = x[_object(sim, "bullet").indices].mean(axis=0), x[_object(sim, "target").indices].mean(axis=0)
            close = abs(b[1] - t[1]) < sim.values["size"]
            ahead = bool(b[0] > t[0])
            if close and seen.get("close") and ahead != seen.get("ahead", False):
                seen["passed"] = True
            seen["close"], seen["ahead"] = close, ahead

    sim, row, _ = simulate("shot_2d", overrides, device, frames, case, None, on_frame)
    ok = not seen["passed"] and not seen["outside"] and row["intersections"] == 0
    persist = longest_run(_frames_of(sim, "inverted") > 0)
    row["inverted_run"] = persist
    return _finish(row, ok, f"speed {speed:g} m/s, passed through {seen['passed']}, left the container {seen['outside']}, "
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
        rows.append(_finish(row, inside and row["intersections"] == 0,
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
        persist = longest_run(_frames_of(sim, "inverted") > 0)
        row["inverted_run"] = persist
        ok = persist <= 5 and row["final_inverted"] == 0
        rows.append(_finish(row, ok, f"air_passes {passes}: longest run of frames with inversions {persist}, "
                                     f"frames with intersections {int(np.sum(_frames_of(sim, 'intersections') > 0))}"))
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
        cy = [x[_object(sim, f"box_{k}").indices, 1].mean() for k in range(boxes)]
        ordered = bool(np.all(np.diff(cy) > 0))
        # The column may topple in its 3-box-wide container, so the order by height is reported, not required.
        ok = row["intersections"] == 0 and row["final_inverted"] == 0 and tr.speed[-1] < 0.05
        rows.append(_finish(row, ok, f"order kept {ordered}, end speed {tr.speed[-1]:.3g} m/s, "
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
    return [_finish(row, ok, f"order kept {ordered}, final inverted {row['final_inverted']}")]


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
            s0 = _object(sim, "strand_0")
            n = s0.count
            dragged = s0.start + np.arange(n // 3, n - n // 3)
            x = sim.positions()
            sep = sim.values["separation"]
            x[dragged, 1] += depth * sep
            sim.state.x.assign(wp.array(x, dtype=wp.vec3, device="cpu"))
            state["dragged"] = dragged
            state["w"] = sim.model.inv_mass.numpy().copy()
            if hold > 0:
                w = state["w"].copy()
                w[dragged] = 0.0
                sim.model.inv_mass.assign(wp.array(w, dtype=wp.float32, device="cpu"))
            state["frames_after_release"] = None
            state["inverted_at_start"] = sim.measure(0, 0.0, 0.0).inverted

        def on_frame(sim, hold=hold):
            if sim.frame == hold and hold > 0:
                sim.model.inv_mass.assign(wp.array(state["w"], dtype=wp.float32, device="cpu"))
            if sim.frame < hold:
                return
            x = sim.positions()
            s0, s1 = _object(sim, "strand_0"), _object(sim, "strand_1")
            below = bool(np.all(x[s0.indices, 1] < x[s1.indices, 1]))
            m = sim.history[-1]
            good = below and m.inverted == 0 and m.intersections == 0
            if good and state["frames_after_release"] is None:
                state["frames_after_release"] = sim.frame - hold
            elif not good:
                state["frames_after_release"] = None

        sim, row, _ = simulate("strands_2d", {}, device, frames, f"entangled_hold_{hold}", setup, on_frame)
        rec = state["frames_after_release"]
        rows.append(_finish(row, rec is not None,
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
    values = _scene("pile_2d").resolve({})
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
    return [_finish(row, ok, f"{frames * values['substeps']} substeps, drift after settling {drift * 1e3:.3f} mm "
                             f"(first half {drift_half * 1e3:.3f} mm), end speed {tr.speed[-1]:.2e} m/s")]


def degenerate_scenes() -> dict[str, tuple[Callable[[], Any], str | None]]:
    """Degenerate inputs: name -> (builds a SceneBuilder, expected InputError fragment or None if handled)."""
    from ..builder import SceneBuilder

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


def scene_of(builder_fn: Callable, solver_defaults: dict | None = None, name: str | None = None) -> SceneDef:
    """Wraps a function returning a SceneBuilder as a SceneDef without parameters of its own."""
    return SceneDef(name or builder_fn.__name__, 2, "ad-hoc scene", (), lambda p: builder_fn(), solver_defaults or {})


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
            rows.append(_finish(row, ok, f"refused: {exc}"))
            continue
        ok = expect is None and row["intersections"] == 0 and row["final_inverted"] == 0
        rows.append(_finish(row, ok, "handled" if expect is None else f"ran, but '{expect}' refusal was expected"))
    return rows


# -- the 3D cases ------------------------------------------------------------------------------------
#
# The independent check in 3D is the exact triangle-triangle test run by Simulation every frame
# (FrameMetrics.intersections), with the inverted air tets (.inverted) and the vertices out of layer
# order by the scene's layer checks (.order_violations). Quick sizes are small resolutions (8 or 9
# vertices a side) so that each case runs in seconds on the CPU.


def _frames_clean(sim: Simulation) -> np.ndarray:
    """Per frame (0 included): no inverted air tet, no intersecting triangle pair, layers in order."""
    return np.array([m.inverted == 0 and m.intersections == 0 and m.order_violations == 0 for m in sim.history])


def case_3d_total_compression(device, size="quick") -> list[dict]:
    """layers_squeeze_3d: pinned sheets pressed by a plate until the gaps under it total 1e-4 of their
    rest height (min_area_fraction 1e-5, below it), held, released.

    Must hold: the gaps reach the target, and in every frame zero intersections by the exact triangle
    check, zero inverted air tets and zero vertices out of layer order.
    """
    o = {"compress_ratio": 1e-4, "min_area_fraction": 1e-5}
    o.update({"layers": 3, "resolution": 8} if size == "quick" else {"layers": 5, "resolution": 16})
    values = _scene("layers_squeeze_3d").resolve(o)
    rest_gaps = (values["layers"] + 1) * values["gap"]
    frames = int(values["fps"] * (values["wait_time"] + rest_gaps / values["press_speed"] + values["hold_time"]
                                  + rest_gaps / values["release_speed"])) + 60 + 30
    sim, row, _ = simulate("layers_squeeze_3d", o, device, frames, "3d_total_compression")
    plate = sim.frame_hooks[0]
    report = plate.report()
    ratio = float(report["min_gaps_ratio"])
    row["min_gap_ratio"] = ratio
    reached = ratio <= o["compress_ratio"] * 1.0001
    clean = _frames_clean(sim)
    ok = reached and bool(clean.all())
    bad = np.nonzero(~clean)[0]
    return [_finish(row, ok, f"{values['layers']} sheets at resolution {values['resolution']}: min gaps {ratio:.4e} of rest "
                             f"(target {o['compress_ratio']:g}), phase {report['phase']}, recovered {report['recovered']:.2f}, frames with inversions/"
                             f"intersections/order violations {len(bad)}" + (f" ({bad[0]} to {bad[-1]})" if len(bad) else "")
                             + f", max order violations {max(m.order_violations for m in sim.history)}")]


def case_3d_fast_impact(device, size="quick") -> list[dict]:
    """layers_drop_3d with every sheet thrown down at 10, 50 and 100 m/s onto the sphere (``impact_drop_3d``).
    At 100 m/s and 8 substeps at 60 fps a sheet moves 0.21 m per substep: ten gaps (0.02 m).

    Must hold: no tunneling: no sheet vertex ever inside the sphere (closer than 0.9 of its radius to
    its centre, at any frame's end), no vertex out of layer order (a sheet through another), and zero
    intersections by the exact triangle check.
    """
    rows = []
    o = {"layers": 3, "resolution": 8} if size == "quick" else {"layers": 5, "resolution": 16}
    frames = 30 if size == "quick" else 120
    for speed in (10.0, 50.0, 100.0):
        seen = {"inside": 0}

        def on_frame(sim):
            x = sim.positions()
            sheets = np.concatenate([ob.indices for ob in sim.model.objects])
            d = np.linalg.norm(x[sheets], axis=1)  # the sphere is centred at the origin
            seen["inside"] = max(seen["inside"], int(np.sum(d < 0.9 * sim.values["radius"])))

        sim, row, _ = simulate("impact_drop_3d", {**o, "drop_speed": speed}, device, frames, f"3d_impact_{speed:g}", None, on_frame)
        row["inside_sphere"] = seen["inside"]
        ok = seen["inside"] == 0 and row["order_violations"] == 0 and row["intersections"] == 0
        persist = longest_run(_frames_of(sim, "inverted") > 0)
        rows.append(_finish(row, ok, f"drop {speed:g} m/s ({speed / (sim.values['fps'] * sim.values['substeps']) / sim.values['gap']:.1f} "
                                     f"gaps per substep), {o['layers']} sheets at resolution {o['resolution']}: at most "
                                     f"{seen['inside']} vertices inside the sphere, order violations {row['order_violations']}, "
                                     f"inverted frames in a row {persist}, final inverted {row['final_inverted']}"))
    return rows


def case_3d_many_layers(device, size="quick") -> list[dict]:
    """layers_drop_3d with 20 sheets (50 at full size) dropped onto the sphere.

    Must hold: zero intersections by the exact triangle check and zero vertices out of layer order in
    every frame, no inverted air tet at the end, finite.
    """
    layers = 20 if size == "quick" else 50
    o = {"layers": layers, "resolution": 8 if size == "quick" else 12}
    frames = 60 if size == "quick" else 120
    sim, row, tr = simulate("layers_drop_3d", o, device, frames, f"3d_many_layers_{layers}")
    ok = row["intersections"] == 0 and row["order_violations"] == 0 and row["final_inverted"] == 0
    return [_finish(row, ok, f"{layers} sheets at resolution {o['resolution']}: order violations {row['order_violations']}, "
                             f"frames with intersections {int(np.sum(_frames_of(sim, 'intersections') > 0))}, "
                             f"final inverted {row['final_inverted']}, end speed {tr.speed[-1]:.2g} m/s")]


def case_3d_entangled(device, size="quick", hold_frames=(0, 10), depth=2.0) -> list[dict]:
    """Two sheets pinned at their borders (``sheets_3d``); between two frames the middle third (in both
    directions) of the lower one is moved through the upper one, to ``depth`` gaps above its rest height,
    as if dragged through while ignoring the air. Held kinematically (inverse mass 0) for ``hold``
    frames, then let go.

    The air tets between the two sheets are then inverted over the dragged part; restoring them should
    pull the sheet back to its side. Must hold: within the run, the order is back (no vertex out of
    layer order), with no inverted air tet and no intersection, and it stays so. ``detail`` gives the
    frames the recovery took after the release.
    """
    rows = []
    frames = 90 if size == "quick" else 240
    o = {"resolution": 9} if size == "quick" else {"resolution": 24}
    for hold in hold_frames:
        state = {}

        def setup(sim, hold=hold):
            s0 = _object(sim, "sheet_0")
            res = sim.values["resolution"]
            i, j = np.divmod(np.arange(s0.count), res)
            mid = lambda k: (k >= res // 3) & (k < res - res // 3)  # noqa: E731
            dragged = s0.start + np.nonzero(mid(i) & mid(j))[0]
            x = sim.positions()
            x[dragged, 1] += depth * sim.values["gap"]
            sim.state.x.assign(wp.array(x, dtype=wp.vec3, device="cpu"))
            state["dragged"] = dragged
            state["w"] = sim.model.inv_mass.numpy().copy()
            if hold > 0:
                w = state["w"].copy()
                w[dragged] = 0.0
                sim.model.inv_mass.assign(wp.array(w, dtype=wp.float32, device="cpu"))
            start = sim.measure(0, 0.0, 0.0)
            state["inverted_at_start"] = start.inverted
            state["intersections_at_start"] = sim.count_intersections()
            state["order_at_start"] = sim.count_order_violations()

        def on_frame(sim, hold=hold):
            if sim.frame == hold and hold > 0:
                sim.model.inv_mass.assign(wp.array(state["w"], dtype=wp.float32, device="cpu"))

        sim, row, _ = simulate("sheets_3d", o, device, frames, f"3d_entangled_hold_{hold}", setup, on_frame)
        clean = _frames_clean(sim)[hold + 1:]  # frames after the release (frame hold + 1 on)
        rec = None
        if len(clean) and clean[-1]:
            last_bad = np.nonzero(~clean)[0]
            rec = int(last_bad[-1] + 2) if len(last_bad) else 1
        row["recovery_frames"] = rec
        every = _frames_clean(sim)[1:]
        bad = np.nonzero(~every)[0]
        since = None if not every[-1] else (int(bad[-1]) + 2 if len(bad) else 1)  # frame from which on all is clean
        rows.append(_finish(row, rec is not None,
                            f"{len(state['dragged'])} vertices dragged {depth:g} gaps up: inverted tets "
                            f"{state['inverted_at_start']}, intersecting pairs {state['intersections_at_start']}, vertices "
                            f"out of order {state['order_at_start']} after the crossing; clean from frame "
                            f"{'never' if since is None else since}, "
                            f"{'never' if rec is None else f'{rec} frames'} after the release"))
    return rows


# Rows (at "quick" size) that fail what they must hold at the current defaults, with what we measured
# (issue 12: the fast impacts and 2 x 4 large steps pass at the adaptive defaults and left this list);
# docs/LIMITS.md has the settings where they pass. The tests run them as non-strict xfails.
KNOWN_FAILURES: dict[str, str] = {
    "total_compression": "the gaps stall near 4e-4 of rest at 8 x 4: the strips thin instead (any min_area_fraction); "
                         "more substeps alone fall short (40: 1.004e-4) or leave the strips wobbling (56, 64); "
                         "32 substeps x 8 iterations pass",
    "mass_ratio_1000_heavy_top": "heavy boxes on 1000x lighter ones: at the defaults (contact_mass_ratio 10, collider_friction 0.5) "
                                 "nothing intersects and the order is kept, but the stack still moves at 0.07 m/s after 90 frames "
                                 "(the rest bound is 0.05); without the collider friction it comes to rest (0.005 m/s)",
    "3d_total_compression": "the target is reached (9.1e-5 of rest) but with min_area_fraction 1e-5 air tets invert and "
                            "sheets touch in frames 24-54 (8 inverted tets, 90 intersecting pairs over the run); at 5e-5: "
                            "1 inverted tet, no intersection; at 1e-4 it passes; 32 substeps or 32 iterations do not fix it; "
                            "at the adaptive defaults (issue 12) 3 inverted tets, no intersection, 7 frames still inverted "
                            "at max_substeps",
}

# The setting at which each known failure passes what it must hold (at "quick" size, measured; the tests
# run each). Failures not listed here have no passing setting yet (docs/LIMITS.md says what was tried).
PASSING_SETTINGS: dict[str, dict] = {
    "total_compression": {"substeps": 32, "iterations": 8},
    "mass_ratio_1000_heavy_top": {"collider_friction": 0.0},
    "3d_total_compression": {"min_area_fraction": 1e-4},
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
    import airmesh_warp.tools.hard_cases as me

    rows = []
    original = me.simulate
    for overrides in grid:
        def patched(scene, o, *args, _extra=overrides, **kw):
            return original(scene, {**o, **_extra}, *args, **kw)

        me.simulate = patched
        try:
            for row in CASES[case](device, size):
                row["settings"] = " ".join(f"{k}={v}" for k, v in overrides.items())
                rows.append(row)
        finally:
            me.simulate = original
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


def format_rows(rows: list[dict]) -> str:
    """A plain text table of the common columns plus ok and detail."""
    cols = list(COLUMNS) + ["substeps_mean", "retries", "unresolved", "ok", "detail"]

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3g}"
        return "-" if v is None else str(v)

    table = [[fmt(r.get(c)) for c in cols] for r in rows]
    widths = [max(len(c), *(len(t[i]) for t in table)) if table else len(c) for i, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(t, widths)) for t in table]
    return "\n".join(lines)


if __name__ == "__main__":  # python -m airmesh_warp.tools.hard_cases [full] [case ...]
    import sys

    wp.config.log_level = wp.LOG_WARNING
    args = sys.argv[1:]
    size = "full" if args and args[0] == "full" else "quick"
    names = [a for a in args if a in CASES] or list(CASES)
    for name in names:
        t0 = time.perf_counter()
        print(format_rows(CASES[name]("cpu", size)), flush=True)
        print(f"# {name}: {time.perf_counter() - t0:.1f} s", flush=True)
