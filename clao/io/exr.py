"""OpenEXR files through the Academy Software Foundation's `openexr` bindings.

`read_exr` returns every channel of every part as a full-resolution array (a subsampled
channel is repeated up to the data window's size, nearest sample), keeping half floats as
float16 until a consumer converts them; `write_exr` writes one single-part scanline file,
ZIP-compressed, with string attributes in its header. Channel names of a multi-part file
are `PART.CHANNEL`, and also plain `CHANNEL` where no other part has that name.
"""
from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UserError

EXR_MAGIC = b"\x76\x2f\x31\x01"


@dataclass
class ExrImage:
    channels: dict[str, np.ndarray]          # name -> (H, W) array, float16/float32/uint32
    width: int
    height: int
    header: dict = field(default_factory=dict)   # string attributes of the first part
    parts: list[str] = field(default_factory=list)


def _threads() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def decode_threads(count: int | None = None) -> int:
    """Give OpenEXR's global thread pool `count` threads (default: every core this process
    may use) where it has fewer; return the pool's size. The library decompresses a file's
    chunks (ZIP: 16 scanlines each) on that pool; the `File(num_threads=...)` argument of
    the bindings does not start one, so without this a file decodes on the calling thread
    alone (measured: bench/bench_exr_load.py)."""
    import OpenEXR
    if not hasattr(OpenEXR, "set_global_thread_count"):     # bindings before 3.5
        return 0
    want = _threads() if count is None else max(0, int(count))
    if OpenEXR.global_thread_count() < want or count is not None:
        OpenEXR.set_global_thread_count(want)
    return OpenEXR.global_thread_count()


def is_exr(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(4) == EXR_MAGIC
    except OSError:
        return False


@contextlib.contextmanager
def _captured_stderr(sink: list):
    """The OpenEXR library prints its complaints straight to file descriptors 1 and 2;
    within the block they go to `sink` (a list that gets the text), so that a damaged file
    is one clao error line, not a page of library messages."""
    import sys
    import tempfile
    streams = []
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
            streams.append(stream.fileno())
        except (AttributeError, ValueError, OSError):
            pass
    if not streams:
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        saved = [(fd, os.dup(fd)) for fd in streams]
        for fd in streams:
            os.dup2(tmp.fileno(), fd)
        try:
            yield
        finally:
            for fd, copy in saved:
                os.dup2(copy, fd)
                os.close(copy)
            tmp.seek(0)
            sink.append(tmp.read().decode("utf-8", "replace"))


def _upsample(pixels: np.ndarray, xs: int, ys: int, width: int, height: int) -> np.ndarray:
    """A subsampled channel (one sample per xs x ys pixels) at full resolution, nearest."""
    if pixels.shape == (height, width):
        return pixels
    full = np.repeat(np.repeat(pixels, max(ys, 1), axis=0), max(xs, 1), axis=1)
    return full[:height, :width]


def read_exr(path: str | Path, what: str = "G-buffer") -> ExrImage:
    """All channels of the EXR at `path`; a `UserError` naming the file for anything that is
    not a readable flat (non-deep) OpenEXR image."""
    import OpenEXR

    path = Path(path)
    if not is_exr(path):
        raise UserError(f"the {what} is not an OpenEXR file (its first bytes are not EXR's)",
                        file=str(path), fix="export it as OpenEXR (.exr) or give an .npz")
    noise: list[str] = []
    decode_threads()              # decompress on every core this process may use
    try:
        legacy = _read_subsampled(path)
        if legacy is not None:
            return legacy
        with _captured_stderr(noise):
            f = OpenEXR.File(str(path), separate_channels=True)
            parts = list(f.parts)
        if not parts or (noise and noise[0].strip()):
            lines = [ln for ln in "".join(noise).splitlines() if ln.strip()]
            raise RuntimeError(lines[-1] if lines else "no image parts could be read")
        raw = []
        for k, part in enumerate(parts):
            name = part.name() or f"part{k}"
            storage = str(part.type())
            if "deep" in storage:
                raise UserError(f"part {name!r} is a deep image, which clao does not read",
                                file=str(path), fix="export flat (non-deep) passes")
            chans = {}
            for cname, ch in part.channels.items():
                chans[cname] = (np.asarray(ch.pixels), int(ch.xSampling), int(ch.ySampling))
            raw.append((name, part.width(), part.height(), chans, part.header))
    except UserError:
        raise
    except Exception as exc:          # the bindings raise RuntimeError/ValueError alike
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UserError(f"cannot read the {what}: the OpenEXR file is truncated or damaged "
                        f"({text})", file=str(path),
                        fix="export it again; check the copy is complete") from None
    width, height = raw[0][1], raw[0][2]
    channels: dict[str, np.ndarray] = {}
    counts: dict[str, int] = {}
    for name, w, h, chans, _ in raw:
        if (w, h) != (width, height):
            raise UserError(f"part {name!r} is {w}x{h} but part {raw[0][0]!r} is "
                            f"{width}x{height}", file=str(path),
                            fix="export every layer at the same resolution")
        for cname in chans:
            counts[cname] = counts.get(cname, 0) + 1
    for name, w, h, chans, _ in raw:
        for cname, (pixels, xs, ys) in chans.items():
            if pixels.ndim != 2:
                raise UserError(f"channel {cname!r} of part {name!r} has shape "
                                f"{pixels.shape}", file=str(path),
                                fix="export flat scanline or tiled channels")
            full = _upsample(pixels, xs, ys, w, h)
            if len(raw) > 1:
                channels[f"{name}.{cname}"] = full
            if len(raw) == 1 or counts[cname] == 1:
                channels[cname] = full
    header = {k: v for k, v in raw[0][4].items() if isinstance(v, str)}
    return ExrImage(channels, width, height, header, [r[0] for r in raw])


def _read_subsampled(path: Path) -> ExrImage | None:
    """A single-part file with subsampled channels, through the bindings' older
    `InputFile` API (the newer `File` refuses channels of different sizes); None for any
    other file, which `File` reads."""
    import OpenEXR
    try:
        with _captured_stderr([]):
            f = OpenEXR.InputFile(str(path))
            header = f.header()
    except Exception:
        return None
    chans = header.get("channels", {})
    if not any((c.xSampling, c.ySampling) != (1, 1) for c in chans.values()):
        f.close()
        return None
    dw = header["dataWindow"]
    width, height = dw.max.x - dw.min.x + 1, dw.max.y - dw.min.y + 1
    dtypes = {0: np.uint32, 1: np.float16, 2: np.float32}
    out = {}
    with _captured_stderr([]):
        for name, c in chans.items():
            xs, ys = int(c.xSampling), int(c.ySampling)
            rows, cols = -(-height // ys), -(-width // xs)
            data = np.frombuffer(f.channel(name), dtypes[int(c.type.v)])
            if data.size != rows * cols:
                raise RuntimeError(f"channel {name}: {data.size} samples for {cols}x{rows}")
            out[name] = _upsample(data.reshape(rows, cols), xs, ys, width, height)
    f.close()
    attrs = {k: v for k, v in header.items() if isinstance(v, str)}
    return ExrImage(out, width, height, attrs, ["part0"])


def exr_size(path: str | Path) -> tuple[int, int] | None:
    """(W, H) of an EXR's first part from its header alone; None when unreadable."""
    import OpenEXR
    try:
        with _captured_stderr([]):
            f = OpenEXR.File(str(path), header_only=True)
        lo, hi = f.parts[0].header["dataWindow"]
        return int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)
    except Exception:
        return None


def exr_header(path: str | Path) -> dict | None:
    """String attributes and channel names of an EXR's first part, from its header alone."""
    import OpenEXR
    try:
        with _captured_stderr([]):
            f = OpenEXR.File(str(path), header_only=True)
    except Exception:
        return None
    if not f.parts:
        return None
    out = {k: v for k, v in f.parts[0].header.items() if isinstance(v, str)}
    names = []
    for part in f.parts:
        names += [c.name for c in part.header.get("channels", [])]
    out["__channels__"] = names
    return out


def write_exr(path: str | Path, channels: dict[str, np.ndarray],
              attributes: dict[str, str] | None = None) -> None:
    """One single-part scanline EXR, ZIP-compressed: `channels` {name: (H, W) float32 or
    float16}, `attributes` string header attributes."""
    import OpenEXR
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    header.update(attributes or {})
    chans = {name: OpenEXR.Channel(name, np.ascontiguousarray(a))
             for name, a in channels.items()}
    OpenEXR.File(header, chans).write(str(path))
