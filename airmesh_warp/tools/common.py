"""What the tools share: the device a ``--device`` names, a progress bar, atomic writes."""

from __future__ import annotations

import os
import sys
import time

import warp as wp

from ..errors import InputError


def resolve_device(name: str | None):
    """The Warp device of a ``--device`` option (None: Warp's default); InputError naming the devices here."""
    if name is None:
        return wp.get_device()
    try:
        return wp.get_device(name)
    except Exception:
        raise InputError(f"--device '{name}' is not available here (devices: {', '.join(str(d) for d in wp.get_devices())})") from None


class Progress:
    """``done`` of ``total`` units (frames, points), with the time left, on stderr (a terminal only)."""

    def __init__(self, total: int, unit: str, enabled: bool):
        self.total, self.unit, self.enabled, self.t0 = total, unit, enabled and sys.stderr.isatty(), time.perf_counter()
        self.done = self.failed = 0

    def update(self, done: int, failed: int = 0) -> None:
        """Sets the counts so far."""
        self.done, self.failed = done, failed
        if not self.enabled or self.total == 0:
            return
        frac = done / self.total
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        fail = f", {failed} failed" if failed else ""
        sys.stderr.write(f"\r[{bar:<30}] {done}/{self.total} {self.unit}{fail}, {eta:6.1f} s left ")
        sys.stderr.flush()

    def note(self, text: str) -> None:
        """A line of what happens before the first unit (a long build), overwritten by the first update; the time
        left counts from here."""
        self.t0 = time.perf_counter()
        if self.enabled:
            sys.stderr.write(f"\r{text}")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def write_atomic(path: str, text: str, sync: bool = False) -> None:
    """Writes ``text`` to a temporary beside ``path`` and renames it into place (mode 0644); ``sync``: fsync first."""
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)
        if sync:
            f.flush()
            os.fsync(f.fileno())
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def log(text: str) -> None:
    """A progress line of a benchmark on stderr (its table goes to stdout)."""
    print(text, file=sys.stderr, flush=True)


def save_figure(fig, path: str, dpi: int = 110) -> str:
    """Lays out a matplotlib figure, writes it to ``path`` (a temporary renamed into place) and closes it."""
    import matplotlib.pyplot as plt  # optional (the viz extra): only the tools that draw need it

    fig.tight_layout()
    tmp = f"{path}.tmp{os.getpid()}.png"
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    os.replace(tmp, path)
    return path
