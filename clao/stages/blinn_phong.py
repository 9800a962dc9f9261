"""`shade.blinn_phong`: Blinn-Phong shading of the G-buffer, modulated by AO
(`kernels/blinn_phong.cl`).

Lights come from the scene (`ctx.scene.lights`, world space) and are moved to view space
on the host with `ctx.scene.camera.view_matrix`, then uploaded as a small float buffer
(`pack_lights`). Without a scene (a G-buffer loaded from files) the stage uses
`DEFAULT_LIGHT`: one white directional light of intensity 1 shining from the camera's upper
left (view-space travel direction (1, -1, -1)/sqrt(3)). A scene whose light list is empty
gets ambient light only.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from pydantic import Field, field_validator

from .. import constants
from . import register
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import StageParams
from ..core.ports import Port
from ..core.stage import Stage
from ..core.work import per_pixel_work
from ..core.runner import run_stage_class

KERNEL_FILE = "blinn_phong.cl"
LIGHT_FLOATS = 8

# View space: travels right, down and away from the camera, i.e. comes from its upper left.
DEFAULT_LIGHT = SimpleNamespace(type="directional", direction=[1.0, -1.0, -1.0],
                                color=[1.0, 1.0, 1.0], intensity=1.0, falloff="none")


def pack_lights(lights, view_matrix=None) -> np.ndarray:
    """World-space light objects -> the kernel's view-space table, float32 (n, 8).

    Each light has `.type` ('point' | 'directional'), `.position` or `.direction` (world;
    a directional light's direction is the way its light travels), `.color` (3),
    `.intensity` and `.falloff` ('none' | 'inverse_square'; directional lights ignore it).
    Row: kind (0 directional, 1 point), x, y, z (unit vector toward the light, or the
    view-space position), r, g, b (colour * intensity), falloff (0 / 1).
    `view_matrix` (4x4 world -> view, on column vectors) defaults to the identity.
    Directional lights with a zero direction are dropped.
    """
    m = np.eye(4) if view_matrix is None else np.asarray(view_matrix, np.float64)
    rows = []
    for light in lights or []:
        kind = str(getattr(light, "type", "directional")).lower()
        color = getattr(light, "color", None)
        color = np.ones(3) if color is None else np.asarray(color, np.float64).reshape(3)
        intensity = getattr(light, "intensity", None)
        rgb = color * (1.0 if intensity is None else float(intensity))
        falloff = str(getattr(light, "falloff", None) or "none").lower()
        if kind == "point":
            xyz = (m @ np.append(np.asarray(light.position, np.float64).reshape(3), 1.0))[:3]
            rows.append([1.0, *xyz, *rgb, 1.0 if falloff == "inverse_square" else 0.0])
        elif kind == "directional":
            d = m[:3, :3] @ np.asarray(light.direction, np.float64).reshape(3)
            norm = np.linalg.norm(d)
            if not norm > 0 or not np.isfinite(norm):
                continue
            rows.append([0.0, *(-d / norm), *rgb, 0.0])
        else:
            raise ValueError(f"unknown light type {kind!r} (expected point or directional)")
    return np.asarray(rows, np.float32).reshape(-1, LIGHT_FLOATS)


def scene_lights(scene) -> np.ndarray:
    """The packed view-space light table for `ctx.scene`: DEFAULT_LIGHT when there is no
    scene or its file says nothing of lights; `lights: []` means ambient light only."""
    if scene is None:
        return pack_lights([DEFAULT_LIGHT])
    camera = getattr(scene, "camera", None)
    vm = getattr(camera, "view_matrix", None) if camera is not None else None
    if callable(vm):
        vm = vm()
    lights = getattr(scene, "lights", None)
    if lights is None:      # the scene file has no `lights:` at all: the default light
        return pack_lights([DEFAULT_LIGHT])
    return pack_lights(lights, vm)


class BlinnPhongParams(StageParams):
    ambient: float = Field(0.3, ge=0, allow_inf_nan=False, description="ambient factor")
    shininess: float = Field(16.0, ge=0, allow_inf_nan=False, description="specular exponent")
    ao_power: float = Field(2.0, ge=0, allow_inf_nan=False, description="AO exponent")
    ao_ambient_only: bool = Field(False, description="AO darkens the ambient term only")
    background: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3,
                                    max_length=3, description="background linear RGB")

    @field_validator("background")
    @classmethod
    def _finite(cls, value):
        if not all(np.isfinite(v) for v in value):
            raise ValueError("background colour must be finite")
        return value


@register
class BlinnPhong(Stage):
    name = "shade.blinn_phong"
    doc = "Blinn-Phong shading with AO (linear RGB)"
    inputs = {
        "position": Port("vec3", doc="view-space position"),
        "normal": Port("vec3", doc="view-space unit normal"),
        "albedo": Port("vec3", doc="linear RGB"),
        "mask": Port("scalar", doc="1 at geometry, 0 at background"),
        "ao": Port("scalar", optional=True, doc="accessibility; missing -> 1"),
    }
    outputs = {"color": Port("vec3", doc="linear RGB, unclamped")}
    Params = BlinnPhongParams
    # blinn_phong.cl is written in float8 lanes: BP_PIXELS_PER_ITEM pixels a work-item
    schedule_knobs = ("local", "pixels_per_item")

    # work (kernels/blinn_phong.cl, "Work"): 56 B streamed (position, normal, albedo, mask,
    # ao, colour; 52 without an ao input); no taps; 30 FLOPs a pixel plus 60 a light (the x^B of log2 and exp2
    # polynomials is 24 of them); lights from the scene (one default light without one)
    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        n_lights = len(scene_lights(scene)) if scene is not None else 1
        has_ao = inputs is None or "ao" in inputs
        return per_pixel_work(width, height, streamed=52 + 4 * has_ao,
                              flops_per_pixel=30 + 60 * n_lights)

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: BlinnPhongParams):
        mask = inputs["mask"]
        height, width = mask.shape[:2]
        table = scene_lights(ctx.scene)
        lbuf = Image.from_host(table).device_buffer(ctx)
        ao = inputs.get("ao")
        ao_buf = ao.device_buffer(ctx) if ao is not None else ctx.device.empty(4)
        out = ctx.alloc((height, width, 3))
        # N_LIGHTS is compile-time (one program per light count): the light loop unrolls.
        # One work-item shades BP_PIXELS_PER_ITEM pixels of a row (kernels/blinn_phong.cl),
        # 8 or 1 by the schedule (clao/core/schedule.py).
        kern = ctx.device.kernel(KERNEL_FILE, "blinn_phong",
                                 {"N_LIGHTS": len(table),
                                  **constants.kernel_defines("CLAO_EPS"),
                                  "BP_PIXELS_PER_ITEM": ctx.schedule.pixels_per_item})
        bg = [np.float32(c) for c in params.background]
        ctx.launch_image(kern, width, height,
                         inputs["position"].device_buffer(ctx),
                         inputs["normal"].device_buffer(ctx),
                         inputs["albedo"].device_buffer(ctx),
                         mask.device_buffer(ctx), ao_buf, lbuf, out.buf,
                         np.int32(width), np.int32(height), np.int32(ao is not None),
                         np.float32(params.ambient), np.float32(params.shininess),
                         np.float32(params.ao_power),
                         np.int32(params.ao_ambient_only), *bg)
        return {"color": out}


def blinn_phong(position: np.ndarray, normal: np.ndarray, albedo: np.ndarray,
                mask: np.ndarray, ao: np.ndarray | None = None, *, lights=None,
                view_matrix=None, ambient: float = 0.3, shininess: float = 16.0,
                ao_power: float = 2.0, ao_ambient_only: bool = False,
                background=(0.0, 0.0, 0.0), pixels_per_item="auto",
                device=None) -> np.ndarray:
    """Blinn-Phong shading of a G-buffer, darkened by AO.

    Args:
        position: view-space positions, world units, (H, W, 3).
        normal: view-space unit normals, (H, W, 3).
        albedo: linear RGB, (H, W, 3).
        mask: 1 at geometry, 0 at background, (H, W).
        ao: accessibility in [0, 1], (H, W); None means 1 everywhere.
        lights: light objects (see `pack_lights`) in world space; None: `DEFAULT_LIGHT`.
        view_matrix: 4x4 world -> view for `lights`; None: lights are in view space.
        ambient, shininess, ao_power, ao_ambient_only, background: the stage's parameters.
        pixels_per_item: the schedule knob (`clao.core.schedule`): "auto", 1 or 8.
        device: a `Device`, a device spec string, or None for the default device.

    Returns:
        Linear RGB (unclamped), float32 (H, W, 3); background pixels get `background`.
    """
    params = BlinnPhongParams(ambient=ambient, shininess=shininess, ao_power=ao_power,
                              ao_ambient_only=ao_ambient_only, background=list(background))
    scene = None
    if lights is not None:
        scene = SimpleNamespace(lights=list(lights), camera=SimpleNamespace(
            view_matrix=np.eye(4) if view_matrix is None else view_matrix))
    inputs = {"position": position, "normal": normal, "albedo": albedo, "mask": mask, "ao": ao}
    return run_stage_class(BlinnPhong, inputs, None, device, scene=scene, params=params,
                           node="blinn_phong",
                           schedule={"pixels_per_item": pixels_per_item})["color"]
