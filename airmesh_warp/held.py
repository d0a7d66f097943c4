"""Cloth vertices held by a collider (a scene file's ``pin_to``): pinned vertices that move with a moving collider
instead of staying where they started in the world.

A rigid (scripted) collider carries them as particles of its own body (their place about its pivot); an animated
one (time-sampled points) carries each on its nearest triangle: the barycentric weights of its projection onto the
triangle's plane and its height over that plane along the unit normal, both taken at the start, so that the vertex
keeps its place on a triangle that moves and bends with the body. A fixed collider leaves them where they are,
as pinned vertices.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from .errors import InputError
from .kernels import distance3d as _kd


@dataclasses.dataclass
class Held:
    """Particles (global ids, inverse mass 0) that collider ``collider`` carries."""

    collider: str
    particles: np.ndarray


def embed_on_triangles(points: np.ndarray, triangles: np.ndarray, queries: np.ndarray):
    """(face, weights (m, 3), heights (m,)) of ``queries`` on their nearest triangles of the mesh: the face's
    plane holds the projection ``weights @ corners`` and the query lies ``height`` along the unit normal from it
    (right-handed in the triangle's order). Nearest by Warp's mesh query on the default device."""
    device = wp.get_device()
    mesh = wp.Mesh(points=wp.array(points.astype(np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(triangles.astype(np.int32).ravel(), dtype=wp.int32, device=device))
    q = wp.array(queries.astype(np.float32), dtype=wp.vec3, device=device)
    face = wp.empty(len(queries), dtype=wp.int32, device=device)
    wp.launch(_kd.nearest_face, dim=len(queries), inputs=[mesh.id, q, 1e30], outputs=[face], device=device)
    face = face.numpy().astype(np.int64)
    a, b, c = (points[triangles[face, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    height = np.einsum("ij,ij->i", queries - a, n)
    foot = queries - height[:, None] * n
    # the foot's barycentric weights: least squares on the two edges (exact, as the foot is in the plane)
    e = np.stack([b - a, c - a], axis=2)  # (m, 3, 2)
    st = np.linalg.solve(np.einsum("mij,mik->mjk", e, e), np.einsum("mij,mi->mj", e, foot - a)[..., None])[..., 0]
    weights = np.stack([1.0 - st[:, 0] - st[:, 1], st[:, 0], st[:, 1]], axis=1)
    return face, weights, height


def place_on_triangles(points: np.ndarray, triangles: np.ndarray, face, weights, height) -> np.ndarray:
    """The positions ``embed_on_triangles`` describes, on the mesh at ``points`` (the inverse of it)."""
    a, b, c = (points[triangles[face, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return weights[:, :1] * a + weights[:, 1:2] * b + weights[:, 2:] * c + height[:, None] * n


class _CarriedAnimation:
    """A collider's animation followed by the places of the vertices it carries: positions (count + m, 3)."""

    def __init__(self, animation, triangles, face, weights, height):
        self.animation, self.triangles, self.embedding = animation, triangles, (face, weights, height)

    def __call__(self, t: float) -> np.ndarray:
        x = np.asarray(self.animation(t), dtype=np.float64)
        return np.vstack([x, place_on_triangles(x, self.triangles, *self.embedding)])


def moving_parts(builder, x: np.ndarray) -> list[tuple]:
    """The builder's moving colliders for its KinematicSet, each with the particles it moves and their places
    about its pivot: (collider, particle ids, local positions). An animated collider that carries vertices is
    given in a copy whose animation also places them (its count theirs too: a body per vertex)."""
    held: dict[str, list[np.ndarray]] = {}
    for h in builder.held:
        held.setdefault(h.collider, []).append(h.particles)
    parts = []
    for c in builder.colliders:
        if c.motion is None and c.animation is None:
            continue
        carried = np.concatenate(held.get(c.name, [np.zeros(0, np.int64)])).astype(np.int64)
        ids = np.concatenate([c.indices, carried])
        if c.animation is None:
            parts.append((c, ids, x[ids] - np.asarray(c.pivot)))
            continue
        if len(carried):
            tris = np.asarray(c.faces, dtype=np.int64)
            embedding = embed_on_triangles(x[c.indices], tris, x[carried])
            c = dataclasses.replace(c, count=len(ids), animation=_CarriedAnimation(c.animation, tris, *embedding))
        parts.append((c, ids, np.zeros((len(ids), 3))))
    return parts


def check_held(builder, collider: str, particles: np.ndarray, what: str) -> None:
    """InputError unless ``collider`` is one of the builder's colliders and ``particles`` are pinned (mass 0) and
    carried by no other."""
    names = [c.name for c in builder.colliders]
    if collider not in names:
        raise InputError(f"{what}: pin_to '{collider}' is not a collider of the scene ({', '.join(names) or 'none'})")
    if len(particles) == 0:
        raise InputError(f"{what}: pin_to '{collider}' needs pinned vertices to carry")
    if np.any(builder.arrays()[2][particles] != 0.0):
        raise InputError(f"{what}: pin_to carries pinned vertices only (mass 0)")
    for h in builder.held:
        twice = np.intersect1d(h.particles, particles)
        if len(twice):
            raise InputError(f"{what}: particle {int(twice[0])} is carried by collider '{h.collider}' already")
