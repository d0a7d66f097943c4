"""The plans of stack_compress_2d's pistons held in arrays, one row a piston, so that a batch's hooks plan all
of its pistons in one numpy pass and its transforms read their plans without a Python loop over the replicas.

A piston's plan (phase, t0, y0, speed, hold_until, min_gaps, now) is read and written as attributes
(``PlanField``), the values Python floats or np.float32 scalars (what a plan of measured float32 gaps holds),
or None; a row holds its values in float64 (a float32 is exact there) with the kind of each. A value of any
other type is kept as it is, and the batched passes then leave that batch to the pistons one by one.
"""

from __future__ import annotations

import numpy as np

PHASES = ("wait", "press", "hold", "release", "done")
FIELDS = ("t0", "y0", "speed", "hold_until", "min_gaps", "now")
F32 = np.float32
FLOAT, SINGLE, NONE, UNSET = 0, 1, 2, 3  # the kinds of a row's value: Python float, np.float32, None, not set yet
_PHASE_CODES = {name: k for k, name in enumerate(PHASES)}
FIELD_INDEX = {name: k for k, name in enumerate(FIELDS)}
T0, Y0, SPEED, HOLD_UNTIL, MIN_GAPS, NOW = range(len(FIELDS))


class PistonPlans:
    """Rows of piston plans: ``values[FIELD_INDEX[field], row]`` (float64), ``kinds[...]`` (FLOAT, SINGLE, NONE, UNSET),
    ``phase[row]`` (index into PHASES), and ``other[(field, row)]``: a value of another type, kept as given (None while
    there is none). Few Python objects (a piston has one of its own until a batch joins it): a batch's build
    makes one per replica, and each tracked object adds to the collector's work."""

    __slots__ = ("values", "kinds", "phase", "other")
    moves = 0  # how often pistons were moved to other rows (joined): the motions' cached rows are stale then

    def __init__(self, rows: int):
        self.values = np.zeros((len(FIELDS), rows))
        self.kinds = np.full((len(FIELDS), rows), UNSET, np.int8)
        self.phase = np.zeros(rows, np.int64)
        self.other: dict | None = None

    def get(self, field: str, row: int):
        other = self.other
        if other and (field, row) in other:
            return other[field, row]
        i = FIELD_INDEX[field]
        kind = self.kinds[i, row]
        if kind == FLOAT:
            return float(self.values[i, row])
        if kind == SINGLE:
            return F32(self.values[i, row])
        if kind == NONE:
            return None
        raise AttributeError(field)

    def set(self, field: str, row: int, value) -> None:
        kind, i = type(value), FIELD_INDEX[field]
        if kind is float or kind is F32 or value is None:
            self.values[i, row] = 0.0 if value is None else value
            self.kinds[i, row] = NONE if value is None else SINGLE if kind is F32 else FLOAT
            if self.other:
                self.other.pop((field, row), None)
        else:
            self.other = {} if self.other is None else self.other
            self.other[field, row] = value

    def get_phase(self, row: int) -> str:
        other = self.other
        return other["phase", row] if other and ("phase", row) in other else PHASES[self.phase[row]]

    def set_phase(self, row: int, phase: str) -> None:
        if phase in _PHASE_CODES:
            self.phase[row] = _PHASE_CODES[phase]
            if self.other:
                self.other.pop(("phase", row), None)
        else:
            self.other = {} if self.other is None else self.other
            self.other["phase", row] = phase

    def plain(self, fields=FIELDS + ("phase",)) -> bool:
        """Whether the rows hold only floats, float32s and None in ``fields`` (the batched passes' types)."""
        return not self.other or not any(f in fields for f, _ in self.other)

    @classmethod
    def joined(cls, pistons: list) -> "PistonPlans":
        """One set of rows for ``pistons``, their plans copied into it (row k: pistons[k]), each piston moved to its row."""
        plans = cls(len(pistons))
        for k, piston in enumerate(pistons):
            own, row = piston.plans, piston.row
            plans.values[:, k], plans.kinds[:, k], plans.phase[k] = own.values[:, row], own.kinds[:, row], own.phase[row]
            for (f, r), value in (own.other or {}).items():
                if r == row:
                    plans.other = {} if plans.other is None else plans.other
                    plans.other[f, k] = value
            piston.plans, piston.row = plans, k
        PistonPlans.moves += 1
        return plans


class PlanField:
    """A piston's plan value, in its row of ``piston.plans``."""

    def __set_name__(self, owner, name: str) -> None:
        self.name = name

    def __get__(self, piston, owner=None):
        return self if piston is None else piston.plans.get(self.name, piston.row)

    def __set__(self, piston, value) -> None:
        piston.plans.set(self.name, piston.row, value)


class PhaseField:
    def __get__(self, piston, owner=None):
        return self if piston is None else piston.plans.get_phase(piston.row)

    def __set__(self, piston, value: str) -> None:
        piston.plans.set_phase(piston.row, value)


class BatchedPlans:
    """``Piston._plan`` of a batch's pistons in one numpy pass over their rows: the same floats and kinds. Each
    float32 operation of the scalar code is one here, on float32 arrays; a Python float meeting a float32 is cast to
    float32 first, as NumPy >= 2 does (in comparisons too). The pistons' parameters and geometry are read once
    (a run does not change them)."""

    def __init__(self, pistons: list, float32_stays: bool):
        keys = ("wait_time", "press_speed", "hold_time", "release_speed", "fps", "compress_ratio")
        self.usable = float32_stays and all(type(v) is float for h in pistons
                                            for v in (h.rest_bottom, h.floor_y, h.rest_gaps, *(h.p[k] for k in keys)))
        self.const = {k: np.array([h.p[k] for h in pistons], np.float64) for k in keys}
        self.target = np.array([h.p["compress_ratio"] * h.rest_gaps for h in pistons])  # as _plan computes it
        self.rest_bottom = np.array([h.rest_bottom for h in pistons], np.float64)
        self.floor_y = np.array([h.floor_y for h in pistons], np.float64)
        self.plans = PistonPlans.joined(pistons)

    def _replayable(self, t) -> bool:
        p, kinds = self.plans, self.plans.kinds
        if not self.usable or type(t) is not float or not p.plain():
            return False
        if (kinds[T0] != FLOAT).any() or (kinds[Y0] > SINGLE).any() or (kinds[SPEED] > SINGLE).any():
            return False
        if (kinds[MIN_GAPS] > SINGLE).any() or ((kinds[HOLD_UNTIL] != FLOAT) & (kinds[HOLD_UNTIL] != NONE)).any():
            return False
        if ((p.phase == 2) & (kinds[HOLD_UNTIL] != FLOAT)).any():
            return False  # holding without a hold's end: _plan's t >= None raises
        # min_gaps: the start's inf, or a measured float32 gap total
        return bool(np.all((kinds[MIN_GAPS] == SINGLE) | (p.values[MIN_GAPS] == np.inf)))

    def run(self, t: float, strips: np.ndarray) -> bool:
        """The plans after the frame that ended at time t [s], ``strips`` (float32) the middle columns' strip
        thicknesses; False (nothing done) where a plan holds values of other types: then each plans on its own."""
        if not self._replayable(t):
            return False
        p, c = self.plans, self.const
        values, kinds = p.values, p.kinds
        phase, t0, y0, speed = p.phase, values[T0], values[Y0], values[SPEED]
        y0_32, speed_32 = kinds[Y0] == SINGLE, kinds[SPEED] == SINGLE

        # y = offset(t) = y0 + speed * (t - t0): float32 from the first float32 operand on
        d = t - t0
        y_32 = y0_32 | speed_32
        y32 = y0.astype(F32) + np.where(speed_32, speed.astype(F32) * d.astype(F32), (speed * d).astype(F32))
        y = np.where(y_32, y32.astype(np.float64), y0 + speed * d)
        # gaps = rest_bottom + y - floor_y - strips (gap_total at now = t): float32, as the strips are
        a32 = (self.rest_bottom.astype(F32) + y32) - self.floor_y.astype(F32)
        gaps = np.where(y_32, a32, ((self.rest_bottom + y) - self.floor_y).astype(F32)) - strips

        wait, press, hold, release = (phase == k for k in range(4))
        lower = (press | hold) & (gaps < values[MIN_GAPS])  # min(min_gaps, gaps): the gaps where below
        starts = wait & (t >= c["wait_time"])
        holds = press & (gaps <= self.target.astype(F32))
        presses = press & ~holds
        releases = hold & (t >= values[HOLD_UNTIL])
        dones = release & (y >= 0.0)
        # pressing on: speed = -min(press_speed, 0.5 * left * fps), left = gaps - 0.5 * target, all float32
        q = (F32(0.5) * (gaps - (0.5 * self.target).astype(F32))) * c["fps"].astype(F32)
        slower = presses & (q < c["press_speed"].astype(F32))
        new = starts | holds | presses | releases | dones

        values[MIN_GAPS, lower], kinds[MIN_GAPS, lower] = gaps[lower], SINGLE
        phase[starts], phase[holds], phase[releases], phase[dones] = 1, 2, 3, 4
        t0[new] = t
        y0[new], kinds[Y0, new] = y[new], np.where(y_32, SINGLE, FLOAT)[new]
        y0[dones], kinds[Y0, dones] = 0.0, FLOAT
        speed[starts], speed[holds], speed[releases], speed[dones] = -c["press_speed"][starts], 0.0, c["release_speed"][releases], 0.0
        speed[presses] = np.where(slower, -q.astype(np.float64), -c["press_speed"])[presses]
        kinds[SPEED, new] = np.where(slower, SINGLE, FLOAT)[new]
        values[HOLD_UNTIL, holds], kinds[HOLD_UNTIL, holds] = t + c["hold_time"][holds], FLOAT
        values[NOW], kinds[NOW] = t, FLOAT
        return True
