"""Warp initialised without noise, for the command line (the Python API leaves Warp's settings to the user).

Warp's native library prints "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver" with
``fprintf(stderr)`` while it initialises on a machine without a GPU, whatever ``wp.config`` says; the CLI
promises one ``error:`` line on stderr for bad input, so it initialises Warp with file descriptor 2
redirected and passes on whatever else was printed.
"""

from __future__ import annotations

import os
import sys
import tempfile

import warp as wp

# Lines of Warp's start-up that say only "no GPU here": dropped.
_NOISE = ("Could not find or load the NVIDIA CUDA driver",)


def init_warp_quietly() -> None:
    """``wp.init()`` with the banner and module-load lines off and without the no-CUDA-driver warning."""
    wp.config.log_level = wp.LOG_WARNING  # the start-up banner and module-load lines would land on stdout
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable fd 2 (an embedding without one): nothing to keep clean
        wp.init()
        return
    try:
        with tempfile.TemporaryFile() as capture:
            os.dup2(capture.fileno(), 2)
            try:
                wp.init()
            finally:
                os.dup2(saved, 2)
            capture.seek(0)
            text = capture.read().decode("utf-8", "replace")
    finally:
        os.close(saved)
    kept = [line for line in text.splitlines() if line.strip() and not any(n in line for n in _NOISE)]
    if kept:
        sys.stderr.write("\n".join(kept) + "\n")
