"""PoCL's work-group vectoriser takes the slice methods' kernels (gtao.cl with and without
bent normals and multi-bounce, hbao.cl, vbao.cl), whose estimators are functions forced
inline (kernels/horizon.h says why): a kernel it cannot vectorise runs several times slower
on the CPU. Read from PoCL's own remarks (POCL_VECTORIZER_REMARKS), with its kernel cache
off so that everything is compiled, in a subprocess."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = r"""
import sys
sys.path.insert(0, sys.argv[1])
from conftest import synthetic_gbuffer
from clao.device import get_device, show_build_logs
from clao.stages.gtao import gtao
from clao.stages.hbao import hbao
from clao.stages.vbao import vbao
show_build_logs(True)
dev = get_device(sys.argv[2])
gb, view = synthetic_gbuffer(40, 24)
args = (gb["position"], gb["normal"], gb["depth"], view)
gtao(*args, device=dev)
gtao(*args, device=dev, bent_normal=True, multibounce=True, albedo=gb["albedo"])
hbao(*args, device=dev)
vbao(*args, device=dev)
gtao(*args, device=dev, steps=20, loops="runtime")
"""


def test_pocl_vectorises_the_slice_kernels(device):
    if "portable computing language" not in device.info()["platform"].lower():
        pytest.skip("PoCL's vectoriser remarks only")
    from clao.device import all_devices
    pi, di = next((pi, di) for pi, di, _, d in all_devices()
                  if d.int_ptr == device.cl_device.int_ptr)
    env = dict(os.environ, POCL_KERNEL_CACHE="0", POCL_VECTORIZER_REMARKS="1",
               POCL_DEBUG="llvm")
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(Path(__file__).parent),
                          f"{pi}:{di}"], env=env, capture_output=True, text=True, timeout=600)
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-3000:]
    target = re.search(r"target-cpu (\S+)", log)
    # as in test_sao.py: legality failures show on every target; LLVM 14's cost model takes
    # the legal loops on Intel targets and declines them, without a remark, on znver3
    if target is None or not target.group(1).startswith("znver"):
        assert "vectorized loop" in log, "PoCL printed no vectoriser remarks"
    assert "loop not vectorized" not in log, \
        "PoCL did not vectorise a kernel: " + log[log.index("loop not vectorized") - 300:][:600]
