"""Raw channels + conventions → clao's G-buffer (docs/conventions.md).

Every conversion is plain float64 numpy on the host:

- depth → view depth d = −z. `view_z` is d itself; `distance` (ray length L) is
  d = L·(−dir_z) for the unit pixel ray; device depth is unprojected through the
  projection's depth row: with NDC depth z_n = (P22·z + P23)/(−z), d = P23 / (z_n + P22).
  Without a matrix the depth row is built from near/far: OpenGL [−1, 1]
  P22 = −(f+n)/(f−n), P23 = −2fn/(f−n) (infinite far: −1, −2n); D3D/Vulkan [0, 1]
  P22 = −f/(f−n), P23 = −fn/(f−n) (infinite: −1, −n); reversed-Z swaps the two ends
  (D3D: P22 = n/(f−n), P23 = fn/(f−n); infinite: 0, n). The clear value (far plane:
  1, or 0 / −1 reversed) is background.
- normals: `packed01` n = 2v − 1; `octahedral` two channels in [−1, 1] unfolded as in
  Cigolle et al. 2014 ("A Survey of Efficient Representations for Independent Unit
  Vectors", JCGT 3(2), listing 1); `world` normals turn into view space by the view
  matrix's rotation.
- motion: the named channels times `motion_scale` (SPEC's motion: previous position minus
  this one, pixels, x right, y down); 0 at background.

- projection: a matrix (checked to be a perspective one, with square pixels at the image's
  aspect) gives fov_y = 2 atan(1/m11) and its off-axis terms m02, m12; with the jitter they
  become the view's principal-point shift (`clao.core.view.shift_of`, the one place that
  defines jitter's sign and axes), which every stage and twin honours (`camera_of`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import UserError
from .conventions import NPZ_CHANNELS, LoadedConventions, check_projection_matrix
from .formats import RawFrame
from .sequence import FrameCamera

DEVICE_DEPTH = ("ndc_gl", "ndc_d3d")
RANGE_TOL = 1e-6
UNIT_TOL = 1e-2            # |n| - 1 allowed for `unit` normals (half floats: ~1e-3)
UNIT_BAD_SHARE = 0.01      # more than this share of pixels off by UNIT_TOL: not unit


@dataclass
class Decoded:
    """What a frame gives beyond its G-buffer arrays: the camera and optional channels."""
    position: np.ndarray            # (H, W, 3) float64 view space; inf where no depth
    nan_pixels: np.ndarray          # non-finite input pixels (counted in a warning)
    normal: np.ndarray | None
    albedo: np.ndarray | None
    mask: np.ndarray | None
    fov_y: float
    shift: tuple[float, float]      # the principal point's NDC shift (clao.core.view)
    near: float | None
    far: float | None
    motion: np.ndarray | None = None
    ao_truth: np.ndarray | None = None
    notes: dict = field(default_factory=dict)


def depth_row(kind: str, near: float, far: float, reversed_z: bool) -> tuple[float, float]:
    """(P22, P23) of the depth row for device depth `kind` (see the module docstring)."""
    n, f = float(near), float(far)
    inf = math.isinf(f)
    if kind == "ndc_gl":
        if reversed_z:
            return (1.0, 2.0 * n) if inf else ((f + n) / (f - n), 2.0 * f * n / (f - n))
        return (-1.0, -2.0 * n) if inf else (-(f + n) / (f - n), -2.0 * f * n / (f - n))
    if reversed_z:
        return (0.0, n) if inf else (n / (f - n), f * n / (f - n))
    return (-1.0, -n) if inf else (-f / (f - n), -f * n / (f - n))


def projection_matrix(fov_y: float, aspect: float, kind: str = "ndc_gl", near: float = 0.05,
                      far: float = 1000.0, reversed_z: bool = False) -> np.ndarray:
    """The symmetric perspective projection of SPEC's pixel rays with the depth row of
    `kind` (`ndc_gl` or `ndc_d3d`), acting on column vectors."""
    t = math.tan(math.radians(fov_y) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = 1.0 / (aspect * t), 1.0 / t
    m[2, 2], m[2, 3] = depth_row(kind, near, far, reversed_z)
    m[3, 2] = -1.0
    return m


def device_depth_of(d: np.ndarray, p22: float, p23: float) -> np.ndarray:
    """NDC depth of view depth d (the inverse of `view_depth_of`)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return -p22 + p23 / d


def view_depth_of(zn: np.ndarray, p22: float, p23: float) -> np.ndarray:
    """View depth d = P23 / (z_n + P22) of NDC depth z_n."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return p23 / (zn + p22)


def pixel_rays(width: int, height: int, fov_y: float, shift=(0.0, 0.0)) -> np.ndarray:
    """Unit view-space rays through pixel centres, SPEC's formula with the principal point
    shifted by `shift` (NDC; clao.core.view), float64, (H, W, 3)."""
    from ..core.view import View, view_directions
    rows, cols = np.mgrid[0:height, 0:width]
    return view_directions(View(width, height, fov_y, shx=shift[0], shy=shift[1]), rows,
                           cols)


def octahedral_decode(e: np.ndarray) -> np.ndarray:
    """Unit vectors of octahedral codes e (..., 2) in [−1, 1]²."""
    x, y = e[..., 0].astype(np.float64), e[..., 1].astype(np.float64)
    z = 1.0 - np.abs(x) - np.abs(y)
    fold = z < 0
    xf = np.where(fold, (1.0 - np.abs(y)) * np.where(x >= 0, 1.0, -1.0), x)
    yf = np.where(fold, (1.0 - np.abs(x)) * np.where(y >= 0, 1.0, -1.0), y)
    n = np.stack([xf, yf, z], -1)
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def octahedral_encode(n: np.ndarray) -> np.ndarray:
    """Octahedral codes (..., 2) in [−1, 1]² of unit vectors n (the inverse of decode)."""
    n = np.asarray(n, np.float64)
    s = np.abs(n).sum(-1, keepdims=True)
    p = np.divide(n, s, out=np.zeros_like(n), where=s > 0)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    sx, sy = np.where(x >= 0, 1.0, -1.0), np.where(y >= 0, 1.0, -1.0)
    ex = np.where(z < 0, (1.0 - np.abs(y)) * sx, x)
    ey = np.where(z < 0, (1.0 - np.abs(x)) * sy, y)
    return np.stack([ex, ey], -1)


class Channels:
    """Channel lookup by the conventions' names, with errors naming file and channel."""

    def __init__(self, frame: RawFrame, conv: LoadedConventions):
        self.frame, self.conv = frame, conv

    def names(self, key: str):
        c = self.conv.conv
        if key in c.channels:
            return c.channels[key]
        if self.frame.kind in ("npz", "folder") and not c.preset:
            return NPZ_CHANNELS[key]
        return None

    def present(self, key: str) -> bool:
        """Whether the frame has the `key` channel(s); one the user's conventions name
        explicitly must be there (a missing one is an error, not an absent channel)."""
        if self.names(key) is None:
            return False
        if key in self.conv.explicit_channels:
            self.get(key, required=True)
            return True
        return self.named(key)

    def named(self, key: str) -> bool:
        """Whether every channel name of `key` is in the frame (names only, no data)."""
        names = self.names(key)
        if names is None:
            return False
        listed = names if isinstance(names, list) else [names]
        return all(self.frame.find(n) is not None for n in listed)

    def get(self, key: str, required: bool = False) -> np.ndarray | None:
        """(H, W) or (H, W, C) array, float64 for depth (device depth needs it), float32
        otherwise (integer channels of packed normals scaled to [0, 1]); None where absent
        and not required."""
        dtype = np.float64 if key == "depth" else np.float32
        names = self.names(key)
        file = self.frame.file
        if names is None:
            if required:
                raise UserError(f"the conventions name no {key} channel", file=file,
                                fix=f"add channels: {{{key}: NAME}} to the conventions")
            return None
        listed = names if isinstance(names, list) else [names]
        found = [self.frame.find(n) for n in listed]
        missing = [n for n, f in zip(listed, found) if f is None]
        if missing:
            if not required and len(missing) == len(listed):
                return None
            have = ", ".join(sorted(self.frame.arrays)[:12])
            raise UserError(f"no channel {missing[0]!r} ({key}); the file has: {have}",
                            file=file, fix=f"name the {key} channel(s) in the conventions' "
                            f"channels: (or export the {key} pass)")
        arrays = []
        for name in found:
            a = self.frame.arrays[name]
            if a.dtype.kind == "u" or a.dtype.kind == "i":
                if key == "normal" and self.conv.conv.normal_encoding == "packed01":
                    a = a.astype(dtype) / dtype(np.iinfo(a.dtype).max)
                elif key == "mask":
                    a = a.astype(dtype)
                else:
                    raise UserError(f"channel {name!r} ({key}) holds integers "
                                    f"({a.dtype}); {key} must be half or float",
                                    file=file, fix=f"export {key} as a float channel")
            elif a.dtype.kind != "f":
                raise UserError(f"channel {name!r} ({key}) has type {a.dtype}", file=file,
                                fix=f"export {key} as a float channel")
            arrays.append(np.asarray(a, dtype))
        if len(arrays) == 1:
            out = arrays[0]
        else:
            shapes = {a.shape for a in arrays}
            if len(shapes) != 1 or arrays[0].ndim != 2:
                raise UserError(f"the {key} channels {listed} differ in shape "
                                f"({sorted(shapes)})", file=file,
                                fix="export every channel at the same resolution")
            out = np.stack(arrays, -1)
        return self._shaped(key, out, listed)

    def _shaped(self, key, a, listed):
        h, w = self.frame.height, self.frame.width
        width = 2 if (key == "normal" and self.conv.conv.normal_encoding == "octahedral") \
            else {"position": 3, "normal": 3, "albedo": 3, "motion": 2}.get(key, 1)
        want = (h, w) if width == 1 else (h, w, width)
        if width == 1 and a.ndim == 3 and a.shape[2] >= 1 and a.shape[:2] == (h, w) \
                and key in ("ao_truth", "mask"):
            a = a[..., 0]                  # an RGB(A) AO or mask image: its first channel
        if key == "albedo" and a.ndim == 3 and a.shape[2] == 4:
            a = a[..., :3]
        if a.shape != want:
            raise UserError(f"channel {'/'.join(listed)} ({key}) has shape {a.shape}, "
                            f"expected {want}", file=self.frame.file,
                            fix=f"store {key} as {'x'.join(map(str, want))} (the frame's "
                                f"H x W{'' if width == 1 else f' x {width}'})")
        return a


def camera_of(matrix: np.ndarray | None, jitter, width: int, height: int, where: str,
              file: str | None, line: int | None = None
              ) -> tuple[float | None, tuple[float, float]]:
    """(fov_y or None without a matrix, the principal point's NDC shift) of a projection
    matrix (already checked by `check_projection_matrix`) and a jitter in pixels. The
    matrix's off-axis terms (an asymmetric frustum) and the jitter shift the principal
    point (clao.core.view); its focal terms must give square pixels at this image's aspect
    (m11 / m00 = W / H): the stages take one focal length for both axes, so a matrix of
    non-square pixels is refused rather than resampled."""
    from ..core.view import shift_of
    jx, jy = (float(jitter[0]), float(jitter[1])) if jitter is not None else (0.0, 0.0)
    if not (math.isfinite(jx) and math.isfinite(jy)):
        raise UserError(f"{where}: jitter [{jx:g}, {jy:g}] is not finite", file=file,
                        line=line, fix="jitter: [x, y] in pixels")
    if matrix is None:
        return None, shift_of(0.0, 0.0, (jx, jy), width, height)
    m = np.asarray(matrix, float)
    aspect = m[1, 1] / m[0, 0]
    if abs(aspect - width / height) > 1e-4 * (width / height):
        raise UserError(f"{where}: the matrix's aspect m[1][1]/m[0][0] = {aspect:.5f} is not "
                        f"the image's {width}x{height} = {width / height:.5f} (non-square "
                        "pixels, which clao's stages do not support)", file=file, line=line,
                        fix="give the projection this image was rendered with (square "
                            "pixels)")
    return (math.degrees(2.0 * math.atan(1.0 / m[1, 1])),
            shift_of(m[0, 2], m[1, 2], (jx, jy), width, height))


def decode_frame(frame: RawFrame, loaded: LoadedConventions, camera: FrameCamera | None,
                 fov_param: float | None) -> Decoded:
    """Decode one raw frame into view-space position (from depth or a position channel),
    unit-or-None normals in view space, albedo, mask and the optional motion and
    ao_truth, checking that the data fit the conventions."""
    c = loaded.conv
    file = frame.file
    ch = Channels(frame, loaded)
    w, h = frame.width, frame.height
    if w < 1 or h < 1:
        raise UserError("the G-buffer is empty", file=file, fix="export a non-empty image")
    # --- projection: per-frame camera > conventions > the stage's fov_y > the file's
    matrix = camera.matrix if camera is not None and camera.matrix is not None else None
    fov = camera.fov_y if camera is not None and camera.fov_y is not None else None
    where = "cameras file" if (matrix is not None or fov is not None) else "conventions"
    if matrix is None and fov is None and c.projection is not None:
        matrix = None if c.projection.matrix is None else np.asarray(c.projection.matrix,
                                                                     float)
        fov = c.projection.fov_y
    jitter = camera.jitter if camera is not None and camera.jitter != (0.0, 0.0) else c.jitter
    if matrix is not None:
        check_projection_matrix(matrix, where=f"{where} projection.matrix", file=loaded.file
                                if where == "conventions" else file)
    fov_m, shift = camera_of(matrix, jitter, w, h, f"{where} projection",
                             loaded.file if where == "conventions" else file,
                             loaded.line("projection") if where == "conventions" else None)
    fov = fov_m if fov_m is not None else fov
    if fov is None:
        fov = fov_param
    if fov is None and "fov_y" in frame.arrays:
        fov = float(np.asarray(frame.arrays["fov_y"]).reshape(-1)[0])
    if fov is None and frame.header.get("clao_fov_y"):
        fov = float(frame.header["clao_fov_y"])
    if fov is None:
        raise UserError("the G-buffer does not say the camera's projection", file=file,
                        fix="add projection: {fov_y: DEGREES} (or a matrix) to the "
                            "conventions, or set gbuffer.fov_y")
    if not 0 < fov < 180:
        raise UserError(f"fov_y {fov} is out of range", file=file, fix="0 < fov_y < 180")
    near, far = c.near, c.far
    if matrix is not None and c.depth in DEVICE_DEPTH:
        p22, p23 = float(matrix[2, 2]), float(matrix[2, 3])
    elif c.depth in DEVICE_DEPTH:
        p22, p23 = depth_row(c.depth, near, far, c.reversed_z)
    # --- position
    nan_pixels = np.zeros((h, w), bool)
    if ch.present("position"):                 # view space, as clao writes it
        position = ch.get("position", True)
        nan_pixels |= ~_all_finite(position)
    else:
        raw = ch.get("depth", required=True)
        nan_pixels |= np.isnan(raw)
        finite = np.isfinite(raw)
        # the pixel ray before normalising, (rx, ry, -1) (clao.core.view's `view_rays`, the
        # principal-point shift included): a point at view depth d is d·(rx, ry, -1), and
        # the ray's unit z is -1/|(rx, ry, -1)|
        t = math.tan(math.radians(fov) / 2.0)
        rx = (2.0 * (np.arange(w) + 0.5) / w - 1.0 + shift[0]) * (w / h) * t
        ry = (1.0 - 2.0 * (np.arange(h) + 0.5) / h + shift[1]) * t
        if c.depth in DEVICE_DEPTH:
            lo, hi = (0.0, 1.0) if c.depth == "ndc_d3d" else (-1.0, 1.0)
            bad = finite & ((raw < lo - RANGE_TOL) | (raw > hi + RANGE_TOL))
            if bad.any():
                k = int(bad.sum())
                raise UserError(f"channel {_name(ch, 'depth')} (depth: {c.depth}) has {k} "
                                f"pixels outside [{lo:g}, {hi:g}] (e.g. {raw[bad][0]:g})",
                                file=file, fix="this is not device depth of that range: "
                                "say depth: view_z or distance in the conventions, or the "
                                "other ndc range")
            clear = (lo if c.reversed_z else hi)
            d = view_depth_of(raw, p22, p23)
            background = ~finite | (raw == clear)
            with np.errstate(invalid="ignore"):
                if (finite & ~background & ~(d > 0)).any():
                    k = int((finite & ~background & ~(d > 0)).sum())
                    raise UserError(f"channel {_name(ch, 'depth')}: {k} pixels unproject "
                                    f"behind the camera under depth: {c.depth}, reversed_z: "
                                    f"{str(c.reversed_z).lower()}", file=file,
                                    fix="check reversed_z and near/far (or the matrix)")
            d = np.where(background, np.inf, d)
        else:
            with np.errstate(invalid="ignore"):
                neg = finite & (raw < 0)
            if neg.any() and neg.sum() > 0.5 * max(finite.sum(), 1):
                raise UserError(f"channel {_name(ch, 'depth')}: most depths are negative "
                                f"({int(neg.sum())} pixels): that is signed z, not −z",
                                file=file, fix="store −z (positive in front), or say depth: "
                                "ndc_gl/ndc_d3d for device depth")
            if c.depth == "view_z":
                d = raw
            else:
                d = raw / np.sqrt(rx[None, :] ** 2 + ry[:, None] ** 2 + 1.0)
            d = np.where(np.isneginf(raw), np.nan, d)
            nan_pixels |= np.isneginf(raw)
        if c.background_depth is not None:
            with np.errstate(invalid="ignore"):
                d = np.where(d >= c.background_depth, np.inf, d)
        with np.errstate(invalid="ignore"):
            given = np.isfinite(d) & (d > 0)
        dd = np.where(given, d, np.inf)
        with np.errstate(invalid="ignore"):
            position = np.empty((h, w, 3), np.float32)
            position[..., 0] = rx[None, :] * dd
            position[..., 1] = ry[:, None] * dd
            position[..., 2] = -dd
        position[~given] = np.inf          # background: inf, without 0·inf NaNs
    # --- normals
    normal = None
    if ch.present("normal"):
        normal = decode_normals(ch.get("normal", True), loaded, camera, file,
                                _name(ch, "normal"), position)
    albedo = ch.get("albedo") if ch.present("albedo") else None
    mask = ch.get("mask") if ch.present("mask") else None
    motion = None
    if ch.present("motion"):
        motion = ch.get("motion", True) * np.asarray(c.motion_scale, float)
    ao_truth = ch.get("ao_truth") if ch.present("ao_truth") else None
    return Decoded(position, nan_pixels, normal, albedo, mask, float(fov), shift, near, far,
                   motion, ao_truth)


def _name(ch: Channels, key: str) -> str:
    names = ch.names(key)
    return "/".join(names) if isinstance(names, list) else str(names)


def _all_finite(a: np.ndarray) -> np.ndarray:
    """isfinite over the last axis, channel by channel (an (H, W, C) reduction over its
    short last axis is several times slower)."""
    out = np.isfinite(a[..., 0])
    for k in range(1, a.shape[-1]):
        out &= np.isfinite(a[..., k])
    return out


def decode_normals(raw: np.ndarray, loaded: LoadedConventions, camera: FrameCamera | None,
                   file: str, name: str, position: np.ndarray) -> np.ndarray:
    """View-space normals (not yet unit or facing; `assemble` does that) from the stored
    encoding and space, checked against what the conventions say."""
    c = loaded.conv
    finite = _all_finite(raw)
    valid = finite & np.isfinite(position[..., 2])
    if c.normal_encoding == "octahedral":
        if (np.abs(raw[finite]) > 1 + RANGE_TOL).any():
            raise UserError(f"channel {name}: octahedral codes outside [-1, 1]", file=file,
                            fix="store octahedral normals in [-1, 1] (not packed to [0, 1])")
        n = octahedral_decode(np.where(finite[..., None], raw, 0.0)).astype(np.float32)
    elif c.normal_encoding == "packed01":
        sel = raw[finite]
        if sel.size and ((sel < -RANGE_TOL) | (sel > 1 + RANGE_TOL)).any():
            raise UserError(f"channel {name}: values outside [0, 1] under normal_encoding: "
                            "packed01 (min {:.3g}, max {:.3g})".format(sel.min(), sel.max()),
                            file=file, fix="say normal_encoding: unit for normals stored as "
                            "unit vectors")
        n = raw * 2.0 - 1.0
    else:
        n = raw
        with np.errstate(invalid="ignore"):
            length = np.sqrt(n[..., 0] * n[..., 0] + n[..., 1] * n[..., 1]
                             + n[..., 2] * n[..., 2])
        hit = valid & (length > 0)
        if hit.any():
            off = np.abs(length[hit] - 1.0) > UNIT_TOL
            if off.mean() > UNIT_BAD_SHARE:
                sel = raw[hit]
                hint = ("all in [0, 1]: say normal_encoding: packed01"
                        if sel.min() >= -RANGE_TOL else "normalise them before export")
                raise UserError(f"channel {name}: {100 * off.mean():.1f} % of normals are "
                                f"not unit length (median length "
                                f"{np.median(length[hit]):.3g})", file=file, fix=hint)
    if c.normals == "world":
        vm = camera.view_matrix if camera is not None and camera.view_matrix is not None \
            else (np.asarray(c.view_matrix, float) if c.view_matrix is not None else None)
        if vm is None:
            raise UserError("normals: world, but no view matrix for this frame", file=file,
                            fix="give view_matrix in the conventions or the cameras file")
        n = (n @ np.asarray(vm, float)[:3, :3].T).astype(np.float32)
    return n                # non-finite entries stay so: `assemble` counts and drops them
