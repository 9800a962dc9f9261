"""`ao.ssao`: the seed pipeline's Crytek/Chapman normal-oriented hemisphere SSAO.

The host draws the sample kernel and the noise texture from the node's seed
(`np.random.default_rng(seed)`: first `make_kernel`, then `make_noise`); `sample_arrays`
returns exactly the arrays a node with that seed uploads, so the numpy reference
(`clao.reference.ssao`) can be fed the same ones. The kernel is `kernels/ssao.cl`.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from .. import constants
from . import register
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import ROLE_AO_RADIUS, ROLE_LENGTH, ROLE_SEED, StageParams, param
from ..core.ports import Port
from ..core.stage import Stage
from ..core.work import per_pixel_work
from ..core.view import View
from ..core.runner import run_stage_class

KERNEL_FILE = "ssao.cl"


def make_kernel(samples: int, rng: np.random.Generator) -> np.ndarray:
    """`samples` points in the tangent-space unit hemisphere (z >= 0), float32 (N, 3).

    Point i is a normalised random vector (x, y uniform in [-1, 1], z in [0, 1]), times a
    uniform length u in [0, 1], times lerp(0.1, 1, (i/N)^2) so that points cluster near the
    centre. A (vanishingly unlikely) zero vector is replaced by +z.
    """
    n = int(samples)
    v = np.empty((n, 3))
    v[:, :2] = rng.uniform(-1.0, 1.0, (n, 2))
    v[:, 2] = rng.uniform(0.0, 1.0, n)
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    v = np.where(norm > 1e-12, v / np.where(norm > 1e-12, norm, 1.0), [0.0, 0.0, 1.0])
    v *= rng.uniform(0.0, 1.0, (n, 1))
    f = (np.arange(n) / n) ** 2
    v *= (0.1 + 0.9 * f)[:, None]
    return v.astype(np.float32)


def make_noise(size: int, rng: np.random.Generator) -> np.ndarray:
    """`size` x `size` rotation vectors (x, y uniform in [-1, 1], z = 0), float32 (S, S, 3).

    Not normalised (the kernel's Gram-Schmidt step normalises); pixel (i, j) uses
    `noise[i % size, j % size]`.
    """
    s = int(size)
    noise = np.zeros((s, s, 3))
    noise[..., :2] = rng.uniform(-1.0, 1.0, (s, s, 2))
    return noise.astype(np.float32)


def sample_arrays(samples: int, noise_size: int, seed: int,
                  frame: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(kernel (N, 3), noise (S, S, 3)), float32: exactly what a node with this seed uses
    at frame `frame` of a sequence.

    `seed` is the node's effective seed, `RunContext.seed_for(params)`: its own `seed`
    parameter if set, else one derived from the run's seed and the node's name. From frame
    to frame the noise vectors turn about the normal by `noise.frame_rotation(frame)`
    (2π times the van der Corput point of the frame), so that accumulated frames see
    stratified rotations of the kernel; frame 0 is the still noise exactly.
    """
    rng = np.random.default_rng(int(seed))
    kernel = make_kernel(samples, rng)
    noise = make_noise(noise_size, rng)
    if frame:
        from ..reference.noise import frame_rotation
        a = frame_rotation(frame)
        c, s = np.cos(a), np.sin(a)
        x, y = noise[..., 0].astype(np.float64), noise[..., 1].astype(np.float64)
        noise = noise.copy()
        noise[..., 0], noise[..., 1] = c * x - s * y, s * x + c * y
    return kernel, noise


class SSAOParams(StageParams):
    samples: int = param(32, tune=(4, 128), log=True, ge=1, le=4096,
                         description="hemisphere samples per pixel")
    radius: float = param(0.5, role=ROLE_AO_RADIUS, gt=0, allow_inf_nan=False,
                          description="hemisphere radius, world units")
    bias: float = param(0.025, role=ROLE_LENGTH, tune=(0.0, 0.2), ge=0, allow_inf_nan=False,
                        description="depth bias against self-occlusion, world units")
    noise_size: int = param(4, tune=[1, 2, 4, 8], ge=1, le=64,
                            description="noise texture edge, pixels")
    depth_test: Literal["gradient", "nearest", "plane"] = param(
        "gradient", tune=["gradient", "nearest", "plane"],
        description="gradient: the tap's depth moved to the sample's sub-pixel position "
        "along p's tangent plane (no band of self-occlusion on distant ground); nearest: "
        "the seed's tap depth; plane: the tap's tangent-plane depth along the sample's ray "
        "(also no self-occlusion at grazing angles; 7x the bytes a tap)")
    seed: int | None = param(None, role=ROLE_SEED, ge=0,
                             description="own seed; default derives from the run's")


@register
class SSAO(Stage):
    name = "ao.ssao"
    doc = "Crytek/Chapman normal-oriented hemisphere SSAO (accessibility, background 1)"
    inputs = {
        "position": Port("vec3", doc="view-space position, world units"),
        "normal": Port("vec3", doc="view-space unit normal"),
        "depth": Port("scalar", doc="-z of position; +inf at background"),
    }
    outputs = {"ao": Port("scalar", doc="accessibility in [0, 1]; 1 at background")}
    Params = SSAOParams
    # ssao.cl is written in float8 lanes: SSAO_PIXELS_PER_ITEM pixels of a row a work-item
    schedule_knobs = ("local", "pixels_per_item")
    # exactly 1 on an open plane (the default tolerance 0), at grazing incidence too with
    # the default gradient depth test (or the plane test); the seed's nearest-pixel test
    # (depth_test: nearest) is a documented limit there
    open_plane_params = {}

    # work (kernels/ssao.cl, "Work"): 32 B streamed (position, normal, depth, ao); one tap
    # per sample (depth 4 B; plane test: + position and normal, 28 B); FLOPs counted there
    FLOPS_PER_TAP = {"nearest": 43, "plane": 71, "gradient": 56}
    FLOPS_PER_PIXEL = 90
    FLOPS_PER_PIXEL_EXTRA = {"nearest": 0, "plane": 0, "gradient": 14}

    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        plane = params.depth_test == "plane"
        return per_pixel_work(width, height, streamed=32, taps=params.samples,
                              tap_bytes=28 if plane else 4,
                              flops_per_tap=cls.FLOPS_PER_TAP[params.depth_test],
                              flops_per_pixel=cls.FLOPS_PER_PIXEL
                              + cls.FLOPS_PER_PIXEL_EXTRA[params.depth_test])

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: SSAOParams):
        view = ctx.require_view()
        depth = inputs["depth"]
        height, width = depth.shape[:2]
        kernel_pts, noise = sample_arrays(params.samples, params.noise_size,
                                          ctx.seed_for(params), ctx.frame)
        kbuf = Image.from_host(kernel_pts).device_buffer(ctx)
        nbuf = Image.from_host(noise).device_buffer(ctx)
        out = ctx.alloc((height, width))
        kern = ctx.device.kernel(KERNEL_FILE, "ssao",
                                 {"SAMPLES": params.samples, "NOISE_SIZE": params.noise_size,
                                  "DEPTH_TEST_PLANE": int(params.depth_test == "plane"),
                                  "DEPTH_TEST_GRADIENT": int(params.depth_test == "gradient"),
                                  **constants.kernel_defines(),
                                  "SSAO_PIXELS_PER_ITEM": ctx.schedule.pixels_per_item})
        _, _, at, t, shx, shy = view.kernel_args()
        ctx.launch_image(kern, width, height,
                         inputs["position"].device_buffer(ctx),
                         inputs["normal"].device_buffer(ctx),
                         depth.device_buffer(ctx), kbuf, nbuf, out.buf,
                         np.int32(width), np.int32(height), at, t, shx, shy,
                         np.float32(params.radius), np.float32(params.bias))
        return {"ao": out}


def ssao(position: np.ndarray, normal: np.ndarray, depth: np.ndarray, view: View, *,
         samples: int = 32, radius: float = 0.5, bias: float = 0.025, noise_size: int = 4,
         seed: int | None = None, depth_test: str = "gradient", pixels_per_item="auto",
         device=None) -> np.ndarray:
    """Screen-space ambient occlusion of a G-buffer (Crytek/Chapman hemisphere SSAO).

    Args:
        position: view-space positions, world units, (H, W, 3).
        normal: view-space unit normals facing the camera, (H, W, 3).
        depth: -z of `position`, world units, +inf at background, (H, W).
        view: the camera (`clao.stages.View`) whose projection made the G-buffer.
        samples: hemisphere samples per pixel.
        radius: hemisphere radius, world units (> 0).
        bias: depth bias, world units (>= 0).
        noise_size: edge of the tiled noise texture, pixels.
        seed: seed of the sample kernel and noise (`sample_arrays`); None derives one from
            run seed 0 and node name "ssao".
        depth_test: "gradient" (the tap's depth moved along p's tangent plane to the
            sample's sub-pixel position), "nearest" (the seed's) or "plane" (the tap's
            tangent-plane depth).
        pixels_per_item: the schedule knob (`clao.core.schedule`): "auto", 1 or 8.
        device: a `Device`, a device spec string, or None for the default device.

    Returns:
        Accessibility in [0, 1] (1 = unoccluded; exactly 1 at background), float32 (H, W).
    """
    params = SSAOParams(samples=samples, radius=radius, bias=bias, noise_size=noise_size,
                        seed=seed, depth_test=depth_test)
    out = run_stage_class(SSAO, {"position": position, "normal": normal, "depth": depth},
                          view, device, params=params, node="ssao",
                          schedule={"pixels_per_item": pixels_per_item})
    return out["ao"]


