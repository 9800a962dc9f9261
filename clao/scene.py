"""Scene files → `Scene`: trimesh meshes and primitives in world space, camera, lights.

The scene YAML is docs/scene-format.md's. Transforms are M = T·R·S on column vectors with
R = Rz·Ry·Rx (degrees, X first), or a 4x4 `matrix` row by row. Meshes are resolved
relative to the scene file. Every problem is a `SceneError` naming the file and line.
"""
from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from . import progress
from .errors import SCENE_FORMAT, EnvironmentProblem, SceneError
from .resources import packaged_names, resolve_named
from .schema import line_at, validate
from .yamlio import LDict, load_file

Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CameraSpec(_Strict):
    position: Vec3 = (0.0, 1.0, 5.0)
    look_at: Vec3 = (0.0, 0.0, 0.0)
    up: Vec3 = (0.0, 1.0, 0.0)
    fov_y: float = Field(60.0, gt=0.0, lt=180.0)
    near: float = Field(0.05, ge=0.0)
    far: float = Field(1000.0, gt=0.0)

    @model_validator(mode="after")
    def _check(self):
        if not all(math.isfinite(v) for v in (*self.position, *self.look_at, *self.up)):
            raise ValueError("camera position, look_at and up must be finite")
        d = np.subtract(self.look_at, self.position)
        if np.linalg.norm(d) == 0:
            raise ValueError("look_at must differ from position")
        if np.linalg.norm(np.cross(d, self.up)) <= 1e-12 * np.linalg.norm(d) * max(
                np.linalg.norm(self.up), 1e-300):
            raise ValueError("up must not be parallel to the viewing direction")
        if self.far <= self.near:
            raise ValueError("far must be greater than near")
        return self


class PathKeySpec(_Strict):
    time: float = Field(allow_inf_nan=False)
    position: Vec3
    look_at: Vec3

    @model_validator(mode="after")
    def _check(self):
        if not all(math.isfinite(v) for v in (*self.position, *self.look_at)):
            raise ValueError("a key's position and look_at must be finite")
        if np.linalg.norm(np.subtract(self.look_at, self.position)) == 0:
            raise ValueError("a key's look_at must differ from its position")
        return self


class OrbitSpec(_Strict):
    center: Vec3 = (0.0, 0.0, 0.0)
    radius: float = Field(gt=0.0, allow_inf_nan=False)
    height: float = Field(0.0, allow_inf_nan=False)
    turns: float = Field(1.0, allow_inf_nan=False)
    start: float = Field(0.0, allow_inf_nan=False)     # degrees about +Y from +Z


class CameraPathSpec(_Strict):
    """`camera_path:`: keyframes (`keys:`, interpolated smoothly in time) or an `orbit:`,
    with the intrinsics and `up` of `camera:`."""
    keys: Optional[list[PathKeySpec]] = Field(None, min_length=1)
    orbit: Optional[OrbitSpec] = None
    up: Vec3 = (0.0, 1.0, 0.0)
    fov_y: float = Field(60.0, gt=0.0, lt=180.0)
    near: float = Field(0.05, ge=0.0)
    far: float = Field(1000.0, gt=0.0)

    @model_validator(mode="after")
    def _check(self):
        if (self.keys is None) == (self.orbit is None):
            raise ValueError("a camera_path gives either keys: or orbit:, not both or neither")
        if self.keys is not None:
            times = [k.time for k in self.keys]
            if any(b <= a for a, b in zip(times, times[1:])):
                raise ValueError("the keys' times must increase strictly")
        if self.far <= self.near:
            raise ValueError("far must be greater than near")
        return self


class ImageSpec(_Strict):
    width: int = Field(1280, ge=1, le=16384)
    height: int = Field(720, ge=1, le=16384)


class TransformSpec(_Strict):
    translate: Vec3 = (0.0, 0.0, 0.0)
    rotate: Vec3 = (0.0, 0.0, 0.0)
    scale: Union[float, Vec3] = 1.0
    matrix: Optional[list[list[float]]] = None

    @field_validator("matrix")
    @classmethod
    def _matrix(cls, m):
        if m is not None and (len(m) != 4 or any(len(r) != 4 for r in m)):
            raise ValueError("matrix must be 4 rows of 4 numbers")
        return m

    @field_validator("scale")
    @classmethod
    def _scale(cls, s):
        vals = (s,) if isinstance(s, (int, float)) else s
        if any(v == 0 or not math.isfinite(v) for v in vals):
            raise ValueError("scale must be finite and non-zero")
        return s


DEFAULT_ALBEDO = (0.8, 0.8, 0.8)


class MaterialSpec(_Strict):
    # linear RGB, or "mesh": the mesh file's own colours (materials, texture, vertex colours)
    albedo: Union[Vec3, Literal["mesh"]] = DEFAULT_ALBEDO

    @field_validator("albedo")
    @classmethod
    def _albedo(cls, a):
        if a != "mesh" and any(not (0.0 <= v <= 1.0) for v in a):
            raise ValueError("albedo components must lie in [0, 1]")
        return a


class ObjectSpec(_Strict):
    mesh: Optional[str] = None
    primitive: Optional[Literal["plane", "box", "sphere", "cylinder"]] = None
    name: Optional[str] = None
    size: Optional[tuple[float, float]] = None
    extents: Optional[Vec3] = None
    radius: Optional[float] = Field(None, gt=0.0)
    height: Optional[float] = Field(None, gt=0.0)
    subdivisions: int = Field(3, ge=0, le=7)
    sections: int = Field(48, ge=3, le=1024)
    transform: TransformSpec = TransformSpec()
    material: MaterialSpec = MaterialSpec()
    normals: Optional[Literal["smooth", "face"]] = None

    @model_validator(mode="after")
    def _one_source(self):
        if (self.mesh is None) == (self.primitive is None):
            raise ValueError("an object needs exactly one of `mesh:` or `primitive:`")
        for name in ("size", "extents"):
            v = getattr(self, name)
            if v is not None and any(not (x > 0 and math.isfinite(x)) for x in v):
                raise ValueError(f"{name} must be positive and finite")
        return self


class LightSpec(_Strict):
    type: Literal["point", "directional"]
    position: Optional[Vec3] = None
    direction: Optional[Vec3] = None
    color: Vec3 = (1.0, 1.0, 1.0)
    intensity: float = Field(1.0, ge=0.0)
    falloff: Literal["none", "inverse_square"] = "none"

    @model_validator(mode="after")
    def _needs(self):
        if self.type == "point" and self.position is None:
            raise ValueError("a point light needs `position`")
        if self.type == "directional":
            if self.direction is None:
                raise ValueError("a directional light needs `direction`")
            if np.linalg.norm(self.direction) == 0:
                raise ValueError("direction must not be zero")
        return self


class EffectsSpec(_Strict):
    ao: bool = True
    shading: bool = True


class SceneSpec(_Strict):
    name: Optional[str] = None
    description: Optional[str] = None
    camera: CameraSpec = CameraSpec()
    cameras: Optional[list[CameraSpec]] = Field(None, min_length=1)   # several views
    camera_path: Optional[CameraPathSpec] = None      # for --frames
    image: ImageSpec = ImageSpec()
    objects: list[ObjectSpec] = Field(default_factory=list)
    lights: Optional[list[LightSpec]] = None     # absent: a default light from the camera
    effects: EffectsSpec = EffectsSpec()
    # the radius of every AO node and the references' max_distance (`--set` still wins)
    ao_radius: Optional[float] = Field(None, gt=0.0, allow_inf_nan=False)


# ---------------------------------------------------------------------------------------
@dataclass
class Camera:
    position: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    fov_y: float
    near: float
    far: float

    @property
    def view_matrix(self) -> np.ndarray:
        """World → view (4x4, float64): camera at the origin looking down −Z, +Y up."""
        f = self.look_at - self.position
        f = f / np.linalg.norm(f)
        r = np.cross(f, self.up)
        r = r / np.linalg.norm(r)
        u = np.cross(r, f)
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = r, u, -f
        m[:3, 3] = -m[:3, :3] @ self.position
        return m


@dataclass
class Light:
    type: str
    position: np.ndarray | None
    direction: np.ndarray | None
    color: np.ndarray
    intensity: float
    falloff: str = "none"


@dataclass
class SceneObject:
    name: str
    vertices: np.ndarray        # (V, 3) float64, world space
    faces: np.ndarray           # (F, 3) int64
    vertex_normals: np.ndarray  # (V, 3) world space, unit
    albedo: np.ndarray          # (3,)
    smooth: bool
    face_albedo: np.ndarray | None = None   # (F, 3) linear RGB from the mesh's own colours


@dataclass
class Scene:
    name: str
    path: str | None
    camera: Camera
    width: int
    height: int
    objects: list[SceneObject] = field(default_factory=list)
    lights: list[Light] | None = None           # None: the file names no lights
    effects: dict = field(default_factory=lambda: {"ao": True, "shading": True})
    cache: dict = field(default_factory=dict, repr=False)   # acceleration structures, once
    load_ms: float = 0.0                        # reading files and computing normals
    framed_from: dict | None = None             # a bare mesh's scene, as a scene file's data
    cameras: list[Camera] = field(default_factory=list)     # a `cameras:` list; else [camera]
    ao_radius: float | None = None              # the scene's `ao_radius`, where it gives one
    ao_radius_line: int | None = None           # its YAML line, for error messages
    camera_path: "CameraPath | None" = None     # the scene's `camera_path:` (for --frames)

    def frame_camera(self, frame: int, frames: int) -> Camera:
        """The camera of frame `frame` of `frames`: on the scene's camera path at time
        frame / (frames − 1) of it, or the scene's camera where it has no path."""
        if self.camera_path is None:
            return self.camera
        return self.camera_path.at(frame / (frames - 1) if frames > 1 else 0.0)

    def with_frame(self, frame: int, frames: int) -> "Scene":
        """The same scene seen through frame `frame`'s camera (geometry shared)."""
        import dataclasses
        return dataclasses.replace(self, camera=self.frame_camera(frame, frames),
                                   cameras=self.cameras, cache=self.cache)

    def __post_init__(self):
        if not self.cameras:
            self.cameras = [self.camera]

    def with_camera(self, index: int) -> "Scene":
        """The same scene seen through camera `index` of its `cameras:` list; the geometry
        and its acceleration structures are shared (their caches are camera-independent or
        keyed by the view)."""
        if not 0 <= index < len(self.cameras):
            raise SceneError(f"scene {self.name!r} has {len(self.cameras)} camera(s); there is "
                             f"no camera {index}", file=self.path,
                             fix=f"use a camera index in 0..{len(self.cameras) - 1}")
        import dataclasses
        return dataclasses.replace(self, camera=self.cameras[index], cameras=self.cameras,
                                   cache=self.cache)

    def cached(self, key, build):
        """`build()` once per scene: Embree scenes and BVHs are shared by every stage."""
        if key not in self.cache:
            self.cache[key] = build()
        return self.cache[key]

    @property
    def view(self):
        from .core.view import View
        c = self.camera
        return View(self.width, self.height, c.fov_y, c.near, c.far)

    @property
    def triangle_count(self) -> int:
        return sum(len(o.faces) for o in self.objects)

    def triangles(self) -> np.ndarray:
        """All triangles, world space, (F, 3, 3) float32 in object order."""
        if not self.objects:
            return np.zeros((0, 3, 3), np.float32)
        return np.concatenate([o.vertices[o.faces] for o in self.objects]).astype(np.float32)

    def corner_normals(self) -> np.ndarray:
        """Per-triangle corner normals (F, 3, 3) float32, world space: the vertex normals
        for smooth objects, the face normal repeated for the others."""
        out = []
        for o in self.objects:
            if o.smooth:
                out.append(o.vertex_normals[o.faces])
            else:
                tri = o.vertices[o.faces]
                n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
                length = np.linalg.norm(n, axis=1, keepdims=True)
                n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
                out.append(np.repeat(n[:, None, :], 3, axis=1))
        if not out:
            return np.zeros((0, 3, 3), np.float32)
        return np.concatenate(out).astype(np.float32)

    def objects_in_view(self) -> list[bool]:
        """For each object, whether its bounding box may meet the camera's view frustum
        (False only where it lies wholly outside one of the frustum's planes)."""
        c = self.camera
        m = c.view_matrix
        t = math.tan(math.radians(c.fov_y) / 2.0)
        a = self.width / self.height
        # inward plane normals in view space (the camera looks down -Z); planes through 0
        planes = [np.array([1.0, 0.0, -a * t]), np.array([-1.0, 0.0, -a * t]),
                  np.array([0.0, 1.0, -t]), np.array([0.0, -1.0, -t])]
        # inside the frustum is p·x >= 0 for all four
        out = []
        for o in self.objects:
            if not len(o.vertices):
                out.append(False)
                continue
            lo, hi = o.vertices.min(0), o.vertices.max(0)
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                for z in (lo[2], hi[2])])
            v = corners @ m[:3, :3].T + m[:3, 3]
            depth = -v[:, 2]
            outside = (depth.max() < c.near or depth.min() > c.far
                       or any((v @ p).max() < 0 for p in planes))
            out.append(not outside)
        return out

    def triangle_albedos(self) -> np.ndarray:
        """Linear RGB albedo of each triangle, (F, 3) float32 in object order: the object's
        face colours where it takes them from its mesh, else its one albedo."""
        out = [o.face_albedo if o.face_albedo is not None else
               np.broadcast_to(o.albedo, (len(o.faces), 3)) for o in self.objects]
        return np.concatenate(out or [np.zeros((0, 3))]).astype(np.float32)


# ---------------------------------------------------------------------------------------
def transform_matrix(t: TransformSpec) -> np.ndarray:
    if t.matrix is not None:
        return np.array(t.matrix, dtype=np.float64)
    rx, ry, rz = np.radians(t.rotate)
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    s = np.broadcast_to(np.asarray(t.scale, dtype=np.float64), (3,))
    m = np.eye(4)
    m[:3, :3] = Rz @ Ry @ Rx @ np.diag(s)
    m[:3, 3] = t.translate
    return m


def _file_has_normals(path: Path) -> bool:
    """Whether a mesh file carries its own vertex normals (OBJ `vn`, PLY nx, glTF NORMAL)."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".obj":
            with open(path, "rb") as fh:
                return any(line.startswith(b"vn ") for line in fh)
        if suffix == ".ply":
            with open(path, "rb") as fh:
                head = fh.read(4096)
            return b"property float nx" in head or b"property double nx" in head
        if suffix in (".glb", ".gltf"):
            return True
    except OSError:
        return False
    return False


def _primitive(spec: ObjectSpec):
    import trimesh
    kind = spec.primitive
    if kind == "plane":
        sx, sz = spec.size or (10.0, 10.0)
        v = np.array([[-sx / 2, 0, -sz / 2], [sx / 2, 0, -sz / 2],
                      [sx / 2, 0, sz / 2], [-sx / 2, 0, sz / 2]])
        f = np.array([[0, 2, 1], [0, 3, 2]])       # counter-clockwise seen from +Y
        return trimesh.Trimesh(v, f, process=False), False
    if kind == "box":
        return trimesh.creation.box(extents=spec.extents or (1.0, 1.0, 1.0)), False
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=spec.subdivisions,
                                          radius=spec.radius or 1.0), True
    # cylinder: trimesh's axis is +Z; the scene's is +Y
    m = trimesh.creation.cylinder(radius=spec.radius or 0.5, height=spec.height or 1.0,
                                  sections=spec.sections)
    m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    return m, False


@dataclass
class LoadedMesh:
    mesh: object                        # one trimesh.Trimesh, every part of the file joined
    has_normals: bool                   # the file gives vertex normals
    face_albedo: np.ndarray | None      # (F, 3) linear RGB, None: the file has no colours


def srgb_decode(encoded: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] → linear."""
    c = np.asarray(encoded, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _is_stand_in(material) -> bool:
    """Whether `material` is trimesh's placeholder for a file with texture coordinates but
    no material (a 2x2 grey image, the default colour): not the mesh's own colour."""
    from trimesh.visual.material import SimpleMaterial, empty_material
    if not isinstance(material, SimpleMaterial) or material.image is None:
        return False
    blank = empty_material()
    return (np.array_equal(np.asarray(material.image), np.asarray(blank.image))
            and np.array_equal(material.diffuse, blank.diffuse))


def part_albedo(part) -> np.ndarray | None:
    """Linear RGB per face of one trimesh from its own colours, or None if it has none.

    A material's colour (OBJ `Kd`, glTF `baseColorFactor`) is taken as linear, as
    renderers read it; 8-bit texels and vertex colours are display values, so they are
    sRGB-decoded. A texture or vertex colours are sampled at the vertices and averaged per
    face (the G-buffer's albedo is per triangle)."""
    visual = part.visual
    faces = np.asarray(part.faces)
    if visual.kind == "texture":
        material = visual.material
        if material is None or _is_stand_in(material):
            return None
        texture = getattr(material, "image", None)              # OBJ's map_Kd
        if texture is None:
            texture = getattr(material, "baseColorTexture", None)   # glTF's
        if texture is not None and visual.uv is not None:
            corners = srgb_decode(np.asarray(visual.to_color().vertex_colors)[:, :3] / 255.0)
            return corners[faces].mean(axis=1)
        rgb = np.asarray(material.main_color, np.float64)[:3] / 255.0
        return np.broadcast_to(rgb, (len(faces), 3))
    if visual.kind == "vertex":
        corners = srgb_decode(np.asarray(visual.vertex_colors)[:, :3] / 255.0)
        return corners[faces].mean(axis=1)
    if visual.kind == "face":
        return srgb_decode(np.asarray(visual.face_colors)[:, :3] / 255.0)
    return None


def _join_parts(parts) -> tuple[object, np.ndarray | None]:
    """The parts of a loaded file as one mesh (what trimesh's `force="mesh"` gives) and
    their faces' albedo in the same order (the default grey for parts without colours)."""
    import trimesh
    albedos = [part_albedo(p) for p in parts]
    mesh = parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)
    if all(a is None for a in albedos):
        return mesh, None
    face_albedo = np.concatenate([a if a is not None else
                                  np.broadcast_to(DEFAULT_ALBEDO, (len(p.faces), 3))
                                  for p, a in zip(parts, albedos)]).astype(np.float32)
    return mesh, np.clip(face_albedo, 0.0, 1.0)


def _load_mesh(spec: ObjectSpec, base: Path, file: str, line: int | None) -> LoadedMesh:
    import trimesh
    path = (base / spec.mesh).resolve() if not Path(spec.mesh).is_absolute() else Path(spec.mesh)
    if not path.is_file():
        raise SceneError(f"mesh file not found: {path}", file=file, line=line,
                         fix="mesh paths are relative to the scene file; check the name")
    is_obj = path.suffix.lower() == ".obj"
    if is_obj:
        check_obj_vertices(path, file, line)
    try:
        with progress.task(f"loading {path.name}"):
            # as a scene: an OBJ with several materials is a part per material
            parts = [g for g in trimesh.load_scene(str(path)).dump()
                     if isinstance(g, trimesh.Trimesh) and len(g.faces)]
            mesh, face_albedo = _join_parts(parts) if parts else (None, None)
    except ModuleNotFoundError as exc:
        if exc.name in ("charset_normalizer", "chardet"):  # trimesh's encoding guesser
            raise SceneError(f"cannot load mesh {path}: it is not UTF-8 text (reading it "
                             f"would need the optional package {exc.name!r})", file=file,
                             line=line, fix="save the mesh as UTF-8 text, or as binary PLY, "
                             "STL or GLB") from None
        raise EnvironmentProblem(f"reading {path.suffix} meshes needs the optional package "
                                 f"{exc.name!r}, which is not installed", file=file, line=line,
                                 fix=f"pip install {exc.name}") from None
    except Exception as exc:  # trimesh raises many kinds for unreadable or unknown files
        if is_obj:
            check_obj_faces(path, file, line)
        raise SceneError(f"cannot load mesh {path}: {exc}", file=file, line=line,
                         fix="give a mesh trimesh reads (OBJ, PLY, STL, GLB, OFF, ...)") from None
    if mesh is None:
        if is_obj:
            check_obj_faces(path, file, line)
        raise SceneError(f"mesh {path} has no triangles", file=file, line=line,
                         fix="check the file holds faces, not only points or lines")
    return LoadedMesh(mesh, _file_has_normals(path), face_albedo)


def _obj_error(path: Path, line_no: int, what: str, file, line) -> SceneError:
    return SceneError(f"mesh {path} line {line_no}: {what}", file=file, line=line,
                      fix="repair or re-export the mesh; the file may be truncated or corrupt")


def _obj_bytes(path: Path, file, line) -> bytes:
    data = path.read_bytes()
    if b"\0" in data[:1 << 16]:
        raise SceneError(f"mesh {path} is binary data, not a text OBJ", file=file, line=line,
                         fix="give an OBJ text file, or the file's real extension "
                             "(.ply, .stl, .glb, ...)")
    return data


# `v` lines with fewer than three numbers, and `v` lines holding a NaN or an infinity,
# searched over the whole file at C speed (a per-line Python loop costs as much as the
# load); each pattern starts with a literal, which `re` scans for quickly
_SHORT_VERTEX = re.compile(rb"\nv[ \t]+\S+(?:[ \t]+\S+)?[ \t]*\r?\n")
_NONFINITE_VERTEX = re.compile(rb"\nv[ \t][^\n]*?(?<![a-z])(?:nan|inf(?:inity)?)(?![a-z])",
                               re.I)


def check_obj_vertices(path: Path, file=None, line=None) -> None:
    """Every `v` line of an OBJ has three finite coordinates (trimesh would drop NaN
    vertices and their faces silently, and misread short lines), and the last line is
    not a face cut short (a truncated file)."""
    data = _obj_bytes(path, file, line)
    last = data.rstrip().rsplit(b"\n", 1)[-1]
    if last[:2] in (b"f ", b"f\t") and len(last.split()) < 4:
        raise _obj_error(path, data.rstrip().count(b"\n") + 1, "a face needs three "
                         f"vertices, this one has {len(last.split()) - 1}", file, line)
    text = b"\n" + data + b"\n"           # every line, the first and last too, in newlines
    checks = [(_SHORT_VERTEX, "a vertex needs three numbers")]
    lowered = data.lower()
    if b"nan" in lowered or b"inf" in lowered:
        checks.append((_NONFINITE_VERTEX, "a vertex is NaN or infinite"))
    for pattern, what in checks:
        found = pattern.search(text)
        if found is not None:
            start = found.start() + 1
            end = text.find(b"\n", start)
            shown = text[start:end].decode("utf-8", "replace").strip()
            raise _obj_error(path, text.count(b"\n", 0, start), f"{what}: {shown}", file,
                             line)


def check_obj_faces(path: Path, file=None, line=None) -> None:
    """Find the first `f` line of an OBJ that names a missing vertex or is cut short
    (run when trimesh fails, to say which line is wrong)."""
    lines = _obj_bytes(path, file, line).splitlines()
    total = sum(1 for l in lines if l[:2] in (b"v ", b"v\t"))
    seen = 0
    for i, l in enumerate(lines):
        head = l[:2]
        if head in (b"v ", b"v\t"):
            seen += 1
        elif head in (b"f ", b"f\t"):
            corners = l.split()[1:]
            if len(corners) < 3:
                raise _obj_error(path, i + 1, f"a face needs three vertices, this one has "
                                 f"{len(corners)}", file, line)
            for c in corners:
                try:
                    k = int(c.split(b"/", 1)[0])
                except ValueError:
                    raise _obj_error(path, i + 1, f"face corner {c.decode('utf-8', 'replace')!r}"
                                     " is not a vertex number", file, line) from None
                if k == 0 or k > total or k < -seen:
                    raise _obj_error(path, i + 1, f"face names vertex {k}, but the file has "
                                     f"{total} vertices", file, line)


def build_object(spec: ObjectSpec, index: int, base: Path, file: str, line: int | None,
                 loaded=None):
    face_albedo = None
    if spec.mesh is not None:
        loaded = loaded or _load_mesh(spec, base, file, line)
        mesh, has_normals = loaded.mesh, loaded.has_normals
        name = spec.name or Path(spec.mesh).stem
        if spec.material.albedo == "mesh":
            if loaded.face_albedo is None:
                raise SceneError(f"object {name!r}: albedo: mesh, but {spec.mesh} has no "
                                 "materials, texture or vertex colours", file=file, line=line,
                                 fix="give albedo: [r, g, b], or put the mesh's .mtl file "
                                     "beside it")
            face_albedo = loaded.face_albedo
    else:
        if spec.material.albedo == "mesh":
            raise SceneError(f"a {spec.primitive} primitive has no mesh colours for "
                             "albedo: mesh", file=file, line=line,
                             fix="give albedo: [r, g, b]")
        mesh, has_normals = _primitive(spec)
        name = spec.name or f"{spec.primitive}{index}"
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if not np.isfinite(vertices).all():
        raise SceneError(f"object {name!r} has vertices that are NaN or infinite", file=file,
                         line=line, fix="repair the mesh; clao does not guess missing vertices")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise SceneError(f"object {name!r} has faces that name missing vertices", file=file,
                         line=line, fix="repair or re-export the mesh")
    smooth = spec.normals == "smooth" if spec.normals else has_normals
    # vertex normals only where they are used: computing them is most of a big mesh's load
    normals = np.asarray(mesh.vertex_normals, dtype=np.float64) if smooth else \
        np.zeros_like(vertices)
    m = transform_matrix(spec.transform)
    if not np.isfinite(m).all() or abs(np.linalg.det(m[:3, :3])) < 1e-300:
        raise SceneError(f"object {name!r} has a singular or non-finite transform", file=file,
                         line=line, fix="use a transform with non-zero scale")
    vertices = vertices @ m[:3, :3].T + m[:3, 3]
    normal_m = np.linalg.inv(m[:3, :3]).T
    normals = normals @ normal_m.T
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    albedo = np.array(DEFAULT_ALBEDO if face_albedo is not None else spec.material.albedo)
    return SceneObject(name, vertices, faces, normals, albedo, smooth, face_albedo)


SCENE_SUFFIXES = (".yaml", ".yml")


def load_scene(name_or_path: str | Path = "demo") -> Scene:
    """A scene file, a packaged scene's name, or a bare mesh file (framed automatically)."""
    t0 = time.perf_counter()
    path = resolve_named("scenes", name_or_path)
    if path is None:
        raise SceneError(f"no scene file or packaged scene named {str(name_or_path)!r}",
                         fix=f"give a path or one of: {', '.join(packaged_names('scenes'))}")
    if path.suffix.lower() not in SCENE_SUFFIXES and is_mesh_file(path):
        scene = framed_mesh_scene(path)
    else:
        scene = _load_scene_file(path)
    scene.load_ms = (time.perf_counter() - t0) * 1e3
    return scene


def _load_scene_file(path: Path) -> Scene:
    file = str(path)
    data = load_file(path, SceneError)
    if data is None:
        raise SceneError("the scene file is empty", file=file,
                         fix="give at least `objects:` (a mesh or a primitive); "
                         + SCENE_FORMAT)
    if not isinstance(data, dict):
        raise SceneError("a scene file must be a mapping (camera:, image:, objects: ...)",
                         file=file, line=getattr(data, "line", 1), fix=SCENE_FORMAT)
    spec = validate(SceneSpec, data, file=file, what="the scene", error_cls=SceneError)
    if not spec.objects:
        raise SceneError("the scene has no objects", file=file,
                         line=line_at(data, ("objects",)) if "objects" in data else None,
                         fix="add `objects:` with at least one `mesh:` or `primitive:`")
    objects = []
    for i, ospec in enumerate(spec.objects):
        line = line_at(data, ("objects", i))
        objects.append(build_object(ospec, i, path.parent, file, line))
    scene = _scene_from_spec(spec, path, objects)
    if "ao_radius" in data:
        scene.ao_radius_line = line_at(data, ("ao_radius",))
    return scene


def is_mesh_file(path: Path) -> bool:
    """Whether trimesh has a loader for the file's extension."""
    import trimesh
    return path.suffix.lower().lstrip(".") in trimesh.available_formats()


# A bare mesh's framing. An object is seen from the front-right and above (azimuth 35°,
# elevation 25°, a three-quarter view), its bounding sphere filling FILL of the narrower
# field of view, on a ground plane. An interior (a mesh that encloses the vertical line
# through its bounding box's centre) is seen from inside, with no ground plane.
FRAME_AZIMUTH_DEG = 35.0
FRAME_ELEVATION_DEG = 25.0
FRAME_FOV_Y = 40.0
FRAME_FILL = 0.8
# the AO radius of a bare mesh: a few per cent of its bounding-box diagonal, so that AO
# shows in creases and contacts at any scale without swallowing the shape
AO_RADIUS_FRACTION = 0.05
# Interior test: rays in ENCLOSURE_RAYS directions from a point; the point is enclosed when
# at least ENCLOSED_SHARE of them first hit a surface facing it. A closed room scores 1, a
# room missing one wall (the Cornell box) 5/6, Sponza, open to the sky, 0.93; from inside a
# solid object every first hit is a back face (0), and from open air beside an object's
# parts at most about half the directions meet a face looking back.
ENCLOSURE_RAYS = 1024
ENCLOSED_SHARE = 0.75
# Eye heights tried, as fractions of the vertical extent: a bit below the middle first,
# then further out; the first enclosed one is where the camera stands (never in a solid).
EYE_HEIGHTS = (0.4, 0.5, 0.3, 0.6, 0.2, 0.7)
INTERIOR_FOV_Y = 75.0
# the camera backs away from the eye, against the view, by this share of the free distance
# behind it (through an open side, to the bounding box), to see more of the room
INTERIOR_BACK_OFF = 0.8


def _sphere_directions(n: int) -> np.ndarray:
    """n unit vectors spread evenly over the sphere (a Fibonacci lattice), float32."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = math.pi * (1.0 + math.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), z, r * np.sin(phi)], axis=1).astype(np.float32)


class _FirstHits:
    """First hits of rays against a mesh's triangles (Embree), for framing it."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        from embreex import mesh_construction, rtcore_scene
        tris = np.ascontiguousarray(vertices[faces], np.float32)
        self.normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        self.scene = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(self.scene, tris)

    def cast(self, origin, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance, facing) per direction: distance inf on a miss; facing True where the
        surface hit faces the origin."""
        d = np.ascontiguousarray(directions, np.float32)
        o = np.ascontiguousarray(np.broadcast_to(np.float32(origin), d.shape))
        hits = self.scene.run(o, d, query="INTERSECT", output=1)
        prim = hits["primID"]
        hit = prim >= 0
        t = np.where(hit, hits["tfar"], np.inf)
        facing = np.zeros(len(d), bool)
        facing[hit] = np.einsum("ij,ij->i", self.normals[prim[hit]], d[hit]) < 0
        return t, facing

    def enclosure(self, point) -> float:
        """The share of directions from `point` whose first hit faces it."""
        return float(self.cast(point, _sphere_directions(ENCLOSURE_RAYS))[1].mean())


def _round(v):
    return [float(f"{x:.6g}") for x in v]


def interior_eye(hits: _FirstHits, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """The first of the eye points above the bounding box's centre (at EYE_HEIGHTS) that
    the mesh encloses, or None: the mesh is an object, not an interior."""
    centre = (lo + hi) / 2.0
    for f in EYE_HEIGHTS:
        eye = np.array([centre[0], lo[1] + f * (hi[1] - lo[1]), centre[2]])
        if hits.enclosure(eye) >= ENCLOSED_SHARE:
            return eye
    return None


def interior_camera(hits: _FirstHits, eye: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """(position, view direction) inside: looking horizontally along the longest horizontal
    extent, or, where the room has an open side, in through it (the Cornell box's missing
    front wall); backed away from `eye` against the view by INTERIOR_BACK_OFF of the free
    distance behind it, and never out of the bounding box."""
    axes = sorted((0, 2), key=lambda a: -(hi[a] - lo[a]))          # longest first
    dirs = np.array([s * np.eye(3)[a] for a in axes for s in (-1.0, 1.0)], np.float32)
    free, _ = hits.cast(eye, dirs)
    view = dirs[0]                      # along the longest extent, towards -axis
    for k in range(4):                  # an open side behind, a wall ahead: look in
        if np.isinf(free[k ^ 1]) and np.isfinite(free[k]):
            view = dirs[k]
            break
    back = -view
    a = int(np.flatnonzero(back)[0])
    to_box = (hi[a] - eye[a]) if back[a] > 0 else (eye[a] - lo[a])
    free_behind = float(hits.cast(eye, back[None])[0][0])
    behind = min(INTERIOR_BACK_OFF * free_behind, float(to_box))
    return eye - behind * view.astype(np.float64), view.astype(np.float64)


def framing_for(vertices: np.ndarray, faces: np.ndarray, width: int, height: int) -> dict:
    """The scene dict (without the mesh) that frames the mesh (world space): an interior
    seen from inside, an object from outside on a ground plane; lights; an AO radius
    AO_RADIUS_FRACTION of its bounding-box diagonal."""
    lo, hi = vertices.min(0), vertices.max(0)
    diagonal = float(max(np.linalg.norm(hi - lo), 1e-6))
    hits = _FirstHits(vertices, faces)
    eye = interior_eye(hits, lo, hi)
    objects = []
    if eye is not None:
        position, view = interior_camera(hits, eye, lo, hi)
        camera = {"position": _round(position), "look_at": _round(position + view),
                  "up": [0, 1, 0], "fov_y": INTERIOR_FOV_Y,
                  "near": float(f"{diagonal * 1e-4:.3g}"),
                  "far": float(f"{diagonal * 2:.3g}")}
    else:
        centre = (lo + hi) / 2.0
        radius = float(max(np.linalg.norm(vertices - centre, axis=1).max(), 1e-6))
        half = math.radians(FRAME_FOV_Y) / 2.0
        half_narrow = min(half, math.atan(math.tan(half) * width / height))
        distance = radius / (math.sin(half_narrow) * FRAME_FILL)
        az, el = math.radians(FRAME_AZIMUTH_DEG), math.radians(FRAME_ELEVATION_DEG)
        direction = np.array([math.sin(az) * math.cos(el), math.sin(el),
                              math.cos(az) * math.cos(el)])
        position = centre + distance * direction
        ground = float(f"{100.0 * radius:.3g}")      # reaches near the horizon
        camera = {"position": _round(position), "look_at": _round(centre), "up": [0, 1, 0],
                  "fov_y": FRAME_FOV_Y, "near": float(f"{distance * 1e-3:.6g}"),
                  "far": float(f"{(distance + ground) * 2:.6g}")}
        objects.append({"primitive": "plane", "name": "ground", "size": [ground, ground],
                        "transform": {"translate": _round([centre[0], lo[1], centre[2]])},
                        "material": {"albedo": [0.6, 0.6, 0.6]}})
    return {
        "camera": camera,
        "image": {"width": width, "height": height},
        "objects": objects,
        # the demo's balance: a key light from above and to one side, a weak camera fill
        "lights": [{"type": "directional", "direction": [-0.4, -1.0, -0.3], "intensity": 0.55},
                   {"type": "point", "position": list(camera["position"]), "intensity": 0.2}],
        "effects": {"ao": True, "shading": True},
        "ao_radius": float(f"{AO_RADIUS_FRACTION * diagonal:.3g}"),
    }


def framed_mesh_scene(path: Path) -> Scene:
    """A scene for a bare mesh file, framed by `framing_for` and lit by a default light,
    its albedo the mesh's own colours where it has them. `framed_scene_yaml` gives the
    scene file that says the same."""
    path = path.resolve()
    image = ImageSpec()
    spec_mesh = ObjectSpec(mesh=str(path))
    loaded = _load_mesh(spec_mesh, path.parent, str(path), None)
    data = framing_for(np.asarray(loaded.mesh.vertices, np.float64),
                       np.asarray(loaded.mesh.faces), image.width, image.height)
    interior = not data["objects"]
    data = {"name": path.stem, "description": f"{path.name}, framed automatically"
            + (" (an interior, seen from inside)" if interior else ""), **data}
    mesh_object = {"mesh": str(path)}
    if loaded.face_albedo is not None:
        mesh_object["material"] = {"albedo": "mesh"}
    data["objects"].insert(0, mesh_object)
    spec = validate(SceneSpec, data, file=str(path), what="the scene", error_cls=SceneError)
    objects = [build_object(spec.objects[0], 0, path.parent, str(path), None, loaded=loaded)]
    objects += [build_object(o, i, path.parent, str(path), None)
                for i, o in enumerate(spec.objects[1:], start=1)]
    scene = _scene_from_spec(spec, path, objects)
    scene.framed_from = data
    return scene


def framed_scene_yaml(scene: Scene) -> str | None:
    """The scene file for a bare mesh's scene (at the scene's image size), or None."""
    import yaml
    if scene.framed_from is None:
        return None
    data = dict(scene.framed_from, image={"width": scene.width, "height": scene.height})
    return (f"# made by clao for the bare mesh {Path(scene.path).name}; edit it and render it "
            "with `clao render scene.yaml`\n"
            f"# ao_radius: {AO_RADIUS_FRACTION:.0%} of the mesh's bounding-box diagonal\n"
            + yaml.safe_dump(data, sort_keys=False, default_flow_style=None))


def _camera(c: CameraSpec) -> Camera:
    return Camera(np.array(c.position, float), np.array(c.look_at, float),
                  np.array(c.up, float), c.fov_y, c.near, c.far)


@dataclass
class CameraPath:
    """A camera moving along keyframes or an orbit; `at(s)` for s in [0, 1] of the path.

    Keys: position and look_at are interpolated by a cubic Hermite spline through the keys
    in time (Catmull-Rom tangents for uneven times: (p_{k+1} − p_{k−1}) / (t_{k+1} −
    t_{k−1}), one-sided at the ends), so the motion is C1 (smooth velocity) through every
    key; s maps linearly onto [first key's time, last key's time]. Orbit: position
    centre + (r sin θ, height, r cos θ) with θ = start + 360° · turns · s, looking at the
    centre."""
    times: np.ndarray | None
    positions: np.ndarray | None
    look_ats: np.ndarray | None
    orbit: dict | None
    up: np.ndarray
    fov_y: float
    near: float
    far: float

    @staticmethod
    def _hermite(times, values, t):
        n = len(times)
        if n == 1:
            return values[0].copy()
        t = min(max(t, times[0]), times[-1])
        k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, n - 2))

        def tangent(i):
            lo, hi = max(i - 1, 0), min(i + 1, n - 1)
            return (values[hi] - values[lo]) / (times[hi] - times[lo])
        h = times[k + 1] - times[k]
        u = (t - times[k]) / h
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        return (h00 * values[k] + h10 * h * tangent(k) + h01 * values[k + 1]
                + h11 * h * tangent(k + 1))

    def at(self, s: float) -> Camera:
        s = float(s)
        if self.orbit is not None:
            o = self.orbit
            theta = math.radians(o["start"] + 360.0 * o["turns"] * s)
            c = np.asarray(o["center"], float)
            pos = c + np.array([o["radius"] * math.sin(theta), o["height"],
                                o["radius"] * math.cos(theta)])
            look = c.copy()
        else:
            t = self.times[0] + s * (self.times[-1] - self.times[0])
            pos = self._hermite(self.times, self.positions, t)
            look = self._hermite(self.times, self.look_ats, t)
        return Camera(pos, look, self.up.copy(), self.fov_y, self.near, self.far)


def _camera_path(p: CameraPathSpec, file: str | None) -> CameraPath:
    if p.keys is not None:
        path = CameraPath(np.array([k.time for k in p.keys], float),
                          np.array([k.position for k in p.keys], float),
                          np.array([k.look_at for k in p.keys], float), None,
                          np.array(p.up, float), p.fov_y, p.near, p.far)
    else:
        path = CameraPath(None, None, None, p.orbit.model_dump(), np.array(p.up, float),
                          p.fov_y, p.near, p.far)
    for s in np.linspace(0.0, 1.0, 257):        # every frame must have a valid camera
        c = path.at(s)
        d = c.look_at - c.position
        if np.linalg.norm(d) == 0 or np.linalg.norm(np.cross(d, c.up)) <= 1e-9 * np.linalg.norm(d):
            raise SceneError(f"camera_path: at {s:.3f} of the path the camera looks along "
                             "`up` or at its own position", file=file,
                             fix="move the keys (or the orbit's height) so the camera never "
                                 "looks straight up or down, or change camera_path.up")
    return path


def _scene_from_spec(spec: SceneSpec, path: Path | None, objects) -> Scene:
    camera_path = _camera_path(spec.camera_path, str(path) if path else None) \
        if spec.camera_path is not None else None
    if spec.cameras:
        cameras = [_camera(c) for c in spec.cameras]
    elif camera_path is not None and "camera" not in spec.model_fields_set:
        cameras = [camera_path.at(0.0)]         # a still render sees the path's start
    else:
        cameras = [_camera(spec.camera)]
    camera = cameras[0]
    lights = [Light(ls.type, None if ls.position is None else np.array(ls.position, float),
                    None if ls.direction is None else np.array(ls.direction, float),
                    np.array(ls.color, float), ls.intensity, ls.falloff)
              for ls in spec.lights] if spec.lights is not None else None
    name = spec.name or (path.stem if path else "scene")
    return Scene(name, str(path) if path else None, camera, spec.image.width, spec.image.height,
                 objects, lights, {"ao": spec.effects.ao, "shading": spec.effects.shading},
                 cameras=cameras, ao_radius=spec.ao_radius, camera_path=camera_path)


def scene_from_dict(data: dict, base: Path | str = ".", file: str = "<dict>") -> Scene:
    """A scene from a Python dict of the same shape as the YAML (tests, notebooks)."""
    spec = validate(SceneSpec, data, file=file, what="the scene", error_cls=SceneError)
    objects = [build_object(o, i, Path(base), file, None) for i, o in enumerate(spec.objects)]
    return _scene_from_spec(spec, None, objects)
