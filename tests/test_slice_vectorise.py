"""PoCL's work-group vectoriser takes the slice methods' kernels (gtao.cl with and without
bent normals and multi-bounce, hbao.cl, vbao.cl) in their unrolled form, whose estimators
are functions forced inline (kernels/horizon.h says why): a kernel it cannot vectorise runs
several times slower on the CPU. (The runtime-loop form, which the schedule takes past 16
trips to keep builds short, has a loop inside the work-item loop and is not vectorised:
that is its price, kernels/slice_kernel.h.) Read from PoCL's own remarks (POCL_VECTORIZER_REMARKS), with its kernel cache
off so that everything is compiled, in a subprocess (tests/vectorise.py)."""
from __future__ import annotations

from vectorise import assert_pocl_vectorises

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
"""


def test_pocl_vectorises_the_slice_kernels(device):
    assert_pocl_vectorises(device, SCRIPT)
