"""Warp kernels and the ``@wp.func`` formulas they share (installed as ``airmesh_warp.kernels``)."""
