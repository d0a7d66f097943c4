"""Kept only so that code written against the old module path still imports: the 3D predicates are in
:mod:`airmesh_warp.geometry.predicates` (the one module of exact predicates). Import from there."""

from .predicates import insphere, insphere_exact, insphere_np, orient3d, orient3d_exact, orient3d_np  # noqa: F401
