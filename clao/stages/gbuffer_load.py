"""`gbuffer.load`: a user's own G-buffer from files, so clao can add AO to renders made
elsewhere: an `.npz` in this stage's own layout (below), or an OpenEXR / `.npz` / folder of
`.npy`/`.pfm` channel files stored as a conventions file says (`clao.io`, docs/
conventions.md), one frame of a `%04d` pattern or glob with cameras from a sidecar file.

The file holds `position` (H x W x 3, view space) or `depth` (H x W, -z), optionally
`normal` (H x W x 3, view space; reconstructed from depth derivatives if absent), `albedo`,
`mask`, and `fov_y` (degrees; or give it as a parameter); `depth2` (H x W, a deep G-buffer's
second layer, +inf where none) and `normal2` give the optional ports `depth2`, `position2`
(from depth2 along each pixel's ray) and `normal2` (0 where absent). Pixels whose position, depth or
normal is not finite, or whose normal is zero, become background (mask 0): a NaN in the
input never reaches a kernel. The count of NaN pixels is reported as a warning on stderr.
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Optional

import numpy as np
from pydantic import Field

from ..errors import UserError
from . import register
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import StageParams
from ..core.ports import Port
from ..core.stage import Stage
from ..core.view import View, view_directions
from ..io.formats import npz_header_shapes
from .gbuffer_embree import GBUFFER_PORTS, LAYER2_PORTS

# what a loaded G-buffer offers beyond the five ports, where its file has the channel
EXTRA_PORTS = {
    "motion": Port("vec2", optional=True, encoding="range",
                   doc="pixels: where the surface point was in the previous frame minus "
                   "where it is now, x right, y down; where the file has motion vectors"),
    "ao_truth": Port("scalar", optional=True,
                     doc="the file's own ray-traced AO (an engine's or Blender's), 1 at "
                     "background; where the file has one"),
}


def _one_sided(p: np.ndarray, valid: np.ndarray, axis: int):
    """dp along `axis` per pixel: of the two one-sided differences whose neighbour is valid,
    the one with the smaller depth change (so a silhouette or a depth jump is not crossed)."""
    fwd = np.zeros_like(p)
    ok_f = np.zeros(valid.shape, bool)
    lo = [slice(None)] * 2
    hi = [slice(None)] * 2
    lo[axis], hi[axis] = slice(None, -1), slice(1, None)
    lo, hi = tuple(lo), tuple(hi)
    fwd[lo] = p[hi] - p[lo]
    ok_f[lo] = valid[hi] & valid[lo]
    bwd = np.zeros_like(p)
    ok_b = np.zeros(valid.shape, bool)
    bwd[hi] = p[hi] - p[lo]
    ok_b[hi] = valid[hi] & valid[lo]
    use_f = ok_f & (~ok_b | (np.abs(fwd[..., 2]) <= np.abs(bwd[..., 2])))
    return np.where(use_f[..., None], fwd, bwd), ok_f | ok_b


def _reconstruct_normals(position: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Normals from the cross product of screen-space position differences, each one-sided
    towards the valid neighbour with the smaller depth change, facing the camera. Pixels
    without a valid neighbour along both axes get no normal (zero)."""
    p = np.where(valid[..., None], position, 0.0).astype(np.float64)
    dx, ok_x = _one_sided(p, valid, 1)
    dy, ok_y = _one_sided(p, valid, 0)
    n = np.cross(dx, -dy)                       # rows grow downwards
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    n = np.where((n * p).sum(-1, keepdims=True) > 0, -n, n)
    return np.where((valid & ok_x & ok_y)[..., None], n, 0.0)


NPZ_FIX = "save it with numpy.savez(path, depth=..., normal=..., fov_y=...)"


def check_npz_file(path: Path, file: str | None = None, line: int | None = None) -> None:
    """The file exists and is a zip archive (what numpy.savez writes): one clear error
    naming the resolved path and the YAML line that named it."""
    where = f"gbuffer.load path {path}"
    if not path.is_file():
        raise UserError(f"{where}: no such file" if not path.exists() else
                        f"{where}: is not a file", file=file, line=line,
                        fix="a relative path starts from the folder of the file that names "
                            "it; check the name")
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as exc:
        raise UserError(f"{where}: cannot read it ({exc.strerror})", file=file, line=line,
                        fix="check the file's permissions") from None
    if head != b"PK\x03\x04":
        raise UserError(f"{where}: is not an .npz archive", file=file, line=line, fix=NPZ_FIX)


def npz_shapes(path: Path) -> dict[str, tuple[int, ...]] | None:
    """{channel: shape} of the G-buffer arrays in an .npz, from their headers, without
    loading them; None when the archive cannot be read (`load_npz` says why)."""
    return npz_header_shapes(path, GBUFFER_PORTS)


def check_channel_shapes(shapes: dict[str, tuple[int, ...]], file: str,
                         line: int | None = None, where: str = "") -> None:
    """`position` is H x W x 3 (or, without it, `depth` H x W), and `normal`, `albedo` and
    `mask` have their ports' shapes over the same H x W; else a `UserError` naming the
    file (and `where`, the .npz when `file` is the graph that names it) and the channel."""
    lead = f"{where}: " if where else ""
    base = "position" if "position" in shapes else "depth"
    if base not in shapes:
        return                      # load_npz: "neither position nor depth"

    def want(name, size):
        return (*size, 3) if GBUFFER_PORTS[name].kind == "vec3" else tuple(size)

    shape = shapes[base]
    dims = len(want(base, (0, 0)))
    if len(shape) != dims or (dims == 3 and shape[2] != 3):
        raise UserError(f"{lead}{base} has shape {shape}, expected "
                        f"{'HxWx3' if dims == 3 else 'HxW'}", file=file, line=line,
                        fix="store view-space positions as HxWx3" if dims == 3 else
                        "store depth (-z, world units) as HxW")
    for name in ("normal", "albedo", "mask"):
        if name in shapes and shapes[name] != want(name, shape[:2]):
            raise UserError(f"{lead}{name} has shape {shapes[name]}, expected "
                            f"{want(name, shape[:2])} (the H x W of {base})", file=file,
                            line=line, fix=f"store {name} with the same H x W as {base}")


def load_npz(path: str | Path, fov_y: float | None = None, near: float = 0.0,
             far: float = np.inf):
    """(G-buffer arrays, View, dropped pixels) of an .npz in gbuffer.load's own layout."""
    gb, view, dropped, _ = _load_npz(path, fov_y, near, far)
    return gb, view, dropped


def _load_npz(path, fov_y, near, far):
    path = Path(path)
    check_npz_file(path)
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise UserError(f"cannot read the G-buffer ({exc})", file=str(path),
                        fix="save it with numpy.savez(path, depth=..., normal=..., fov_y=...)") \
            from None
    keys = set(data.files)
    if "position" not in keys and "depth" not in keys:
        raise UserError("the G-buffer has neither `position` nor `depth`", file=str(path),
                        fix="save position (HxWx3) or depth (HxW) in the .npz")
    if fov_y is None:
        if "fov_y" not in keys:
            raise UserError("the G-buffer does not say the camera's fov_y", file=str(path),
                            fix="save fov_y (degrees) in the .npz or set gbuffer.fov_y")
        fov_y = float(np.asarray(data["fov_y"]).reshape(-1)[0])
    if not (0 < fov_y < 180):
        raise UserError(f"fov_y {fov_y} is out of range", file=str(path), fix="0 < fov_y < 180")
    arrays = {k: data[k] for k in (*GBUFFER_PORTS, *EXTRA_PORTS) if k in keys}  # read once
    check_channel_shapes({k: a.shape for k, a in arrays.items() if k in GBUFFER_PORTS},
                         str(path))
    if "position" in keys:
        position = np.asarray(arrays["position"], np.float64)
        h, w = position.shape[:2]
        nan_pixels = ~np.isfinite(position).all(-1)
    else:
        depth_in = np.asarray(arrays["depth"], np.float64)
        h, w = depth_in.shape
        view = View(w, h, fov_y)
        rows, cols = np.mgrid[0:h, 0:w]
        d = view_directions(view, rows, cols)
        nan_pixels = np.isnan(depth_in) | np.isneginf(depth_in)
        given = np.isfinite(depth_in) & (depth_in > 0)
        position = d * (np.where(given, depth_in, 0.0) / -d[..., 2])[..., None]
        position[~given] = np.inf                  # background, without 0·inf NaNs
    if h < 1 or w < 1:
        raise UserError("the G-buffer is empty", file=str(path), fix="save a non-empty image")

    def _load(name):
        return np.asarray(arrays[name], np.float64) if name in arrays else None

    gb, dropped = assemble(position, nan_pixels, _load("normal"), _load("albedo"),
                           _load("mask"), near, far, str(path))
    if "depth2" in keys:           # a deep G-buffer's second layer (Mara et al. 2016)
        layer2 = _second_layer(data, keys, str(path), gb["mask"] > 0,
                               gb["depth"].astype(np.float64),
                               view_directions(View(w, h, fov_y), *np.mgrid[0:h, 0:w]))
        gb.update({k: v.astype(np.float32) for k, v in layer2.items()})
    extras = {}
    for name, port in EXTRA_PORTS.items():
        if name in arrays:
            a = np.asarray(arrays[name], np.float64)
            want = (h, w, 2) if port.kind == "vec2" else (h, w)
            if a.shape != want:
                raise UserError(f"{name} has shape {a.shape}, expected {want}",
                                file=str(path), fix=f"store {name} with the H x W of depth")
            extras[name] = a
    return gb, View(w, h, fov_y), dropped, finish_extras(extras, gb["mask"] > 0)


def finish_extras(extras: dict, valid: np.ndarray) -> dict:
    """Motion 0 and AO truth 1 at background pixels (as a G-buffer stage writes them)."""
    out = {}
    if extras.get("motion") is not None:
        m = np.nan_to_num(extras["motion"], nan=0.0, posinf=0.0, neginf=0.0)
        out["motion"] = np.where(valid[..., None], m, 0.0).astype(np.float32)
    if extras.get("ao_truth") is not None:
        a = np.clip(np.nan_to_num(extras["ao_truth"], nan=1.0), 0.0, 1.0)
        out["ao_truth"] = np.where(valid, a, 1.0).astype(np.float32)
    return out


def assemble(position: np.ndarray, nan_pixels: np.ndarray, normal: np.ndarray | None,
             albedo: np.ndarray | None, mask: np.ndarray | None, near: float, far: float,
             file: str):
    """The G-buffer ports from view-space positions (inf where there is no surface) and
    the optional normal, albedo and mask (float64): pixels outside near/far, masked off,
    non-finite or with a zero normal become background; normals made unit and facing the
    camera, or reconstructed from positions when absent. Returns (arrays, dropped).
    Works in the inputs' precision (float64 for an .npz in this stage's layout, float32
    for the conventions path)."""
    h, w = position.shape[:2]
    if position.dtype == np.float32 and normal is not None:
        return _assemble_compiled(position, nan_pixels, normal, albedo, mask, near, far,
                                  file)
    nan_pixels = nan_pixels.copy()
    with np.errstate(invalid="ignore"):
        depth = -position[..., 2]
        valid = np.isfinite(position).all(-1) & (depth > 0) & (depth >= near) & (depth <= far)
    if mask is not None:
        valid &= mask > 0.5
    if normal is not None:
        nan_pixels |= ~np.isfinite(normal).all(-1)      # before the division hides them
        length = np.sqrt(normal[..., 0] * normal[..., 0] + normal[..., 1] * normal[..., 1]
                         + normal[..., 2] * normal[..., 2]) if normal.dtype == np.float32 \
            else np.linalg.norm(normal, axis=-1)
        with np.errstate(invalid="ignore"):
            valid &= np.isfinite(length) & (length > 1e-12)
        normal = np.divide(normal, length[..., None], out=np.zeros_like(normal),
                           where=valid[..., None])
        facing = (normal * np.where(valid[..., None], position, 0.0)).sum(-1) > 0
        normal = np.where(facing[..., None], -normal, normal)
    else:
        normal = _reconstruct_normals(position, valid)
        valid &= np.linalg.norm(normal, axis=-1) > 0
    albedo = albedo if albedo is not None else np.full((h, w, 3), 0.8, position.dtype)
    albedo = np.clip(np.nan_to_num(albedo), 0.0, 1.0)
    if not valid.any():
        raise UserError(f"the G-buffer has no valid pixel: all {h * w} are background, "
                        "non-finite or degenerate", file=file,
                        fix="check the arrays saved (depth > 0, finite positions and normals)")
    dropped = int(nan_pixels.sum())
    v3 = valid[..., None]
    gb = {"position": np.where(v3, position, 0.0),
          "normal": np.where(v3, normal, 0.0),
          "albedo": np.where(v3, albedo, 0.0),
          "depth": np.where(valid, depth, np.inf),
          "mask": valid.astype(np.float64)}
    return {k: v.astype(np.float32, copy=False) for k, v in gb.items()}, dropped


def _assemble_f32(position, nan_pixels, normal, albedo, mask, near, far, file):
    """`assemble` for float32 inputs with normals (the conventions path), the same rules
    written channel by channel and in place, so that a 1920x1080 frame takes a few tens of
    milliseconds rather than a second of (H, W, 3) temporaries."""
    h, w = position.shape[:2]
    px, py, pz = position[..., 0], position[..., 1], position[..., 2]
    nx, ny, nz = (np.ascontiguousarray(normal[..., k], np.float32) for k in range(3))
    with np.errstate(invalid="ignore", over="ignore"):
        depth = -pz
        valid = np.isfinite(px) & np.isfinite(py) & np.isfinite(depth) & (depth > 0) & \
            (depth >= near) & (depth <= far)
        if mask is not None:
            valid &= mask > 0.5
        bad_n = ~(np.isfinite(nx) & np.isfinite(ny) & np.isfinite(nz))
        nan_pixels = nan_pixels | bad_n
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        valid &= ~bad_n & (length > 1e-12)
        inv = np.where(valid, 1.0 / np.where(valid, length, 1.0), 0.0).astype(np.float32)
        facing = (nx * px + ny * py + nz * pz) * inv > 0
        inv = np.where(facing, -inv, inv)
    if not valid.any():
        raise UserError(f"the G-buffer has no valid pixel: all {h * w} are background, "
                        "non-finite or degenerate", file=file,
                        fix="check the arrays saved (depth > 0, finite positions and normals)")
    out_n = np.empty((h, w, 3), np.float32)
    for k, c in enumerate((nx, ny, nz)):
        np.multiply(c, inv, out=out_n[..., k])
    out_n[~valid] = 0.0                        # NaN · 0 at background
    out_p = position if position.flags.c_contiguous else np.array(position, np.float32)
    out_p[~valid] = 0.0                         # the decoder's own array, reused
    if albedo is None:
        out_a = np.full((h, w, 3), 0.8, np.float32)
    else:
        out_a = np.clip(np.asarray(albedo, np.float32), 0.0, 1.0)   # ±inf → 1 / 0
        out_a[np.isnan(out_a)] = 0.0
    out_a[~valid] = 0.0
    gb = {"position": out_p, "normal": out_n, "albedo": out_a,
          "depth": np.where(valid, depth, np.float32(np.inf)).astype(np.float32),
          "mask": valid.astype(np.float32)}
    return gb, int(nan_pixels.sum())


def _assemble_compiled(position, nan_pixels, normal, albedo, mask, near, far, file):
    """`_assemble_f32` as one compiled pass over the pixels (`clao.jit.gbuffer_import`)."""
    from ..jit.gbuffer_import import assemble_pixels
    h, w = position.shape[:2]
    f32 = np.float32
    out = {"position": np.empty((h, w, 3), f32), "normal": np.empty((h, w, 3), f32),
           "albedo": np.empty((h, w, 3), f32), "depth": np.empty((h, w), f32),
           "mask": np.empty((h, w), f32)}
    none3, none2 = np.zeros((0, 0, 3), f32), np.zeros((0, 0), f32)
    n_valid, dropped = assemble_pixels(
        np.ascontiguousarray(position, f32), np.ascontiguousarray(normal, f32),
        none3 if albedo is None else np.ascontiguousarray(albedo, f32),
        none2 if mask is None else np.ascontiguousarray(mask, f32),
        np.ascontiguousarray(nan_pixels, np.bool_), f32(near),
        f32(min(far, np.finfo(np.float32).max)) if np.isfinite(far) else f32(np.inf),
        out["position"], out["normal"], out["albedo"], out["depth"], out["mask"])
    if n_valid == 0:
        raise UserError(f"the G-buffer has no valid pixel: all {h * w} are background, "
                        "non-finite or degenerate", file=file,
                        fix="check the arrays saved (depth > 0, finite positions and normals)")
    return out, int(dropped)


def load_gbuffer(path: str | Path, conventions=None, camera=None, fov_y: float | None = None,
                 near: float = 0.0, far: float = np.inf):
    """One frame's G-buffer from any supported file: (arrays, View, dropped pixels,
    extras {motion, ao_truth} where the file has them).

    `conventions` (a `clao.io.conventions.LoadedConventions`, or None) says how the file
    stores it; without one an .npz is read in gbuffer.load's own layout and an EXR must be
    clao's own (its header carries its conventions). `camera` is the frame's
    `clao.io.sequence.FrameCamera` from a cameras file, if any."""
    from ..io.decode import decode_frame
    from ..io.exr import is_exr
    from ..io.formats import read_frame
    path = Path(path)
    if conventions is None and path.is_file() and not is_exr(path):
        return _load_npz(path, fov_y, near, far)
    frame = read_frame(path)
    if conventions is None:
        conventions = header_conventions(frame.header, str(path), frame.kind)
    dec = decode_frame(frame, conventions, camera, fov_y)
    gb, dropped = assemble(dec.position, dec.nan_pixels, dec.normal, dec.albedo, dec.mask,
                           near, far, str(path))
    extras = finish_extras({"motion": dec.motion, "ao_truth": dec.ao_truth}, gb["mask"] > 0)
    return gb, View(frame.width, frame.height, dec.fov_y, shx=dec.shift[0],
                    shy=dec.shift[1]), dropped, extras


def header_conventions(header: dict, file: str, kind: str = "exr"):
    """The conventions an EXR's header carries (clao's own export), else a `UserError`."""
    from ..io.conventions import conventions_from_text
    text = header.get("clao_conventions")
    if not text:
        raise UserError(f"the {'EXR' if kind == 'exr' else 'G-buffer folder'} does not say "
                        "how it stores its G-buffer", file=file,
                        fix="give --conventions FILE (or a preset: blender, plain), or set "
                            "gbuffer.conventions")
    return conventions_from_text(text, f"{file} (its clao_conventions header)")


def resolve_relative(text: str, base: Path) -> Path:
    path = Path(text).expanduser()
    return path if path.is_absolute() else (base / path).resolve()


def frame_path(params) -> str:
    """The file of frame `params.frame` of `params.path` (a file, a pattern or a glob)."""
    from ..io.sequence import expand
    frames = expand(params.path, "gbuffer.load path")
    if params.frame >= len(frames):
        raise UserError(f"gbuffer.load path {params.path}: frame {params.frame} asked for, "
                        f"but it matches {len(frames)} frame(s)",
                        fix=f"set gbuffer.frame from 0 to {len(frames) - 1}")
    return frames[params.frame].path


def frame_camera(params, conventions):
    """The cameras file's camera for frame `params.frame` (None without a cameras file)."""
    from ..io.sequence import camera_for, expand, load_cameras
    if conventions is None or conventions.conv.cameras is None:
        return None
    cams = load_cameras(resolve_relative(conventions.conv.cameras, conventions.base_dir))
    number = expand(params.path, "gbuffer.load path")[params.frame].number
    return camera_for(cams, number)


def load_params_conventions(params):
    from ..io.conventions import load_conventions
    return load_conventions(params.conventions) if params.conventions else None


def _second_layer(data, keys, path: str, valid, depth, rays) -> dict[str, np.ndarray]:
    """`depth2` (and `normal2` where the file has it) of an .npz: position2 along the pixel
    rays; +inf / 0 where the first layer is background or the second is missing, not
    finite, or not behind the first."""
    h, w = depth.shape
    d2 = np.asarray(data["depth2"], np.float64)
    if d2.shape != (h, w):
        raise UserError(f"depth2 has shape {d2.shape}, expected {(h, w)} (the H x W of the "
                        "G-buffer)", file=path, fix="store depth2 (-z of the second layer, "
                        "+inf where none) with the same H x W")
    with np.errstate(invalid="ignore"):
        ok = valid & np.isfinite(d2) & (d2 > depth)
    out = {"depth2": np.where(ok, d2, np.inf),
           "position2": np.where(ok[..., None], rays * (np.where(ok, d2, 0.0)
                                                        / -rays[..., 2])[..., None], 0.0),
           "normal2": np.zeros((h, w, 3))}
    if "normal2" in keys:
        n2 = np.asarray(data["normal2"], np.float64)
        if n2.shape != (h, w, 3):
            raise UserError(f"normal2 has shape {n2.shape}, expected {(h, w, 3)}", file=path,
                            fix="store normal2 (view space, unit) with the same H x W as depth")
        length = np.linalg.norm(n2, axis=-1)
        with np.errstate(invalid="ignore"):
            good = ok & np.isfinite(length) & (length > 1e-12)
        out["normal2"] = np.divide(n2, length[..., None], out=np.zeros_like(n2),
                                   where=good[..., None])
    return out


@register
class LoadGBuffer(Stage):
    name = "gbuffer.load"
    doc = "a user's own G-buffer from files: .npz, OpenEXR, or per-channel .npy/.pfm"
    inputs = {}
    outputs = {**GBUFFER_PORTS, **EXTRA_PORTS, **LAYER2_PORTS}   # the extra ones where the file has them
    on_host = True
    schedule_knobs = ()                # runs on the host: no kernel to schedule
    host_bytes_per_pixel = 256     # float64 working copies of every array while loading

    class Params(StageParams):
        path: str = Field(..., min_length=1,
                          description="the .npz, .exr or folder of .npy/.pfm channel files, "
                          "or a %04d pattern or glob of them (a sequence); relative to the "
                          "file that names it")
        conventions: Optional[str] = Field(None, description="how the file stores its "
                                           "G-buffer: a conventions YAML (relative to the "
                                           "file that names it) or a preset (blender, plain, "
                                           "clao); default: the file's own (an .npz in this "
                                           "stage's layout, clao's EXR header)")
        frame: int = Field(0, ge=0, description="which frame of a pattern or glob path, "
                           "counted from 0 in frame order")
        fov_y: Optional[float] = Field(None, gt=0, lt=180,
                                       description="vertical field of view, degrees; default "
                                       "the conventions' projection or the file's own `fov_y`")
        near: float = Field(0.0, ge=0, description="pixels nearer than this (depth) become "
                            "background")
        far: float = Field(float("inf"), gt=0, description="pixels farther than this (depth) "
                           "become background")

    @classmethod
    def prepare(cls, params, source):
        from ..io.conventions import PRESETS, load_conventions
        from ..io.exr import exr_header, is_exr
        from ..io.sequence import expand, is_sequence
        file, line, base = source.where("path")
        path = resolve_relative(params.path, base) if not Path(params.path).is_absolute() \
            else Path(params.path)
        update = {"path": str(path)}
        conv = None
        if params.conventions:
            c_file, c_line, c_base = source.where("conventions")
            spec = params.conventions
            if spec not in PRESETS:
                spec = str(resolve_relative(spec, c_base))
            try:
                conv = load_conventions(spec)
            except UserError as exc:
                if exc.file is None:
                    exc.file, exc.line = c_file, c_line
                raise
            update["conventions"] = spec
        frames = expand(str(path), "gbuffer.load path", file, line) \
            if is_sequence(str(path)) else None
        if frames is not None:
            if params.frame >= len(frames):
                raise UserError(f"gbuffer.load path {path}: frame {params.frame} asked for, "
                                f"but it matches {len(frames)} frame(s)", file=file,
                                line=line, fix=f"set frame from 0 to {len(frames) - 1}")
            one = Path(frames[params.frame].path)
        else:
            one = path
        if one.is_dir():
            if conv is None:
                from ..io.formats import read_frame
                header_conventions({}, str(one), "folder")
                read_frame(one)
        elif conv is None and one.is_file() and is_exr(one):
            head = exr_header(one)
            if head is None:
                raise UserError(f"gbuffer.load path {one}: the OpenEXR file is truncated "
                                "or damaged", file=file, line=line,
                                fix="export it again; check the copy is complete")
            header_conventions(head, str(one))
        elif not (one.is_file() and is_exr(one)):
            check_npz_file(one, file, line)
            if conv is None:
                shapes = npz_shapes(one)
                if shapes is not None:       # else load_npz says what is wrong with the file
                    check_channel_shapes(shapes, file, line, where=f"gbuffer.load path {one}")
        if conv is not None and conv.conv.cameras is not None:
            from ..io.sequence import load_cameras
            load_cameras(resolve_relative(conv.conv.cameras, conv.base_dir))
        return params.model_copy(update=update)

    @classmethod
    def produced_size(cls, params):
        from ..io.formats import frame_size
        try:
            return frame_size(frame_path(params))
        except UserError:
            return None

    def run(self, ctx: RunContext, inputs, params):
        conv = load_params_conventions(params)
        path = frame_path(params)
        gb, view, dropped, extras = load_gbuffer(path, conv, frame_camera(params, conv),
                                                 params.fov_y, params.near, params.far)
        if dropped:
            print(f"clao: warning: {path}: {dropped} pixels with non-finite or "
                  "degenerate values treated as background", file=sys.stderr)
        # the file's camera (its principal-point shift included) for every later stage
        ctx.view = dataclasses.replace(view, near=params.near, far=params.far)
        ctx.scene = None      # lights and camera of the scene file do not apply
        out = {k: Image.from_host(v) for k, v in gb.items()}
        out.update({k: Image.from_host(v) for k, v in extras.items()})
        if "motion" not in extras and ctx.view_matrix is not None:
            out["motion"] = Image.from_host(camera_motion(gb, ctx.view, ctx))
        return out


def camera_motion(gb: dict, view, ctx) -> np.ndarray:
    """Motion vectors of a frame whose file has none but whose camera is known (a sequence
    with a cameras file): the motion of a static scene under the camera's own move, as
    `gbuffer.embree` derives it (`clao.reference.motion`); 0 on a first frame. A moving
    object's own motion is not in it: export motion vectors for that."""
    from ..reference.motion import motion_vectors, previous_from_current
    m = None if ctx.previous_view_matrix is None else \
        previous_from_current(ctx.view_matrix, ctx.previous_view_matrix)
    return motion_vectors(gb["position"], gb["depth"], view, m).astype(np.float32)
