"""Thin elastic strips pinned at both ends, pressed flat by a piston, held, released.

The hard part is the squeeze: the piston goes down until the gaps under it total at most
``compress_ratio`` of their rest height, so the air triangles between layers are nearly flat, yet the
layers must keep their order and spring back once the piston withdraws.
"""

from __future__ import annotations

import numpy as np

from airmesh_warp.batch_hooks import BatchedHook
from airmesh_warp.builder import SceneBuilder
from airmesh_warp.motion import FLOAT32_STAYS, BatchedMotion
from airmesh_warp.params import Param
from airmesh_warp.scene import SceneDef

from ._common import compress_ratio, layer_count, length, press_params
from ._piston_plans import FLOAT, SINGLE, SPEED, T0, Y0, BatchedPlans, PhaseField, PistonPlans, PlanField

PARAMS = (
    layer_count(6, "strips", high=200),
    compress_ratio("piston"),
    Param("segments", 24, "", "segments along each strip", low=2, high=4096),
    length("width", 1.0, "inner width of the container", low=0.01),
    length("thickness", 0.01, "strip thickness", low=1e-5),
    length("gap", 0.015, "rest gap between strips (and below the first, above the last)", low=1e-5),
    length("piston_width", 0.4, "width of the piston", low=1e-3),
    Param("compliance", 2e-5, "m/N", "XPBD compliance of the strips' edges", low=0.0),
    Param("area_compliance", 0.0, "m^2/N", "XPBD compliance of the strips' areas (0: incompressible)", low=0.0),
    Param("density", 50.0, "kg/m^2", "strip density", low=1e-6),
    *press_params("piston", wait=0.1, press_speed=0.15, hold=0.5, release_speed=0.3),
)


class Piston(BatchedHook):
    """Presses until the measured gaps close to ``compress_ratio``, holds, withdraws to its start.

    Its motion is planned a frame ahead (``motion(t)`` is read for the substeps of the next frame) and
    re-planned after each frame from the measured gaps, through the builder's frame hook. The plan's values live in
    a row of ``plans`` (_piston_plans.py): a batch's pistons share one, which its hooks and motions read at once.
    """

    phase = PhaseField()
    t0, y0, speed, hold_until, min_gaps, now = PlanField(), PlanField(), PlanField(), PlanField(), PlanField(), PlanField()

    def __init__(self, p, layers, floor_y, rest_bottom):
        self.plans, self.row = PistonPlans(1), 0
        self.p = p
        self.layers = layers  # per layer: (bottom particle, top particle) of the middle column
        self.floor_y = floor_y
        self.rest_bottom = rest_bottom
        self.rest_gaps = (p["layers"] + 1) * p["gap"]
        self.phase = "wait"
        self.t0, self.y0, self.speed = 0.0, 0.0, 0.0  # offset(t) = y0 + speed * (t - t0)
        self.hold_until = None
        self.min_gaps = float("inf")
        self.motion = PistonMotion(self)

    def offset(self, t: float) -> float:
        return self.y0 + self.speed * (t - self.t0)

    def gap_total(self, x: np.ndarray) -> float:
        """Air height in the middle column: piston to floor minus the strips' own thicknesses."""
        return self._gaps(sum(x[top, 1] - x[bottom, 1] for bottom, top in self.layers))

    def _gaps(self, strips) -> float:
        piston = self.rest_bottom + self.offset(self.now)
        return piston - self.floor_y - strips

    def __call__(self, sim) -> None:
        self._plan(sim.state.time, lambda: self.gap_total(sim.positions()))

    @classmethod
    def batched(cls, hooks, reps):
        """The hooks of a batch's pistons: the strips' thicknesses of all middle columns with as many strips in one
        pass (the same float32 sums), then the plans of all (_piston_plans.BatchedPlans: the same floats as
        ``_plan``'s), or each piston's own where a plan holds values of other types."""
        if cls.__call__ is not Piston.__call__ or cls._plan is not Piston._plan or not all(h.layers for h in hooks):
            return None  # a subclass plans otherwise
        by_count: dict = {}
        for k, (hook, rep) in enumerate(zip(hooks, reps)):
            by_count.setdefault(len(hook.layers), []).append((k, hook, rep))
        groups = []
        for members in by_count.values():
            offsets = np.array([rep.span.particles[0] for _, _, rep in members])[:, None]
            bottoms = offsets + np.array([[b for b, _ in h.layers] for _, h, _ in members])
            tops = offsets + np.array([[t for _, t in h.layers] for _, h, _ in members])
            groups.append((np.array([k for k, _, _ in members]), bottoms, tops))
        plans = BatchedPlans(hooks, FLOAT32_STAYS)
        clock = reps[0]

        def run(x: np.ndarray) -> None:
            t = clock.state.time
            strips = np.empty(len(hooks), np.float32)
            for ids, bottoms, tops in groups:
                thickness = x[tops, 1] - x[bottoms, 1]
                total = 0 + thickness[:, 0]  # sum() from 0, strip by strip
                for k in range(1, thickness.shape[1]):
                    total = total + thickness[:, k]
                strips[ids] = total
            if not plans.run(t, strips):
                for hook, s in zip(hooks, strips):  # np.float32 each, as the sums above
                    hook._plan(t, lambda hook=hook, s=s: hook._gaps(s))

        return run

    def _plan(self, t: float, gaps_now) -> None:
        """The plan after the frame that ended at time t [s]; ``gaps_now()``: the gaps (gap_total) at t."""
        self.now = t
        y = self.offset(t)
        p = self.p
        if self.phase == "wait" and t >= p["wait_time"]:
            self.phase, self.t0, self.y0, self.speed = "press", t, y, -p["press_speed"]
        elif self.phase == "press":
            gaps = gaps_now()
            self.min_gaps = min(self.min_gaps, gaps)
            target = p["compress_ratio"] * self.rest_gaps
            if gaps <= target:
                self.phase, self.t0, self.y0, self.speed = "hold", t, y, 0.0
                self.hold_until = t + p["hold_time"]
            else:
                # Planned a frame ahead, a constant speed would overshoot by up to speed * frame time, far
                # beyond a small target: near it, cover at most half of what is left to (half) the target.
                left = gaps - 0.5 * target
                self.t0, self.y0 = t, y
                self.speed = -min(p["press_speed"], 0.5 * left * p["fps"])
        elif self.phase == "hold":
            self.min_gaps = min(self.min_gaps, gaps_now())
            if t >= self.hold_until:
                self.phase, self.t0, self.y0, self.speed = "release", t, y, p["release_speed"]
        elif self.phase == "release" and y >= 0.0:
            self.phase, self.t0, self.y0, self.speed = "done", t, 0.0, 0.0


# The plan's types that PistonMotion.placements replays: t0 is a frame's time; y0 and speed become float32
# once they come from measured gaps (float32 positions; with NumPy >= 2 the arithmetic stays float32).
_FLOAT = {float, np.float32} if FLOAT32_STAYS else {float}


class PistonMotion(BatchedMotion):
    """The piston's motion: its offset(t) clamped to <= 0, as min(0.0, offset), read from its current plan."""

    def __init__(self, piston):
        self.piston = piston

    def __call__(self, t: float):
        p = self.piston  # offset(t), inlined: a run calls this per substep
        y = p.y0 + p.speed * (t - p.t0)
        return (0.0, y if y < 0.0 else 0.0, 0.0), 0.0

    @classmethod
    def placements(cls, motions, pivots, times):
        plan = _shared_plan(motions) or _listed_plan(motions)
        if plan is None:
            return None
        t0, y0, speed, single_speed, single = plan  # float32 values are exact in float64
        f32 = np.float32
        d = times[:, None] - t0  # t - t0: both Python floats
        y = y0 + speed * d
        # where the plan holds a float32, the scalar arithmetic is float32 from that operation on
        product = np.where(single_speed, speed.astype(f32) * d.astype(f32), (speed * d).astype(f32))
        y_single = y0.astype(f32) + product
        y = np.where(single, y_single.astype(np.float64), y)
        pressed = y < 0.0
        out = np.broadcast_to(pivots + 0.0, (len(times),) + pivots.shape).copy()
        py = pivots[:, 1]
        out[..., 1] = np.where(pressed & single, (py.astype(f32) + y_single).astype(np.float64), py + np.where(pressed, y, 0.0))
        return out, np.zeros(y.shape)


_SHARED: dict = {}  # _shared_plan's last answer: the motions list, PistonPlans.moves then, the plans and rows


def _shared_plan(motions: list):
    """(t0, y0, speed, speed is float32, y0 or speed is float32) of pistons whose plans are rows of one PistonPlans
    (a batch's: BatchedPlans), read from its arrays; None where they are not, or hold values of other types."""
    cached = _SHARED.get("last")
    if cached is not None and cached[0] is motions and cached[1] == PistonPlans.moves:
        plans, rows = cached[2], cached[3]
    else:
        plans = motions[0].piston.plans
        if any(m.piston.plans is not plans for m in motions):
            return None
        plans, rows = plans, np.array([m.piston.row for m in motions])
        _SHARED["last"] = (motions, PistonPlans.moves, plans, rows)
    if not plans.plain(("t0", "y0", "speed")):
        return None
    kinds, values = plans.kinds, plans.values
    t0_kind, y0_kind, speed_kind = kinds[T0, rows], kinds[Y0, rows], kinds[SPEED, rows]
    if (t0_kind != FLOAT).any() or (y0_kind > (SINGLE if FLOAT32_STAYS else FLOAT)).any() or (speed_kind > (SINGLE if FLOAT32_STAYS else FLOAT)).any():
        return None
    single_speed = speed_kind == SINGLE
    return values[T0, rows], values[Y0, rows], values[SPEED, rows], single_speed, single_speed | (y0_kind == SINGLE)


def _listed_plan(motions: list):
    """_shared_plan's answer from each piston's attributes, one by one."""
    pistons = [m.piston for m in motions]
    t0, y0, speed = [p.t0 for p in pistons], [p.y0 for p in pistons], [p.speed for p in pistons]
    y0_types, speed_types = set(map(type, y0)), set(map(type, speed))
    if set(map(type, t0)) != {float} or not (y0_types | speed_types) <= _FLOAT:
        return None
    single_speed = np.array([type(v) is np.float32 for v in speed]) if np.float32 in speed_types else np.zeros(len(speed), bool)
    single = single_speed | (np.array([type(v) is np.float32 for v in y0]) if np.float32 in y0_types else False)
    return tuple(np.array(v, dtype=np.float64) for v in (t0, y0, speed)) + (single_speed, single)


def geometry(p) -> SceneBuilder:
    """The strips, the piston's collider and the container: what points of equal geometry share (build's first
    stage; no density, compliance or timing read here, so a batch runs it once for points that differ in those)."""
    b = SceneBuilder("stack_compress_2d")
    w, t, g, n, segs = p["width"], p["thickness"], p["gap"], p["layers"], p["segments"]
    clearance = 0.02 * w
    for k in range(n):
        y = g + t / 2 + k * (t + g)
        b.add_strip(f"layer_{k}", clearance, w - clearance, y, t, segs, compliance=0.0, area_compliance=0.0)
    start = n * (t + g) + g  # the piston's lower face starts one gap above the top layer
    x0 = (w - p["piston_width"]) / 2
    height = 0.1 * w
    corners = [(x0, start), (x0 + p["piston_width"], start), (x0 + p["piston_width"], start + height), (x0, start + height)]
    # the piston's face gets vertices at the strips' spacing, so the air between them stays regular
    b.add_collider("piston", corners, spacing=(w - 2 * clearance) / segs)
    b.set_container(0.0, 0.0, w, start + height + 0.05 * w, spacing=0.1 * w)
    return b


def dress(b: SceneBuilder, p) -> None:
    """A point's own parts (build's second stage): the strips' density and compliances, the piston's motion and hook."""
    t, g, n, segs = p["thickness"], p["gap"], p["layers"], p["segments"]
    b.set_density(p["density"])
    middle = []
    for strip in b.objects[:n]:
        b.set_compliance(strip.name, p["compliance"], p["area_compliance"])
        i = segs // 2  # bottom row runs left to right, the top row back: top of i is 2*(segs+1)-1-i
        middle.append((strip.start + i, strip.start + 2 * (segs + 1) - 1 - i))
    piston = Piston(p, middle, 0.0, n * (t + g) + g)
    b.set_motion("piston", piston.motion)
    b.frame_hooks.append(piston)


SCENE = SceneDef(
    name="stack_compress_2d",
    dimension=2,
    summary="elastic strips pressed flat by a piston, held, released: order kept, layers spring back",
    params=PARAMS,
    solver_defaults={"frames": 200, "gravity": 0.0, "damping": 2.0, "substeps": 10, "iterations": 4},
    geometry=geometry,
    dress=dress,
)
