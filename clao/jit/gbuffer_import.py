"""`gbuffer.load`'s compiled per-pixel pass (numba) for imported frames: the rules of
`clao.stages.gbuffer_load._assemble_f32` (its numpy oracle) in one pass over the pixels,
so that a 1920x1080 frame is assembled in milliseconds. Imported only where it runs."""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(nogil=True, cache=True)
def assemble_pixels(position, normal, albedo, mask, nan_pixels, near, far, out_p, out_n,
                    out_a, out_d, out_m):
    """Per pixel: valid = finite position with near <= depth = -z <= far, mask > 0.5 (when
    `mask` has rows), finite non-zero normal; the normal made unit and facing the camera;
    albedo clamped to [0, 1] (NaN 0; 0.8 where `albedo` has no rows); background 0 (depth
    +inf). Returns (valid pixels, pixels counted as dropped: `nan_pixels` or a non-finite
    normal)."""
    h, w = position.shape[0], position.shape[1]
    has_mask = mask.shape[0] > 0
    has_albedo = albedo.shape[0] > 0
    n_valid = 0
    n_bad = 0
    for i in range(h):
        for j in range(w):
            px, py, pz = position[i, j, 0], position[i, j, 1], position[i, j, 2]
            nx, ny, nz = normal[i, j, 0], normal[i, j, 1], normal[i, j, 2]
            d = -pz
            ok = np.isfinite(px) and np.isfinite(py) and np.isfinite(d) and d > 0 \
                and d >= near and d <= far
            if has_mask and not mask[i, j] > 0.5:
                ok = False
            finite_n = np.isfinite(nx) and np.isfinite(ny) and np.isfinite(nz)
            if not finite_n:
                ok = False
            if nan_pixels[i, j] or not finite_n:
                n_bad += 1
            length = np.sqrt(nx * nx + ny * ny + nz * nz) if finite_n else np.float32(0.0)
            if not length > 1e-12:
                ok = False
            if ok:
                inv = np.float32(1.0) / length
                if (nx * px + ny * py + nz * pz) * inv > 0:
                    inv = -inv
                out_n[i, j, 0], out_n[i, j, 1], out_n[i, j, 2] = nx * inv, ny * inv, nz * inv
                out_p[i, j, 0], out_p[i, j, 1], out_p[i, j, 2] = px, py, pz
                for c in range(3):
                    a = albedo[i, j, c] if has_albedo else np.float32(0.8)
                    if a != a:
                        a = np.float32(0.0)
                    out_a[i, j, c] = min(max(a, np.float32(0.0)), np.float32(1.0))
                out_d[i, j] = d
                out_m[i, j] = 1.0
                n_valid += 1
            else:
                for c in range(3):
                    out_n[i, j, c] = 0.0
                    out_p[i, j, c] = 0.0
                    out_a[i, j, c] = 0.0
                out_d[i, j] = np.inf
                out_m[i, j] = 0.0
    return n_valid, n_bad
