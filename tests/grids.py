"""A small mesh shared by the 3D geometry tests (imported as ``grids``: pytest puts tests/ on the path)."""

import numpy as np


def grid_sheet(n, h=1.0):
    """An n x n vertex grid of spacing h in the plane y = 0 (vertex (i, j) at x = i h, z = j h), two triangles a cell."""
    x, z = np.meshgrid(np.arange(n) * h, np.arange(n) * h, indexing="ij")
    pts = np.stack([x.ravel(), np.zeros(n * n), z.ravel()], 1)
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            tris += [[a, a + n, a + 1], [a + 1, a + n, a + n + 1]]
    return pts, np.array(tris)
