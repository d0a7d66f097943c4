"""The benchmark suites of ``airmesh bench`` (bench_accuracy.py, bench_scaling.py): speed against error, cost against
size, launch overhead.

- ``tiny``: a few settings of a small pile for a few frames (seconds on the CPU; the tests run it).
- ``pareto``: for each 2D scene, every solver x substeps x iterations of a grid: ms per frame against
  trajectory and constraint error (docs/ERROR.md), with the Pareto front marked.
- ``scaling``: ms per substep against the number of air triangles (a grid of small bodies in a big
  container), cost per element and achieved bytes per second against the device's memory bandwidth.
- ``launch_overhead``: the share of a frame that is launching kernels: graph against no graph.
"""

from __future__ import annotations

from .bench_accuracy import ACCURACY_COLUMNS, mark_fronts, suggest_defaults
from .bench_accuracy import SUITES as ACCURACY_SUITES
from .bench_scaling import AIR_TET_BYTES, BODY_GRID, SHEET_GRIDS, count_launches
from .bench_scaling import SUITES as COST_SUITES

SUITES = {**ACCURACY_SUITES, **COST_SUITES}
__all__ = ["ACCURACY_COLUMNS", "AIR_TET_BYTES", "BODY_GRID", "SHEET_GRIDS", "SUITES", "count_launches", "mark_fronts", "suggest_defaults"]
