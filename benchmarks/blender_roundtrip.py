"""A Blender round trip, actually run: Blender makes and animates a skinned arm, exports it with its own USD
exporter, airmesh simulates two sleeves on it, and Blender imports the result and checks it.

Run it with the Python of a virtual environment that has Blender's module (``bpy``, headless; not a
dependency of this project)::

    python3 -m venv /tmp/bpyenv && /tmp/bpyenv/bin/pip install bpy==4.2.0
    /tmp/bpyenv/bin/python benchmarks/blender_roundtrip.py [--frames 48] [--project-python .venv/bin/python]
    /tmp/bpyenv/bin/python benchmarks/blender_roundtrip.py --write-data    # also rewrite the kept Blender files (write_data)

In Blender: an arm (a capsule of quads, triangle fans at the poles) with an armature of two bones and vertex
groups blended over the elbow, the forearm bending by keyframes and the armature object swaying; the
project's sleeves (scenes/data/*.obj) imported and exported again with Blender's OBJ exporter. The body is
exported with ``bpy.ops.wm.usd_export`` as the README tells users to, with each option it names: Armatures
on (UsdSkel, Blender 4.2's default) and off (baked points), Convert Orientation, Triangulate Meshes, Use
Settings for Viewport; and once the wrong way (the mesh selected without its armature); then with Preserve
Volume, a shape key and a Displace modifier, to measure what each export leaves out. The project's own
reader (run in the project's environment, ``--read``) must give Blender's evaluated vertex positions at every
frame from each good export and refuse the wrong one; ``airmesh run`` of scenes/data/sleeves_on_blender_arm.toml
on the UsdSkel export must end clean (exact intersection check, inverted tets); the result, imported with
``bpy.ops.wm.usd_import``, must hold the garments and the body as meshes with materials whose evaluated
vertices move over the frames and equal the result stage's points (Y-up there, Z-up in Blender), and the
body's must equal Blender's own animation. Prints one line per check; writes
benchmarks/results/blender_roundtrip.json; exit status 1 if any check fails.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(ROOT, "scenes", "data")
SLEEVES = ("inner_sleeve", "outer_sleeve")
FPS = 24
RADIUS, HALF_LENGTH, AROUND, ALONG, CAP_RINGS = 0.06, 0.2, 20, 16, 4  # garment_on_body_3d's arm
JITTER = 0.00024  # m: radial, at random, the kept files' (--jitter 0: a perfectly round arm, docs/LIMITS.md)
BEND_DEG, SWAY = 35.0, 0.03
TOLERANCE = 1e-5  # m: float32 points through two file formats
ARM_PRIM = "/root/Rig/Arm/ArmMesh"  # Blender 4.2: /<Root Prim>/<armature object>/<mesh object>/<mesh data>


def z_up(points_y_up: np.ndarray) -> np.ndarray:
    """The simulator's +Y-up frame to Blender's +Z-up: (x, y, z) -> (x, -z, y)."""
    return np.stack([points_y_up[..., 0], -points_y_up[..., 2], points_y_up[..., 1]], axis=-1)


# -- in Blender -----------------------------------------------------------------------------------


def capsule_polygons(jitter: float):
    """An arm along +x: rings of quads, triangle fans at the two poles, faces wound outward; every vertex moved
    by up to ``jitter`` [m] along its normal (away from the arm's axis), as garment_on_body_3d's arm."""
    rings = []  # (x, radius) of each ring, from -x to +x
    for k in range(CAP_RINGS, 0, -1):
        phi = 0.5 * math.pi * k / CAP_RINGS
        rings.append((-HALF_LENGTH - RADIUS * math.sin(phi), RADIUS * math.cos(phi)))
    rings = rings[1:]  # k = CAP_RINGS is the pole itself
    rings += [(-HALF_LENGTH + 2.0 * HALF_LENGTH * i / ALONG, RADIUS) for i in range(ALONG + 1)]
    rings += [(-x, rad) for x, rad in reversed(rings[: CAP_RINGS - 1])]
    verts = [(x, rad * math.cos(2 * math.pi * j / AROUND), rad * math.sin(2 * math.pi * j / AROUND))
             for x, rad in rings for j in range(AROUND)]
    south, north = len(verts), len(verts) + 1
    verts += [(-HALF_LENGTH - RADIUS, 0.0, 0.0), (HALF_LENGTH + RADIUS, 0.0, 0.0)]
    pts = np.array(verts)
    radial = pts - np.stack([np.clip(pts[:, 0], -HALF_LENGTH, HALF_LENGTH), 0 * pts[:, 1], 0 * pts[:, 2]], 1)
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    verts = (pts + jitter * np.random.default_rng(1).uniform(-1.0, 1.0, (len(pts), 1)) * radial).tolist()
    faces = []
    for i in range(len(rings) - 1):
        a, b = i * AROUND, (i + 1) * AROUND
        faces += [(a + j, a + (j + 1) % AROUND, b + (j + 1) % AROUND, b + j) for j in range(AROUND)]
    last = (len(rings) - 1) * AROUND
    faces += [(south, (j + 1) % AROUND, j) for j in range(AROUND)]
    faces += [(north, last + j, last + (j + 1) % AROUND) for j in range(AROUND)]
    return verts, faces


def smoothstep(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def build_rig(bpy, frames: int, jitter: float):
    """The arm mesh (``jitter``: capsule_polygons), its armature (upper arm, forearm), vertex groups, keyframes;
    the scene at FPS, frames 1 .. frames + 1 (Blender's first frame is 1)."""
    scene = bpy.context.scene
    scene.render.fps, scene.frame_start, scene.frame_end = FPS, 1, frames + 1
    verts, faces = capsule_polygons(jitter)
    mesh = bpy.data.meshes.new("ArmMesh")
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    arm = bpy.data.objects.new("Arm", mesh)
    rig = bpy.data.objects.new("Rig", bpy.data.armatures.new("RigData"))
    for obj in (rig, arm):
        scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    bones = rig.data.edit_bones
    upper = bones.new("upper")
    upper.head, upper.tail = (-HALF_LENGTH - RADIUS, 0, 0), (0, 0, 0)
    fore = bones.new("fore")
    fore.head, fore.tail, fore.parent, fore.use_connect = (0, 0, 0), (HALF_LENGTH + RADIUS, 0, 0), upper, True
    bpy.ops.object.mode_set(mode="OBJECT")
    arm.parent = rig
    arm.modifiers.new("Armature", "ARMATURE").object = rig
    groups = {name: arm.vertex_groups.new(name=name) for name in ("upper", "fore")}
    for v in mesh.vertices:  # the forearm's weight blends over one radius either side of the elbow
        w = smoothstep((v.co.x + RADIUS) / (2.0 * RADIUS))
        groups["fore"].add([v.index], w, "REPLACE")
        groups["upper"].add([v.index], 1.0 - w, "REPLACE")
    forearm = rig.pose.bones["fore"]
    forearm.rotation_mode = "XYZ"
    # two bends over the run, the rig swaying up and down; the bone's local x is world -y: +angle bends up
    period = frames / 2
    for k in range(5):
        frame = 1 + round(k * period / 2)
        bent = k % 2 == 1
        forearm.rotation_euler = (math.radians(BEND_DEG) if bent else 0.0, 0.0, 0.0)
        forearm.keyframe_insert("rotation_euler", frame=frame)
        rig.location = (0.0, 0.0, SWAY * (1 if k == 1 else -1 if k == 3 else 0))
        rig.keyframe_insert("location", frame=frame)
    return arm, rig


def evaluated_points(bpy, obj, frames) -> np.ndarray:
    """(len(frames), n, 3) world positions of obj's evaluated mesh [Blender units, Z-up] at each frame."""
    out = []
    for f in frames:
        bpy.context.scene.frame_set(f)
        ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        m = np.array(ev.matrix_world)
        co = np.empty(len(ev.data.vertices) * 3)
        ev.data.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3)
        out.append(co @ m[:3, :3].T + m[:3, 3])
    return np.stack(out)


def select_only(bpy, objects):
    for obj in bpy.context.scene.objects:
        obj.select_set(obj in objects)


def export_blender_files(bpy, arm, rig, out: str) -> dict:
    """Blender's USD exports of the body (UsdSkel, baked points, the mesh without its armature) and its OBJ
    exports of the sleeves; {name: path}."""
    files = {}
    # the README's options: Selection Only, Animation, and each variant's own; everything else at Blender's defaults
    for name, objects, options in (("skel", (arm, rig), {}), ("points", (arm, rig), {"export_armatures": False}),
                                   ("skel_y_up", (arm, rig), {"convert_orientation": True}),  # Y up, -Z forward
                                   ("skel_triangulated", (arm, rig), {"triangulate_meshes": True}),
                                   ("points_viewport", (arm, rig), {"export_armatures": False, "evaluation_mode": "VIEWPORT"}),
                                   ("mesh_only", (arm,), {})):
        select_only(bpy, objects)
        files[name] = os.path.join(out, f"blender_arm_{name}.usdc")
        bpy.ops.wm.usd_export(filepath=files[name], selected_objects_only=True, export_animation=True,
                              export_materials=False, **options)
    for sleeve in SLEEVES:
        bpy.ops.wm.obj_import(filepath=os.path.join(DATA, f"{sleeve}.obj"))  # default axes: Y up, -Z forward
        obj = bpy.context.selected_objects[0]
        obj.name = sleeve
        select_only(bpy, (obj,))
        files[sleeve] = os.path.join(out, f"{sleeve}.obj")
        bpy.ops.wm.obj_export(filepath=files[sleeve], export_selected_objects=True, apply_modifiers=True,
                              export_materials=False)
    return files


def preserve_volume_difference(bpy, arm, rig, animation, python: str, tmp: str) -> float:
    """Largest distance [m] between Blender's arm with the Armature modifier's Preserve Volume (dual
    quaternion skinning) and its UsdSkel export baked here; the modifier is set back after."""
    modifier = arm.modifiers["Armature"]
    modifier.use_deform_preserve_volume = True
    frames = list(range(1, len(animation) + 1))
    dual_quaternion = evaluated_points(bpy, arm, frames)
    path = os.path.join(tmp, "blender_arm_preserve_volume.usdc")
    select_only(bpy, (arm, rig))
    bpy.ops.wm.usd_export(filepath=path, selected_objects_only=True, export_animation=True, export_materials=False)
    modifier.use_deform_preserve_volume = False
    (baked,) = read_in_project(python, [f"{path}:{ARM_PRIM}"], tmp)
    return float(np.abs(z_up(baked["samples"]) - dual_quaternion).max())


def other_deformers(bpy, arm, rig, animation, python: str, tmp: str, check) -> dict:
    """A shape key (the upper arm bulging) keyed over the first frames, then a Displace modifier after the
    Armature: which exports carry them. Returns the largest distances [m] of the exports that do not."""
    basis = arm.shape_key_add(name="Basis")
    bulge = arm.shape_key_add(name="bulge")
    for v, rest in zip(bulge.data, basis.data):
        if -HALF_LENGTH < rest.co.x < -RADIUS:
            v.co = (rest.co.x, 1.15 * rest.co.y, 1.15 * rest.co.z)
    frames = len(animation) - 1
    for frame, value in ((1, 0.0), (1 + frames // 4, 1.0)):
        bulge.value = value
        bulge.keyframe_insert("value", frame=frame)
    variants = {"shape key, Armatures on": {}, "shape key, Armatures and Shape Keys off": {"export_armatures": False, "export_shapekeys": False},
                "shape key, Armatures off, Shape Keys on": {"export_armatures": False},
                "Displace modifier, Armatures on": {}, "Displace modifier, Armatures and Shape Keys off": {"export_armatures": False, "export_shapekeys": False}}
    select_only(bpy, (arm, rig))
    errors, wanted = {}, {}
    for name, options in variants.items():
        if name.startswith("Displace") and "Displace" not in arm.modifiers:  # the arm inflating by 3 mm
            displace = arm.modifiers.new("Displace", "DISPLACE")
            displace.direction, displace.mid_level = "NORMAL", 0.0
            for frame, strength in ((1, 0.0), (1 + frames // 2, 0.003)):
                displace.strength = strength
                displace.keyframe_insert("strength", frame=frame)
        wanted[name] = evaluated_points(bpy, arm, range(1, frames + 2))
        path = os.path.join(tmp, f"blender_arm_{len(errors)}.usdc")
        bpy.ops.wm.usd_export(filepath=path, selected_objects_only=True, export_animation=True, export_materials=False, **options)
        (got,) = read_in_project(python, [f"{path}:{ARM_PRIM}"], tmp)
        errors[name] = float(np.abs(z_up(got["samples"]) - wanted[name]).max()) if "samples" in got else float("inf")
    arm.modifiers.remove(arm.modifiers["Displace"])
    arm.shape_key_clear()
    for name in ("shape key, Armatures on", "shape key, Armatures and Shape Keys off", "Displace modifier, Armatures and Shape Keys off"):
        check(f"{name}: read equals Blender's evaluated arm", errors[name] < TOLERANCE, f"max |error| {errors[name]:.2e} m")
    lost = {name: errors[name] for name in ("shape key, Armatures off, Shape Keys on", "Displace modifier, Armatures on")}
    moved = {"shape key, Armatures off, Shape Keys on": float(np.abs(wanted["shape key, Armatures on"] - animation).max()),
             "Displace modifier, Armatures on": float(np.abs(wanted["Displace modifier, Armatures on"] - wanted["shape key, Armatures on"]).max())}
    for name, err in lost.items():  # Blender's export leaves the armature's motion, or the modifier, out of the file
        what = "the shape key moves the arm" if name.startswith("shape") else "the modifier moves it"
        print(f"info {name}: Blender's file is up to {err:.4f} m off its evaluated arm ({what} up to {moved[name]:.4f} m)")
    return lost


def imported_meshes(bpy, result: str, names) -> dict:
    """The result stage imported into an empty Blender scene: {name: mesh object}."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = FPS
    bpy.ops.wm.usd_import(filepath=result)
    by_name = {obj.name: obj for obj in bpy.context.scene.objects}
    return {name: by_name.get(name) for name in names}


# -- in the project's environment (--read) ---------------------------------------------------------


def read_for_blender(spec: str, out: str) -> None:
    """Each 'path' or 'path:prim' of spec (comma-separated) read with airmesh_warp.mesh_io, into one .npz:
    points, times, samples, triangles of each, or its error message."""
    from airmesh_warp.errors import InputError
    from airmesh_warp.mesh_io import read_mesh

    arrays = {}
    for k, item in enumerate(spec.split(",")):
        path, _, prim = item.partition(":")
        try:
            m = read_mesh(path, prim or None, f"file {k}")
        except InputError as exc:
            arrays[f"{k}_error"] = np.array(str(exc))
            continue
        arrays[f"{k}_points"], arrays[f"{k}_triangles"] = m.points, m.triangles
        if m.samples is not None:
            arrays[f"{k}_times"], arrays[f"{k}_samples"] = m.times, m.samples
    np.savez(out, **arrays)


def read_in_project(python: str, items: list[str], tmp: str) -> list[dict]:
    path = os.path.join(tmp, f"read_{len(os.listdir(tmp))}.npz")
    subprocess.run([python, os.path.abspath(__file__), "--read", ",".join(items), "--read-out", path], check=True)
    with np.load(path) as z:
        return [{key.split("_", 1)[1]: z[key] for key in z.files if key.split("_", 1)[0] == str(k)} for k in range(len(items))]


# -- the round trip ----------------------------------------------------------------------------------


class Checks:
    def __init__(self):
        self.rows = []

    def __call__(self, name: str, ok: bool, detail: str = "") -> bool:
        self.rows.append({"check": name, "ok": bool(ok), "detail": detail})
        print(f"{'ok  ' if ok else 'FAIL'} {name}{': ' + detail if detail else ''}", flush=True)
        return bool(ok)


def write_report(report: dict, check: Checks, path: str) -> list:
    """``report`` with the check rows, the date and the commit, as JSON to ``path``; the failed rows."""
    report["checks"] = check.rows
    report["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    report["commit"] = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        json.dump(report, f, indent=1)
    return [r for r in check.rows if not r["ok"]]


def scene_toml(frames: int) -> str:
    """scenes/data/sleeves_on_blender_arm.toml with ``frames``: its files have the names of the round trip's."""
    with open(os.path.join(DATA, "sleeves_on_blender_arm.toml"), encoding="utf-8") as f:
        text = f.read()
    assert "frames = 48\n" in text and f'prim = "{ARM_PRIM}"' in text
    return text.replace("frames = 48\n", f"frames = {frames}\n")


def round_trip(args, check: Checks, tmp: str) -> dict:
    import bpy

    report = {"blender": bpy.app.version_string, "frames": args.frames, "fps": FPS, "jitter_m": args.jitter}
    check("bpy imports, usd_export and usd_import exist", hasattr(bpy.ops.wm, "usd_export") and hasattr(bpy.ops.wm, "usd_import"),
          f"Blender {bpy.app.version_string}, headless ({'background' if bpy.app.background else 'ui'})")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm, rig = build_rig(bpy, args.frames, args.jitter)
    blender_frames = list(range(1, args.frames + 2))
    animation = evaluated_points(bpy, arm, blender_frames)  # Blender's own deformed arm, Z-up
    moved = float(np.abs(animation - animation[0]).max())
    check("the rig deforms the arm in Blender", moved > 0.05, f"largest vertex travel {moved:.3f} m over {args.frames} frames")
    report["preserve_volume_m"] = preserve_volume_difference(bpy, arm, rig, animation, args.project_python, tmp)
    print(f"info Preserve Volume (dual quaternions) on: UsdSkel baked differs from Blender by up to "
          f"{report['preserve_volume_m']:.4f} m (UsdSkel skins linearly: untick Armatures and Shape Keys to export such a rig)")
    files = export_blender_files(bpy, arm, rig, tmp)
    report["files_kb"] = {k: round(os.path.getsize(v) / 1024, 1) for k, v in files.items()}

    variants = ("skel", "points", "skel_y_up", "skel_triangulated", "points_viewport", "mesh_only")
    *read, mesh_only = read_in_project(args.project_python, [f"{files[k]}:{ARM_PRIM}" for k in variants], tmp)
    sleeves = read_in_project(args.project_python, [files[s] for s in SLEEVES] + [os.path.join(DATA, f"{s}.obj") for s in SLEEVES], tmp)
    skel = read[0]
    expected = animation  # Z-up; the reader gives Y-up
    for name, got in zip(("UsdSkel (Armatures on)", "baked points (Armatures off)", "UsdSkel, Convert Orientation (Y up)",
                          "UsdSkel, Triangulate Meshes", "baked points, Use Settings for Viewport"), read):
        if not check(f"{name}: read by mesh_io", "error" not in got and "samples" in got, str(got.get("error", ""))):
            continue
        err = float(np.abs(z_up(got["samples"]) - expected).max()) if got["samples"].shape == expected.shape else float("inf")
        times_ok = np.allclose(got["times"], np.arange(len(blender_frames)) / FPS)
        check(f"{name}: every frame equals Blender's evaluated arm", err < TOLERANCE and times_ok,
              f"{len(got['times'])} samples, max |error| {err:.2e} m, times {'' if times_ok else 'NOT '}(f - 1) / {FPS} s")
        report.setdefault("read_error_m", {})[name] = err
    n_quads = sum(1 for p in arm.data.polygons if len(p.vertices) == 4)
    n_tris = len(arm.data.polygons) - n_quads
    check("quads of Blender's export split into triangles", "triangles" in skel and len(skel["triangles"]) == 2 * n_quads + n_tris,
          f"{n_quads} quads + {n_tris} triangles -> {len(skel.get('triangles', []))} triangles")
    check("Blender's Triangulate Meshes: as many triangles", "triangles" in read[3] and len(read[3]["triangles"]) == 2 * n_quads + n_tris)
    check("the mesh exported without its armature is refused, naming the fix", "error" in mesh_only and "armature" in str(mesh_only.get("error")),
          str(mesh_only.get("error", "read without an error"))[-160:])
    for s, exported, original in zip(SLEEVES, sleeves[:2], sleeves[2:]):
        same = exported["points"].shape == original["points"].shape and np.array_equal(exported["triangles"], original["triangles"])
        err = float(np.abs(exported["points"] - original["points"]).max()) if same else float("inf")
        check(f"{s}: Blender's OBJ export keeps vertices, order and axes", same and err < TOLERANCE, f"max |error| {err:.2e} m")

    report["lost_in_export_m"] = other_deformers(bpy, arm, rig, animation, args.project_python, tmp, check)

    scene_path = os.path.join(tmp, "sleeves_on_blender_arm.toml")
    with open(scene_path, "w", encoding="utf-8") as f:
        f.write(scene_toml(args.frames))
    result = os.path.join(tmp, "result.usdc")
    t = time.perf_counter()
    run = subprocess.run([args.project_python, "-m", "airmesh_warp", "run", scene_path, "--device", "cpu", "--out", result,
                          "--json", "--quiet"], capture_output=True, text=True)
    summary = json.loads(run.stdout) if run.returncode == 0 and run.stdout.strip() else {}
    report["run"] = {"rc": run.returncode, "wall_s": round(time.perf_counter() - t, 1), **{k: summary.get(k) for k in (
        "frames", "max_inverted", "intersections", "ms_per_frame", "substeps_mean", "retries", "unresolved_frames")}}
    if not check("airmesh run on Blender's UsdSkel body", run.returncode == 0, f"exit {run.returncode} {run.stderr.strip()[-300:]}"):
        return report
    check("the run is clean: no intersecting pair (exact check), no inverted tet", summary["intersections"] == 0 and summary["max_inverted"] == 0,
          f"intersections={summary['intersections']} max_inverted={summary['max_inverted']} frames={summary['frames']}")

    names = (*SLEEVES, "arm")
    stage = dict(zip(names, read_in_project(args.project_python, [f"{result}:/World/Objects/{s}" for s in SLEEVES]
                                              + [f"{result}:/World/Colliders/arm"], tmp)))
    imported = imported_meshes(bpy, result, names)
    scene = bpy.context.scene
    check("Blender's importer sets the frame range", (scene.frame_start, scene.frame_end) == (0, args.frames),
          f"frames {scene.frame_start} .. {scene.frame_end} at {scene.render.fps} fps")
    probe = sorted({0, args.frames // 4, args.frames // 2, args.frames})
    for name in names:
        obj, want = imported[name], stage[name]
        if not check(f"{name}: imported as a mesh", obj is not None and obj.type == "MESH", f"{obj.type if obj else 'missing'}"):
            continue
        check(f"{name}: imported with its material", obj.active_material is not None,
              obj.active_material.name if obj.active_material else "none")
        got = evaluated_points(bpy, obj, probe)
        want = z_up(want["samples"][probe]) if "samples" in want else None
        err = float(np.abs(got - want).max()) if want is not None and got.shape == want.shape else float("inf")
        travel = float(np.abs(got - got[0]).max())
        check(f"{name}: evaluated at frames {probe} equals the stage's points", err < TOLERANCE, f"max |error| {err:.2e} m")
        check(f"{name}: its vertices move over the frames", travel > 0.01, f"largest travel {travel:.3f} m")
        if name == "arm":
            err = float(np.abs(got - animation[probe]).max())
            check("arm: the simulated collider is Blender's animation, frame for frame", err < TOLERANCE,
                  f"max |error| {err:.2e} m against the rig in Blender (frame f + 1)")
    frame_rate_of_import(args, check, scene_path, tmp)
    return report


def frame_rate_of_import(args, check: Checks, scene_path: str, tmp: str) -> None:
    """A stage at 60 fps imported into Blender's 24 fps scene: what frame f shows, and the scene's rate."""
    import bpy

    result = os.path.join(tmp, "result_60fps.usdc")
    frames = 6
    run = subprocess.run([args.project_python, "-m", "airmesh_warp", "run", scene_path, "--device", "cpu", "--fps", "60",
                          "--frames", str(frames), "--out", result, "--quiet"], capture_output=True, text=True)
    if not check("airmesh run --fps 60", run.returncode == 0, run.stderr.strip()[-200:]):
        return
    (arm,) = read_in_project(args.project_python, [f"{result}:/World/Colliders/arm"], tmp)
    obj = imported_meshes(bpy, result, ("arm",))["arm"]
    got = evaluated_points(bpy, obj, range(frames + 1))
    err = float(np.abs(got - z_up(arm["samples"])).max())
    fps = bpy.context.scene.render.fps
    check("a 60 fps stage in a 24 fps Blender scene: frame f shows time code f, the scene stays at 24 fps",
          err < TOLERANCE and fps == FPS, f"max |error| {err:.2e} m, scene at {fps} fps after the import")


def write_data(frames_kept: int, jitter: float) -> None:
    """Blender's files that the project keeps: scenes/data/blender_arm_skel.usdc (the whole animation, 48
    frames; sleeves_on_blender_arm.toml loads it) and, for tests/test_blender_files.py, tests/data/:
    blender_arm_points.usdc (its first frames_kept + 1 frames as baked points, without normals: they are
    large), blender_arm_mesh_only.usdc (the arm exported without its armature) and blender_cube.obj
    (Blender's default cube through its OBJ exporter: normals and texture coordinates per face corner)."""
    import bpy

    tests_data = os.path.join(ROOT, "tests", "data")
    os.makedirs(tests_data, exist_ok=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm, rig = build_rig(bpy, 48, jitter)
    written = []
    for path, objects, frames, armatures, normals in (
            (os.path.join(DATA, "blender_arm_skel.usdc"), (arm, rig), 48, True, True),
            (os.path.join(tests_data, "blender_arm_points.usdc"), (arm, rig), frames_kept, False, False),
            (os.path.join(tests_data, "blender_arm_mesh_only.usdc"), (arm,), frames_kept, True, False)):
        bpy.context.scene.frame_end = 1 + frames
        select_only(bpy, objects)
        bpy.ops.wm.usd_export(filepath=path, selected_objects_only=True, export_animation=True, export_armatures=armatures,
                              export_normals=normals, export_materials=False)
        written.append(path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    written.append(os.path.join(tests_data, "blender_cube.obj"))
    bpy.ops.wm.obj_export(filepath=written[-1], export_selected_objects=True, export_materials=False)
    print("wrote", ", ".join(f"{os.path.relpath(p, ROOT)} ({os.path.getsize(p) / 1024:.0f} KB)" for p in written))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=48, help=f"frames of the animation and the run, at {FPS} fps")
    ap.add_argument("--project-python", default=os.path.join(ROOT, ".venv", "bin", "python"),
                    help="a Python with airmesh_warp installed (runs the reader and `airmesh run`)")
    ap.add_argument("--jitter", type=float, default=JITTER,
                    help="m: the arm's vertices moved along their normals by up to this, at random (0: exactly round)")
    ap.add_argument("--keep", help="keep the exported and simulated files in this folder")
    ap.add_argument("--write-data", action="store_true", help="also rewrite the Blender files kept in scenes/data and tests/data")
    ap.add_argument("--json", default=os.path.join(ROOT, "benchmarks", "results", "blender_roundtrip.json"))
    ap.add_argument("--read", help=argparse.SUPPRESS)  # internal: the project-side reader
    ap.add_argument("--read-out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.read:
        read_for_blender(args.read, args.read_out)
        return 0
    check = Checks()
    tmp = tempfile.mkdtemp(prefix="blender_roundtrip_")
    try:
        report = round_trip(args, check, tmp)
        if args.write_data:
            write_data(frames_kept=8, jitter=args.jitter)
        if args.keep:
            shutil.copytree(tmp, args.keep, dirs_exist_ok=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    failed = write_report(report, check, args.json)
    print(f"{len(check.rows) - len(failed)}/{len(check.rows)} checks passed; Blender {report['blender']}; run: {report.get('run')}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
