"""Running and measuring the hard cases (hard_cases.py, hard_cases3d.py): one simulation per row, with
what each case judges (speed, energy, finiteness, frames clean) and the catalogue's table."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Callable

import numpy as np
import warp as wp

from ..errors import SimulationError
from ..scene import SceneDef
from ..scenes import BUILTIN
from ..scenes.hard_2d import SCENES
from ..scenes.hard_3d import SCENES as SCENES_3D
from ..simulation import Simulation

COLUMNS = ("case", "device", "frames", "max_inverted", "intersections", "max_speed", "energy_drift", "finite", "ms_per_frame")

# Solver settings applied on top of every case's own (settings_applied: the settings sweeps).
_EXTRA_SETTINGS: dict[str, Any] = {}


def scene_named(name: str) -> SceneDef:
    return BUILTIN[name] if name in BUILTIN else SCENES[name] if name in SCENES else SCENES_3D[name]


@contextmanager
def settings_applied(overrides: dict[str, Any]):
    """Inside, every scene that :func:`simulate` runs gets ``overrides`` on top of the case's own."""
    saved = dict(_EXTRA_SETTINGS)
    _EXTRA_SETTINGS.update(overrides)
    try:
        yield
    finally:
        _EXTRA_SETTINGS.clear()
        _EXTRA_SETTINGS.update(saved)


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
    scene_def = scene_named(scene) if isinstance(scene, str) else scene
    values = scene_def.resolve({"frames": frames, **overrides, **_EXTRA_SETTINGS})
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


def frames_of(sim: Simulation, key: str) -> np.ndarray:
    return np.array([getattr(m, key) for m in sim.history])


def longest_run(flags) -> int:
    """Length of the longest run of consecutive true values."""
    best = cur = 0
    for f in flags:
        cur = cur + 1 if f else 0
        best = max(best, cur)
    return best


def finish(row: dict, ok: bool, detail: str) -> dict:
    row["ok"] = bool(ok and row["finite"])
    row["detail"] = detail
    return row


def object_named(sim: Simulation, name: str):
    return next(o for o in sim.model.objects if o.name == name)


def drag_through(sim: Simulation, dragged: np.ndarray, lift: float, hold: int) -> np.ndarray:
    """Moves the ``dragged`` particles up by ``lift`` between two frames, ignoring the air, and holds them
    kinematically (inverse mass 0) while ``hold`` > 0; returns the inverse masses :func:`release` restores."""
    x = sim.positions()
    x[dragged, 1] += lift
    sim.state.x.assign(wp.array(x, dtype=wp.vec3, device="cpu"))
    sim.state_edited()
    inv_mass = sim.model.inv_mass.numpy().copy()
    if hold > 0:
        held = inv_mass.copy()
        held[dragged] = 0.0
        sim.model.inv_mass.assign(wp.array(held, dtype=wp.float32, device="cpu"))
    return inv_mass


def release(sim: Simulation, hold: int, inv_mass: np.ndarray) -> None:
    """At frame ``hold`` (> 0), lets the particles :func:`drag_through` held go."""
    if sim.frame == hold and hold > 0:
        sim.model.inv_mass.assign(wp.array(inv_mass, dtype=wp.float32, device="cpu"))


def scene_of(builder_fn: Callable, solver_defaults: dict | None = None, name: str | None = None) -> SceneDef:
    """Wraps a function returning a SceneBuilder as a SceneDef without parameters of its own."""
    return SceneDef(name or builder_fn.__name__, 2, "ad-hoc scene", (), lambda p: builder_fn(), solver_defaults or {})


def frames_clean(sim: Simulation) -> np.ndarray:
    """Per frame (0 included): no inverted air tet, no intersecting triangle pair, layers in order."""
    return np.array([m.inverted == 0 and m.intersections == 0 and m.order_violations == 0 for m in sim.history])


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
