"""Frame sequences: a `%04d`-style pattern or a glob of G-buffer files (or folders), and
the per-frame cameras of a cameras file (docs/conventions.md, "Sequences").

A `%d` pattern's frame numbers are those in the file names; a glob's are 0, 1, ... in
sorted order. A cameras file lists one entry a frame, `{frame: k, view_matrix: 4x4 or
position/look_at/up, projection: {fov_y: ...} or {matrix: 4x4}, jitter: [x, y]}`; a frame
without an entry takes the previous one's camera.
"""
from __future__ import annotations

import glob
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..yamlio import LDict, LList, check_keys, load_file

_PATTERN = re.compile(r"%0?(\d*)d")
CAMERA_KEYS = ("frame", "view_matrix", "position", "look_at", "up", "projection", "jitter")


def is_sequence(path: str) -> bool:
    return bool(_PATTERN.search(path)) or any(c in path for c in "*?[")


@dataclass(frozen=True)
class Frame:
    number: int          # the frame number (from the file name, or the glob index)
    path: str


def expand(path: str, where: str = "--gbuffer", file: str | None = None,
           line: int | None = None) -> list[Frame]:
    """The frames of `path`: one for a plain file or folder, every match of a pattern or
    glob in frame order; a `UserError` when nothing matches."""
    m = _PATTERN.search(path)
    if m:
        width = int(m.group(1) or 0)
        digits = rf"\d{{{width}}}" if width else r"\d+"
        rx = re.compile(re.escape(path[:m.start()]) + f"({digits})" +
                        re.escape(path[m.end():]) + "$")
        candidates = glob.glob(glob.escape(path[:m.start()]) + "*" +
                               glob.escape(path[m.end():]))
        frames = []
        for c in candidates:
            hit = rx.match(c)
            if hit:
                frames.append(Frame(int(hit.group(1)), c))
        frames.sort(key=lambda f: f.number)
    elif any(ch in path for ch in "*?["):
        frames = [Frame(k, p) for k, p in enumerate(sorted(glob.glob(path)))]
    else:
        return [Frame(0, path)]
    if not frames:
        raise UserError(f"{where} {path}: no file matches the pattern", file=file, line=line,
                        fix="check the folder and the pattern (%04d is a 4-digit frame "
                            "number; * and ? are globs)")
    return frames


@dataclass
class FrameCamera:
    view_matrix: np.ndarray | None = None      # world → view, 4x4
    fov_y: float | None = None
    matrix: np.ndarray | None = None            # projection, 4x4
    jitter: tuple[float, float] = (0.0, 0.0)
    line: int | None = None                     # where the cameras file gave it


def look_at_matrix(position, look_at, up) -> np.ndarray:
    """World → view for a camera at `position` looking at `look_at` (as scene cameras)."""
    from ..scene import Camera
    cam = Camera(np.asarray(position, float), np.asarray(look_at, float),
                 np.asarray(up, float), 60.0, 0.05, 1000.0)
    return cam.view_matrix


def _matrix(value, file, line, what) -> np.ndarray:
    try:
        m = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        m = None
    if m is None or m.shape != (4, 4):
        raise UserError(f"{what} is not a 4x4 matrix", file=file, line=line,
                        fix="write 4 rows of 4 numbers")
    return m


def load_cameras(path: Path) -> dict[int, FrameCamera]:
    """{frame: camera} from a cameras file; every entry checked, with its line."""
    from .conventions import check_projection_matrix, check_view_matrix
    data = load_file(path)
    file = str(path)
    if isinstance(data, dict) and "frames" in data:
        data = data["frames"]
    if not isinstance(data, list) or not data:
        raise UserError("a cameras file is a list of frames ({frame: k, view_matrix: ...})",
                        file=file, fix="see docs/conventions.md, Sequences")
    out: dict[int, FrameCamera] = {}
    for k, entry in enumerate(data):
        line = data.item_line(k) if isinstance(data, LList) else None
        if not isinstance(entry, dict):
            raise UserError(f"frame entry {k} is not a mapping", file=file, line=line,
                            fix="write {frame: k, view_matrix: [[...]]}")
        if isinstance(entry, LDict):
            check_keys(entry, CAMERA_KEYS, file=file, what=f"frame entry {k}")

        def kl(key):
            return entry.key_line(key) if isinstance(entry, LDict) else line
        frame = entry.get("frame", k)
        if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
            raise UserError(f"frame {frame!r} is not a frame number", file=file,
                            line=kl("frame"), fix="frame: a whole number ≥ 0")
        cam = FrameCamera(line=line)
        if "view_matrix" in entry:
            cam.view_matrix = _matrix(entry["view_matrix"], file, kl("view_matrix"),
                                      f"frame {frame}: view_matrix")
            check_view_matrix(cam.view_matrix, where=f"frame {frame}: view_matrix",
                              file=file, line=kl("view_matrix"))
        elif "position" in entry:
            try:
                cam.view_matrix = look_at_matrix(entry["position"],
                                                 entry.get("look_at", [0, 0, 0]),
                                                 entry.get("up", [0, 1, 0]))
            except Exception:
                cam.view_matrix = None
            if cam.view_matrix is None or not np.isfinite(cam.view_matrix).all():
                raise UserError(f"frame {frame}: position/look_at/up give no camera",
                                file=file, line=kl("position"),
                                fix="look_at must differ from position, up not parallel")
        proj = entry.get("projection")
        if proj is not None:
            if not isinstance(proj, dict) or len(set(proj) & {"fov_y", "matrix"}) != 1:
                raise UserError(f"frame {frame}: projection is {{fov_y: ...}} or "
                                "{matrix: 4x4}", file=file, line=kl("projection"),
                                fix="give one of fov_y or matrix")
            if "fov_y" in proj:
                fov = proj["fov_y"]
                if isinstance(fov, bool) or not isinstance(fov, (int, float)) or \
                        not 0 < fov < 180:
                    raise UserError(f"frame {frame}: fov_y {fov!r} is out of range",
                                    file=file, line=kl("projection"), fix="0 < fov_y < 180")
                cam.fov_y = float(fov)
            else:
                cam.matrix = _matrix(proj["matrix"], file, kl("projection"),
                                     f"frame {frame}: projection.matrix")
                check_projection_matrix(cam.matrix, where=f"frame {frame}: "
                                        "projection.matrix", file=file, line=kl("projection"))
        if "jitter" in entry:
            j = entry["jitter"]
            if not (isinstance(j, list) and len(j) == 2 and
                    all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in j)):
                raise UserError(f"frame {frame}: jitter {j!r} is not [x, y]", file=file,
                                line=kl("jitter"), fix="jitter: [x, y] in pixels")
            cam.jitter = (float(j[0]), float(j[1]))
        if frame in out:
            raise UserError(f"frame {frame} is listed twice", file=file, line=line,
                            fix="one entry a frame")
        out[frame] = cam
    return out


def camera_for(cameras: dict[int, FrameCamera], number: int) -> FrameCamera | None:
    """Frame `number`'s camera: its own entry, else the nearest earlier one; None if none
    comes at or before it."""
    earlier = [k for k in cameras if k <= number]
    return cameras[max(earlier)] if earlier else None
