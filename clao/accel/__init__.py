"""Acceleration structures for OpenCL ray tracing (see kernels/bvh.h)."""

from pathlib import Path

from .bvh import BVH, MAX_DEPTH, SWEEP_MAX, build_bvh

#: Folder holding bvh.h; pass ``-I`` this to the OpenCL compiler.
KERNEL_DIR = Path(__file__).resolve().parents[2] / "kernels"

__all__ = ["BVH", "MAX_DEPTH", "SWEEP_MAX", "build_bvh", "KERNEL_DIR"]
