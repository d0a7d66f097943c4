"""Tools built on the simulator core: the CLI, benchmarks, sweeps, the hard-case catalogue, previews.

The core (``airmesh_warp`` and ``airmesh_warp.geometry``) never imports from here."""
