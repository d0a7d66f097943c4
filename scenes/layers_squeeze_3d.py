"""A stack of square cloth sheets, pinned along their borders like drum skins, pressed by a plate until
the gaps under it total at most ``compress_ratio`` of their rest height, held, released: the sheets keep
their order and spring back.

The air is layered over one grid: from the floor's top face through every sheet, and from the top sheet
to the plate's bottom face (a centred part of the grid, whose outer band of width ``plate_round`` curves up
so that the sheets wrap a rounded edge: a sharp box edge folds a 32-res sheet over one cell, and the
thin air between the folded sheets then inverts). As in stack_compress_2d, a frame hook measures
the gaps under the plate and plans its next frame: it presses, slowing down as the gaps close (a plate
moving more than the remaining gap in one frame would crush the air against the fixed floor), holds,
and withdraws.
"""

from __future__ import annotations

import numpy as np

from airmesh_warp.batch_hooks import BatchedHook
from airmesh_warp.builder import SceneBuilder
from airmesh_warp.shapes import box_surface, grid_triangles, match_vertices, radial_order, renumber, square_sheet
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from ._common import compress_ratio, layer_count, length, press_params, sheet_params

PARAMS = (
    layer_count(5, "sheets"),
    Param("resolution", 32, "", "vertices along each side of a sheet", low=4, high=1024),
    compress_ratio("plate"),
    length("width", 0.6, "side of the sheets (their borders are pinned)", low=0.01),
    length("gap", 0.005, "rest gap between sheets, below the first and above the last", low=1e-5),
    Param("plate_fraction", 0.4, "", "side of the plate as a fraction of the sheets' side", low=0.05, high=0.9),
    length("plate_round", 0.1, "width of the band along the plate's lower edges where its lower face curves up "
          "(a parabola rising half the band at an edge, 45 degrees there, the whole band at a corner); 0: a sharp box edge", low=0.0),
    *sheet_params(1e-5),
    *press_params("plate", wait=0.05, press_speed=0.05, hold=0.3, release_speed=0.2, press_speed_is="top speed"),
)


class Plate(BatchedHook):
    """Presses until the measured gaps under the plate close to ``compress_ratio``, holds, withdraws.

    ``motion(t)`` interpolates between the offsets planned at the last two frame ends; the hook
    (``__call__``, after each frame) measures and plans the next one; a batch's plates plan at once (``batched``).
    """

    def __init__(self, p, column, floor_y, bottom_y):
        self.p = p
        self.column = column  # the sheets' particles nearest the centre, bottom to top
        self.floor_y = floor_y
        self.bottom_y = bottom_y  # the plate's lower face at rest
        self.rest_gaps = bottom_y - floor_y
        self.target = p["compress_ratio"] * self.rest_gaps
        self.phase = "wait"
        self.t0, self.y0, self.t1, self.y1 = 0.0, 0.0, 1.0, 0.0  # offset: y0 at t0 to y1 at t1
        self.hold_until = None
        self.min_gaps = float("inf")
        self.min_single_gap = float("inf")
        self.recovered = 1.0

    def offset(self, t: float) -> float:
        u = min(max((t - self.t0) / (self.t1 - self.t0), 0.0), 1.0)
        return self.y0 + u * (self.y1 - self.y0)

    def motion(self, t: float):
        return (0.0, self.offset(t), 0.0), 0.0

    def gaps(self, x: np.ndarray) -> np.ndarray:
        """The gaps of the centre column: floor to first sheet, ..., last sheet to the plate."""
        ys = np.concatenate([[self.floor_y], x[self.column, 1], [self.bottom_y + self.offset(self.now)]])
        return np.diff(ys)

    def report(self) -> dict:
        """min_gaps_ratio: the smallest total of the gaps under the plate over their rest total;
        recovered: the sheets' heights at the centre over their rest heights, after the last frame."""
        return {"phase": self.phase, "min_gaps_ratio": self.min_gaps / self.rest_gaps, "recovered": self.recovered}

    def __call__(self, sim) -> None:
        p = self.p
        self.now = t = sim.state.time
        y = self.offset(t)
        dt = 1.0 / p["fps"]
        gaps = self.gaps(sim.positions())
        total = float(gaps.sum())
        if self.phase in ("press", "hold"):
            self.min_gaps = min(self.min_gaps, total)
            self.min_single_gap = min(self.min_single_gap, float(gaps.min()))
        if self.phase == "wait" and t >= p["wait_time"]:
            self.phase = "press"
        if self.phase == "press" and total <= self.target:
            self.phase, self.hold_until = "hold", t + p["hold_time"]
        elif self.phase == "hold" and t >= self.hold_until:
            self.phase = "release"
        elif self.phase == "release" and y >= 0.0:
            self.phase = "done"
        heights = np.cumsum(gaps[:-1])
        self.recovered = float(np.min(heights / (self.p["gap"] * np.arange(1, len(heights) + 1))))
        step = 0.0
        if self.phase == "press":
            # at most the top speed, and never more than half of what is left above half the target
            step = -min(p["press_speed"] * dt, max(0.0, 0.5 * (total - 0.5 * self.target)))
        elif self.phase == "release":
            step = min(p["release_speed"] * dt, -y)
        self.t0, self.y0, self.t1, self.y1 = t, y, t + dt, y + step

    @classmethod
    def batched(cls, hooks, reps):
        """The hooks of a batch's plates in numpy passes over the plates of as many sheets: ``__call__``'s float64
        arithmetic row by row (a row's sums are numpy's of that row), where every plan holds Python floats."""
        if cls.__call__ is not Plate.__call__:
            return None
        by_count: dict = {}
        for hook, rep in zip(hooks, reps):
            by_count.setdefault(len(hook.column), []).append((hook, rep))
        groups = [_PlatePlans([h for h, _ in members], [r for _, r in members]) for members in by_count.values()]
        clock = reps[0]

        def run(x: np.ndarray) -> None:
            t = clock.state.time
            for group in groups:
                if not group.run(t, x):
                    for hook, rep in zip(group.hooks, group.reps):
                        hook(rep)

        return run


_PLAN = ("t0", "y0", "t1", "y1", "min_gaps", "min_single_gap", "recovered")
_PHASES = ("wait", "press", "hold", "release", "done")


class _PlatePlans:
    """Plate.__call__ for plates whose columns have as many sheets: gather, plan in float64 arrays, scatter back.
    Python's min(a, b) and max(a, b) are written as the comparisons they make (b if b < a else a), so that -0.0
    and NaN come out as they do."""

    def __init__(self, hooks: list, reps: list):
        self.hooks, self.reps = hooks, reps
        self.column = np.array([rep.span.particles[0] for rep in reps])[:, None] + np.array([h.column for h in hooks])
        keys = ("wait_time", "hold_time", "press_speed", "release_speed", "fps", "gap")
        self.usable = all(type(v) is float for h in hooks for v in (h.floor_y, h.bottom_y, h.target, *(h.p[k] for k in keys)))
        c = {k: np.array([h.p[k] for h in hooks], np.float64) for k in keys}
        c["dt"] = np.array([1.0 / h.p["fps"] for h in hooks])
        c["floor_y"], c["bottom_y"], c["target"] = (np.array([getattr(h, k) for h in hooks], np.float64) for k in ("floor_y", "bottom_y", "target"))
        self.c = c

    def run(self, t, x: np.ndarray) -> bool:
        hooks, c = self.hooks, self.c
        if not self.usable or type(t) is not float:
            return False
        plan = {k: [getattr(h, k) for h in hooks] for k in _PLAN}
        phases, hold_until = [h.phase for h in hooks], [h.hold_until for h in hooks]
        if (any(set(map(type, v)) != {float} for v in plan.values()) or not set(phases) <= set(_PHASES)
                or not set(map(type, hold_until)) <= {float, type(None)}):
            return False
        v = {k: np.array(values, np.float64) for k, values in plan.items()}
        phase = np.array([_PHASES.index(ph) for ph in phases])
        held = np.array([np.nan if h is None else h for h in hold_until], np.float64)
        if ((phase == 2) & np.isnan(held)).any() or (v["t1"] == v["t0"]).any():
            return False  # where __call__ raises: holding without a hold's end (t >= None), offset's division by 0
        # offset(t): u = min(max((t - t0) / (t1 - t0), 0.0), 1.0), y0 + u * (y1 - y0)
        u = (t - v["t0"]) / (v["t1"] - v["t0"])
        u = np.where(0.0 > u, 0.0, u)
        u = np.where(1.0 < u, 1.0, u)
        y = v["y0"] + u * (v["y1"] - v["y0"])
        ys = np.concatenate([c["floor_y"][:, None], x[self.column, 1].astype(np.float64), (c["bottom_y"] + y)[:, None]], axis=1)
        gaps = ys[:, 1:] - ys[:, :-1]
        total = gaps.sum(axis=1)
        measured = (phase == 1) | (phase == 2)
        v["min_gaps"] = np.where(measured & (total < v["min_gaps"]), total, v["min_gaps"])
        least = gaps.min(axis=1)
        v["min_single_gap"] = np.where(measured & (least < v["min_single_gap"]), least, v["min_single_gap"])
        phase = np.where((phase == 0) & (t >= c["wait_time"]), 1, phase)
        holds = (phase == 1) & (total <= c["target"])
        releases = ~holds & (phase == 2) & (t >= held)
        dones = ~holds & ~releases & (phase == 3) & (y >= 0.0)
        held = np.where(holds, t + c["hold_time"], held)
        phase = np.select([holds, releases, dones], [2, 3, 4], phase)
        heights = np.cumsum(gaps[:, :-1], axis=1)
        v["recovered"] = np.min(heights / (c["gap"][:, None] * np.arange(1, heights.shape[1] + 1)), axis=1)
        # press: -min(press_speed * dt, max(0.0, 0.5 * (total - 0.5 * target))); release: min(release_speed * dt, -y)
        left = 0.5 * (total - 0.5 * c["target"])
        left = np.where(left > 0.0, left, 0.0)
        top = c["press_speed"] * c["dt"]
        press_step = -np.where(left < top, left, top)
        back = c["release_speed"] * c["dt"]
        release_step = np.where(-y < back, -y, back)
        step = np.select([phase == 1, phase == 3], [press_step, release_step], 0.0)
        v["t0"], v["y0"], v["t1"], v["y1"] = np.full(len(hooks), t), y, t + c["dt"], y + step
        out = {k: a.tolist() for k, a in v.items()}
        phases, held = phase.tolist(), held.tolist()
        for k, hook in enumerate(hooks):
            hook.now = t
            for name in _PLAN:
                setattr(hook, name, out[name][k])
            hook.phase, hook.hold_until = _PHASES[phases[k]], None if held[k] != held[k] else held[k]
        return True


def build(p) -> SceneBuilder:
    b = SceneBuilder("layers_squeeze_3d", dimension=3)
    n, res, w, g = p["layers"], p["resolution"], p["width"], p["gap"]
    flat, grid_tris = square_sheet((0.0, 0.0, 0.0), w, res)
    order = radial_order(flat, res)
    tris = renumber(flat, grid_tris, order)[1]
    cell = w / (res - 1)

    # the floor: a box whose top face (y = 0) is the sheets' grid, its vertices first, in the sheets' order
    floor_pts, floor_tris = box_surface((0.0, -0.05 * w, 0.0), (w, 0.1 * w, w), (res - 1, 1, res - 1))
    top = match_vertices(floor_pts, flat, 1e-6 * w)[order]
    rest = np.setdiff1d(np.arange(len(floor_pts)), top)
    floor = b.add_surface_collider("floor", *renumber(floor_pts, floor_tris, np.concatenate([top, rest])))
    layers = [floor.start + np.arange(res * res)]

    i, j = np.divmod(np.arange(res * res), res)
    border = (i == 0) | (j == 0) | (i == res - 1) | (j == res - 1)
    for k in range(n):
        pts = flat[order] + np.array([0.0, (k + 1) * g, 0.0])
        sheet = b.add_sheet(f"sheet_{k}", pts, tris, p["density"], p["stretch_compliance"], p["bend_compliance"],
                            pinned=np.nonzero(border[order])[0])
        layers.append(sheet.indices)
    b.add_air_layers(layers, tris)
    # each vertex on its side of the sheet below, not above its grid twin: pressed sheets slide along each
    # other over the plate's rounded band, and a vertex a few nanometres above the sheet below may sit
    # below its twin (the column test flagged such vertices at resolution 32, docs/LIMITS.md)
    b.add_layer_check("sheets", layers[1:], kind="sheets", triangles=tris)

    # the plate: its lower face is the centred m x m part of the grid, one gap above the top sheet
    m = int(round(p["plate_fraction"] * (res - 1))) + 1
    m += (res - m) % 2  # centred: as many grid lines either side
    lo = (res - m) // 2
    sub = (lo + np.arange(m))[:, None] * res + (lo + np.arange(m))[None, :]
    sub = sub.ravel()  # grid ids of the part, in its own (i, j) order
    plate_w = (m - 1) * cell
    bottom_y = (n + 1) * g
    band = min(p["plate_round"], 0.5 * plate_w)
    plate_h = 0.1 * w + band  # the rounded corners rise by up to band: keep the plate's top above them
    plate_pts, plate_tris = box_surface((0.0, bottom_y + 0.5 * plate_h, 0.0), (plate_w, plate_h, plate_w), (m - 1, 1, m - 1))
    face = match_vertices(plate_pts, flat[sub] + np.array([0.0, bottom_y, 0.0]), 1e-6 * w)
    if band > 0.0:
        # round the lower edges: beyond the flat middle the face rises as d^2 / (2 band), d the distance
        # past the flat part along x and z (corners take both), so a 32-res sheet wrapping the edge bends
        # over several cells rather than folding over one
        fx = plate_pts[face]
        d = np.maximum(np.abs(fx[:, [0, 2]]) - (0.5 * plate_w - band), 0.0)
        plate_pts[face, 1] += (d ** 2).sum(1) / (2.0 * band)
    others = np.setdiff1d(np.arange(len(plate_pts)), face)
    plate_ids = np.concatenate([face, others])
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    plate = Plate(p, None, 0.0, bottom_y)
    col = b.add_surface_collider("plate", *renumber(plate_pts, plate_tris, plate_ids), motion=plate.motion,
                                 pivot=(0.0, bottom_y + 0.5 * plate_h, 0.0))
    b.add_air_layers([layers[-1][rank[sub]], col.start + np.arange(m * m)], grid_triangles(m, m))
    plate.column = np.array([ids[0] for ids in layers[1:]])  # local id 0: the vertex nearest the centre
    b.frame_hooks.append(plate)
    b.plate = plate
    return b


SCENE = SceneDef(
    name="layers_squeeze_3d",
    dimension=3,
    summary="pinned cloth sheets pressed flat by a plate, held, released: order kept, layers spring back",
    params=PARAMS,
    build=build,
    solver_defaults={"air_friction": 0.0, "frames": 150, "gravity": 0.0, "damping": 2.0, "substeps": 8, "iterations": 8,
                     "remesh_interval": 0, "quality_floor": 0.0, "min_area_fraction": 0.002,
                     # the pressed stack needs more sweeps than the 2D strips: 4 + 4 left a few tets
                     # inverted at the plate's edge (measured at resolution 8 and 12)
                     "air_passes": 12},
)
