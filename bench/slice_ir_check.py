"""Whether the slice kernels' one-pixel form (SLICE_PIXELS_PER_ITEM=1) compiles to the same
program as the kernels of an earlier commit (before they were written on lanes.h's
vfloat / vint): PoCL's optimised LLVM IR (`program.bc` in its kernel cache, disassembled
with llvm-dis) of both, compared after renaming values and blocks in order of appearance,
for define sets covering the options slice_kernel.h supports and the GPU maths path
(CLAO_NO_CPU_MATH=1: the sqrt / rsqrt builtins a GPU compiler gets). A changed constant or
operation shows as a difference; only names are ignored.

    PYTHONPATH=. python bench/slice_ir_check.py --against cd57d0b [--device 1:0]

Needs PoCL and llvm-dis. Prints one line a define set; exit 1 if any differs.
"""
from __future__ import annotations

import argparse
import difflib
import glob
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASE = "CLAO_EPS=1e-20f GTAO_MIN_PX=1.3f VBAO_MIN_PX=1.3f HBAO_MIN_PX=1.0f"
CONFIGS = [
    ("gtao", "SLICES=2 STEPS=4"),
    ("gtao", "SLICE_RUNTIME_LOOPS=1"),
    ("gtao", "SLICES=3 STEPS=8 FALLOFF=0 NORMALIZE=0 CLAMP_ABOVE=0 MULTIBOUNCE=1 BENT_NORMAL=1"),
    ("gtao", "SLICES=2 STEPS=4 DEPTH_MIP=1 DEPTH_MIP_LEVELS=5 THIN_OCCLUDER=1 LAYERS=2 "
             "BENT_NORMAL=1"),
    ("gtao", "SLICE_RUNTIME_LOOPS=1 DEPTH_MIP=1 DEPTH_MIP_LEVELS=5 THIN_OCCLUDER=1 LAYERS=2 "
             "MULTIBOUNCE=1"),
    ("gtao", "CLAO_NO_CPU_MATH=1 SLICES=2 STEPS=4 BENT_NORMAL=1 MULTIBOUNCE=1"),
    ("gtao", "CLAO_NO_CPU_MATH=1 SLICE_RUNTIME_LOOPS=1 DEPTH_MIP=1 DEPTH_MIP_LEVELS=5 "
             "THIN_OCCLUDER=1 LAYERS=2"),
    ("vbao", "SLICES=1 STEPS=8"),
    ("vbao", "SLICE_RUNTIME_LOOPS=1 NORMALIZE=0"),
    ("vbao", "SLICES=2 STEPS=3 DEPTH_MIP=1 DEPTH_MIP_LEVELS=5 THIN_OCCLUDER=1"),
    ("vbao", "CLAO_NO_CPU_MATH=1 SLICES=1 STEPS=8"),
    ("vbao", "CLAO_NO_CPU_MATH=1 SLICE_RUNTIME_LOOPS=1 DEPTH_MIP=1 DEPTH_MIP_LEVELS=5 "
             "THIN_OCCLUDER=1"),
    ("hbao", "SLICES=4 STEPS=4"),
    ("hbao", "SLICE_RUNTIME_LOOPS=1 FALLOFF=0"),
    ("hbao", "SLICES=4 STEPS=4 DEPTH_MIP=1 DEPTH_MIP_LEVELS=5 THIN_OCCLUDER=1"),
    ("hbao", "CLAO_NO_CPU_MATH=1 SLICES=8 STEPS=6"),
    ("hbao", "CLAO_NO_CPU_MATH=1 SLICE_RUNTIME_LOOPS=1 DEPTH_MIP=1 DEPTH_MIP_LEVELS=5 "
             "THIN_OCCLUDER=1"),
]

BUILD = r"""
import sys
from pathlib import Path
import pyopencl as cl
from clao.device import get_device, resolve_includes
dev = get_device(sys.argv[3]).cl_device
src = resolve_includes(Path(sys.argv[1]) / sys.argv[2])
cl.Program(cl.Context([dev]), src).build(options=["-D" + d for d in sys.argv[4:]])
"""


def program_ir(kernels: Path, name: str, defines: list[str], device: str) -> str:
    """PoCL's program.bc of kernels/NAME.cl with `defines`, as LLVM assembly."""
    cache = tempfile.mkdtemp(prefix="clao-ir-")
    try:
        env = dict(os.environ, POCL_CACHE_DIR=cache, POCL_KERNEL_CACHE="1",
                   PYTHONPATH=str(ROOT))
        subprocess.run([sys.executable, "-c", BUILD, str(kernels), f"{name}.cl", device,
                        *defines], env=env, check=True, capture_output=True)
        (bc,) = glob.glob(f"{cache}/**/program.bc", recursive=True)
        return subprocess.run(["llvm-dis", bc, "-o", "-"], check=True, capture_output=True,
                              text=True).stdout
    finally:
        shutil.rmtree(cache, ignore_errors=True)


def canonical(ir: str) -> list[str]:
    """The IR's lines with values and blocks renamed in order of appearance per function,
    metadata and attribute-group numbers and module names dropped."""
    out, names = [], {}

    def rename(key: str) -> str:
        return names.setdefault(key, f"%v{len(names)}")
    for line in ir.splitlines():
        if line.startswith(("source_filename", "; ModuleID", "!")):
            continue
        if line.startswith("define"):
            names = {}
        label = re.match(r"^([A-Za-z_.][\w.]*|\d+):", line)
        if label:                               # a block: its name, its preds comment dropped
            line = rename("%" + label.group(1)) + ":"
        line = re.sub(r"%[A-Za-z_.][\w.]*|%\d+", lambda m: rename(m.group(0)), line)
        line = re.sub(r"![\w.]+ ?![0-9]+", "!MD", line)
        out.append(re.sub(r"#\d+", "#A", line))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", required=True, help="the commit whose kernels/ to compare")
    ap.add_argument("--device", default="1:0", help="PoCL's P:D (clao devices)")
    args = ap.parse_args(argv)
    old = Path(tempfile.mkdtemp(prefix="clao-old-kernels-"))
    try:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.against, "kernels"],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
        bad = 0
        for name, defines in CONFIGS:
            d = BASE.split() + defines.split()
            a = canonical(program_ir(old / "kernels", name, d, args.device))
            b = canonical(program_ir(ROOT / "kernels", name, d + ["SLICE_PIXELS_PER_ITEM=1"],
                                     args.device))
            diff = list(difflib.unified_diff(a, b, lineterm="", n=1))
            bad += bool(diff)
            print(f"{name} {defines}: " + ("identical" if not diff else
                                           "DIFFERENT\n" + "\n".join(diff[:30])), flush=True)
        return 1 if bad else 0
    finally:
        shutil.rmtree(old, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
