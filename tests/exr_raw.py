"""A minimal OpenEXR writer for tests: uncompressed scanline files with subsampled
channels, which the `openexr` bindings cannot write (they take full-size arrays only).
Layout per the OpenEXR file format (openexr.com, "The OpenEXR File Layout"): magic and
version, the header attributes, one offset a scanline, then each scanline's channels in
name order, a subsampled channel only on its rows and columns."""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

PIXEL_TYPES = {np.dtype(np.float16): 1, np.dtype(np.float32): 2}


def _attr(name: str, kind: str, value: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value


def write_raw_exr(path: Path, channels: dict[str, tuple[np.ndarray, int, int]], width: int,
                  height: int) -> None:
    """`channels` {name: (samples, x sampling, y sampling)}; samples is
    (height // ys, width // xs), float16 or float32."""
    names = sorted(channels)
    chlist = b""
    for n in names:
        a, xs, ys = channels[n]
        chlist += n.encode() + b"\0" + struct.pack("<iB3xii", PIXEL_TYPES[a.dtype], 0, xs, ys)
    chlist += b"\0"
    box = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    header = (b"\x76\x2f\x31\x01" + struct.pack("<i", 2) +
              _attr("channels", "chlist", chlist) +
              _attr("compression", "compression", b"\0") +
              _attr("dataWindow", "box2i", box) + _attr("displayWindow", "box2i", box) +
              _attr("lineOrder", "lineOrder", b"\0") +
              _attr("pixelAspectRatio", "float", struct.pack("<f", 1.0)) +
              _attr("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0)) +
              _attr("screenWindowWidth", "float", struct.pack("<f", 1.0)) + b"\0")
    blocks = []
    for y in range(height):
        data = b""
        for n in names:
            a, xs, ys = channels[n]
            if y % ys == 0:
                data += np.ascontiguousarray(a[y // ys]).astype(a.dtype.newbyteorder("<")
                                                                ).tobytes()
        blocks.append(struct.pack("<ii", y, len(data)) + data)
    offset = len(header) + 8 * height
    table = b""
    for b in blocks:
        table += struct.pack("<Q", offset)
        offset += len(b)
    Path(path).write_bytes(header + table + b"".join(blocks))
