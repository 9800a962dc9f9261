"""Numpy twin of `kernels/depth_mip.cl`: SAO's rotated-grid depth MIP chain (exact: it picks)."""
from __future__ import annotations

import numpy as np

from ..core.ports import mip_shapes


def depth_mip_reference(depth: np.ndarray, levels: int) -> list[np.ndarray]:
    """Levels 0..levels-1 (fewer if 1 x 1 comes first), level 0 = `depth`, float64.

    level_{k+1}[i, j] = level_k[min(2i + (j & 1), H_k - 1), min(2j + (i & 1), W_k - 1)].
    """
    d = np.asarray(depth, np.float64)
    shapes = mip_shapes(d.shape[0], d.shape[1], levels)
    chain = [d]
    for h, w in shapes[1:]:
        prev = chain[-1]
        i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        si = np.minimum(2 * i + (j & 1), prev.shape[0] - 1)
        sj = np.minimum(2 * j + (i & 1), prev.shape[1] - 1)
        chain.append(prev[si, sj])
    return chain
