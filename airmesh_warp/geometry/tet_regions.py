"""Which tets of a tetrahedralization are air (:func:`air_region_tets`), a mesh's boundary faces and its report
(:func:`mesh_report`: orientation, face pairing, boundary)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .tets import _as_ids, _parity3, face_keys, nonpositive_tets, tet_faces


def air_region_tets(tets, n_particles: int, min_particle_vertices: int = 1, keep=None) -> np.ndarray:
    """Keeps only the tets where a collision can happen.

    Rule: vertex ids ``< n_particles`` are simulated particles (cloth, collider), ids ``>=
    n_particles`` are auxiliary region vertices (bounding-box or margin-shell corners, which do not
    move). A tet is kept iff it has at least ``min_particle_vertices`` particle vertices (default 1:
    drops tets spanned by corners only, which constrain nothing; 2 would also drop tets that only
    keep a single particle inside the box). ``keep`` (optional bool mask over tets) is and-ed in.
    Returns the kept tets, in their input order, as int32.
    """
    t = _as_ids(tets, 4, "tets")
    if not 0 <= min_particle_vertices <= 4:
        raise InputError(f"min_particle_vertices must be in 0..4, got {min_particle_vertices}")
    npart = (t < int(n_particles)).sum(axis=1)
    mask = npart >= min_particle_vertices
    if keep is not None:
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (len(t),):
            raise InputError("keep must be a bool mask with one entry per tet")
        mask &= keep
    return t[mask].astype(np.int32)


def boundary_faces(tets) -> np.ndarray:
    """Outward faces (m, 3) that belong to exactly one tet (tets assumed positive)."""
    f = tet_faces(tets)
    if len(f) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    k = face_keys(f)
    _, inv, cnt = np.unique(k, return_inverse=True, return_counts=True)
    return f[cnt[inv.reshape(-1)] == 1]


def mesh_report(points, tets) -> dict:
    """Validation of a tet mesh: a dict with

    * ``nonpositive``: ids of tets with exact orient3d <= 0,
    * ``overshared``: face keys shared by more than two tets,
    * ``same_orientation``: face keys of interior faces whose two tets induce the same orientation
      (they must induce opposite ones: the tets lie on both sides),
    * ``boundary_faces``: (m, 3) outward boundary faces,
    * ``ok``: all of the first three empty.
    """
    t = _as_ids(tets, 4, "tets")
    nonpos = nonpositive_tets(points, t)
    f = tet_faces(t)
    k = face_keys(f)
    par = _parity3(f)
    uk, inv, cnt = np.unique(k, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    over = uk[cnt > 2]
    par_sum = np.bincount(inv, weights=par, minlength=len(uk))
    same = uk[(cnt == 2) & (par_sum != 1)]
    bnd = f[cnt[inv] == 1]
    return {
        "nonpositive": nonpos,
        "overshared": over,
        "same_orientation": same,
        "boundary_faces": bnd,
        "ok": len(nonpos) == 0 and len(over) == 0 and len(same) == 0,
    }
