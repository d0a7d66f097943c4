"""A benchmark suite: what ``airmesh bench NAME`` runs (bench.py), defined by bench_suites.py and hard_cases.py."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass
class Suite:
    """One benchmark.

    Args:
        name: what ``airmesh bench NAME`` calls it.
        description: one line for ``--list``.
        run: ``run(device, quick) -> rows``; ``device`` is a Warp device name ("cpu", "cuda:0"), ``quick`` asks
            for a shorter version; each row is a flat dict of numbers, strings, bools or None.
        columns: the columns of the printed table (default: every key of the rows).
        settings: ``settings(quick) -> dict``: everything the suite fixed (scenes, frames, grids), for the files.
        report: ``report(rows) -> lines`` printed after the table (conclusions, such as suggested defaults).
        plot: ``plot(rows, out_dir) -> paths`` of the PNG charts it wrote (matplotlib is imported by the caller).
    """

    name: str
    description: str
    run: Callable[[str, bool], list[dict]]
    columns: tuple[str, ...] = ()
    settings: Callable[[bool], dict] | None = None
    report: Callable[[list[dict]], list[str]] | None = None
    plot: Callable[[list[dict], str], list[str]] | None = None
