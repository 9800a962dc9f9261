"""Acceleration structures for OpenCL ray tracing: the binary BVH (kernels/bvh.h) and the
4-wide BVH collapsed from it (kernels/bvh4.h); kernels include kernels/trace.h, which
picks one (BVH_WIDE). Kernel sources live in `clao.resources.kernels_dir()`."""

from .bvh import BVH, MAX_DEPTH, SWEEP_MAX, build_bvh
from .wide import WideBVH, build_wide_bvh

#: The BVH layouts a tracing stage can use (`bvh` parameter; "auto" picks per device).
LAYOUTS = ("binary", "wide")

__all__ = ["BVH", "MAX_DEPTH", "SWEEP_MAX", "build_bvh", "WideBVH", "build_wide_bvh",
           "LAYOUTS"]
