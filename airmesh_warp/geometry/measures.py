"""Float64 measures of the air elements: the air constraint's value C, vectorized (no exactness claimed;
the exact signs are predicates.py's)."""

from __future__ import annotations

import numpy as np


def signed_double_areas(x: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """C = (p2 - p1) x (p3 - p1) per triangle: twice the signed area (the 2D air constraint's value)."""
    a, b, c = x[tris[:, 0]], x[tris[:, 1]], x[tris[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def signed_six_volumes(x: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """C = det[p2 - p1, p3 - p1, p4 - p1] per tetrahedron: six times the signed volume (the 3D air constraint)."""
    a = x[tets[:, 0]]
    return np.einsum("ij,ij->i", np.cross(x[tets[:, 1]] - a, x[tets[:, 2]] - a), x[tets[:, 3]] - a)


def air_values(x: np.ndarray, elements: np.ndarray) -> np.ndarray:
    """The air constraint's C per element: triangles (k, 3) or tetrahedra (k, 4)."""
    return signed_six_volumes(x, elements) if elements.shape[1] == 4 else signed_double_areas(x, elements)


def tet_qualities(x: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """kernels/geometry.py's ``tet_quality`` (paper eq. 4: 12/sqrt(2) V / l_rms^3, 1 for the regular tet, < 0
    inverted) per tetrahedron, in float64."""
    p = [x[tets[:, k]] for k in range(4)]
    squares = sum(((p[j] - p[i]) ** 2).sum(axis=1) for i in range(4) for j in range(i + 1, 4))
    l_rms = np.sqrt(squares / 6.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (12.0 / np.sqrt(2.0)) * signed_six_volumes(x, tets) / 6.0 / l_rms**3
    return np.where(squares > 0.0, q, 0.0)
