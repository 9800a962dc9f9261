"""`ao.sao` (Scalable Ambient Obscurance) and its denoiser `filter.sao_blur`.

`ao.sao` is the Alchemy AO estimator (McGuire et al. 2011) with SAO's structure (McGuire,
Mara and Luebke 2012): spiral taps in screen space, tap depths read from a depth MIP chain
(`filter.depth_mip`) at a level that grows with the tap's distance, positions rebuilt from
depth, and normals from the G-buffer or, where the graph gives depth only, reconstructed
from depth (`kernels/depth_normals.h`):

    A = max(0, 1 - (2 sigma / s) sum_k w_k max(0, v_k.n - beta d) / (v_k.v_k + eps))^k

with sigma = intensity * radius and eps = epsilon * radius^2 (so the parameters mean the
same at every scene scale), d the positive depth, w_k = [|v_k| < radius] or the reference
shader's smooth (1 - |v_k|^2 / radius^2)^3. Presets are tap counts per pixel; the spiral's
turn count comes from McGuire's table of minimum-discrepancy turns. The kernel is
`kernels/sao.cl`; `sao_tables` returns the exact host tables it uploads, so the numpy twin
(`clao.reference.sao`) can be fed the same ones.

`filter.sao_blur` is one axis of SAO's own separable blur (SAO_blur.pix), `kernels/sao_blur.cl`:
taps every `scale` pixels, Gaussian plus a constant, times a linear depth falloff. The seed's
`filter.bilateral` is not equivalent (unit stride, hard relative depth threshold).
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from . import register
from .lane_probe import axis_blur_probe, time_forms
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import ROLE_AO_RADIUS, ROLE_LENGTH, ROLE_SEED, StageParams, param
from ..core.ports import Port
from ..core.stage import Stage
from ..core.work import per_pixel_work
from ..core.view import View
from ..core.runner import run_stage_class
from ..reference.depth_mip import pick_offsets
from .depth_mip import build_depth_mip

KERNEL_FILE = "sao.cl"
BLUR_KERNEL_FILE = "sao_blur.cl"

# Taps per pixel of each preset (the reference shader's NUM_SAMPLES is 11).
PRESETS = {"low": 8, "medium": 16, "high": 32}

# McGuire's minimum-discrepancy spiral turns for N = 1..98 taps (SAO's reference code,
# G3D's AmbientOcclusion): SPIRAL_TURNS[N - 1] turns keep N spiral taps from lining up.
SPIRAL_TURNS = (1, 1, 2, 3, 2, 5, 2, 3, 2, 3, 3, 5, 5, 3, 4, 7, 5, 5, 7, 9, 8, 5, 5, 7, 7, 7,
                8, 5, 8, 11, 12, 7, 10, 13, 8, 11, 8, 7, 14, 11, 11, 13, 12, 13, 19, 17, 13,
                11, 18, 19, 11, 11, 14, 17, 21, 15, 16, 17, 18, 13, 17, 11, 17, 19, 18, 25,
                18, 19, 19, 29, 21, 19, 27, 31, 29, 21, 18, 17, 29, 31, 31, 23, 18, 25, 26,
                25, 23, 19, 34, 19, 27, 21, 25, 39, 29, 17, 21, 27)
MAX_SAMPLES = len(SPIRAL_TURNS)

SPIN_BITS = 6
SPIN_COUNT = 1 << SPIN_BITS      # per-pixel spin angles: the hash's top SPIN_BITS bits pick one


def tap_table(samples: int, turns: int) -> np.ndarray:
    """(cos 2 pi turns alpha_k, alpha_k, sin 2 pi turns alpha_k), alpha_k = (k + 1/2) / N,
    float32 (N, 3): the unrotated spiral taps on the unit disk (this order: see sao.cl)."""
    alpha = (np.arange(int(samples)) + 0.5) / int(samples)
    theta = 2.0 * math.pi * int(turns) * alpha
    return np.stack([np.cos(theta), alpha, np.sin(theta)], -1).astype(np.float32)


def spin_table() -> np.ndarray:
    """cos (row 0) and sin (row 1) of the SPIN_COUNT spin angles 2 pi (m + 1/2) / SPIN_COUNT,
    float32 (2, S) (two rows, not pairs: see sao.cl)."""
    phi = 2.0 * math.pi * (np.arange(SPIN_COUNT) + 0.5) / SPIN_COUNT
    return np.stack([np.cos(phi), np.sin(phi)]).astype(np.float32)


def spin_indices(height: int, width: int, seed: int) -> np.ndarray:
    """The spin each pixel uses: top SPIN_BITS bits of sampling.h's
    hash_combine(hash_u32(seed), pixel index), int (H, W)."""
    from ..reference.sampling import pixel_seeds
    h = pixel_seeds(int(height) * int(width), int(seed))
    return (h >> np.uint32(32 - SPIN_BITS)).astype(np.int64).reshape(height, width)


class SAOParams(StageParams):
    preset: Literal["low", "medium", "high"] = param(
        "medium", description="taps per pixel: low 8, medium 16, high 32 (see samples)")
    samples: int | None = param(None, tune=(4, 64), log=True, ge=1, le=MAX_SAMPLES,
                                description="taps per pixel; overrides the preset")
    spiral_turns: int | None = param(None, ge=1, le=1000,
                                     description="turns of the tap spiral; default "
                                     "McGuire's minimum-discrepancy choice for the taps")
    radius: float = param(0.5, role=ROLE_AO_RADIUS, gt=0, allow_inf_nan=False,
                          description="obscurance radius, world units")
    intensity: float = param(1.0, tune=(0.1, 4.0), log=True, gt=0, allow_inf_nan=False,
                             description="sigma / radius: Alchemy's intensity scale")
    contrast: int = param(1, tune=(1, 4), ge=1, le=8,
                          description="Alchemy's contrast exponent k")
    bias: float = param(0.01, tune=(0.0, 0.05), ge=0, allow_inf_nan=False,
                        description="beta: self-occlusion bias per unit of depth "
                        "(subtracted as beta * d from v.n)")
    epsilon: float = param(0.01, tune=(1e-4, 0.1), log=True, gt=0, allow_inf_nan=False,
                           description="eps / radius^2: keeps v.v + eps away from 0")
    falloff: Literal["cut", "smooth"] = param(
        "cut", tune=["cut", "smooth"],
        description="cut: taps beyond radius dropped; smooth: the reference shader's "
        "(r^2 - v.v)^3 / r^6 weight")
    # the MIP choice: 0 reads the full-resolution depth only (exact, cache-hostile taps)
    max_mip_level: int = param(5, ge=0, le=15, tune=(0, 5),
                               description="coarsest depth MIP level read (SAO: 5)")
    log_max_offset: int = param(3, ge=0, le=8,
                                description="taps within 2^(this+1) pixels read level 0 "
                                "(SAO's LOG_MAX_OFFSET)")
    seed: int | None = param(None, role=ROLE_SEED, ge=0,
                             description="own seed of the per-pixel spin; default derives "
                             "from the run's")

    @property
    def tap_count(self) -> int:
        return int(self.samples) if self.samples is not None else PRESETS[self.preset]

    def effective_value(self, name: str):
        return self.tap_count if name == "samples" else super().effective_value(name)

    @property
    def turns(self) -> int:
        return int(self.spiral_turns or SPIRAL_TURNS[self.tap_count - 1])


def sao_constants(params: SAOParams, view: View) -> dict:
    """The scalars the kernel gets, float32 as uploaded: disk_scale (pixels x world units:
    R_px = disk_scale / d), ao_scale (2 sigma / N), epsilon (world units^2)."""
    r = float(params.radius)
    return {"disk_scale": np.float32(r * view.height / (2.0 * view.tan_half)),
            "ao_scale": np.float32(2.0 * params.intensity * r / params.tap_count),
            "epsilon": np.float32(params.epsilon * r * r)}


def sao_tables(params: SAOParams) -> tuple[np.ndarray, np.ndarray]:
    """(taps (N, 3), spins (2, S)), float32: exactly the tables a node with `params` uploads."""
    return tap_table(params.tap_count, params.turns), spin_table()


@register
class SAO(Stage):
    # Q rebuilt where its depth was taken (sao.cl) leaves an open plane's taps on it, and
    # bias = 0.01 covers float32 rounding: 1 up to that
    open_plane_tolerance = 1e-4
    name = "ao.sao"
    doc = "Scalable Ambient Obscurance (McGuire et al.): spiral taps on a depth MIP chain"
    inputs = {
        "depth": Port("scalar", doc="-z of the view-space position; +inf at background"),
        "normal": Port("vec3", optional=True,
                       doc="view-space unit normal; missing: reconstructed from depth"),
        "mip": Port("mip", optional=True,
                    doc="filter.depth_mip of `depth`; missing: built by this node"),
    }
    outputs = {"ao": Port("scalar", doc="accessibility in [0, 1]; 1 at background")}
    Params = SAOParams

    # work (kernels/sao.cl, "Work"): 8 B streamed (depth, ao) and 12 more with a normal
    # input; one depth tap a sample (4 B, from the MIP level its radius picks) of 34
    # FLOPs; 40 FLOPs a pixel, and 36 more to rebuild the normal from the depth's
    # neighbours (coherent reads, depth_normals.h) without a normal input
    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        normal = inputs is None or "normal" in inputs
        return per_pixel_work(width, height, streamed=8 + (12 if normal else 0),
                              taps=params.tap_count, tap_bytes=4, flops_per_tap=34,
                              flops_per_pixel=40 + (0 if normal else 36))

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: SAOParams):
        view = ctx.require_view()
        depth = inputs["depth"]
        height, width = depth.shape[:2]
        normal, chain = inputs.get("normal"), inputs.get("mip")
        if chain is None:
            chain = build_depth_mip(ctx, depth, params.max_mip_level + 1)
        levels = min(params.max_mip_level + 1, chain.levels)
        shapes = chain.level_shapes[:levels]           # rows: offsets, widths, heights
        info = np.array([chain.level_offsets[:levels], [w for _, w in shapes],
                         [h for h, _ in shapes], *pick_offsets(levels)], dtype=np.int32)
        taps, spins = sao_tables(params)
        tbuf = Image.from_host(taps).device_buffer(ctx)
        sbuf = Image.from_host(spins).device_buffer(ctx)
        ibuf, event = ctx.device.upload(info)
        ctx.record_transfer(event)
        out = ctx.alloc((height, width))
        kern = ctx.device.kernel(KERNEL_FILE, "sao", {
            "SAMPLES": params.tap_count, "LEVELS": levels,
            "LOG_MAX_OFFSET": params.log_max_offset, "SPIN_COUNT": SPIN_COUNT,
            "SPIN_BITS": SPIN_BITS, "FALLOFF_SMOOTH": int(params.falloff == "smooth"),
            "NORMALS_FROM_DEPTH": int(normal is None), "CONTRAST": params.contrast})
        from ..reference.sampling import hash_u32
        with np.errstate(over="ignore"):                 # uint32 wrapping is the hash
            # a sequence's frame f hashes seed + f·0x9E3779B9 (golden-ratio steps); frame 0
            # is the still seed
            seed_hash = np.uint32(hash_u32(np.uint32(
                (ctx.seed_for(params) + 0x9E3779B9 * ctx.frame) & 0xFFFFFFFF)))
        k = sao_constants(params, view)
        _, _, at, t, shx, shy = view.kernel_args()
        dbuf = depth.device_buffer(ctx)
        try:
            ctx.launch_image(kern, width, height, dbuf,
                             normal.device_buffer(ctx) if normal is not None else dbuf,
                             chain.device_buffer(ctx), tbuf, sbuf, ibuf, out.buf,
                             np.int32(width), np.int32(height), at, t, shx, shy,
                             np.float32(params.radius), k["disk_scale"], k["ao_scale"],
                             np.float32(params.bias), k["epsilon"], seed_hash)
        finally:
            if inputs.get("mip") is None:     # OpenCL keeps it until the kernel is done
                chain.release()
        return {"ao": out}


def sao(depth: np.ndarray, view: View, *, normal: np.ndarray | None = None,
        mip: list[np.ndarray] | None = None, device=None, **params) -> np.ndarray:
    """Scalable Ambient Obscurance of a depth buffer.

    Args:
        depth: view depth (-z), world units, +inf at background, (H, W).
        view: the camera (`clao.stages.View`) whose projection made the depth.
        normal: view-space unit normals (H, W, 3); None reconstructs them from depth.
        mip: the depth's MIP chain (`clao.stages.depth_mip.depth_mip`); None builds it.
        device: a `Device`, a device spec string, or None for the default device.
        **params: `SAOParams` fields (preset, samples, radius, intensity, contrast, bias,
            epsilon, falloff, max_mip_level, log_max_offset, spiral_turns, seed); with no
            `seed`, one derives from run seed 0 and node name "sao".

    Returns:
        Accessibility in [0, 1] (1 = unoccluded; exactly 1 at background), float32 (H, W).
    """
    inputs = {"depth": depth, "normal": normal, "mip": mip}
    out = run_stage_class(SAO, inputs, view, device, params=SAOParams(**params), node="sao")
    return out["ao"]


# ---------------------------------------------------------------------------------------
# SAO's denoiser
def blur_weights(radius: int, sigma: float) -> np.ndarray:
    """Normalised Gaussian g_0..g_radius over taps -radius..radius (tap units), float32.

    radius 4, sigma 3 is SAO's table (0.153170, 0.144893, 0.122649, 0.092902, 0.062970).
    """
    k = np.arange(int(radius) + 1, dtype=np.float64)
    g = np.exp(-(k * k) / (2.0 * float(sigma) ** 2))
    return (g / (g[0] + 2.0 * g[1:].sum())).astype(np.float32)


class SAOBlurParams(StageParams):
    axis: Literal["x", "y"] = Field("x", description="x: along rows; y: along columns")
    radius: int = param(4, tune=(1, 8), ge=1, le=64, description="taps on each side (SAO's R)")
    scale: int = param(2, tune=(1, 3), ge=1, le=8,
                       description="pixels between taps (SAO's SCALE)")
    sigma: float = param(3.0, tune=(1.0, 6.0), gt=0, allow_inf_nan=False,
                         description="Gaussian sigma, in taps")
    offset: float = param(0.3, tune=(0.0, 1.0), ge=0, allow_inf_nan=False,
                          description="constant added to every off-centre tap's weight")
    depth_tolerance: float = param(0.15, role=ROLE_LENGTH, tune=(0.01, 1.0), log=True, gt=0,
                                   allow_inf_nan=False,
                                   description="depth difference, world units, at which a "
                                   "tap's weight reaches 0 (SAO: 300 / 2000)")

    @model_validator(mode="after")
    def _reach(self):
        if self.radius * self.scale > 512:
            raise ValueError("radius * scale must be at most 512 pixels")
        return self


@register
class SAOBlur(Stage):
    name = "filter.sao_blur"
    doc = "one axis of SAO's separable depth-aware blur (taps every `scale` pixels)"
    inputs = {
        "src": Port("scalar", doc="image to blur (SAO's AO)"),
        "depth": Port("scalar", doc="-z of the view-space position; +inf at background"),
    }
    outputs = {"out": Port("scalar", doc="blurred image; background unchanged")}
    Params = SAOBlurParams
    # sao_blur.cl is written in float8 lanes: SB_PIXELS_PER_ITEM pixels a work-item
    schedule_knobs = ("local", "pixels_per_item")

    # what `pixels_per_item: auto` times on a CPU (clao/core/schedule_probe.py)
    pixels_per_item_probe = classmethod(axis_blur_probe)
    time_pixels_per_item = classmethod(time_forms)

    # work (kernels/sao_blur.cl, "Work"): 12 B streamed; no taps (the 2 radius neighbours,
    # SCALE pixels apart, are coherent across work-items); 11 FLOPs a neighbour, 4 a pixel
    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        return per_pixel_work(width, height, streamed=12, taps=0,
                              note=f"{2 * params.radius} coherent neighbour reads a pixel "
                                   "(cache-served, not taps)",
                              flops_per_pixel=4 + 2 * params.radius * 11)

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: SAOBlurParams):
        src, depth = inputs["src"], inputs["depth"]
        height, width = src.shape[:2]
        out = ctx.alloc((height, width))
        wbuf = Image.from_host(blur_weights(params.radius, params.sigma)).device_buffer(ctx)
        kern = ctx.device.kernel(BLUR_KERNEL_FILE, f"sao_blur_{params.axis}",
                                 {"RADIUS": params.radius, "SCALE": params.scale,
                                  "SB_PIXELS_PER_ITEM": ctx.schedule.pixels_per_item})
        ctx.launch_image(kern, width, height, src.device_buffer(ctx), depth.device_buffer(ctx),
                         wbuf, out.buf, np.int32(width), np.int32(height),
                         np.float32(params.depth_tolerance), np.float32(params.offset))
        return {"out": out}


def sao_blur(src: np.ndarray, depth: np.ndarray, *, device=None, view: View | None = None,
             **params) -> np.ndarray:
    """One pass of SAO's blur along `axis` (`SAOBlurParams`: axis, radius, scale, sigma,
    offset, depth_tolerance). src, depth: (H, W); returns float32 (H, W), background and
    non-finite pixels unchanged."""
    out = run_stage_class(SAOBlur, {"src": src, "depth": depth}, view, device,
                    params=SAOBlurParams(**params))
    return out["out"]
