"""Issue 14, "Tried as a new user would": bad sizes, full disks, bad scene files, failing sweep points,
signals, stale temporaries and a quiet Warp. Each test is small and asserts no timing."""

import os
import subprocess
import sys

import pytest

from airmesh_warp.tools.cli import main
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
    # from "/" unless told: in the repository root the source tree would shadow the installed package
    kw.setdefault("cwd", "/")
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


# -- 1: sizes are bounded, and a scene's particle count is checked before its geometry is made -------


@pytest.mark.parametrize("setting,key", [("width=1e300", "width"), ("size=1e300", "size"), ("width=1e20", "width")])
def test_huge_sizes_are_one_error_line_naming_the_parameter(tmp_path, capsys, setting, key):
    out = tmp_path / "a.usdc"
    code, stdout, err = run_cli(capsys, "run", "pile_2d", "--frames", "2", "--quiet", "--set", setting, "--out", str(out))
    assert code == 2 and stdout == "" and f"parameter '{key}'" in one_error_line(err)
    assert not out.exists()


def test_every_length_parameter_of_the_builtin_scenes_is_bounded():
    from airmesh_warp.scenes import BUILTIN

    for scene in BUILTIN.values():
        for p in scene.params:
            if p.unit == "m":
                assert p.high is not None and p.high <= 1e3, (scene.name, p.name)


def test_too_many_particles_are_refused_before_the_geometry_is_made(tmp_path, capsys):
    """70 million wall particles would take minutes and gigabytes: the count is estimated first."""
    path = tmp_path / "fine.toml"
    path.write_text('[container]\nbounds = [0.0, 0.0, 2.0, 1.5]\nspacing = 0.0000001\n'
                    '[[box]]\nname = "a"\ncenter = [1.0, 0.5]\nsize = [0.2, 0.2]\n')
    out = tmp_path / "a.usdc"
    code, _, err = run_cli(capsys, "run", str(path), "--frames", "1", "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and "max_particles" in line and "spacing 1e-07" in line and "70,000,004 particles" in line
    assert not out.exists()


def test_the_particle_limit_is_a_parameter(tmp_path, capsys):
    out = tmp_path / "a.usdc"
    code, _, err = run_cli(capsys, "run", "pile_2d", "--frames", "1", "--set", "bodies=2", "--set", "max_particles=20", "--out", str(out))
    assert code == 2 and "max_particles = 20" in one_error_line(err) and not out.exists()
    code, _, err = run_cli(capsys, "run", "pile_2d", "--frames", "1", "--quiet", "--set", "bodies=2", "--set", "max_particles=200", "--out", str(out))
    assert code == 0 and out.exists()


def test_builder_checks_counts_and_coordinates_before_generating():
    from airmesh_warp.builder import SceneBuilder
    from airmesh_warp.limits import particle_limit
    from airmesh_warp.shapes import grid_triangles

    with particle_limit(1000):
        b = SceneBuilder("s")
        with pytest.raises(InputError, match="max_particles = 1,000"):
            b.set_container(0.0, 0.0, 1.0, 1.0, spacing=1e-12)
        with pytest.raises(InputError, match="max_particles"):
            b.add_blob("b", (0.5, 0.5), 0.1, segments=10**9)
        with pytest.raises(InputError, match="max_particles"):
            grid_triangles(10**6, 10**6)
    b = SceneBuilder("s")
    with pytest.raises(InputError, match="beyond"):
        b.set_container(0.0, 0.0, 1e300, 1.0, spacing=0.1)
    with pytest.raises(InputError, match="beyond"):
        b.add_box("x", (1e200, 0.0), (1.0, 1.0))


# -- 3, 4: scene files name the key at fault -----------------------------------------------------------

SCENE_FILE = """{top}
[container]
bounds = [0.0, 0.0, 2.0, 1.5]
spacing = 0.1
[[blob]]
name = "ball"
center = [1.0, 0.6]
radius = {radius}
[parameters]
frames = 2
{extra}
"""


@pytest.mark.parametrize("top,radius,extra,says", [
    ('dimension = "abc"', "0.2", "", "'dimension': 'abc' is not 2 or 3"),
    ("", '"big"', "", "blob #1 'radius': 'big' is not a number"),
    ("", "0.2", "bogus = 3", "parameters has unknown key 'bogus'"),
    ("", "0.2", 'substeps = "many"', "parameters.substeps"),
])
def test_scene_file_errors_name_the_key(tmp_path, capsys, top, radius, extra, says):
    path = tmp_path / "s.toml"
    path.write_text(SCENE_FILE.format(top=top, radius=radius, extra=extra))
    out = tmp_path / "a.usdc"
    code, _, err = run_cli(capsys, "run", str(path), "--frames", "1", "--out", str(out))
    assert code == 2 and says in one_error_line(err) and not out.exists()


# -- 2, 8: saving: a failing write is one line and leaves nothing; stale temporaries are cleaned -------


def _hidden(directory):
    return sorted(n for n in os.listdir(directory) if n.startswith("."))


def test_a_failing_export_is_one_error_line_exit_2_and_leaves_nothing(tmp_path, capfd, monkeypatch):
    """A full disk: USD prints thousands of diagnostic lines, then Export raises Tf.ErrorException."""
    from pxr import Tf

    import airmesh_warp.usd_files as uw

    def full_disk(layer, tmp):
        with open(tmp, "wb") as f:
            f.write(b"PXR-USDC partial")
        for _ in range(2000):
            os.write(2, b"Warning: in WriteToAsset at line 1 of crateFile.cpp -- Failed write: No space left on device\n")
        raise Tf.ErrorException("\n\tError in 'SdfLayer::Export' at line 1 in file layer.cpp : 'Failed to export layer: No space left on device'")

    monkeypatch.setattr(uw, "_export", full_disk)
    out = tmp_path / "a.usdc"
    code = main(["run", "pile_2d", "--frames", "1", "--quiet", "--set", "bodies=2", "--out", str(out)])
    stdout, err = capfd.readouterr()
    line = one_error_line(err)
    assert code == 2 and stdout == "" and "No space left on device" in line and str(out) in line
    assert os.listdir(tmp_path) == []


def test_stale_temporaries_of_dead_writers_are_removed_on_the_next_save(tmp_path, capsys):
    out = tmp_path / "a.usdc"
    with open("/proc/sys/kernel/pid_max") as f:
        dead = int(f.read()) + 1  # no process can have it
    stale = [f".a.tmp-{dead}-x1y2z3.usdc", ".a.tmp-k9_abc12.usdc"]  # a killed writer's, and the older unnamed form
    alive = f".a.tmp-{os.getpid()}-live01.usdc"  # a writer of the same path still at work (this process)
    other = ".b.tmp-k9_abc12.usdc"  # another output's
    for name in stale + [alive, other]:
        (tmp_path / name).write_bytes(b"x" * 10)
    code, _, _ = run_cli(capsys, "run", "pile_2d", "--frames", "1", "--quiet", "--set", "bodies=2", "--out", str(out))
    assert code == 0 and out.exists()
    assert _hidden(tmp_path) == sorted([alive, other])


# -- 7: Ctrl-C during `airmesh run` ------------------------------------------------------------------

# Runs the CLI with Simulation.step_frame patched to deliver SIGINT to itself at frame 3: "plain" from
# the step itself, "swallowed" from inside a __del__ (as from Warp's array.__del__), where Python prints
# "Exception ignored ... KeyboardInterrupt" and goes on.
_CTRL_C = """
import os, signal, sys
from airmesh_warp import simulation
from airmesh_warp.tools.cli import main

orig = simulation.Simulation.step_frame
mode = sys.argv[1]


class Deleted:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(10000):  # the handler runs here, inside __del__, and its exception is swallowed
            pass


def step(self):
    m = orig(self)
    if self.frame == 3:
        if mode == "plain":
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10000):
                pass
        else:
            Deleted()
    return m


simulation.Simulation.step_frame = step
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.parametrize("mode", ["plain", "swallowed"])
def test_ctrl_c_stops_the_run_with_130_one_line_and_keeps_the_old_file(tmp_path, mode):
    out = tmp_path / "a.usdc"
    out.write_bytes(b"the old stage")
    r = subprocess.run(
        [sys.executable, "-c", _CTRL_C, mode, "run", "pile_2d", "--set", "bodies=2", "--frames", "8", "--out", str(out)],
        capture_output=True, text=True, cwd=str(tmp_path),
    )
    assert r.returncode == 130, (r.returncode, r.stderr)
    assert "interrupted" in one_error_line(r.stderr) and r.stdout == ""
    assert out.read_bytes() == b"the old stage" and _hidden(tmp_path) == []


# -- 5: a sweep point that fails to build is recorded, and the sweep goes on --------------------------


def _sweep_file(tmp_path, axes: str) -> str:
    path = tmp_path / "s.toml"
    path.write_text(f'scene = "pile_2d"\nframes = 1\n[set]\nbodies = 2\n[axes]\n{axes}\n')
    return str(path)


@pytest.mark.parametrize("batch", [1, 16])
def test_a_point_that_fails_to_build_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch, batch):
    from airmesh_warp.scenes import BUILTIN
    from airmesh_warp.tools.sweep import load_sweep, run_sweep

    scene = BUILTIN["pile_2d"]

    def fragile(stage):  # an unforeseen failure (not an InputError) at one size
        def call(values):
            if values["size"] == 0.3:
                raise ZeroDivisionError("float division by zero")
            return stage(values)
        return call

    # a run builds by scene.build, a batch by its geometry stage (then the point's dress)
    monkeypatch.setattr(scene, "build", fragile(scene.build))
    monkeypatch.setattr(scene, "geometry", fragile(scene.geometry))
    spec = load_sweep(_sweep_file(tmp_path, "size = [0.2, 0.3, 0.25]\nmax_particles = [1000, 20]"))
    result = run_sweep(spec, str(tmp_path / "out"), device="cpu", batch=batch)
    status = {(r["size"], r["max_particles"]): r["status"] for r in result.rows}
    assert status == {
        (0.2, 1000): "ok", (0.25, 1000): "ok",
        (0.3, 1000): "input-error", (0.3, 20): "input-error", (0.2, 20): "input-error", (0.25, 20): "input-error",
    }
    errors = {(r["size"], r["max_particles"]): r["error"] for r in result.rows}
    assert "ZeroDivisionError" in errors[(0.3, 1000)] and "max_particles" in errors[(0.2, 20)]
    with open(tmp_path / "out" / "results.jsonl") as f:
        assert len(f.read().splitlines()) == 6


def test_a_sweep_value_out_of_range_is_refused_before_anything_runs(tmp_path):
    """size = 1e300 is beyond the parameter's bound: the whole file is checked first (exit 2, nothing written)."""
    r = cli("sweep", _sweep_file(tmp_path, "size = [0.2, 1e300]"), "--out", str(tmp_path / "out"), cwd=str(tmp_path))
    assert r.returncode == 2 and "axes.size" in one_error_line(r.stderr) and "maximum" in r.stderr
    assert not (tmp_path / "out").exists()


# -- 6: worker processes end when the sweep process does -----------------------------------------------

_ORPHANS = """
import os, signal, sys, time
from airmesh_warp.tools.sweep_run import process_pool

pool = process_pool(2)
for f in [pool.submit(time.sleep, 0) for _ in range(4)]:
    f.result()  # both workers are up, their parent watch started
print(" ".join(str(p) for p in pool._processes), flush=True)
pool.submit(time.sleep, 600)
pool.submit(time.sleep, 600)
os.kill(os.getpid(), getattr(signal, sys.argv[1]))
"""


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")  # a zombie nobody reaped has ended
    except FileNotFoundError:
        return True


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", ["SIGKILL", "SIGTERM"])
def test_sweep_workers_end_when_the_parent_is_killed(sig):
    import time

    r = subprocess.run([sys.executable, "-c", _ORPHANS, sig], capture_output=True, text=True, timeout=300, cwd="/")
    pids = [int(p) for p in r.stdout.split()]
    assert len(pids) == 2, (r.stdout, r.stderr)
    deadline = time.monotonic() + 120  # only an upper bound: they end within about PARENT_POLL_S
    while not all(_gone(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = [p for p in pids if not _gone(p)]
    for p in alive:
        os.kill(p, 9)
    assert not alive, "workers outlived their parent"


# -- 11: record_run after frames already stepped -------------------------------------------------------


def test_record_run_after_stepping_summarises_and_starts_at_the_recorded_frames(tmp_path):
    from pxr import Usd

    from airmesh_warp import Simulation, load_scene, record_run

    scene = load_scene("pile_2d")
    sim = Simulation(scene, scene.resolve({"bodies": 2, "substeps": 2}), device="cpu")
    for _ in range(3):
        sim.step_frame()
    summary = record_run(sim, str(tmp_path / "a.usda"), frames=2)
    assert summary.frames == 2 and summary.line().startswith("frames=2 ")
    stage = Usd.Stage.Open(str(tmp_path / "a.usda"))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (3.0, 5.0)


def test_version(capsys):
    from airmesh_warp import __version__

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"airmesh {__version__}"


# -- 14: the outside contract is in the repository ----------------------------------------------------


def test_the_contract_is_in_docs_and_every_citation_points_there():
    import re

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    contract = os.path.join(root, "docs/CONTRACT.md")
    text = open(contract, encoding="utf-8").read()
    for must in ("wrap = \"periodic\"", "/World/AirSurface", "/World/Looks", "UsdPreviewSurface", "| 130 |",
                 "airmesh:invertedCount", "airmesh:parameters", "airmesh:kind"):
        assert must in text, must
    assert "](docs/CONTRACT.md)" in open(os.path.join(root, "README.md"), encoding="utf-8").read()
    for folder in ("airmesh_warp", "tests", "scenes", "kernels"):
        for dirpath, _, files in os.walk(os.path.join(root, folder)):
            for name in files:
                if name.endswith(".py"):
                    source = open(os.path.join(dirpath, name), encoding="utf-8").read()
                    bare = re.findall(r"(?<!docs/)CONTRACT\.md", source)
                    assert not bare, f"{name} cites the contract without its folder, docs/"
