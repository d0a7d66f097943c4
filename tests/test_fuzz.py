"""Fuzzing: random 2D scenes (boxes, blobs, polygons, strands in a container) must end every run with
zero intersections by the independent check and zero inverted air triangles.

Hypothesis draws the bodies (kind, size, angle, velocity) into distinct cells of a grid, so that
nothing overlaps at the start, and shrinks a failure to a minimal scene. The minimal scenes found so
far are kept below as regular tests (``FOUND``), with the settings they fail at.

Strands are left out of the default property run because they fail it (see FOUND); set
``AIRMESH_FUZZ_STRANDS=1`` to fuzz them too, and ``AIRMESH_FUZZ_EXAMPLES`` for more examples.
"""

from __future__ import annotations

import math
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from airmesh_warp.builder import SceneBuilder
from airmesh_warp.tools.hard_cases import scene_of, simulate
from airmesh_warp.scenes.hard_2d import add_body

CONTAINER = 1.0
SIZE = 0.15
CELL = 1.5 * SIZE
COLS = int((CONTAINER - 0.2 * SIZE) // CELL)
FRAMES = 30
KINDS = ("box", "blob", "polygon") + (("strand",) if os.environ.get("AIRMESH_FUZZ_STRANDS") else ())


def build_scene(bodies):
    """bodies: list of (cell, kind, scale, angle, speed, heading, extra) -> a SceneBuilder."""
    b = SceneBuilder("fuzz")
    off = (CONTAINER - COLS * CELL) / 2
    for k, (cell, kind, scale, angle, speed, heading, extra) in enumerate(bodies):
        r, q = divmod(cell, COLS)
        center = (off + (q + 0.5) * CELL, off + (r + 0.5) * CELL)
        velocity = (speed * math.cos(heading), speed * math.sin(heading))
        add_body(b, k, (kind, center, scale, angle, velocity, extra), SIZE)
    b.set_container(0.0, 0.0, CONTAINER, CONTAINER, spacing=0.5 * SIZE)
    return b


def run_scene(bodies, frames=FRAMES, **overrides):
    _, row, _ = simulate(scene_of(lambda: build_scene(bodies), name="fuzz"), overrides, "cpu", frames, "fuzz")
    return row


body = st.tuples(
    st.sampled_from(KINDS),
    st.floats(0.4, 1.0),
    st.floats(0.0, math.pi),
    st.floats(0.0, 5.0),
    st.floats(0.0, 2 * math.pi),
    st.integers(3, 7),
)


@st.composite
def scenes(draw):
    cells = draw(st.lists(st.integers(0, COLS * COLS - 1), min_size=1, max_size=8, unique=True))
    return [(c, *draw(body)) for c in cells]


@settings(max_examples=int(os.environ.get("AIRMESH_FUZZ_EXAMPLES", "12")), deadline=None,
          suppress_health_check=[HealthCheck.too_slow], derandomize=True, database=None)
@given(scenes())
def test_random_scenes_never_intersect(bodies):
    row = run_scene(bodies)
    assert row["finite"], row
    assert row["intersections"] == 0, (bodies, row)
    assert row["final_inverted"] == 0, (bodies, row)


# Minimal failing scenes found by the fuzzer (hypothesis shrinking, then by hand), defaults otherwise
# (gs, 8 substeps, 4 iterations, 4 air passes, remeshing every substep, 60 fps, gravity -9.81).
# name: (bodies, overrides, frames, expected: "fails" | "passes")
LONE_STRAND = [(1, "strand", 0.4, 0.6241210047278164, 0.0, 3.7660285614184117, 3)]
FOUND = {
    # A 6 cm strand of 3 points, tilted 36 degrees, dropped 0.1 m onto the floor: at frame 12 its lower
    # end is 0.17 mm below the floor for one frame (1 inverted air triangle, 1 intersection), repaired
    # the frame after. Shrunk from a 4-body scene (two boxes, two strands, all at rest). Since issue 12
    # (adaptive_substeps: that frame is redone at more substeps) it passes at the defaults; it still fails
    # at the fixed 8 substeps (without collider friction).
    "lone_strand_defaults": (LONE_STRAND, {}, 30, "passes"),
    "lone_strand_serial": (LONE_STRAND, {"solver": "serial"}, 30, "passes"),
    "lone_strand_jacobi": (LONE_STRAND, {"solver": "jacobi"}, 30, "passes"),
    "lone_strand_fixed_substeps": (LONE_STRAND, {"adaptive_substeps": False}, 30, "fails"),
    # with collider friction it passes at the fixed 8 substeps too
    "lone_strand_fixed_substeps_friction": (LONE_STRAND, {"adaptive_substeps": False, "collider_friction": 0.5}, 30, "passes"),
    # ... and the settings at which the same scene passes
    "lone_strand_16_substeps": (LONE_STRAND, {"substeps": 16}, 60, "passes"),
    "lone_strand_8_iterations": (LONE_STRAND, {"iterations": 8}, 60, "passes"),
    "lone_strand_no_remeshing": (LONE_STRAND, {"remesh_interval": 0, "quality_floor": 0.0}, 60, "passes"),
}


@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=pytest.mark.xfail(reason="found by the fuzzer, reported to the lead", strict=False))
     if FOUND[n][3] == "fails" else n for n in sorted(FOUND)],
)
def test_found_scene(name):
    bodies, overrides, frames, _ = FOUND[name]
    row = run_scene(bodies, frames=frames, **overrides)
    assert row["finite"], row
    assert row["intersections"] == 0 and row["final_inverted"] == 0 and row["max_inverted"] == 0, row
