"""The 3D hard cases (the ``3d_`` rows of the catalogue in hard_cases.py).

The independent check in 3D is the exact triangle-triangle test run by Simulation every frame
(FrameMetrics.intersections), with the inverted air tets (.inverted) and the vertices out of layer
order by the scene's layer checks (.order_violations). Quick sizes are small resolutions (8 or 9
vertices a side) so that each case runs in seconds on the CPU.
"""

from __future__ import annotations

import numpy as np

from .hard_runs import finish, frames_clean, frames_of, object_named, scene_named, drag_through, longest_run, release, simulate


def case_3d_total_compression(device, size="quick") -> list[dict]:
    """layers_squeeze_3d: pinned sheets pressed by a plate until the gaps under it total 1e-4 of their
    rest height (min_area_fraction 1e-5, below it), held, released.

    Must hold: the gaps reach the target, and in every frame zero intersections by the exact triangle
    check, zero inverted air tets and zero vertices out of layer order.
    """
    o = {"compress_ratio": 1e-4, "min_area_fraction": 1e-5}
    o.update({"layers": 3, "resolution": 8} if size == "quick" else {"layers": 5, "resolution": 16})
    values = scene_named("layers_squeeze_3d").resolve(o)
    rest_gaps = (values["layers"] + 1) * values["gap"]
    frames = int(values["fps"] * (values["wait_time"] + rest_gaps / values["press_speed"] + values["hold_time"]
                                  + rest_gaps / values["release_speed"])) + 60 + 30
    sim, row, _ = simulate("layers_squeeze_3d", o, device, frames, "3d_total_compression")
    plate = sim.frame_hooks[0]
    report = plate.report()
    ratio = float(report["min_gaps_ratio"])
    row["min_gap_ratio"] = ratio
    reached = ratio <= o["compress_ratio"] * 1.0001
    clean = frames_clean(sim)
    ok = reached and bool(clean.all())
    bad = np.nonzero(~clean)[0]
    ran = sim.values  # with the settings a sweep applied (settings_applied), which may change the size
    return [finish(row, ok, f"{ran['layers']} sheets at resolution {ran['resolution']}: min gaps {ratio:.4e} of rest "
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
        persist = longest_run(frames_of(sim, "inverted") > 0)
        rows.append(finish(row, ok, f"drop {speed:g} m/s ({speed / (sim.values['fps'] * sim.values['substeps']) / sim.values['gap']:.1f} "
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
    return [finish(row, ok, f"{layers} sheets at resolution {o['resolution']}: order violations {row['order_violations']}, "
                             f"frames with intersections {int(np.sum(frames_of(sim, 'intersections') > 0))}, "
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
            s0 = object_named(sim, "sheet_0")
            res = sim.values["resolution"]
            i, j = np.divmod(np.arange(s0.count), res)
            mid = lambda k: (k >= res // 3) & (k < res - res // 3)  # noqa: E731
            dragged = s0.start + np.nonzero(mid(i) & mid(j))[0]
            state["dragged"] = dragged
            state["w"] = drag_through(sim, dragged, depth * sim.values["gap"], hold)
            start = sim.measure(0, 0.0, 0.0)
            state["inverted_at_start"] = start.inverted
            state["intersections_at_start"] = sim.count_intersections()
            state["order_at_start"] = sim.count_order_violations()

        def on_frame(sim, hold=hold):
            release(sim, hold, state["w"])

        sim, row, _ = simulate("sheets_3d", o, device, frames, f"3d_entangled_hold_{hold}", setup, on_frame)
        clean = frames_clean(sim)[hold + 1:]  # frames after the release (frame hold + 1 on)
        rec = None
        if len(clean) and clean[-1]:
            last_bad = np.nonzero(~clean)[0]
            rec = int(last_bad[-1] + 2) if len(last_bad) else 1
        row["recovery_frames"] = rec
        every = frames_clean(sim)[1:]
        bad = np.nonzero(~every)[0]
        since = None if not every[-1] else (int(bad[-1]) + 2 if len(bad) else 1)  # frame from which on all is clean
        rows.append(finish(row, rec is not None,
                            f"{len(state['dragged'])} vertices dragged {depth:g} gaps up: inverted tets "
                            f"{state['inverted_at_start']}, intersecting pairs {state['intersections_at_start']}, vertices "
                            f"out of order {state['order_at_start']} after the crossing; clean from frame "
                            f"{'never' if since is None else since}, "
                            f"{'never' if rec is None else f'{rec} frames'} after the release"))
    return rows
