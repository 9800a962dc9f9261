"""PoCL's work-group vectoriser takes the slice methods' kernels in their one-pixel form
(pixels_per_item = 1, forced here: the form SIMT GPUs get, and the scalar code the
float8-lane form (kernels/slice_kernel.h, the CPUs' default) is written beside, which must
stay what it was): gtao.cl with and without bent normals and multi-bounce, hbao.cl,
vbao.cl, each also with the far-step depth MIP and the thin-occluder distance, GTAO with
its second depth layer, in their unrolled form, whose estimators are functions forced
inline (kernels/horizon.h says why): a one-pixel kernel it cannot vectorise runs several
times slower on a CPU. (The runtime-loop form, which the schedule takes past 16 trips to
keep builds short, has a loop inside the work-item loop and is not vectorised: that is its
price, kernels/slice_kernel.h. The eight-lane form needs no vectoriser: its lanes are
explicit; tests/test_slice_lanes.py checks that both forms agree.) Read from PoCL's own
remarks (POCL_VECTORIZER_REMARKS), with its kernel cache off so that everything is
compiled, in a subprocess (tests/vectorise.py)."""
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
one = {"pixels_per_item": 1}       # the one-pixel form (a schedule knob, given per call)
gtao(*args, device=dev, **one)
gtao(*args, device=dev, bent_normal=True, multibounce=True, albedo=gb["albedo"], **one)
hbao(*args, device=dev, **one)
vbao(*args, device=dev, **one)
# the far-step MIP (given, so that only the slice kernels are built: the MIP's own
# 2 x 2 kernels are short per-level passes the check does not cover), the thin-occluder
# distance and GTAO's second layer
from clao.reference.depth_mip import depth_mip_xegtao_reference
mip = [m.astype("float32") for m in depth_mip_xegtao_reference(gb["depth"], 5)]
depth2 = gb["depth"] + 0.3
gtao(*args, device=dev, mip_offset=1.0, mip=mip, thin_occluder=0.5, depth2=depth2, **one)
hbao(*args, device=dev, mip_offset=1.0, mip=mip, thin_occluder=0.5, **one)
vbao(*args, device=dev, mip_offset=1.0, mip=mip, thin_occluder=0.5, **one)
"""


def test_pocl_vectorises_the_slice_kernels(device):
    assert_pocl_vectorises(device, SCRIPT)
