"""USD stage writer: one stage per run, built in memory and written atomically on ``save``.

Layout (see docs/CONTRACT.md, "USD stage")::

    /World                 Xform   int airmesh:invertedCount, float airmesh:minQuality,
                                   int airmesh:flips, int airmesh:substeps (the substeps the
                                   frame took), int airmesh:retries (time-sampled per frame)
    /World/Objects         Xform
    /World/Objects/<name>  Mesh | BasisCurves (linear)   token airmesh:kind
    /World/Colliders       Xform
    /World/Colliders/<name> Mesh | BasisCurves           token airmesh:kind = "collider"
    /World/Air             Mesh (2D) | TetMesh (3D)      points = every particle, topology at
                                                        time 0 and at every changed frame,
                                                        uniform primvar airmesh:quality
    /World/AirSurface      Mesh (3D only)                the TetMesh's surface faces, same points
    /World/Looks/<name>    Material (UsdPreviewSurface)  one per object, "colliders", "air";
                                                        bound to every prim above

The stage lives in an in-memory layer until :meth:`StageWriter.save`, which exports it atomically
(``usd_files.save_layer``: a temporary file next to the target, renamed into place). A crash never
leaves a half-written file at the target path.
"""

from __future__ import annotations

import colorsys
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdShade, Vt

from .errors import InputError
from .usd_files import SUPPORTED_EXTENSIONS, check_writable, extension_of, remove_stale_temporaries, save_layer

__all__ = ["PrimSpec", "StageWriter", "check_writable", "object_color", "remove_stale_temporaries", "SUPPORTED_EXTENSIONS"]

KINDS = ("solid", "sheet", "strand", "collider")

# Colours (linear RGB): objects by index (object_color), colliders a neutral grey, the air a light,
# semi-transparent blue.
_COLLIDER_COLOR = (0.45, 0.45, 0.48)
_AIR_COLOR = (0.70, 0.85, 1.00)
_AIR_OPACITY = 0.25


def object_color(k: int) -> tuple[float, float, float]:
    """The colour of object ``k`` (its index in the scene): hues a golden ratio of a turn apart, so
    neighbours in the list (stacked layers) differ strongly and no two objects get the same colour."""
    return colorsys.hsv_to_rgb((0.05 + 0.618033988749895 * k) % 1.0, 0.7, 0.85)


@dataclass
class PrimSpec:
    """One object or collider prim.

    ``indices`` are global particle indices (solver order) of this prim's vertices in prim-local
    order; ``faces`` are triangles and ``curves`` polylines in LOCAL indices. A prim with faces is
    a Mesh, otherwise one with curves is a linear BasisCurves. ``closed=True``: the curves are closed
    loops (a container's walls), written with ``wrap = "periodic"``, each point once (a repeated
    first index at the end is dropped). ``animated=False``: the points are written once, from the
    first frame added, as a static (not time-sampled) value.
    """

    name: str
    kind: str
    indices: np.ndarray
    faces: np.ndarray | None = None
    curves: list[np.ndarray] | None = None
    animated: bool = True
    closed: bool = False


# ----------------------------------------------------------------------------------------------
# Values
# ----------------------------------------------------------------------------------------------


def _dict_value(key: str, v: Any):
    """A Python/numpy value as something VtDictionary stores with a proper USD type."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        v = int(v)
        if not -(2**63) <= v < 2**63:
            raise InputError(f"parameter {key!r} = {v} does not fit a 64-bit integer")
        return v  # stored as int, or int64 when it does not fit 32 bits
    if isinstance(v, (float, np.floating)):
        return float(v)
    if isinstance(v, (str, np.str_)):
        return str(v)
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    if isinstance(v, dict):
        return {str(k): _dict_value(f"{key}.{k}", x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        items = list(np.asarray(v).reshape(-1).tolist()) if isinstance(v, np.ndarray) else list(v)
        if all(isinstance(x, (bool, np.bool_)) for x in items):
            return Vt.BoolArray([bool(x) for x in items])
        if all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in items):
            return Vt.Int64Array([int(x) for x in items])
        if all(isinstance(x, (int, float, np.integer, np.floating)) for x in items):
            return Vt.DoubleArray([float(x) for x in items])
        if all(isinstance(x, str) for x in items):
            return Vt.StringArray(items)
    raise InputError(f"parameter {key!r} has a value of type {type(v).__name__} that USD cannot store")


def _identifier(name: str, taken: set[str]) -> str:
    ident = Tf.MakeValidIdentifier(str(name)) if name else "_"
    base, k = ident, 1
    while ident in taken:
        ident = f"{base}_{k}"
        k += 1
    taken.add(ident)
    return ident


def _vec3f(a: np.ndarray) -> Vt.Vec3fArray:
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32))


def _extent(p: np.ndarray, pad: float = 0.0) -> Vt.Vec3fArray:
    if len(p) == 0:
        return Vt.Vec3fArray([Gf.Vec3f(0.0), Gf.Vec3f(0.0)])
    lo = p.min(axis=0) - pad
    hi = p.max(axis=0) + pad
    return _vec3f(np.stack((lo, hi)))


def _tet_surface(tets: np.ndarray) -> np.ndarray:
    """Boundary triangles (faces used by one tet), outward for positively oriented tets."""
    if len(tets) == 0:
        return np.zeros((0, 3), np.int64)
    a, b, c, d = tets.T
    faces = np.concatenate(
        [np.stack(f, axis=1) for f in ((a, c, b), (a, b, d), (a, d, c), (b, c, d))]
    ).astype(np.int64)
    key = np.sort(faces, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return faces[counts[inv.reshape(-1)] == 1]


# ----------------------------------------------------------------------------------------------
# Writer
# ----------------------------------------------------------------------------------------------


class StageWriter:
    """Collects a run's frames in an in-memory stage; :meth:`save` writes it atomically."""

    def __init__(
        self,
        path,
        *,
        fps: float,
        scene_name: str,
        dimension: int,
        parameters: dict,
        objects: list[PrimSpec],
        colliders: list[PrimSpec],
        write_air: bool,
        version: str,
    ):
        self.path = os.fspath(path)
        self._ext = extension_of(self.path)
        check_writable(self.path)
        if dimension not in (2, 3):
            raise ValueError(f"dimension must be 2 or 3, got {dimension!r}")
        if not (fps > 0):
            raise InputError(f"fps must be positive, got {fps!r}")
        self.dimension = int(dimension)
        self.write_air = bool(write_air)
        self._last_frame: int | None = None
        self._first_frame_written = False
        self._air_topology: np.ndarray | None = None
        self._closed = False
        self._saved = False
        self._curve_width: float | None = None
        self.prim_paths: list[str] = []  # object prims, then collider prims, in the given order

        self.stage = Usd.Stage.CreateInMemory()
        st = self.stage
        layer = st.GetRootLayer()
        UsdGeom.SetStageUpAxis(st, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(st, 1.0)
        st.SetTimeCodesPerSecond(float(fps))
        st.SetFramesPerSecond(float(fps))
        st.SetStartTimeCode(0)
        st.SetEndTimeCode(0)
        layer.customLayerData = {
            "airmesh:version": str(version),
            "airmesh:scene": str(scene_name),
            "airmesh:dimension": int(dimension),
            "airmesh:parameters": _dict_value("parameters", dict(parameters)),
        }

        world = UsdGeom.Xform.Define(st, "/World")
        st.SetDefaultPrim(world.GetPrim())
        UsdGeom.Xform.Define(st, "/World/Objects")
        UsdGeom.Xform.Define(st, "/World/Colliders")
        wp = world.GetPrim()
        self._a_inverted = wp.CreateAttribute("airmesh:invertedCount", Sdf.ValueTypeNames.Int, custom=True)
        self._a_minq = wp.CreateAttribute("airmesh:minQuality", Sdf.ValueTypeNames.Float, custom=True)
        self._a_flips = wp.CreateAttribute("airmesh:flips", Sdf.ValueTypeNames.Int, custom=True)
        self._a_substeps = wp.CreateAttribute("airmesh:substeps", Sdf.ValueTypeNames.Int, custom=True)
        self._a_retries = wp.CreateAttribute("airmesh:retries", Sdf.ValueTypeNames.Int, custom=True)

        UsdGeom.Scope.Define(st, "/World/Looks")
        looks: set[str] = {"colliders", "air"}  # material names taken

        self._prims: list[tuple[PrimSpec, Any, np.ndarray, float]] = []
        taken_o: set[str] = set()
        taken_c: set[str] = set()
        for k, spec in enumerate(objects):
            if spec.kind not in ("solid", "sheet", "strand"):
                raise ValueError(f"object {spec.name!r} has kind {spec.kind!r}")
            geom = self._define(spec, "/World/Objects", taken_o)
            color = object_color(k)
            self._paint(geom, self._material(_identifier(geom.GetPrim().GetName(), looks), color), color)
        collider_look = self._material("colliders", _COLLIDER_COLOR) if colliders else None
        for spec in colliders:
            if spec.kind != "collider":
                raise ValueError(f"collider {spec.name!r} has kind {spec.kind!r}")
            self._paint(self._define(spec, "/World/Colliders", taken_c), collider_look, _COLLIDER_COLOR)

        self._air = None
        if self.write_air:
            if self.dimension == 2:
                air = UsdGeom.Mesh.Define(st, "/World/Air")
                air.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
                air.CreateDoubleSidedAttr(True)
                self._air_counts = air.CreateFaceVertexCountsAttr()
                self._air_indices = air.CreateFaceVertexIndicesAttr()
            else:
                air = UsdGeom.TetMesh.Define(st, "/World/Air")
                self._air_indices = air.CreateTetVertexIndicesAttr()
                self._air_surface = air.CreateSurfaceFaceVertexIndicesAttr()
            air.GetPrim().CreateAttribute("airmesh:kind", Sdf.ValueTypeNames.Token, custom=True).Set("air")
            air_look = self._material("air", _AIR_COLOR, _AIR_OPACITY)
            self._paint(air, air_look, _AIR_COLOR, _AIR_OPACITY)
            self._air_points = air.CreatePointsAttr()
            self._air_extent = air.CreateExtentAttr()
            self._surface = None
            if self.dimension == 3:
                # The TetMesh's boundary faces as a plain Mesh, for tools that cannot read a TetMesh.
                surface = UsdGeom.Mesh.Define(st, "/World/AirSurface")
                surface.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
                surface.CreateDoubleSidedAttr(True)
                self._paint(surface, air_look, _AIR_COLOR, _AIR_OPACITY)
                self._surface = (
                    surface.CreateFaceVertexCountsAttr(), surface.CreateFaceVertexIndicesAttr(),
                    surface.CreatePointsAttr(), surface.CreateExtentAttr(),
                )
            self._air_quality = UsdGeom.PrimvarsAPI(air).CreatePrimvar(
                "airmesh:quality", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.uniform
            )
            self._air = air

    # -- setup -------------------------------------------------------------------------------

    def _define(self, spec: PrimSpec, parent: str, taken: set[str]) -> None:
        st = self.stage
        path = Sdf.Path(parent).AppendChild(_identifier(spec.name, taken))
        idx = np.asarray(spec.indices, dtype=np.int64).reshape(-1)
        if spec.faces is not None and len(spec.faces):
            faces = np.asarray(spec.faces, dtype=np.int64).reshape(-1, 3)
            if faces.size and (faces.min() < 0 or faces.max() >= len(idx)):
                raise ValueError(f"prim {spec.name!r}: face index out of range")
            geom = UsdGeom.Mesh.Define(st, path)
            geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            geom.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
            geom.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.reshape(-1).astype(np.int32)))
            if self.dimension == 2:
                geom.CreateDoubleSidedAttr(True)
            curve = False
        elif spec.curves is not None and len(spec.curves):
            curves = [np.asarray(c, dtype=np.int64).reshape(-1) for c in spec.curves]
            if spec.closed:
                curves = [c[:-1] if len(c) > 1 and c[0] == c[-1] else c for c in curves]
            least = 3 if spec.closed else 2
            for c in curves:
                if len(c) < least or c.min() < 0 or c.max() >= len(idx):
                    raise ValueError(f"prim {spec.name!r}: bad curve (needs >= {least} valid local indices)")
            # BasisCurves vertices are consecutive per curve: remap through a per-curve order.
            order = np.concatenate(curves)
            idx = idx[order]
            geom = UsdGeom.BasisCurves.Define(st, path)
            geom.CreateTypeAttr(UsdGeom.Tokens.linear)
            geom.CreateWrapAttr(UsdGeom.Tokens.periodic if spec.closed else UsdGeom.Tokens.nonperiodic)
            geom.CreateCurveVertexCountsAttr(Vt.IntArray([len(c) for c in curves]))
            curve = True
        else:
            raise ValueError(f"prim {spec.name!r} has neither faces nor curves")
        prim = geom.GetPrim()
        prim.CreateAttribute("airmesh:kind", Sdf.ValueTypeNames.Token, custom=True).Set(spec.kind)
        pts_attr = geom.CreatePointsAttr()
        ext_attr = geom.CreateExtentAttr()
        self.prim_paths.append(str(path))
        self._prims.append((spec, geom, idx, curve, pts_attr, ext_attr))
        return geom

    def _material(self, name: str, color, opacity: float = 1.0) -> UsdShade.Material:
        """``/World/Looks/<name>``: a UsdPreviewSurface of diffuse ``color`` and ``opacity``."""
        path = Sdf.Path("/World/Looks").AppendChild(name)
        material = UsdShade.Material.Define(self.stage, path)
        shader = UsdShade.Shader.Define(self.stage, path.AppendChild("PreviewSurface"))
        shader.CreateIdAttr("UsdPreviewSurface")
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*color))
        shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.6)
        shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(opacity))
        material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        return material

    @staticmethod
    def _paint(geom, material: UsdShade.Material, color, opacity: float | None = None) -> None:
        """Binds ``material`` to ``geom``; the same colour (and opacity) as displayColor for viewers
        that show no materials."""
        UsdShade.MaterialBindingAPI.Apply(geom.GetPrim()).Bind(material)
        geom.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*color)]))
        if opacity is not None:
            geom.CreateDisplayOpacityAttr(Vt.FloatArray([opacity]))

    # -- frames ------------------------------------------------------------------------------

    def add_frame(
        self,
        frame: int,
        positions: np.ndarray,
        *,
        inverted_count: int,
        min_quality: float,
        flips: int,
        air_elements: np.ndarray | None = None,
        air_quality: np.ndarray | None = None,
        substeps: int | None = None,
        retries: int = 0,
    ) -> None:
        """Record frame ``frame`` (time code = frame). Frames must increase.

        ``positions``: (n, 3) every particle in solver order. ``air_elements``: (k, 3) triangles
        (2D) or (k, 4) tets (3D), required on the first frame when air is written, and given
        whenever the topology may have changed (it is written only if it differs from the last
        written topology). ``air_quality``: (k,) per air element, time-sampled when given.
        ``substeps``: the substeps the frame took (written when given), ``retries``: how often it was redone.
        """
        if self._closed:
            raise RuntimeError("StageWriter was saved-and-discarded or discarded")
        frame = int(frame)
        if self._last_frame is not None and frame <= self._last_frame:
            raise ValueError(f"frame {frame} added after frame {self._last_frame}")
        pos = np.asarray(positions)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions must have shape (n, 3), got {pos.shape}")
        pos32 = np.ascontiguousarray(pos, dtype=np.float32)
        t = Usd.TimeCode(frame)
        first = not self._first_frame_written

        with Sdf.ChangeBlock():
            self._a_inverted.Set(int(inverted_count), t)
            self._a_minq.Set(float(min_quality), t)
            self._a_flips.Set(int(flips), t)
            if substeps is not None:
                self._a_substeps.Set(int(substeps), t)
                self._a_retries.Set(int(retries), t)

            if first:
                # Curve width: a small fraction of the whole scene's size, the same for all.
                size = float(np.max(pos32.max(axis=0) - pos32.min(axis=0))) if len(pos32) else 0.0
                self._curve_width = 0.004 * size if size > 0 else 0.01
                for spec, geom, idx, curve, _, _ in self._prims:
                    if curve:
                        geom.CreateWidthsAttr(Vt.FloatArray([self._curve_width]))
                        geom.SetWidthsInterpolation(UsdGeom.Tokens.constant)
            for spec, geom, idx, curve, pts_attr, ext_attr in self._prims:
                if not spec.animated and not first:
                    continue
                p = pos32[idx]
                when = t if spec.animated else Usd.TimeCode.Default()
                pts_attr.Set(_vec3f(p), when)
                ext_attr.Set(_extent(p, 0.5 * self._curve_width if curve else 0.0), when)

            if self._air is not None:
                self._air_points.Set(Vt.Vec3fArray.FromNumpy(pos32), t)
                self._air_extent.Set(_extent(pos32), t)
                if self._surface is not None:
                    self._surface[2].Set(Vt.Vec3fArray.FromNumpy(pos32), t)
                    self._surface[3].Set(_extent(pos32), t)
                if air_elements is not None:
                    self._set_air_topology(np.asarray(air_elements), t, len(pos32))
                elif first:
                    raise ValueError("air_elements must be given on the first frame")
                if air_quality is not None:
                    q = np.ascontiguousarray(air_quality, dtype=np.float32).reshape(-1)
                    if len(q) != len(self._air_topology):
                        raise ValueError(
                            f"air_quality has {len(q)} values for {len(self._air_topology)} air elements"
                        )
                    self._air_quality.Set(Vt.FloatArray.FromNumpy(q), t)

        if first:
            self.stage.SetStartTimeCode(frame)  # a run recorded from a later frame starts there
        self._first_frame_written = True
        self._last_frame = frame
        self.stage.SetEndTimeCode(frame)

    def _set_air_topology(self, elems: np.ndarray, t: Usd.TimeCode, n: int) -> None:
        nv = self.dimension + 1
        if elems.ndim != 2 or elems.shape[1] != nv:
            raise ValueError(f"air_elements must have shape (k, {nv}) in {self.dimension}D, got {elems.shape}")
        elems = np.ascontiguousarray(elems, dtype=np.int32)
        if elems.size and (elems.min() < 0 or elems.max() >= n):
            raise ValueError("air_elements index out of range")
        if self._air_topology is not None and np.array_equal(elems, self._air_topology):
            return
        self._air_topology = elems.copy()
        if self.dimension == 2:
            self._air_counts.Set(Vt.IntArray.FromNumpy(np.full(len(elems), 3, np.int32)), t)
            self._air_indices.Set(Vt.IntArray.FromNumpy(elems.reshape(-1)), t)
        else:
            self._air_indices.Set(Vt.Vec4iArray.FromNumpy(elems), t)
            surf = _tet_surface(elems).astype(np.int32)
            self._air_surface.Set(Vt.Vec3iArray.FromNumpy(surf), t)
            counts, indices = self._surface[:2]
            counts.Set(Vt.IntArray.FromNumpy(np.full(len(surf), 3, np.int32)), t)
            indices.Set(Vt.IntArray.FromNumpy(surf.reshape(-1)), t)

    @property
    def last_frame(self) -> int | None:
        return self._last_frame

    # -- output ------------------------------------------------------------------------------

    def save(self, before_replace=None) -> None:
        """Write the stage atomically (temp file in the target directory, then ``os.replace``).

        May be called more than once (each call writes everything added so far). A write that fails
        (a full disk, a vanished directory) raises InputError and leaves neither the target nor a
        temporary behind; temporaries that a killed writer left beside the target are removed first.
        ``before_replace()``, when given, runs after the temporary is complete and before it replaces the
        target: what it raises (an interrupt) leaves the old target in place.
        """
        if self._closed:
            raise RuntimeError("StageWriter was discarded")
        self.stage.SetEndTimeCode(self._last_frame if self._last_frame is not None else 0)
        save_layer(self.stage.GetRootLayer(), self.path, before_replace)
        self._saved = True

    def discard(self) -> None:
        """Drop everything and leave no file behind (a file this writer saved is removed)."""
        if self._saved:
            try:
                os.unlink(os.path.abspath(self.path))
            except FileNotFoundError:
                pass
            self._saved = False
        self._closed = True
        self.stage = None
        self._prims = []
