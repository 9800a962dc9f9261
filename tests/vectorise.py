"""The check that PoCL's work-group vectoriser takes a set of kernels: `script` (Python,
argv[1] = the tests folder, argv[2] = the device's P:D) builds and runs them in a fresh
process with PoCL's remarks on and its kernel cache off, so that everything is compiled;
a kernel it cannot vectorise runs several times slower on the CPU."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest


def assert_pocl_vectorises(device, script: str) -> None:
    if "portable computing language" not in device.info()["platform"].lower():
        pytest.skip("PoCL's vectoriser remarks only")
    from clao.device import all_devices
    pi, di = next((pi, di) for pi, di, _, d in all_devices()
                  if d.int_ptr == device.cl_device.int_ptr)
    env = dict(os.environ, POCL_KERNEL_CACHE="0", POCL_VECTORIZER_REMARKS="1",
               POCL_DEBUG="llvm")
    out = subprocess.run([sys.executable, "-c", script, str(Path(__file__).parent),
                          f"{pi}:{di}"], env=env, capture_output=True, text=True, timeout=600)
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-3000:]
    target = re.search(r"target-cpu (\S+)", log)
    # Where a loop cannot be vectorised (a legality failure) the kernel is at fault, on every
    # target. Whether a legal loop is taken is LLVM's cost model: LLVM 14 takes them for
    # Intel targets (skylake-avx512, icelake-client, rocketlake) but declines them, without
    # a remark, for AMD's znver3 (seen on an EPYC of family 25, model 17).
    # (pytest.fail, not `assert ... in log`: pytest would diff the whole log)
    if (target is None or not target.group(1).startswith("znver")) and \
            "vectorized loop" not in log:
        pytest.fail("PoCL printed no vectoriser remarks")
    if "loop not vectorized" in log:
        at = log.index("loop not vectorized")
        pytest.fail("PoCL did not vectorise a kernel: " + log[max(0, at - 600):at + 400])
