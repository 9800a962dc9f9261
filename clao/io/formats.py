"""Raw channels of one G-buffer frame, whatever the file: an OpenEXR (`.exr`), an `.npz`,
or a folder of per-channel `.npy` / `.pfm` files. A `RawFrame` names its channels and
gives each as an (H, W) or (H, W, C) array in the dtype it was stored in."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UserError

FORMATS_FIX = "give an .exr, an .npz, or a folder of per-channel .npy/.pfm files"


@dataclass
class RawFrame:
    file: str
    arrays: dict[str, np.ndarray]
    width: int
    height: int
    header: dict = field(default_factory=dict)     # an EXR's string attributes
    kind: str = "exr"                              # exr | npz | folder

    def has(self, name: str) -> bool:
        return self.find(name) is not None

    def find(self, name: str) -> str | None:
        """The stored channel called `name`, or the one channel whose name ends in
        `.name` (a Blender view layer's prefix); None if there is none."""
        if name in self.arrays:
            return name
        hits = [k for k in self.arrays if k.endswith("." + name)]
        if len(hits) > 1:
            raise UserError(f"channel {name!r} matches {len(hits)} channels "
                            f"({', '.join(sorted(hits)[:4])})", file=self.file,
                            fix="name the channel in full in the conventions file, "
                                "view layer included")
        return hits[0] if hits else None


def read_pfm(path: Path) -> np.ndarray:
    """A Portable Float Map: `PF` (3 channels) or `Pf` (1), rows stored bottom to top,
    a negative scale for little-endian. Returned top row first, float32."""
    try:
        with open(path, "rb") as fh:
            kind = fh.readline().strip()
            dims = fh.readline().split()
            scale = float(fh.readline().strip())
            data = fh.read()
        w, h = int(dims[0]), int(dims[1])
        if kind not in (b"PF", b"Pf"):
            raise ValueError("not PF or Pf")
        c = 3 if kind == b"PF" else 1
        arr = np.frombuffer(data, dtype="<f4" if scale < 0 else ">f4")
        if arr.size < w * h * c:
            raise ValueError(f"{arr.size} values for {w}x{h}x{c}")
        arr = arr[:w * h * c].reshape(h, w, c)[::-1].astype(np.float32)
    except (OSError, ValueError, IndexError) as exc:
        raise UserError(f"cannot read the PFM channel file ({exc})", file=str(path),
                        fix="write it as a PF/Pf portable float map") from None
    return arr[..., 0] if c == 1 else arr


def write_pfm(path: Path, array: np.ndarray) -> None:
    a = np.asarray(array, np.float32)
    kind = b"PF" if a.ndim == 3 else b"Pf"
    h, w = a.shape[:2]
    with open(path, "wb") as fh:
        fh.write(kind + b"\n" + f"{w} {h}\n".encode() + b"-1.0\n")
        fh.write(np.ascontiguousarray(a[::-1]).astype("<f4").tobytes())


def read_frame(path: str | Path) -> RawFrame:
    """The raw channels of the G-buffer file or folder at `path`."""
    from .exr import is_exr, read_exr
    path = Path(path)
    if path.is_dir():
        arrays = {}
        for f in sorted(path.iterdir()):
            if f.suffix.lower() == ".npy":
                try:
                    arrays[f.stem] = np.load(f, allow_pickle=False)
                except Exception as exc:
                    raise UserError(f"cannot read the channel file ({exc})", file=str(f),
                                    fix="save it with numpy.save") from None
            elif f.suffix.lower() == ".pfm":
                arrays[f.stem] = read_pfm(f)
        if not arrays:
            raise UserError("the G-buffer folder holds no .npy or .pfm channel files",
                            file=str(path), fix="write one file per channel (depth.npy, "
                                                "normal.pfm, ...)")
        return _sized(RawFrame(str(path), arrays, 0, 0, kind="folder"))
    if not path.is_file():
        raise UserError("no such G-buffer file" if not path.exists() else "is not a file",
                        file=str(path), fix="check the path (a relative one starts from the "
                                            "file that names it)")
    if is_exr(path):
        img = read_exr(path)
        return RawFrame(str(path), img.channels, img.width, img.height, img.header, "exr")
    with open(path, "rb") as fh:
        head = fh.read(4)
    if head == b"PK\x03\x04":
        try:
            data = np.load(path, allow_pickle=False)
            arrays = {k: data[k] for k in data.files}
        except Exception as exc:
            raise UserError(f"cannot read the G-buffer ({exc})", file=str(path),
                            fix="save it with numpy.savez(path, depth=..., normal=...)") \
                from None
        return _sized(RawFrame(str(path), arrays, 0, 0, kind="npz"))
    raise UserError("the G-buffer is neither an OpenEXR file nor an .npz archive",
                    file=str(path), fix=FORMATS_FIX)


def _sized(frame: RawFrame) -> RawFrame:
    """W and H from the first image-shaped array (2-D or 3-D); each channel of an
    H x W x C array is also offered as `NAME.X`/`.Y`/`.Z`/`.W` and `NAME.R`/`.G`/`.B`/`.A`."""
    for name, a in list(frame.arrays.items()):
        if a.ndim == 3 and 1 <= a.shape[2] <= 4:
            for k in range(a.shape[2]):
                for suffix in ("XYZW"[k], "RGBA"[k]):
                    frame.arrays.setdefault(f"{name}.{suffix}", a[..., k])
    for a in frame.arrays.values():
        if a.ndim in (2, 3) and min(a.shape[:2]) >= 1:
            frame.height, frame.width = a.shape[:2]
            break
    return frame


def frame_size(path: str | Path) -> tuple[int, int] | None:
    """(W, H) of a G-buffer file or folder, cheaply (EXR and npz headers); None if
    unknown."""
    from .exr import exr_size, is_exr
    path = Path(path)
    if path.is_file() and is_exr(path):
        return exr_size(path)
    if path.is_file():
        return npz_image_size(path)
    if path.is_dir():
        try:
            fr = read_frame(path)
        except UserError:
            return None
        return (fr.width, fr.height) if fr.width else None
    return None


def npz_header_shapes(path: Path, keys) -> dict[str, tuple[int, ...]] | None:
    """{key: shape} of the arrays `keys` in an .npz, from their headers, without loading
    them; None when the archive cannot be read."""
    import zipfile
    shapes = {}
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            for key in keys:
                if f"{key}.npy" in names:
                    with zf.open(f"{key}.npy") as fh:
                        major, _ = np.lib.format.read_magic(fh)
                        read_header = (np.lib.format.read_array_header_1_0 if major == 1
                                       else np.lib.format.read_array_header_2_0)
                        shapes[key] = tuple(int(n) for n in read_header(fh)[0])
    except (OSError, ValueError, zipfile.BadZipFile):
        return None
    return shapes


def npz_image_size(path: Path) -> tuple[int, int] | None:
    """(W, H) of the G-buffer in an .npz (its `position`, else `depth`), from the array
    headers, without loading it."""
    shapes = npz_header_shapes(path, ("position", "depth")) or {}
    for key, dims in (("position", 3), ("depth", 2)):
        if key in shapes:
            shape = shapes[key]
            if len(shape) == dims and min(shape[:2]) >= 1:
                return shape[1], shape[0]
            return None
    return None
