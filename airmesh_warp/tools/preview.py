"""``--preview PATH.png``: a filmstrip of a run, a handful of frames side by side (needs matplotlib)."""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from .common import save_figure


class Filmstrip:
    """Keeps copies of ``panels`` evenly spaced frames and draws them: objects filled, colliders grey,
    air triangles outlined and colored by quality (2D); shaded sheets and translucent colliders (3D)."""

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
        if sim.model.dimension == 3:
            self._save_3d(sim)
            return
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
                    line = np.append(c.curve, c.curve[0]) if c.closed else c.curve
                    ax.plot(p[c.start + line, 0], p[c.start + line, 1], color="0.2", lw=1.0)
            ax.set_xlim(lo[0] - pad, hi[0] + pad)
            ax.set_ylim(lo[1] - pad, hi[1] + pad)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"frame {frame}  min q {q.min():.2f}", fontsize=9)
        fig.suptitle(f"{model.name}: air colored by quality (yellow = 1)", fontsize=10)
        save_figure(fig, self.path, dpi=110)

    def _save_3d(self, sim) -> None:
        """3D: the sheets shaded by their normals' tilt (light from above), the colliders grey and
        translucent, seen obliquely with mplot3d (axes: x, z, y up)."""
        import matplotlib.pyplot as plt
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        model = sim.model
        n = max(len(self.shots), 1)
        fig = plt.figure(figsize=(3.4 * n, 3.6))
        everything = np.vstack([shot[1] for shot in self.shots]) if self.shots else model.rest_positions
        lo, hi = everything.min(0), everything.max(0)
        mid, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max()) or 1.0
        light = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
        for k, (frame, x, _, q) in enumerate(self.shots):
            ax = fig.add_subplot(1, n, k + 1, projection="3d")
            for c in model.colliders:
                tri = x[c.start + c.faces][:, :, [0, 2, 1]]
                ax.add_collection3d(Poly3DCollection(tri, facecolors=(0.45, 0.45, 0.48, 0.25), edgecolors="none"))
            for j, o in enumerate(model.objects):
                if o.faces is None:
                    continue
                tri = x[o.start + o.faces]
                nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
                nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
                shade = 0.35 + 0.65 * np.abs(nrm @ light)
                base = np.array(plt.get_cmap("tab10")(j % 10)[:3])
                ax.add_collection3d(Poly3DCollection(tri[:, :, [0, 2, 1]], facecolors=shade[:, None] * base, edgecolors="none"))
            ax.set_xlim(mid[0] - half, mid[0] + half)
            ax.set_ylim(mid[2] - half, mid[2] + half)
            ax.set_zlim(mid[1] - half, mid[1] + half)
            ax.view_init(elev=20, azim=-60)
            ax.set_axis_off()
            ax.set_title(f"frame {frame}  min q {q.min():.3f}", fontsize=9)
        fig.suptitle(f"{model.name}: sheets shaded, colliders grey", fontsize=10)
        save_figure(fig, self.path, dpi=100)
