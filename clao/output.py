"""Writing a run's outputs: NAME.npy (float32) and NAME.png, then report.json — each file
written under a temporary name and renamed, so no failure leaves half a file, and the
report is written last, so it never describes outputs that do not exist.

A MIP-chain output (a "mip" port, a list of levels) is written as NAME.npz, its levels
under the keys `level0`, `level1`, ... (float32, level 0 full size), and one PNG per level,
NAME.level0.png, NAME.level1.png, ...; a "range" encoding normalises every level over the
same range (all levels' finite values), recorded once in report.json's `png_ranges`."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .files import write_atomic


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    c = np.clip(np.nan_to_num(linear, nan=0.0), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def is_mip_value(value) -> bool:
    """A MIP chain's host value: a list (or tuple) of level arrays."""
    return isinstance(value, (list, tuple))


def output_files(name: str, value) -> list[str]:
    """The file names an output `name` holding `value` is written as."""
    if is_mip_value(value):
        return [f"{name}.npz"] + [f"{name}.level{k}.png" for k in range(len(value))]
    return [f"{name}.npy", f"{name}.png"]


def _range_mask(a: np.ndarray) -> np.ndarray:
    # geometry only: finite depth, or a non-zero position (background is exactly 0)
    return np.isfinite(a) if a.ndim == 2 else np.isfinite(a).all(-1) & np.any(a != 0, -1)


def to_png_pixels(array: np.ndarray, encoding: str, value_range=None):
    """8-bit pixels for `array` under the PNG encodings of docs/outputs.md; returns (pixels, value range or None).

    For "range", `value_range` (lo, hi) fixes the normalisation (a MIP chain's levels share
    one); by default it is the range of the geometry pixels."""
    a = np.asarray(array, dtype=np.float32)      # 8-bit output: float32 is plenty, and half
    fixed_range = value_range                    # the memory of float64 on a large image
    value_range = None
    if encoding == "color":
        v = srgb_encode(a)
    elif encoding == "normal":
        v = np.clip(np.nan_to_num(a) * 0.5 + 0.5, 0, 1)
        v = v * np.any(a != 0, axis=-1, keepdims=True)     # background stays black
    elif encoding == "motion":
        # H x W x 2 pixel offsets: red x, green y, 0.5 where still, scaled by the largest
        # finite |component| (recorded as the range [-s, s]); blue 0
        m = np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0)
        scale = float(np.abs(m).max()) if m.size else 0.0
        scale = scale if scale > 0 else 1.0
        value_range = [-scale, scale]
        v = np.zeros(a.shape[:2] + (3,), np.float32)
        v[..., :2] = np.clip(0.5 + m[..., :2] / (2.0 * scale), 0.0, 1.0)
    elif encoding == "range":
        m = _range_mask(a)
        if fixed_range is not None:
            lo, hi = float(fixed_range[0]), float(fixed_range[1])
        elif m.any():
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



def _save_npy(path: str, array) -> None:
    with open(path, "wb") as fh:
        np.save(fh, np.asarray(array, np.float32))


def _save_npz(path: str, levels) -> None:
    with open(path, "wb") as fh:
        np.savez(fh, **{f"level{k}": np.asarray(a, np.float32) for k, a in enumerate(levels)})


def _encode_levels(levels, encoding: str):
    """PNG pixels of each level of a MIP chain, and the shared range (or None)."""
    shared = None
    if encoding == "range":
        finite = [np.asarray(a, np.float64)[_range_mask(np.asarray(a, np.float64))]
                  for a in levels]
        finite = np.concatenate(finite) if finite else np.zeros(0)
        shared = [float(finite.min()), float(finite.max())] if finite.size else [0.0, 1.0]
    pixels = [to_png_pixels(a, encoding, shared)[0] for a in levels]
    return pixels, shared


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
        if is_mip_value(arr):
            pixels, value_range = _encode_levels(arr, enc)
        else:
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
        files = [out_dir / f for f in output_files(name, arr)]
        if is_mip_value(arr):
            write_atomic(files[0], lambda t, a=arr: _save_npz(t, a))
            for png, p in zip(files[1:], encoded[name]):
                write_atomic(png, lambda t, p=p: iio.imwrite(t, p, extension=".png"))
        else:
            write_atomic(files[0], lambda t, a=arr: _save_npy(t, a))
            write_atomic(files[1], lambda t, p=encoded[name]: iio.imwrite(t, p, extension=".png"))
        written[name] = [str(f) for f in files]
    report = dict(report)
    for name, text in (extra_files or {}).items():
        write_atomic(out_dir / name, lambda t, x=text: Path(t).write_text(x))
    report["png_ranges"] = ranges
    report["files"] = written
    write_atomic(out_dir / "report.json",
                 lambda t: Path(t).write_text(json.dumps(report, indent=2) + "\n"))
    return written
