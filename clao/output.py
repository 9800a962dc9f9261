"""Writing a run's outputs: NAME.npy (float32) and NAME.png, then report.json — each file
written under a temporary name and renamed, so no failure leaves half a file, and the
report is written last, so it never describes outputs that do not exist."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    c = np.clip(np.nan_to_num(linear, nan=0.0), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def to_png_pixels(array: np.ndarray, encoding: str):
    """8-bit pixels for `array` under SPEC.md's rules; returns (pixels, value range or None)."""
    a = np.asarray(array, dtype=np.float32)      # 8-bit output: float32 is plenty, and half
    value_range = None                           # the memory of float64 on a large image
    if encoding == "color":
        v = srgb_encode(a)
    elif encoding == "normal":
        v = np.clip(np.nan_to_num(a) * 0.5 + 0.5, 0, 1)
        v = v * np.any(a != 0, axis=-1, keepdims=True)     # background stays black
    elif encoding == "range":
        # geometry only: finite depth, or a non-zero position (background is exactly 0)
        m = np.isfinite(a) if a.ndim == 2 else np.isfinite(a).all(-1) & np.any(a != 0, -1)
        if m.any():
            sel = a[m]
            lo, hi = float(sel.min()), float(sel.max())
        else:
            lo, hi = 0.0, 1.0
        value_range = [lo, hi]
        scale = (hi - lo) if hi > lo else 1.0
        v = np.clip((np.nan_to_num(a, nan=lo, posinf=lo, neginf=lo) - lo) / scale, 0, 1)
        v = v * (m[..., None] if a.ndim == 3 else m)
    else:
        v = np.clip(np.nan_to_num(a, nan=0.0), 0.0, 1.0)
    return np.round(v * 255.0).astype(np.uint8), value_range


_UMASK = os.umask(0)
os.umask(_UMASK)


def _atomic_write(path: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)      # mkstemp makes 0600; give what open() would
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _save_npy(path: str, array) -> None:
    with open(path, "wb") as fh:
        np.save(fh, np.asarray(array, np.float32))


def write_outputs(out_dir: str | Path, outputs: dict, ports: dict,
                  report: dict, extra_files: dict[str, str] | None = None) -> dict[str, list[str]]:
    """Write every output's .npy and .png, then `extra_files` ({name: text}, such as the
    scene.yaml made for a bare mesh), then report.json; return {output: [files]}."""
    import imageio.v3 as iio

    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        from .errors import UserError
        raise UserError(f"cannot create the output folder ({exc.strerror})", file=str(out_dir),
                        fix="give a writable folder as --out") from None
    # encode everything first so that a failure writes nothing
    encoded = {}
    ranges = {}
    for name, arr in outputs.items():
        enc = ports[name].png_encoding if name in ports else "unit"
        pixels, value_range = to_png_pixels(arr, enc)
        encoded[name] = pixels
        if value_range is not None:
            ranges[name] = value_range
    # a report from an earlier run must not describe files this run is replacing
    stale = out_dir / "report.json"
    if stale.exists():
        stale.unlink()
    written: dict[str, list[str]] = {}
    for name, arr in outputs.items():
        npy, png = out_dir / f"{name}.npy", out_dir / f"{name}.png"
        _atomic_write(npy, lambda t, a=arr: _save_npy(t, a))
        _atomic_write(png, lambda t, p=encoded[name]: iio.imwrite(t, p, extension=".png"))
        written[name] = [str(npy), str(png)]
    report = dict(report)
    for name, text in (extra_files or {}).items():
        _atomic_write(out_dir / name, lambda t, x=text: Path(t).write_text(x))
    report["png_ranges"] = ranges
    report["files"] = written
    _atomic_write(out_dir / "report.json",
                  lambda t: Path(t).write_text(json.dumps(report, indent=2) + "\n"))
    return written
