"""The scene's BVH, built once per scene and uploaded once per device, shared by every
stage that traces rays (`ao.rtao`, `gbuffer.raycast`)."""
from __future__ import annotations

import numpy as np


def scene_bvh(scene):
    from ..progress import task
    from .bvh import build_bvh
    with task(f"BVH build ({scene.triangle_count} triangles)"):
        return scene.cached("bvh", lambda: build_bvh(scene.triangles()))


def bvh_buffers(ctx):
    """(bvh, [nodes_min, nodes_max, tri_v0, tri_e1, tri_e2] device buffers) for ctx.scene.

    The upload is recorded as a transfer the first time a device needs it."""
    scene = ctx.scene
    bvh = scene_bvh(scene)
    key = ("bvh_buffers", ctx.device.cl_device.int_ptr)

    def upload():
        ctx.device.check_memory(bvh.nbytes, f"the BVH of {scene.triangle_count} triangles")
        bufs = []
        for arr in bvh.device_arrays():
            buf, event = ctx.device.upload(np.ascontiguousarray(arr))
            ctx.record_transfer(event)
            bufs.append(buf)
        return bufs

    return bvh, scene.cached(key, upload)


def view_to_world_rows(view_matrix: np.ndarray):
    """Three float4 rows (rotation | translation) of the view → world transform."""
    inv = np.linalg.inv(np.asarray(view_matrix, np.float64))
    return tuple(_f4(inv[r]) for r in range(3))


def _f4(row):
    import pyopencl.cltypes as cltypes
    return cltypes.make_float4(*[float(x) for x in row[:4]])
