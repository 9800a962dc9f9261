"""Conventions files: how a G-buffer file stores what clao needs (docs/conventions.md,
"G-buffers from elsewhere").

A conventions file is YAML with the keys of `Conventions`; `preset: NAME` starts from one
of `PRESETS` (`blender`, `plain`, `clao`) and the file's own keys replace the preset's
(`channels` key by key). `--conventions NAME` with a preset's name needs no file.
"""
from __future__ import annotations

from pathlib import Path
from typing import Literal, Optional, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ..errors import UserError
from ..schema import validate
from ..yamlio import LDict, load_file, load_text

CONVENTIONS_DOC = "see docs/conventions.md, G-buffers from elsewhere"

# what a conventions file may name in `channels:`, with the number of file channels each
# takes when given as a list (a single name is a scalar channel, or an .npz/.npy/.pfm
# array holding the whole vector)
CHANNEL_WIDTH = {"position": 3, "depth": 1, "normal": 3, "albedo": 3, "mask": 1,
                 "motion": 2, "ao_truth": 1}

Matrix4 = list[list[float]]


class Projection(BaseModel):
    model_config = ConfigDict(extra="forbid")
    fov_y: Optional[float] = Field(None, gt=0, lt=180, description="vertical field of "
                                   "view, degrees (square pixels, aspect W/H)")
    matrix: Optional[Matrix4] = Field(None, description="4x4 projection, row by row, acting "
                                      "on column vectors of view space (looking down -Z)")

    @model_validator(mode="after")
    def _one(self):
        if (self.fov_y is None) == (self.matrix is None):
            raise ValueError("give exactly one of fov_y or matrix")
        return self

    @field_validator("matrix")
    @classmethod
    def _shape(cls, m):
        if m is not None and (len(m) != 4 or any(len(r) != 4 for r in m)):
            raise ValueError("a projection matrix is 4 rows of 4 numbers")
        return m


class Conventions(BaseModel):
    """How one G-buffer file (or every frame of a sequence) is stored."""
    model_config = ConfigDict(extra="forbid")
    preset: Optional[str] = None
    channels: dict[str, Union[str, list[str]]] = Field(default_factory=dict)
    depth: Literal["view_z", "distance", "ndc_gl", "ndc_d3d"] = "view_z"
    reversed_z: bool = False
    near: Optional[float] = Field(None, gt=0)
    far: Optional[float] = Field(None, gt=0)
    projection: Optional[Projection] = None
    jitter: list[float] = Field(default_factory=lambda: [0.0, 0.0], min_length=2,
                                max_length=2)
    normals: Literal["view", "world"] = "view"
    normal_encoding: Literal["unit", "packed01", "octahedral"] = "unit"
    view_matrix: Optional[Matrix4] = None
    cameras: Optional[str] = None
    motion_scale: list[float] = Field(default_factory=lambda: [1.0, 1.0], min_length=2,
                                      max_length=2)
    background_depth: Optional[float] = Field(None, description="a depth value at or beyond "
                                              "which a pixel is background (Blender: 1e10)")

    @field_validator("channels")
    @classmethod
    def _channels(cls, ch):
        for key, value in ch.items():
            if key not in CHANNEL_WIDTH:
                raise ValueError(f"unknown channel {key!r}; one of "
                                 f"{', '.join(CHANNEL_WIDTH)}")
            if isinstance(value, list):
                want = (2, 3) if key == "normal" else (CHANNEL_WIDTH[key],)
                if len(value) not in want:
                    raise ValueError(f"{key} takes {' or '.join(map(str, want))} channel "
                                     f"names, got {len(value)}")
        return ch

    @field_validator("view_matrix")
    @classmethod
    def _vm(cls, m):
        if m is not None and (len(m) != 4 or any(len(r) != 4 for r in m)):
            raise ValueError("view_matrix is 4 rows of 4 numbers")
        return m


PRESETS: dict[str, dict] = {
    # Blender (Cycles or EEVEE) view-layer passes in one multilayer EXR; the view layer's
    # name prefix (`ViewLayer.`) is matched by suffix. Depth: Cycles writes camera-space z
    # (`camera_z_depth`), i.e. view -z, and 1e10 at background; Normal is world space; the
    # first two channels of the 4-channel Vector pass are the previous frame's raster
    # position minus this frame's, with raster y up, hence motion_scale [1, -1].
    "blender": {"channels": {"depth": "Depth.Z", "normal": ["Normal.X", "Normal.Y", "Normal.Z"],
                             "albedo": ["DiffCol.R", "DiffCol.G", "DiffCol.B"],
                             "motion": ["Vector.X", "Vector.Y"], "ao_truth": "AO.R"},
                "depth": "view_z", "normals": "world", "normal_encoding": "unit",
                "motion_scale": [1.0, -1.0], "background_depth": 1.0e9},
    # a plain single-layer layout
    "plain": {"channels": {"depth": "Z", "normal": ["N.X", "N.Y", "N.Z"],
                           "albedo": ["A.R", "A.G", "A.B"], "mask": "M",
                           "motion": ["V.X", "V.Y"], "ao_truth": "AO"},
              "depth": "view_z", "normals": "view", "normal_encoding": "unit"},
    # what `clao render --exr` writes (its header also says so)
    "clao": {"channels": {"position": ["position.X", "position.Y", "position.Z"],
                          "depth": "depth", "normal": ["normal.X", "normal.Y", "normal.Z"],
                          "albedo": ["albedo.R", "albedo.G", "albedo.B"], "mask": "mask",
                          "motion": ["motion.X", "motion.Y"], "ao_truth": "ao_truth"},
             "depth": "view_z", "normals": "view", "normal_encoding": "unit"},
}
# the npz layout of `gbuffer.load` before conventions files: arrays named as the ports
NPZ_CHANNELS = {"position": "position", "depth": "depth", "normal": "normal",
                "albedo": "albedo", "mask": "mask", "motion": "motion",
                "ao_truth": "ao_truth"}


class LoadedConventions:
    """Conventions and where they came from (file and the line of each key) for errors."""

    def __init__(self, conv: Conventions, file: str | None, lines: dict | None = None,
                 base_dir: Path | None = None):
        self.conv = conv
        self.file = file
        self.lines = lines or {}
        self.base_dir = base_dir or Path(".")
        self.given = set(conv.model_fields_set) | set(self.lines)
        # channels the user's file names itself (a preset's may be absent from a file)
        self.explicit_channels: set[str] = set()

    def line(self, key: str) -> int | None:
        return self.lines.get(key)

    def error(self, message: str, key: str | None = None, fix: str | None = None,
              file: str | None = None) -> UserError:
        """A UserError naming the conventions file and key's line (or the data `file`)."""
        if file is not None:
            where = f" (conventions {self.file}" + (f":{self.line(key)}" if key and
                                                    self.line(key) else "") + ")" \
                if self.file else ""
            return UserError(message + where, file=file, fix=fix)
        return UserError(message, file=self.file, line=self.line(key) if key else None,
                         fix=fix)


def _merge(preset: dict, data: dict) -> dict:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in preset.items()}
    for k, v in data.items():
        if k == "channels" and isinstance(v, dict):
            out.setdefault("channels", {}).update(v)
        else:
            out[k] = v
    return out


def _preset_data(name, file, line) -> dict:
    if name not in PRESETS:
        raise UserError(f"unknown conventions preset {name!r}", file=file, line=line,
                        fix=f"one of {', '.join(PRESETS)}")
    return PRESETS[name]


def parse_conventions(data, file: str | None, base_dir: Path | None = None
                      ) -> LoadedConventions:
    """Checked conventions from YAML data (an `LDict` keeps the lines for errors)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise UserError("a conventions file is a YAML mapping (channels:, depth:, ...)",
                        file=file, fix=CONVENTIONS_DOC)
    lines = dict(data.key_lines) if isinstance(data, LDict) else {}
    merged = dict(data)
    if data.get("preset") is not None:
        merged = _merge(_preset_data(data["preset"], file, lines.get("preset")), data)
    conv = validate(Conventions, merged, file=file or "<conventions>",
                    what="the conventions", base_data=data)
    loaded = LoadedConventions(conv, file, lines, base_dir)
    if isinstance(data.get("channels"), dict):
        loaded.explicit_channels = set(data["channels"])
    check_static(loaded)
    return loaded


def load_conventions(spec: str | Path | None) -> LoadedConventions | None:
    """`--conventions SPEC`: a preset's name or a YAML file; None for None."""
    if spec is None:
        return None
    text = str(spec)
    if text in PRESETS and not Path(text).is_file():
        conv = validate(Conventions, PRESETS[text], file=f"preset {text}",
                        what="the conventions")
        return LoadedConventions(conv.model_copy(update={"preset": text}), f"preset {text}")
    path = Path(text).expanduser()
    if not path.is_file():
        raise UserError(f"--conventions {text}: no such file" if not path.exists() else
                        f"--conventions {text}: is not a file", file=str(path),
                        fix=f"give a conventions YAML file or a preset: {', '.join(PRESETS)}")
    data = load_file(path)
    return parse_conventions(data, str(path), path.parent)


def conventions_from_text(text: str, file: str) -> LoadedConventions:
    return parse_conventions(load_text(text, file), file)


def check_static(loaded: LoadedConventions) -> None:
    """What the conventions say about themselves: device depth needs near (and far), world
    normals need a view matrix or cameras, a projection matrix must be one."""
    c = loaded.conv
    if c.depth in ("ndc_gl", "ndc_d3d") and (c.projection is None or
                                              c.projection.matrix is None):
        if c.near is None:
            raise loaded.error(f"depth: {c.depth} is device depth, which needs the near "
                               "plane to become view depth", "depth",
                               fix="add near: (and far:, or far: inf) or a projection "
                                   "matrix")
        if c.far is None:
            raise loaded.error(f"depth: {c.depth} needs the far plane", "depth",
                               fix="add far: (inf for an infinite far plane)")
    if c.near is not None and c.far is not None and not c.far > c.near:
        raise loaded.error(f"far {c.far} is not beyond near {c.near}", "far",
                           fix="far > near")
    if c.projection is not None and c.projection.matrix is not None:
        check_projection_matrix(np.asarray(c.projection.matrix, float), loaded)
    if c.view_matrix is not None:
        check_view_matrix(np.asarray(c.view_matrix, float), loaded)
    if c.normals == "world" and c.view_matrix is None and c.cameras is None:
        raise loaded.error("normals: world needs the camera's view matrix", "normals",
                           fix="add view_matrix: (4x4, world to view) or cameras: FILE")
    if c.normal_encoding == "octahedral" and isinstance(c.channels.get("normal"), list) \
            and len(c.channels["normal"]) != 2:
        raise loaded.error("normal_encoding: octahedral takes 2 normal channels",
                           "normal_encoding", fix="name 2 channels in channels.normal")
    if c.normal_encoding != "octahedral" and isinstance(c.channels.get("normal"), list) \
            and len(c.channels["normal"]) != 3:
        raise loaded.error("2 normal channels need normal_encoding: octahedral",
                           "normal_encoding", fix="say normal_encoding: octahedral, or name "
                           "3 channels")


def check_projection_matrix(m: np.ndarray, loaded: LoadedConventions | None = None,
                            where: str = "projection.matrix", file: str | None = None,
                            line: int | None = None) -> None:
    """A perspective projection of a camera looking down -Z acting on column vectors:
    last row (0, 0, -1, 0), positive focal terms, no skew, and a depth row that maps
    view depth monotonically. Anything else is a user's mistake."""
    def err(msg, fix):
        if loaded is not None:
            return loaded.error(f"{where}: {msg}", "projection", fix=fix)
        return UserError(f"{where}: {msg}", file=file, line=line, fix=fix)
    if not np.isfinite(m).all():
        raise err("has non-finite entries", "write a finite 4x4 matrix")
    if not np.allclose(m[3], [0, 0, -1, 0], atol=1e-6):
        if np.allclose(m[:, 3], [0, 0, -1, 0], atol=1e-6) or \
                np.allclose(m[:, 3], [0, 0, 1, 0], atol=1e-6):
            raise err("is not a projection acting on column vectors (its last column, not "
                      "its last row, is (0, 0, ±1, 0))", "write it transposed (row by row "
                      "for column vectors)")
        raise err(f"is not a perspective projection looking down -Z (last row "
                  f"{list(np.round(m[3], 6))}, expected [0, 0, -1, 0])",
                  "give the camera's projection matrix, or fov_y")
    if not (m[0, 0] > 0 and m[1, 1] > 0):
        raise err("has no positive focal terms (m[0][0], m[1][1])",
                  "give a perspective projection (a y-flipped one: negate row 2)")
    if abs(m[0, 1]) > 1e-6 or abs(m[1, 0]) > 1e-6 or abs(m[2, 0]) > 1e-6 or \
            abs(m[2, 1]) > 1e-6 or abs(m[0, 3]) > 1e-6 or abs(m[1, 3]) > 1e-6:
        raise err("has skew or translation terms a pinhole projection does not have",
                  "give the camera's projection matrix")
    if abs(m[2, 3]) < 1e-12:
        raise err("maps every depth to the same value (m[2][3] = 0)",
                  "give the camera's projection matrix")


def check_view_matrix(m: np.ndarray, loaded: LoadedConventions | None = None,
                      where: str = "view_matrix", file: str | None = None,
                      line: int | None = None) -> None:
    """A rigid world-to-view transform: orthonormal rotation, last row (0, 0, 0, 1)."""
    ok = np.isfinite(m).all() and np.allclose(m[3], [0, 0, 0, 1], atol=1e-6)
    r = m[:3, :3]
    ok = ok and np.allclose(r @ r.T, np.eye(3), atol=1e-4) and np.linalg.det(r) > 0
    if not ok:
        msg = f"{where} is not a rigid world-to-view transform (rotation and translation)"
        fix = "give the camera's world-to-view matrix, row by row for column vectors"
        if loaded is not None:
            raise loaded.error(msg, "view_matrix", fix=fix)
        raise UserError(msg, file=file, line=line, fix=fix)
