"""A result of ``airmesh run`` in Blender's interactive UI: a real Blender window on a virtual screen (Xvfb, software
OpenGL), driven with xdotool as a user would, screenshots looked at; and Blender's USD importer, headless, in each
Blender module given.

Needs (Debian's packages; none is a dependency of this project)::

    apt-get install -y blender xvfb xdotool imagemagick python3-numpy    # Debian 12: Blender 3.4.1

Run it with the project's Python::

    .venv/bin/python benchmarks/blender_ui.py [--blender blender] [--frames 48]
        [--bpy-python /tmp/bpyenv/bin/python ...]     # Pythons with Blender's module (pip install bpy==4.2.0)

What it does:

1. ``airmesh run scenes/data/sleeves_on_blender_arm.toml --fps 24`` (the Blender round trip's scene, README), into
   a temporary folder; the result stage's points of the two sleeves and the arm read with the project's reader.
2. Starts ``blender`` (its GUI, factory settings) on Xvfb with this file as its startup script
   (``--python``; ``--in-gui``): a timer in the running session brings the stage in and then reports, four times
   a second, the current frame and how far each mesh's evaluated vertices are from the stage's points there.
   The stage comes in by ``bpy.ops.wm.usd_import`` where this Blender has it; Debian's Blender is built
   without USD (``bpy.app.build_options.usd`` is False: *File → Import* has no *Universal Scene Description*),
   and then by the project's reader instead: each mesh gets a shape key per frame, keyed so that frame f is the
   stage's time code f, so that Blender's own playback and evaluation run on the result.
3. With xdotool: opens *File → Import* (screenshot), dismisses the menu, steps frames with the arrow keys
   (Shift+Left to the first frame, Right to a quarter of the run, the forearm bent up, and to three
   quarters, bent down; a screenshot at each; one more in X-ray, Alt+Z), then plays with the space
   bar and screenshots during playback. Each step checks the frame Blender reports and that the evaluated
   vertices equal the stage's points there (Y-up to Z-up); the screenshots must change between frames.
4. For each ``--bpy-python``: Blender's USD importer in that Blender module, headless, on the same stage
   (``--bpy-import``): meshes with materials, the frame range, the evaluated vertices at frames 0, 12, 24, 48
   equal to the stage's points.

Writes benchmarks/results/blender_ui.json (Blender versions, each check, pass) and the screenshots, downscaled to
640 x 400 PNGs, to benchmarks/results/blender_ui/; exit status 1 if a check fails. The menu's positions are
those of Blender 3.4's factory layout on a 1280 x 800 screen.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from blender_roundtrip import (FPS, TOLERANCE, Checks, evaluated_points, imported_meshes, read_for_blender,  # noqa: E402
                               write_report, z_up)

SCENE = os.path.join(ROOT, "scenes", "data", "sleeves_on_blender_arm.toml")
PRIMS = {"inner_sleeve": "/World/Objects/inner_sleeve", "outer_sleeve": "/World/Objects/outer_sleeve",
         "arm": "/World/Colliders/arm"}
COLORS = {"inner_sleeve": (0.85, 0.45, 0.15, 1.0), "outer_sleeve": (0.2, 0.5, 0.85, 1.0), "arm": (0.6, 0.6, 0.62, 1.0)}
SCREEN = (1280, 800)
FILE_MENU, IMPORT_ITEM, VIEWPORT = (46, 13), (80, 295), (520, 420)  # Blender 3.4's factory layout at 1280 x 800
VIEW_3D, FULL = np.s_[60:700, 60:1050], np.s_[:, :]  # the 3D view (left of the sidebar, above the timeline), all
SHOT_SIZE = "640x400"
PLAY_S = 4.0  # s of playback before its screenshot


def read_stage(result: str, out: str) -> None:
    """The result stage's points of each mesh of PRIMS, through the project's reader, into ``out`` (.npz)."""
    read_for_blender(",".join(f"{result}:{prim}" for prim in PRIMS.values()), out)


def stage_samples(npz: str) -> dict:
    """{name: (frames, n, 3) points, Blender's Z-up} and {name: triangles} of read_stage's file."""
    with np.load(npz) as z:
        return ({name: z_up(z[f"{k}_samples"]) for k, name in enumerate(PRIMS)},
                {name: z[f"{k}_triangles"] for k, name in enumerate(PRIMS)})


# -- inside Blender's GUI session (--in-gui) -------------------------------------------------------------


def has_usd_importer(bpy) -> bool:
    return bool(getattr(bpy.app.build_options, "usd", False)) and hasattr(bpy.types, "WM_OT_usd_import")


def meshes_from_stage(bpy, samples: dict, triangles: dict) -> dict:
    """Each mesh of the stage as a Blender mesh whose shape keys hold its frames: key f has value 1 at frame f and
    0 at f - 1 and f + 1 (linear), so frame f evaluates to the stage's time code f and playback blends between."""
    objects = {}
    for name, frames in samples.items():
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata(frames[0].tolist(), [], triangles[name].tolist())
        mesh.update()
        obj = bpy.data.objects.new(name, mesh)
        bpy.context.scene.collection.objects.link(obj)
        obj.shape_key_add(name="time 0", from_mix=False)
        for f in range(1, len(frames)):
            key = obj.shape_key_add(name=f"time {f}", from_mix=False)
            key.data.foreach_set("co", frames[f].astype(np.float64).reshape(-1))
            for at, value in ((f - 1, 0.0), (f, 1.0), (f + 1, 0.0)):
                key.value = value
                key.keyframe_insert("value", frame=at)
        for fcurve in mesh.shape_keys.animation_data.action.fcurves:
            for point in fcurve.keyframe_points:
                point.interpolation = "LINEAR"
        objects[name] = obj
    return objects


def frame_the_view(bpy, points: np.ndarray) -> None:
    """Solid shading by object colour; the 3D view looking at ``points`` from the front, a little above."""
    from mathutils import Euler, Vector

    lo, hi = points.min(axis=0), points.max(axis=0)
    for area in bpy.context.window_manager.windows[0].screen.areas:
        if area.type == "VIEW_3D":
            space = area.spaces.active
            space.shading.type, space.shading.color_type = "SOLID", "OBJECT"
            space.overlay.show_floor = space.overlay.show_axis_x = space.overlay.show_axis_y = False
            view = space.region_3d
            view.view_perspective = "PERSP"
            view.view_location = Vector(((lo + hi) / 2).tolist())
            view.view_rotation = Euler((np.radians(75.0), 0.0, np.radians(15.0))).to_quaternion()
            view.view_distance = 1.1 * float(np.max(hi - lo))


def gui_session(state_path: str, npz: str, result: str) -> None:
    """Registered at startup: brings the stage in once the window is up, then writes the session's state to
    ``state_path`` (JSON, replaced atomically) four times a second until Blender quits."""
    import bpy

    samples, triangles = stage_samples(npz)
    info = {"blender": bpy.app.version_string, "background": bpy.app.background,
            "usd_in_build": bool(getattr(bpy.app.build_options, "usd", False)), "usd_importer": has_usd_importer(bpy)}

    def write(state: dict) -> None:
        with open(state_path + ".tmp", "w", encoding="utf-8") as f:
            json.dump(state, f)
        os.replace(state_path + ".tmp", state_path)

    def report():
        scene = bpy.context.scene
        frame = scene.frame_current
        playing = bool(bpy.context.window_manager.windows[0].screen.is_animation_playing)
        errors, travel = {}, {}
        for name, obj in objects.items() if not playing else ():  # evaluated_points sets the frame: not while playing
            got = evaluated_points(bpy, obj, [frame])[0]
            want = samples[name][frame] if 0 <= frame < len(samples[name]) and got.shape == samples[name][0].shape else None
            errors[name] = float(np.abs(got - want).max()) if want is not None else None
            travel[name] = float(np.abs(got - samples[name][0]).max()) if got.shape == samples[name][0].shape else None
        write({**info, "ready": True, "frame": frame, "range": [scene.frame_start, scene.frame_end], "fps": scene.render.fps,
               "playing": playing, "error_m": errors, "travel_m": travel,
               "objects": {n: {"type": o.type, "material": o.active_material.name if o.active_material else None}
                           for n, o in objects.items()}})
        return 0.25

    objects = {}

    def start():
        for obj in list(bpy.context.scene.objects):  # the factory scene's cube, camera and light
            bpy.data.objects.remove(obj)
        scene = bpy.context.scene
        scene.render.fps = FPS
        if info["usd_importer"]:
            bpy.ops.wm.usd_import(filepath=result)
            by_name = {obj.name: obj for obj in scene.objects}
            objects.update({name: by_name[name] for name in PRIMS if name in by_name})
            info["imported_by"] = "bpy.ops.wm.usd_import (Blender's USD importer)"
        else:
            objects.update(meshes_from_stage(bpy, samples, triangles))
            scene.frame_start, scene.frame_end = 0, len(samples["arm"]) - 1
            info["imported_by"] = "the project's reader (this Blender has no USD importer): a shape key per time code"
        for name, obj in objects.items():
            obj.color = COLORS[name]
        frame_the_view(bpy, np.concatenate([s[0] for s in samples.values()]))
        scene.frame_set(scene.frame_start)
        bpy.app.timers.register(report, first_interval=0.25, persistent=True)
        return None

    write(info)
    bpy.app.timers.register(start, first_interval=1.0, persistent=True)


# -- headless, in a Python with Blender's module (--bpy-import) --------------------------------------------


def bpy_import(result: str, npz: str, out: str) -> None:
    """Blender's USD importer (this Python's ``bpy``) on ``result``; the check rows to ``out`` (JSON)."""
    import bpy

    check = Checks()
    samples, _ = stage_samples(npz)
    frames = len(samples["arm"]) - 1
    imported = imported_meshes(bpy, result, PRIMS)
    scene = bpy.context.scene
    check("the importer sets the frame range", (scene.frame_start, scene.frame_end) == (0, frames),
          f"frames {scene.frame_start} .. {scene.frame_end}")
    probe = sorted({0, frames // 4, frames // 2, frames})
    for name, obj in imported.items():
        if not check(f"{name}: imported as a mesh with a material", obj is not None and obj.type == "MESH" and obj.active_material is not None,
                     f"{obj.type if obj else 'missing'}, material {obj.active_material.name if obj and obj.active_material else None}"):
            continue
        got = evaluated_points(bpy, obj, probe)
        err = float(np.abs(got - samples[name][probe]).max()) if got.shape == samples[name][probe].shape else float("inf")
        check(f"{name}: evaluated at frames {probe} equals the stage's points", err < TOLERANCE, f"max |error| {err:.2e} m")
    with open(out, "w", encoding="utf-8") as f:
        json.dump({"blender": bpy.app.version_string, "checks": check.rows}, f)


# -- the driver (the project's Python) ----------------------------------------------------------------------


class Screen:
    """Xvfb on a free display, and xdotool and ImageMagick's ``import`` on it."""

    def __init__(self):
        self.proc = subprocess.Popen(["Xvfb", "-displayfd", "1", "-screen", "0", f"{SCREEN[0]}x{SCREEN[1]}x24", "-nolisten", "tcp"],
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        self.display = ":" + self.proc.stdout.readline().strip()
        self.env = {**os.environ, "DISPLAY": self.display, "LIBGL_ALWAYS_SOFTWARE": "1"}

    def xdotool(self, *args) -> None:
        subprocess.run(["xdotool", *map(str, args)], env=self.env, check=True)

    def click(self, at) -> None:
        self.xdotool("mousemove", *at)
        time.sleep(0.4)
        self.xdotool("mousedown", 1)  # a press and a release apart: Blender misses a click of no duration
        time.sleep(0.2)
        self.xdotool("mouseup", 1)

    def keys(self, *keys, delay_ms: int = 60) -> None:
        self.xdotool("key", "--delay", delay_ms, *keys)

    def shot(self, path: str) -> None:
        subprocess.run(["import", "-window", "root", path], env=self.env, check=True)

    def settled_shot(self, path: str, before: str | None = None, timeout: float = 60.0) -> bool:
        """A screenshot once Blender has drawn: two in a row a second apart alike (and unlike ``before``). Under
        software OpenGL a redraw of the window takes up to seconds; False if it never settled."""
        last, end = None, time.monotonic() + timeout
        while time.monotonic() < end:
            time.sleep(1.0)
            self.shot(path)
            if last is not None and changed_pixels(last, path, FULL) == 0.0 and (before is None or changed_pixels(before, path, FULL) > 0.0):
                return True
            last = path + ".last.png"
            shutil.copyfile(path, last)
        return False

    def close(self) -> None:
        self.proc.terminate()
        self.proc.wait(10)


def wait_for(state_path: str, test, timeout: float = 60.0) -> dict:
    """The GUI session's last state once ``test(state)`` holds (or the last one seen after ``timeout`` s)."""
    end, state = time.monotonic() + timeout, {}
    while time.monotonic() < end:
        try:
            with open(state_path, encoding="utf-8") as f:
                state = json.load(f)
        except (OSError, ValueError):
            pass
        if state and test(state):
            return state
        time.sleep(0.25)
    return state


def changed_pixels(a: str, b: str, box=VIEW_3D) -> float:
    """The share of pixels in ``box`` (rows, columns) that differ between two screenshots."""
    import matplotlib.image as mpimg

    x, y = np.asarray(mpimg.imread(a))[box], np.asarray(mpimg.imread(b))[box]
    return float(np.any(np.abs(x - y) > 1e-3, axis=-1).mean())


def drive_gui(args, check: Checks, tmp: str, npz: str, result: str, shots: list) -> dict:
    """Blender's GUI on Xvfb, driven with xdotool; the checks of step 3 (module docstring)."""
    screen = Screen()
    state_path = os.path.join(tmp, "gui_state.json")
    cmd = [args.blender, "--factory-startup", "--window-geometry", "0", "0", *map(str, SCREEN), "--python",
           os.path.abspath(__file__), "--", "--in-gui", state_path, "--stage", npz, "--result", result]
    blender = subprocess.Popen(cmd, env=screen.env, stdout=open(os.path.join(tmp, "blender_gui.log"), "w"), stderr=subprocess.STDOUT)
    report = {}
    try:
        state = wait_for(state_path, lambda s: s.get("ready"), timeout=120)
        report.update({k: state.get(k) for k in ("blender", "background", "usd_in_build", "usd_importer", "imported_by")})
        if not check("Blender's GUI session starts and takes the stage", bool(state.get("ready")) and state.get("background") is False,
                     f"Blender {state.get('blender')}, {'no window' if state.get('background') else 'a window'} on Xvfb {screen.display}; "
                     f"stage brought in by {state.get('imported_by')}"):
            return report
        scratch = os.path.join(tmp, "scratch.png")
        screen.settled_shot(scratch)
        screen.xdotool("mousemove", *VIEWPORT)
        screen.keys("Escape")  # the splash screen
        screen.settled_shot(scratch)

        def shot(name: str, before: str | None = None, keep: bool = True) -> str:
            path = os.path.join(tmp, f"{name}.png")
            drawn = screen.settled_shot(path, before)
            if keep:
                shots.append(path)
            report.setdefault("screenshots_settled", {})[name] = drawn
            return path

        screen.click(FILE_MENU)
        file_menu = shot("file_menu", scratch, keep=False)
        screen.xdotool("mousemove", IMPORT_ITEM[0] - 20, IMPORT_ITEM[1])
        time.sleep(0.3)
        screen.xdotool("mousemove", *IMPORT_ITEM)
        shot("file_import_menu", file_menu)
        # what the menu offers is seen in the screenshot, not tested: recorded beside the build option it follows
        report["import_menu_has_usd"] = state["usd_importer"]
        screen.keys("Escape", "Escape")
        screen.xdotool("mousemove", *VIEWPORT)
        screen.settled_shot(scratch)

        frames = state["range"][1]
        quarter, three_quarters = frames // 4, 3 * frames // 4  # the forearm bent up, then down (blender_roundtrip's rig)
        pictures = {}
        for keys, want in ((["shift+Left"], 0), (["Right"] * quarter, quarter), (["Right"] * (three_quarters - quarter), three_quarters)):
            screen.keys(*keys)
            state = wait_for(state_path, lambda s, w=want: s.get("frame") == w, timeout=20)
            pictures[want] = shot(f"frame_{want:02d}", pictures[max(pictures)] if pictures else None)
            errors = state.get("error_m", {})
            worst = max((e for e in errors.values() if e is not None), default=float("inf"))
            check(f"{' '.join(keys[:1])}{' x%d' % len(keys) if len(keys) > 1 else ''}: Blender shows frame {want}; "
                  "every mesh's evaluated vertices equal the stage's points there",
                  state.get("frame") == want and len(errors) == len(PRIMS) and None not in errors.values() and worst < TOLERANCE,
                  f"frame {state.get('frame')}, max |error| {worst:.2e} m, travel from frame 0 "
                  + ", ".join(f"{n} {t:.3f} m" for n, t in state.get("travel_m", {}).items() if t is not None))
            report.setdefault("frames", {})[want] = {k: state.get(k) for k in ("frame", "error_m", "travel_m")}
        travel = report["frames"].get(quarter, {}).get("travel_m") or {}
        check(f"every mesh moves between frames 0 and {quarter}", len(travel) == len(PRIMS) and all(t and t > 0.01 for t in travel.values()),
              ", ".join(f"{n} {t:.3f} m" for n, t in travel.items() if t is not None))
        diff = [changed_pixels(pictures[a], pictures[b]) for a, b in ((0, quarter), (quarter, three_quarters))]
        check("the screenshots change between those frames", min(diff) > 0.002,
              "pixels of the 3D view changed: " + ", ".join(f"{d:.1%}" for d in diff))

        screen.keys("alt+z")  # X-ray: the inner sleeve, under the outer one, shows through
        xray = shot(f"frame_{three_quarters:02d}_xray", pictures[three_quarters])
        screen.keys("alt+z")
        check("Alt+Z (X-ray) shows the meshes through each other", changed_pixels(pictures[three_quarters], xray) > 0.002,
              f"{changed_pixels(pictures[three_quarters], xray):.1%} of the 3D view's pixels change")
        screen.keys("shift+Left")
        wait_for(state_path, lambda s: s.get("frame") == 0, timeout=10)
        screen.keys("space")
        started = time.monotonic()
        time.sleep(PLAY_S)
        state = wait_for(state_path, lambda s: s.get("playing") and s.get("frame", 0) > 0, timeout=10)
        played = time.monotonic() - started
        shots.append(os.path.join(tmp, "playing.png"))
        screen.shot(shots[-1])  # while it plays: no settled picture to wait for
        screen.keys("space")
        check("the space bar plays the animation", bool(state.get("playing")) and state.get("frame", 0) > 0,
              f"playing, at frame {state.get('frame')} {played:.1f} s after the key (screenshot playing.png)")
        report["playback_frames_per_s"] = round(state.get("frame", 0) / played, 2)
        return report
    finally:
        blender.terminate()
        try:
            blender.wait(20)
        except subprocess.TimeoutExpired:
            blender.kill()
        screen.close()


def run_scene(args, check: Checks, tmp: str) -> str | None:
    result = os.path.join(tmp, "result.usdc")
    run = subprocess.run([sys.executable, "-m", "airmesh_warp", "run", SCENE, "--device", "cpu", "--fps", str(FPS), "--frames",
                          str(args.frames), "--out", result, "--json", "--quiet"], capture_output=True, text=True, cwd=ROOT)
    summary = json.loads(run.stdout) if run.returncode == 0 and run.stdout.strip() else {}
    ok = check("airmesh run of scenes/data/sleeves_on_blender_arm.toml, clean", run.returncode == 0 and summary.get("intersections") == 0
               and summary.get("max_inverted") == 0, f"exit {run.returncode}, {args.frames} frames at {FPS} fps: intersections "
               f"{summary.get('intersections')}, max inverted {summary.get('max_inverted')} {run.stderr.strip()[-200:]}")
    return result if ok else None


def main(argv=None) -> int | None:
    argv = sys.argv[sys.argv.index("--") + 1:] if argv is None and "--" in sys.argv else argv  # Blender's own arguments before --
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--blender", default="blender", help="the Blender executable whose GUI to drive")
    ap.add_argument("--frames", type=int, default=48, help=f"frames of the run, at {FPS} fps")
    ap.add_argument("--bpy-python", action="append", default=[], help="a Python with Blender's module: its USD importer, headless")
    ap.add_argument("--json", default=os.path.join(ROOT, "benchmarks", "results", "blender_ui.json"))
    ap.add_argument("--shots", default=os.path.join(ROOT, "benchmarks", "results", "blender_ui"), help="folder of the screenshots")
    ap.add_argument("--in-gui", help=argparse.SUPPRESS)  # internal: the startup script of the GUI session
    ap.add_argument("--bpy-import", help=argparse.SUPPRESS)  # internal: the headless import
    ap.add_argument("--stage", help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.in_gui:
        gui_session(args.in_gui, args.stage, args.result)
        return None
    if args.bpy_import:
        bpy_import(args.result, args.stage, args.bpy_import)
        return 0

    check, shots = Checks(), []
    tmp = tempfile.mkdtemp(prefix="blender_ui_")
    report = {"scene": os.path.relpath(SCENE, ROOT), "frames": args.frames, "fps": FPS}
    try:
        result = run_scene(args, check, tmp)
        if result:
            npz = os.path.join(tmp, "stage.npz")
            read_stage(result, npz)
            report["gui"] = drive_gui(args, check, tmp, npz, result, shots)
            report["headless"] = []
            for k, python in enumerate(args.bpy_python):
                out = os.path.join(tmp, f"bpy_{k}.json")
                run = subprocess.run([python, os.path.abspath(__file__), "--bpy-import", out, "--stage", npz, "--result", result],
                                     capture_output=True, text=True)
                if not check(f"Blender's module ({python}) imports the stage headless", run.returncode == 0, run.stderr.strip()[-300:]):
                    continue
                with open(out, encoding="utf-8") as f:
                    headless = json.load(f)
                report["headless"].append({"python": python, **headless})
                for row in headless["checks"]:
                    check(f"Blender {headless['blender']} (module, headless): {row['check']}", row["ok"], row["detail"])
        os.makedirs(args.shots, exist_ok=True)
        for path in shots:
            small = os.path.join(args.shots, os.path.basename(path))
            subprocess.run(["convert", path, "-resize", SHOT_SIZE, "-colors", "128", small], check=True)
            report.setdefault("screenshots", []).append(os.path.relpath(small, ROOT))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    report["pass"] = all(r["ok"] for r in check.rows)
    failed = write_report(report, check, args.json)
    print(f"{len(check.rows) - len(failed)}/{len(check.rows)} checks passed; GUI: Blender {report.get('gui', {}).get('blender')}")
    return 1 if failed else 0


if __name__ == "__main__":
    code = main()
    if code is not None:  # None: the GUI session's startup script, which must leave Blender running
        sys.exit(code)
