"""Issue 14, "Tried as a new user would": bad sizes, full disks, bad scene files, failing sweep points,
signals, stale temporaries and a quiet Warp. Each test is small and asserts no timing."""

import os
import subprocess
import sys

import pytest

from airmesh_warp.cli import main
from airmesh_warp.errors import InputError


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), lines
    return lines[0]


def cli(*argv, **kw):
    return subprocess.run([sys.executable, "-m", "airmesh_warp", *argv], capture_output=True, text=True, **kw)


# -- 10: Warp kept quiet by the CLI ------------------------------------------------------------------


def test_cli_bad_input_in_a_fresh_process_is_one_stderr_line(tmp_path):
    """A fresh process initialises Warp (on a machine without a GPU its native library warns about the
    missing CUDA driver): still exactly one stderr line, and nothing on stdout."""
    r = cli("run", "pile_2d", "--frames", "1", "--device", "nope", "--out", str(tmp_path / "a.usdc"), cwd=str(tmp_path))
    assert r.returncode == 2 and r.stdout == ""
    assert "--device 'nope'" in one_error_line(r.stderr)
    assert not os.listdir(tmp_path)


def test_quiet_init_drops_the_no_cuda_driver_line_and_passes_on_the_rest(monkeypatch, capfd):
    import warp as wp

    from airmesh_warp.quiet import init_warp_quietly

    def noisy_init():
        os.write(2, b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver. GPU execution will not be available.\n")
        os.write(2, b"something else\n")

    monkeypatch.setattr(wp, "init", noisy_init)
    init_warp_quietly()
    out, err = capfd.readouterr()
    assert out == "" and err == "something else\n"
