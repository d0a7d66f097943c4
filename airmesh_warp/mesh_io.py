"""Triangle meshes from the user's files: OBJ and PLY (through meshio), USD Mesh prims (through pxr).

Every reader returns a :class:`MeshData` in the simulator's frame: metres, +Y up. OBJ and PLY carry no
units: they are read as metres, +Y up (what Blender's OBJ exporter writes by default). A USD stage is
converted from its own ``metersPerUnit`` and ``upAxis`` (a Z-up stage, Blender's default, is turned
by -90 degrees about X: (x, y, z) -> (x, z, -y)), and the prim's world transform (its own and its
ancestors' xformOps) is applied. Vertex ids are kept as in the file (pinned vertex ids refer to them); quads and larger convex
polygons are split into triangle fans from their first corner.

A USD prim whose ``points`` are time-sampled (a baked, skinned animation), or whose transform or an
ancestor's is (an animated object), or that is skinned with UsdSkel (baked here, frame by frame over the
stage's time range), gives ``times`` [s, the first sample at 0] and ``samples`` (T, n, 3) at
the union of those time codes; :class:`Interpolator` turns them into positions at any time.
"""

from __future__ import annotations

import heapq
import io
import os
from dataclasses import dataclass

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel

from .errors import InputError

MESH_SUFFIXES = (".obj", ".ply")
USD_SUFFIXES = (".usd", ".usda", ".usdc")


@dataclass
class MeshData:
    points: np.ndarray  # (n, 3) float64 [m], +Y up: the rest (first) positions
    triangles: np.ndarray  # (f, 3) int64
    source: str  # "file" or "file:/Prim", for messages
    times: np.ndarray | None = None  # (T,) [s], increasing, times[0] = 0: time-sampled points
    samples: np.ndarray | None = None  # (T, n, 3) [m], +Y up


def _fan(polygons: list[np.ndarray]) -> np.ndarray:
    """Triangles of (m, k) polygon blocks, each polygon a fan from its first corner."""
    tris = [np.stack([p[:, 0], p[:, j], p[:, j + 1]], axis=1) for p in polygons for j in range(1, p.shape[1] - 1)]
    return np.concatenate(tris).astype(np.int64) if tris else np.zeros((0, 3), np.int64)


def _read_meshio(path: str, what: str) -> MeshData:
    # Imported here: only OBJ and PLY input needs it, and the GPU machines install the project without its
    # dependencies (shared/gpu/stage.sh), where everything else, the built-in garment scene included, runs.
    try:
        import meshio
    except ImportError:
        raise InputError(f"{what}: reading '{path}' needs meshio (pip install meshio)") from None
    try:
        mesh = meshio.read(_obj_without_corner_data(path), "obj") if path.lower().endswith(".obj") else meshio.read(path)
    except Exception as exc:  # meshio raises ReadError, ValueError, IndexError... on a file that is not a mesh
        raise InputError(f"{what}: '{path}' is not a readable mesh ({type(exc).__name__}: {exc})") from None
    polygons = []
    for block in mesh.cells:
        data = np.asarray(block.data)
        if block.type in ("triangle", "quad") or (block.type.startswith("polygon") and data.ndim == 2):
            polygons.append(data.astype(np.int64))
        elif block.type in ("vertex", "line"):
            continue
        else:
            raise InputError(f"{what}: '{path}' has {block.type} cells; a cloth or collider must be a surface of polygons")
    points = np.asarray(mesh.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"{what}: '{path}' does not have 3D vertices")
    tris = _fan(polygons)
    if len(tris) == 0:
        raise InputError(f"{what}: '{path}' has no triangles or polygons")
    return MeshData(points, tris, path)


def _obj_without_corner_data(path: str) -> io.StringIO:
    """The OBJ file without its normals and texture coordinates (``vn``, ``vt``), which the simulator does not
    use: Blender writes them per face corner, meshio takes them as one per vertex and refuses the file."""
    with open(path, encoding="utf-8", errors="replace") as f:
        return io.StringIO("".join(line for line in f if not line.lstrip().startswith(("vn ", "vt ", "vn\t", "vt\t"))))


def _stage_frame(stage):
    """(scale to metres, 3x3 matrix to +Y up) of a stage."""
    scale = float(UsdGeom.GetStageMetersPerUnit(stage))
    if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z:
        to_y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    else:
        to_y = np.eye(3)
    return scale, to_y


def _read_usd(path: str, prim_path: str | None, what: str) -> MeshData:
    if not prim_path:
        raise InputError(f"{what}: '{path}' is a USD file: give the Mesh prim as prim = \"/Path\"")
    try:
        stage = Usd.Stage.Open(path)
    except Exception as exc:  # pxr raises Tf.ErrorException
        raise InputError(f"{what}: '{path}' cannot be opened as USD ({str(exc).strip().splitlines()[-1][:200]})") from None
    if not Sdf.Path.IsValidPathString(prim_path) or not Sdf.Path(prim_path).IsAbsolutePath():
        raise InputError(f"{what}: prim '{prim_path}' is not an absolute USD path")
    prim = stage.GetPrimAtPath(prim_path)
    where = f"'{path}' prim '{prim_path}'"
    if not prim.IsValid():
        raise InputError(f"{what}: {where} does not exist")
    if not prim.IsA(UsdGeom.Mesh):
        raise InputError(f"{what}: {where} is a {prim.GetTypeName() or 'typeless prim'}, not a Mesh")
    if prim.HasAPI(UsdSkel.BindingAPI):
        _bake_skinning(stage, prim, what, where)
    mesh = UsdGeom.Mesh(prim)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get() or [], dtype=np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int64)
    if len(counts) == 0 or counts.min() < 3 or counts.sum() != len(indices):
        raise InputError(f"{what}: {where} has no valid faces (faceVertexCounts / faceVertexIndices)")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    polygons = [indices[starts[counts == k][:, None] + np.arange(k)[None, :]] for k in np.unique(counts)]
    tris = _fan(polygons)
    attr = mesh.GetPointsAttr()
    # Time-sampled points (a deformation: skinning, modifiers) and time-sampled transforms of the prim or
    # its ancestors (an object's own animation) both move the body: sampled at the union of their times.
    xform_codes = set()
    for p in _self_and_ancestors(prim):
        if p.IsA(UsdGeom.Xformable):
            xform_codes.update(UsdGeom.Xformable(p).GetTimeSamples())
    codes = sorted(set(attr.GetTimeSamples()) | xform_codes)
    scale, to_y = _stage_frame(stage)

    def world(code) -> np.ndarray:
        t = Usd.TimeCode(code) if code is not None else Usd.TimeCode.Default()
        points = attr.Get(t)  # held before the first and after the last sample, linear in between
        if points is None or len(points) == 0:
            raise InputError(f"{what}: {where} has no points")
        xf = np.asarray(UsdGeom.XformCache(t).GetLocalToWorldTransform(prim), dtype=np.float64)  # row vectors
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3) @ xf[:3, :3] + xf[3, :3]
        return (p * scale) @ to_y.T

    if len(codes) > 1:
        samples = [world(c) for c in codes]
        if len({s.shape for s in samples}) != 1:
            raise InputError(f"{what}: {where}: the number of points changes between time samples")
        tcps = stage.GetTimeCodesPerSecond() or 24.0
        times = (np.asarray(codes, dtype=np.float64) - codes[0]) / tcps
        return MeshData(samples[0], tris, f"{path}:{prim_path}", times, np.stack(samples))
    return MeshData(world(codes[0] if codes else None), tris, f"{path}:{prim_path}")


def _bake_skinning(stage, prim, what: str, where: str) -> None:
    """A mesh skinned with UsdSkel (Blender's export with *Armatures*): its skinning baked into time-sampled
    points over the stage's time range, in the stage's session layer (in memory; the file is not changed)."""
    if not UsdSkel.BindingAPI(prim).GetInheritedSkeleton():
        raise InputError(f"{what}: {where} has skinning weights (UsdSkel) but no skeleton, so its animation is not in the "
                         "file: export the armature with it (Blender: select both) or bake the points (Blender: untick Armatures and Shape Keys)")
    root = next((p for p in _self_and_ancestors(prim) if p.IsA(UsdSkel.Root)), None)
    if root is None:
        raise InputError(f"{what}: {where} is bound to a skeleton but lies under no SkelRoot")
    if not stage.HasAuthoredTimeCodeRange():
        raise InputError(f"{what}: {where} is skinned (UsdSkel): the stage needs startTimeCode and endTimeCode to bake it")
    stage.SetEditTarget(stage.GetSessionLayer())
    if not UsdSkel.BakeSkinning(UsdSkel.Root(root), Gf.Interval(stage.GetStartTimeCode(), stage.GetEndTimeCode())):
        raise InputError(f"{what}: {where}: its UsdSkel skinning could not be baked")


def _self_and_ancestors(prim):
    while prim and prim.GetPath() != prim.GetPath().absoluteRootPath:
        yield prim
        prim = prim.GetParent()


def read_mesh(path: str, prim: str | None = None, what: str = "mesh") -> MeshData:
    """The triangle mesh in ``path`` (OBJ, PLY, or a USD Mesh prim ``prim``); InputError naming ``what``
    (for example "cloth 'shirt'") and the file when it is missing or not a mesh."""
    if not os.path.isfile(path):
        raise InputError(f"{what}: mesh file '{path}' does not exist")
    suffix = os.path.splitext(path)[1].lower()
    if suffix in USD_SUFFIXES:
        data = _read_usd(path, prim, what)
    elif suffix in MESH_SUFFIXES:
        if prim:
            raise InputError(f"{what}: 'prim' is for USD files, '{path}' is {suffix[1:].upper()}")
        data = _read_meshio(path, what)
    else:
        raise InputError(f"{what}: '{path}' is not a mesh file (.obj, .ply, .usd, .usda or .usdc)")
    if not np.all(np.isfinite(data.points)) or (data.samples is not None and not np.all(np.isfinite(data.samples))):
        raise InputError(f"{what}: {data.source} has a non-finite vertex position")
    if data.triangles.min() < 0 or data.triangles.max() >= len(data.points):
        raise InputError(f"{what}: {data.source}: a face references a vertex outside 0..{len(data.points) - 1}")
    return data


class Interpolator:
    """Positions (n, 3) at time t [s] from time samples, linear in between, held before and after."""

    def __init__(self, times: np.ndarray, samples: np.ndarray):
        self.times = np.asarray(times, dtype=np.float64)
        self.samples = np.asarray(samples, dtype=np.float64)

    def __call__(self, t: float) -> np.ndarray:
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        if k < 0:
            return self.samples[0]
        if k >= len(self.times) - 1:
            return self.samples[-1]
        u = (t - self.times[k]) / (self.times[k + 1] - self.times[k])
        return (1.0 - u) * self.samples[k] + u * self.samples[k + 1]


def weld_coincident(mesh: MeshData) -> tuple[MeshData, np.ndarray]:
    """The mesh with the vertices at exactly one point merged into the first of them (panels of a garment whose
    seams were exported unwelded), in the file's order otherwise; and each file vertex's new id."""
    _, first, inverse = np.unique(mesh.points, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    new_id = np.empty(len(order), np.int64)
    new_id[order] = np.arange(len(order))
    kept = first[order]
    of_file = new_id[inverse.reshape(-1)]
    samples = None if mesh.samples is None else mesh.samples[:, kept]
    return MeshData(mesh.points[kept], of_file[mesh.triangles], mesh.source, mesh.times, samples), of_file


def refine_long_edges(mesh: MeshData, allowed) -> tuple[MeshData, list]:
    """The mesh with its edges longer than ``allowed`` split at their midpoints, the longest first (longest-edge
    bisection: no hanging vertex, and an edge split is the longest of both its triangles within a round, so the
    angles stay bounded), its time samples split alike; and each new vertex's two parents (with_midpoints). The
    file's vertices keep their ids; the new ones follow. ``allowed``: a length [m], or a function of the edges'
    end points (e, 2, 3) giving each one's, evaluated again after each round of splits. Used for colliders of a
    few large triangles (a floor quad, a table top), whose air to a cloth just over them was flat tets that the
    build cut (garments.COLLIDER_FLATNESS)."""
    points = np.asarray(mesh.points, dtype=np.float64)
    new_points, parents = [], []
    tris = np.asarray(mesh.triangles, dtype=np.int64).tolist()
    edges: dict[tuple, list] = {}  # (low, high) -> the triangles that have it
    for k, t in enumerate(tris):
        for j in range(3):
            edges.setdefault(_edge_key(t[j], t[(j + 1) % 3]), []).append(k)

    def at(v: int) -> np.ndarray:
        return points[v] if v < len(points) else new_points[v - len(points)]

    while True:
        keys = list(edges)
        ends = np.array([[at(a), at(b)] for a, b in keys])
        lengths = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
        limit = allowed(ends) if callable(allowed) else np.full(len(keys), float(allowed))
        heap = [(-lengths[k], keys[k]) for k in np.nonzero(lengths > limit)[0].tolist()]
        if not heap:
            break
        heapq.heapify(heap)
        while heap:  # the round's edges, longest first; the edges its splits make wait for the next round
            _, (a, b) = heapq.heappop(heap)
            m = len(points) + len(new_points)
            new_points.append(0.5 * (at(a) + at(b)))
            parents.append((a, b))
            for k in edges.pop((a, b)):
                t = tris[k]
                i = t.index(a)
                u, v, c = (a, b, t[(i + 2) % 3]) if t[(i + 1) % 3] == b else (b, a, t[(i + 1) % 3])  # t is (u, v, c) rotated
                k2 = len(tris)
                tris[k] = [u, m, c]
                tris.append([m, v, c])
                edges[_edge_key(v, c)] = [k2 if x == k else x for x in edges[_edge_key(v, c)]]
                edges[_edge_key(m, c)] = [k, k2]
                edges.setdefault(_edge_key(u, m), []).append(k)
                edges.setdefault(_edge_key(m, v), []).append(k2)
    if not parents:
        return mesh, parents
    samples = None if mesh.samples is None else with_midpoints(mesh.samples, parents)
    return MeshData(np.vstack([points, new_points]), np.asarray(tris, dtype=np.int64), mesh.source, mesh.times, samples), parents


def with_midpoints(points: np.ndarray, parents: list) -> np.ndarray:
    """``points`` (..., n, 3) followed by refine_long_edges' new vertices, each the midpoint of its ``parents`` pair
    (in order: a pair may name an earlier new vertex)."""
    n = points.shape[-2]
    out = np.concatenate([points, np.empty(points.shape[:-2] + (len(parents), 3))], axis=-2)
    for j, (a, b) in enumerate(parents):
        out[..., n + j, :] = 0.5 * (out[..., a, :] + out[..., b, :])
    return out


def _edge_key(a: int, b: int) -> tuple:
    return (a, b) if a < b else (b, a)
