"""`gbuffer.load`: a user's own G-buffer from an `.npz`, so clao can add AO to renders made
elsewhere.

The file holds `position` (H x W x 3, view space) or `depth` (H x W, -z), optionally
`normal` (H x W x 3, view space; reconstructed from depth derivatives if absent), `albedo`,
`mask`, and `fov_y` (degrees; or give it as a parameter); `depth2` (H x W, a deep G-buffer's
second layer, +inf where none) and `normal2` give the optional ports `depth2`, `position2`
(from depth2 along each pixel's ray) and `normal2` (0 where absent). Pixels whose position, depth or
normal is not finite, or whose normal is zero, become background (mask 0): a NaN in the
input never reaches a kernel. The count of NaN pixels is reported as a warning on stderr.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import numpy as np
from pydantic import Field

from ..errors import UserError
from . import register
from .base import Image, RunContext, Stage, StageParams, View
from .gbuffer_embree import GBUFFER_PORTS, LAYER2_PORTS, view_directions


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
    import zipfile
    shapes = {}
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            for key in GBUFFER_PORTS:
                if f"{key}.npy" in names:
                    with zf.open(f"{key}.npy") as fh:
                        major, _ = np.lib.format.read_magic(fh)
                        read_header = (np.lib.format.read_array_header_1_0 if major == 1
                                       else np.lib.format.read_array_header_2_0)
                        shapes[key] = tuple(int(n) for n in read_header(fh)[0])
    except (OSError, ValueError, zipfile.BadZipFile):
        return None
    return shapes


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


def npz_image_size(path: Path) -> tuple[int, int] | None:
    """(W, H) of the G-buffer in an .npz, from its array headers, without loading it."""
    shapes = npz_shapes(path) or {}
    for key, dims in (("position", 3), ("depth", 2)):
        if key in shapes:
            shape = shapes[key]
            if len(shape) == dims and min(shape[:2]) >= 1:
                return shape[1], shape[0]
            return None
    return None


def load_npz(path: str | Path, fov_y: float | None = None, near: float = 0.0,
             far: float = np.inf):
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
    arrays = {k: data[k] for k in GBUFFER_PORTS if k in keys}      # each read once
    check_channel_shapes({k: a.shape for k, a in arrays.items()}, str(path))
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
        return np.asarray(arrays[name], np.float64)

    with np.errstate(invalid="ignore"):
        depth = -position[..., 2]
        valid = np.isfinite(position).all(-1) & (depth > 0) & (depth >= near) & (depth <= far)
    if "mask" in keys:
        valid &= _load("mask") > 0.5
    if "normal" in keys:
        normal = _load("normal")
        nan_pixels |= ~np.isfinite(normal).all(-1)      # before the division hides them
        length = np.linalg.norm(normal, axis=-1)
        with np.errstate(invalid="ignore"):
            valid &= np.isfinite(length) & (length > 1e-12)
        normal = np.divide(normal, length[..., None], out=np.zeros_like(normal),
                           where=valid[..., None])
        facing = (normal * np.where(valid[..., None], position, 0.0)).sum(-1) > 0
        normal = np.where(facing[..., None], -normal, normal)
    else:
        normal = _reconstruct_normals(position, valid)
        valid &= np.linalg.norm(normal, axis=-1) > 0
    albedo = _load("albedo") if "albedo" in keys else np.full((h, w, 3), 0.8)
    albedo = np.clip(np.nan_to_num(albedo), 0.0, 1.0)
    if not valid.any():
        raise UserError(f"the G-buffer has no valid pixel: all {h * w} are background, "
                        "non-finite or degenerate", file=str(path),
                        fix="check the arrays saved (depth > 0, finite positions and normals)")
    dropped = int(nan_pixels.sum())
    v3 = valid[..., None]
    gb = {"position": np.where(v3, position, 0.0),
          "normal": np.where(v3, normal, 0.0),
          "albedo": np.where(v3, albedo, 0.0),
          "depth": np.where(valid, depth, np.inf),
          "mask": valid.astype(np.float64)}
    if "depth2" in keys:
        gb.update(_second_layer(data, keys, str(path), valid, depth, view_directions(
            View(w, h, fov_y), *np.mgrid[0:h, 0:w])))
    return {k: v.astype(np.float32) for k, v in gb.items()}, View(w, h, fov_y), dropped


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
    doc = "a user's own G-buffer from an .npz file"
    inputs = {}
    outputs = {**GBUFFER_PORTS, **LAYER2_PORTS}      # the second layer where the file has it
    on_host = True
    host_bytes_per_pixel = 256     # float64 working copies of every array while loading

    class Params(StageParams):
        path: str = Field(..., min_length=1,
                          description="the .npz; relative to the file that names it")
        fov_y: Optional[float] = Field(None, gt=0, lt=180,
                                       description="vertical field of view, degrees; default "
                                       "the file's own `fov_y`")
        near: float = Field(0.0, ge=0, description="pixels nearer than this (depth) become "
                            "background")
        far: float = Field(float("inf"), gt=0, description="pixels farther than this (depth) "
                           "become background")

    @classmethod
    def prepare(cls, params, source):
        file, line, base = source.where("path")
        path = Path(params.path).expanduser()
        if not path.is_absolute():
            path = (base / path).resolve()
        check_npz_file(path, file, line)
        shapes = npz_shapes(path)
        if shapes is not None:          # else load_npz says what is wrong with the file
            check_channel_shapes(shapes, file, line, where=f"gbuffer.load path {path}")
        return params.model_copy(update={"path": str(path)})

    @classmethod
    def produced_size(cls, params):
        return npz_image_size(Path(params.path))

    def run(self, ctx: RunContext, inputs, params):
        gb, view, dropped = load_npz(params.path, params.fov_y, params.near, params.far)
        if dropped:
            print(f"clao: warning: {params.path}: {dropped} pixels with non-finite or "
                  "degenerate values treated as background", file=sys.stderr)
        ctx.view = View(view.width, view.height, view.fov_y, params.near, params.far)
        ctx.scene = None      # lights and camera of the scene file do not apply
        return {k: Image.from_host(v) for k, v in gb.items()}
