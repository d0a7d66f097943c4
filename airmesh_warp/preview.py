"""``--preview PATH.png``: a filmstrip of a run, a handful of frames side by side (needs matplotlib)."""

from __future__ import annotations

import os

import numpy as np

from .errors import InputError


class Filmstrip:
    """Keeps copies of ``panels`` evenly spaced frames and draws them: objects filled, colliders grey,
    air triangles outlined and colored by quality (2D)."""

    def __init__(self, path: str, frames: int, panels: int = 6):
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise InputError("--preview needs matplotlib: pip install 'airmesh-warp[viz]'") from None
        if not path.lower().endswith(".png"):
            raise InputError(f"--preview '{path}': the preview is a .png file")
        directory = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(directory) or not os.access(directory, os.W_OK):
            raise InputError(f"--preview '{path}': the directory is not writable")
        self.path = path
        self.wanted = sorted(set(int(round(k * frames / max(panels - 1, 1))) for k in range(panels)))
        self.shots: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []

    def offer(self, sim, metrics) -> None:
        if metrics.frame in self.wanted:
            self.shots.append((metrics.frame, sim.positions().copy(), sim.model.air.elements.copy(), sim.air_quality.numpy().copy()))

    def save(self, sim) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.collections import PolyCollection

        model = sim.model
        n = max(len(self.shots), 1)
        fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.4), squeeze=False)
        lo = model.rest_positions[:, :2].min(0)
        hi = model.rest_positions[:, :2].max(0)
        pad = 0.03 * (hi - lo).max()
        cmap = plt.get_cmap("viridis")
        for ax, (frame, x, tris, q) in zip(axes[0], self.shots):
            p = x[:, :2]
            air = PolyCollection(p[tris], facecolors=cmap(np.clip(q, 0, 1)), edgecolors="white", linewidths=0.3, alpha=0.55)
            ax.add_collection(air)
            for k, o in enumerate(model.objects):
                if o.faces is not None:
                    ax.add_collection(PolyCollection(p[o.start + o.faces], facecolors=f"C{k % 10}", edgecolors="none"))
                if o.curve is not None:
                    ax.plot(p[o.start + o.curve, 0], p[o.start + o.curve, 1], color=f"C{k % 10}", lw=1.5)
            for c in model.colliders:
                if c.faces is not None:
                    ax.add_collection(PolyCollection(p[c.start + c.faces], facecolors="0.35", edgecolors="none"))
                if c.curve is not None:
                    ax.plot(p[c.start + c.curve, 0], p[c.start + c.curve, 1], color="0.2", lw=1.0)
            ax.set_xlim(lo[0] - pad, hi[0] + pad)
            ax.set_ylim(lo[1] - pad, hi[1] + pad)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"frame {frame}  min q {q.min():.2f}", fontsize=9)
        fig.suptitle(f"{model.name}: air colored by quality (yellow = 1)", fontsize=10)
        fig.tight_layout()
        tmp = self.path + ".tmp.png"
        fig.savefig(tmp, dpi=110)
        plt.close(fig)
        os.replace(tmp, self.path)
