"""Geometry core: exact predicates, intersection checks, triangulation and tetrahedralization."""
