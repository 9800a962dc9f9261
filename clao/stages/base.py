"""What every stage is: declared ports and typed parameters, and a `run` that enqueues work.

A stage class declares `name` (`family.name`), its `inputs` and `outputs` (`Port`s), a
pydantic `Params` model (unknown keys rejected, ranges checked), and `run(ctx, inputs,
params) -> outputs`. Values between stages are `Image`s: an array that lives on the device,
the host, or both, copied on demand (the copies are timed apart from the stages). The
runner, not the stage, records profiling events: a stage launches through `ctx.launch`.
"""
from __future__ import annotations

import functools
import math
import time
import zlib
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..device import LOCAL_2D, Device, event_ms, global_2d
from ..resources import package_dir, using_kernel_dirs

FAMILIES = ("gbuffer", "ao", "filter", "shade")


PORT_KINDS = ("scalar", "vec2", "vec3", "mip")


def mip_shapes(height: int, width: int, levels: int | None = None) -> list[tuple[int, int]]:
    """(rows, columns) of each level of a MIP chain over an H x W image.

    Level k is max(1, H >> k) x max(1, W >> k), OpenGL's sizes; `levels` None gives every
    level down to 1 x 1, which is also the most a chain can have (longer requests stop
    there).
    """
    height, width = int(height), int(width)
    full = max(height, width).bit_length()          # floor(log2(max)) + 1 levels to 1x1
    count = full if levels is None else max(1, min(int(levels), full))
    return [(max(1, height >> k), max(1, width >> k)) for k in range(count)]


@dataclass(frozen=True)
class Port:
    """A stage's input or output. Kinds: "scalar" (H x W float32), "vec2" (H x W x 2, e.g.
    motion vectors), "vec3" (H x W x 3) and
    "mip", a scalar MIP chain: level 0 is H x W, level k as `mip_shapes`, held on the
    device as one buffer with the levels packed one after another (level 0 first, each
    row-major). On the host a MIP value is a list of (rows, columns) float32 arrays."""
    kind: str = "scalar"
    optional: bool = False
    doc: str = ""
    encoding: str = ""            # PNG: "unit" (grey, [0,1]), "color" (sRGB), "normal", "range",
                                  # "motion" (vec2: 0.5 + m / (2 max|m|) in red and green)
    # inputs of one `resolution` group share one size; "" (every port by default) is the
    # run's; another name (filter.upsample's "low") is a second size, checked on its own
    resolution: str = ""

    def __post_init__(self):
        if self.kind not in PORT_KINDS:
            raise ValueError(f"unknown port kind {self.kind!r}; one of {PORT_KINDS}")

    @property
    def png_encoding(self) -> str:
        return self.encoding or {"vec3": "color", "vec2": "motion"}.get(self.kind, "unit")

    @property
    def channels(self) -> int:
        return {"vec3": 3, "vec2": 2}.get(self.kind, 1)

    def nbytes(self, width: int, height: int) -> int:
        """Device bytes of one value of this port for a W x H run. A MIP chain counts every
        level down to 1 x 1 (at most 4/3 of level 0), the most any chain of it can hold."""
        if self.kind == "mip":
            return 4 * sum(h * w for h, w in mip_shapes(height, width))
        return 4 * int(width) * int(height) * self.channels


class StageParams(BaseModel):
    """Base of every stage's parameter model: unknown keys are errors; floats may be inf."""
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


# Parameter roles: what a parameter *means*, declared once in the stage's model, so that the
# sweep, `clao tune` and the hard-case scaling never name a technique.
#   ao_radius: the world-space distance that defines what the AO estimates; the reference's
#              `max_distance` is set to it, and tuning never changes it (implies a length).
#   length:    a world-space length; scaled with the scene's size.
#   seed:      a random seed; never tuned.
ROLE_AO_RADIUS = "ao_radius"
ROLE_LENGTH = "length"
ROLE_SEED = "seed"
ROLES = (ROLE_AO_RADIUS, ROLE_LENGTH, ROLE_SEED)


def param(default: Any = ..., *, role: str | None = None, tune: Any = None,
          log: bool = False, **field_kwargs):
    """A pydantic `Field` that also declares the parameter's role and tuning range.

    `tune` is `(low, high)` for a number (`log=True` searches it on a log scale) or a list
    of choices; None means the parameter is not tuned. Read back by `param_roles` and
    `tuning_space`.
    """
    if role is not None and role not in ROLES:
        raise ValueError(f"unknown parameter role {role!r}; one of {ROLES}")
    extra: dict[str, Any] = {}
    if role is not None:
        extra["clao_role"] = role
    if tune is not None:
        if isinstance(tune, tuple):
            if len(tune) != 2 or not tune[0] < tune[1]:
                raise ValueError(f"tune range {tune!r} must be (low, high) with low < high")
            extra["clao_tune"] = {"low": tune[0], "high": tune[1], "log": bool(log)}
        else:
            choices = list(tune)
            if not choices:
                raise ValueError("tune choices must not be empty")
            extra["clao_tune"] = {"choices": choices}
    return Field(default, json_schema_extra=extra or None, **field_kwargs)


def _extra(field_info) -> dict:
    extra = field_info.json_schema_extra
    return extra if isinstance(extra, dict) else {}


def param_roles(params_cls: type[BaseModel]) -> dict[str, str]:
    """{parameter: role} for the parameters of a stage's model that declare one."""
    return {name: _extra(f)["clao_role"] for name, f in params_cls.model_fields.items()
            if "clao_role" in _extra(f)}


def params_with_role(params_cls: type[BaseModel], role: str) -> list[str]:
    """Parameter names with `role`; asking for `length` includes the `ao_radius`."""
    roles = param_roles(params_cls)
    wanted = {role, ROLE_AO_RADIUS} if role == ROLE_LENGTH else {role}
    return [name for name, r in roles.items() if r in wanted]


def tuning_space(params_cls: type[BaseModel]) -> dict[str, dict]:
    """{parameter: {"low", "high", "log"} or {"choices"}} for the tunable parameters.

    The AO radius and seeds are never included, whatever they declare.
    """
    roles = param_roles(params_cls)
    return {name: dict(_extra(f)["clao_tune"]) for name, f in params_cls.model_fields.items()
            if "clao_tune" in _extra(f) and roles.get(name) not in (ROLE_AO_RADIUS, ROLE_SEED)}


@dataclass(frozen=True)
class View:
    """Camera intrinsics shared by every stage: pinhole, square pixels, looking down -Z."""
    width: int
    height: int
    fov_y: float            # degrees
    near: float = 0.0
    far: float = math.inf

    @property
    def tan_half(self) -> float:
        return math.tan(math.radians(self.fov_y) / 2.0)

    @property
    def aspect(self) -> float:
        return self.width / self.height

    def kernel_args(self):
        """(width, height, aspect·tan, tan) as the kernels' projection arguments."""
        return (np.int32(self.width), np.int32(self.height),
                np.float32(self.aspect * self.tan_half), np.float32(self.tan_half))


class Image:
    """An H x W (x 3) float32 image, or a MIP chain, on the host, the device, or both.

    A MIP chain (`levels` >= 1; a "mip" port's value) has `shape` = level 0's (H, W) and
    holds its levels packed in one buffer (`level_offsets`); `host` is then that packed
    1-D array, and `value()` / `level_arrays()` give the levels as a list.
    """

    def __init__(self, shape, host: np.ndarray | None = None, buf=None, levels: int = 0):
        self.shape = tuple(int(s) for s in shape)
        self.host = host
        self.buf = buf
        self.levels = int(levels)

    @property
    def is_mip(self) -> bool:
        return self.levels > 0

    @property
    def level_shapes(self) -> list[tuple[int, int]]:
        return mip_shapes(self.shape[0], self.shape[1], self.levels) if self.is_mip else []

    @property
    def level_offsets(self) -> list[int]:
        """Element offset of each level in the packed buffer (level 0 at 0)."""
        sizes = [h * w for h, w in self.level_shapes]
        return [int(x) for x in np.concatenate([[0], np.cumsum(sizes)[:-1]])] if sizes else []

    @property
    def storage_shape(self) -> tuple[int, ...]:
        """Shape of the buffer's contents: the image's, or (total elements,) for a chain."""
        if self.is_mip:
            return (sum(h * w for h, w in self.level_shapes),)
        return self.shape

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.storage_shape)) * 4

    @classmethod
    def from_host(cls, array: np.ndarray) -> "Image":
        a = np.ascontiguousarray(array, dtype=np.float32)
        return cls(a.shape, host=a)

    @classmethod
    def from_levels(cls, levels) -> "Image":
        """A MIP chain from its levels (level 0 first), each (rows, columns); the sizes must
        follow `mip_shapes` of level 0."""
        from ..errors import InputShapeError
        arrays = [np.asarray(a, dtype=np.float32) for a in levels]
        if not arrays:
            raise InputShapeError("a MIP chain needs at least one level",
                                  fix="give level 0 first, then each halved level")
        want = mip_shapes(*arrays[0].shape[:2], len(arrays))
        got = [a.shape for a in arrays]
        if len(want) != len(got) or any(tuple(g) != w for g, w in zip(got, want)):
            raise InputShapeError(f"MIP levels {got} do not halve as {want}",
                                  fix="make each level max(1, H >> k) x max(1, W >> k)")
        packed = np.concatenate([a.ravel() for a in arrays])
        return cls(arrays[0].shape, host=packed, levels=len(arrays))

    @classmethod
    def from_value(cls, value) -> "Image":
        """An array (image) or a list/tuple of arrays (MIP chain)."""
        if isinstance(value, (list, tuple)):
            return cls.from_levels(value)
        return cls.from_host(value)

    def device_buffer(self, ctx: "RunContext"):
        if self.buf is None:
            self.buf, event = ctx.device.upload(self.host)
            ctx.record_transfer(event)
        return self.buf

    def host_array(self, ctx: "RunContext") -> np.ndarray:
        """What the buffer holds: the image, or a chain's packed 1-D levels."""
        if self.host is None:
            self.host, event = ctx.device.download(self.buf, self.storage_shape)
            ctx.record_transfer(event)
        return self.host

    def level_arrays(self, ctx: "RunContext") -> list[np.ndarray]:
        """A MIP chain's levels, level 0 first, as (rows, columns) views of the host copy."""
        packed = self.host_array(ctx)
        return [packed[o:o + h * w].reshape(h, w)
                for o, (h, w) in zip(self.level_offsets, self.level_shapes)]

    def value(self, ctx: "RunContext"):
        """The host value a graph output holds: an array, or a list of levels for a chain."""
        return self.level_arrays(ctx) if self.is_mip else self.host_array(ctx)

    def release(self) -> None:
        if self.buf is not None:
            self.buf.release()
            self.buf = None


@dataclass
class RunContext:
    """What a stage sees while it runs: the device, the camera, its seed, a launcher."""
    device: Device
    view: View | None = None
    scene: Any = None
    base_seed: int = 0
    node: str = ""
    progress: bool = False
    events: list = field(default_factory=list)
    transfer_events: list = field(default_factory=list)
    notes: dict = field(default_factory=dict)
    # frames (`--frames`): this frame's index, and the world-to-view matrices (4x4 float64)
    # of this frame's and the previous frame's camera (None: a first or single frame)
    frame: int = 0
    view_matrix: Any = None
    previous_view_matrix: Any = None
    # state kept across frames by stages that declare `Stage.state`: {node: {name: Image}}
    states: dict = field(default_factory=dict)

    def previous_state(self) -> dict | None:
        """What this node kept at the previous frame (`keep_state`), or None (first frame)."""
        return self.states.get(self.node)

    def keep_state(self, images: dict) -> None:
        """Keep `images` ({name: Image}, the names of the stage's `state`) for the next
        frame, releasing what the node kept before (an image kept again is not released)."""
        old = self.states.get(self.node) or {}
        for name, img in old.items():
            if img is not None and all(img is not new for new in images.values()):
                img.release()
        self.states[self.node] = dict(images)

    def note(self, items: dict) -> None:
        """Record per-device choices (a strategy and why) in this node's report.json entry."""
        self.notes.update(items)

    def seed_for(self, params) -> int:
        """The node's own `seed` parameter, else one derived from the run's seed and name."""
        own = getattr(params, "seed", None)
        if own is not None:
            return int(own)
        return zlib.crc32(f"{self.base_seed}:{self.node}".encode()) & 0x7FFFFFFF

    def launch(self, kernel, global_size, local_size, *args):
        if local_size is not None:
            self.device.check_work_group(kernel, local_size)
        event = kernel(self.device.queue, global_size, local_size, *args)
        self.events.append(event)
        return event

    def launch_image(self, kernel, width: int, height: int, *args):
        return self.launch(kernel, global_2d(width, height), LOCAL_2D, *args)

    def record_transfer(self, event) -> None:
        if event is not None:
            self.transfer_events.append(event)

    def alloc(self, shape) -> Image:
        img = Image(shape)
        self.device.check_memory(img.nbytes, f"a {'x'.join(map(str, shape))} image")
        img.buf = self.device.empty(img.nbytes)
        return img

    def alloc_mip(self, height: int, width: int, levels: int) -> Image:
        """An uninitialised MIP chain of `levels` levels (fewer if 1 x 1 comes first)."""
        count = len(mip_shapes(height, width, levels))
        img = Image((height, width), levels=count)
        self.device.check_memory(img.nbytes, f"a {width}x{height} MIP chain of {count} levels")
        img.buf = self.device.empty(img.nbytes)
        return img

    def require_view(self) -> View:
        if self.view is None:
            raise RuntimeError(f"node {self.node!r} needs a camera, but no G-buffer stage ran")
        return self.view


class Stage:
    """One node kind of a graph. Besides its name, ports, `Params` and `run`, a stage declares:

    `kernel_package`: the importable package whose folder holds the stage's `.cl` files as
        package data (a plugin sets it to its own package, e.g. `"clao_ao_example"`). While
        the stage runs, `ctx.device.kernel(file, ...)` looks `file` up there first and then
        in clao's `kernels/`, and both folders are include paths, so a plugin's kernel can
        `#include "common.h"`. None (clao's own stages): clao's `kernels/` only.
    `open_plane_tolerance`: what the hard-case suite (`tests/hardcases.py`) allows on an open
        plane, where nothing occludes: the mean of 1 − AO over the plane's pixels must be at
        most this. 0 (the default: SSAO, the ray-traced references) means every pixel is
        exactly 1; the slice and obscurance methods (HBAO, GTAO, VBAO, SAO) declare 0.02 (a
        flat floor's mean AO within 0.02 of 1), because their horizon quantisation (a few
        directions and steps over the depth buffer) is not exact at every pixel.
    `open_plane_params`: parameter values under which that promise holds at grazing
        incidence (e.g. SSAO's `{"depth_test": "plane"}`); {} means the defaults.
    """
    name: ClassVar[str] = ""
    inputs: ClassVar[dict[str, Port]] = {}
    outputs: ClassVar[dict[str, Port]] = {}
    Params: ClassVar[type[StageParams]] = StageParams
    on_host: ClassVar[bool] = False      # host stages report device_ms = None
    needs_scene: ClassVar[bool] = False  # traces the scene's geometry (not a loaded G-buffer)
    doc: ClassVar[str] = ""
    kernel_package: ClassVar[str | None] = None
    open_plane_tolerance: ClassVar[float] = 0.0
    open_plane_params: ClassVar[dict[str, Any]] = {}
    # What the stage keeps from one frame to the next ({name: Port}, e.g. a temporal
    # filter's history); the plan lists it and counts its memory, the frame runner hands it
    # back through `RunContext.previous_state` / `keep_state`. {}: the stage is stateless.
    state: ClassVar[dict[str, Port]] = {}

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        run = cls.__dict__.get("run")
        if run is not None and not getattr(run, "_clao_kernel_scoped", False):
            # however a stage is called (graph runner, run_stage, a stage running another),
            # its inputs are checked first (`check_stage_inputs`: one error for every
            # stage), and it sees its own kernel folders and no other stage's
            @functools.wraps(run)
            def scoped_run(self, ctx, inputs, params, *args, **kw):
                from .checks import check_stage_inputs
                check_stage_inputs(type(self), inputs, params, node=ctx.node)
                with using_kernel_dirs(type(self).kernel_dirs()):
                    return run(self, ctx, inputs, params, *args, **kw)
            scoped_run._clao_kernel_scoped = True
            cls.run = scoped_run

    # Memory beyond the output images, per pixel, for the memory check before a run:
    # device buffers the stage allocates and releases itself, and host arrays it builds.
    scratch_bytes_per_pixel: ClassVar[int] = 0
    host_bytes_per_pixel: ClassVar[int] = 0

    @classmethod
    def family(cls) -> str:
        return cls.name.split(".", 1)[0]

    @classmethod
    def kernel_dirs(cls) -> tuple:
        """The stage's own kernel folders, searched before clao's `kernels/`."""
        return (package_dir(cls.kernel_package),) if cls.kernel_package else ()

    @classmethod
    def scratch_bytes(cls, params, width: int, height: int) -> int:
        """Device scratch of one run at W x H (override where it depends on params)."""
        return cls.scratch_bytes_per_pixel * width * height

    @classmethod
    def host_bytes(cls, params, width: int, height: int) -> int:
        """Host memory of one run at W x H beyond its outputs."""
        return cls.host_bytes_per_pixel * width * height

    @classmethod
    def prepare(cls, params, source):
        """Check the files the parameters name and resolve their paths, before a device is
        chosen; return the parameters to run with (raise `UserError` naming the place
        `source.where(param)` gives: a `clao.graph.plan.ParamSource`)."""
        return params

    @classmethod
    def required_inputs(cls, params) -> dict[str, str]:
        """The optional inputs that these parameters make necessary, each with the
        parameter that needs it: `{port: param}` (`ao.gtao` with `multibounce: true` needs
        `albedo`). Checked when a graph is validated and planned, and before every run."""
        return {}

    @classmethod
    def produced_size(cls, params) -> tuple[int, int] | None:
        """(W, H) of the images this stage makes when it does not follow the scene's camera
        (a G-buffer read from a file); None otherwise. Called after `prepare`."""
        return None

    def run(self, ctx: RunContext, inputs: dict[str, Image], params) -> dict[str, Image]:
        raise NotImplementedError


def run_stage(stage_name: str, inputs: dict[str, np.ndarray], view: View | None,
              device: Device | str | None = None, *, scene=None, base_seed: int = 0,
              node: str | None = None, params=None, **param_values) -> dict:
    """Run one stage on numpy arrays, without a graph: `{port: array}` in, `{port: array}`
    out, plus `_device_ms` and `_host_ms`. A "mip" port takes and gives a list of levels.

    Parameters come as keywords (`samples=16`, `seed=3`: a node's own seed) or as a ready
    `params` model. `base_seed` and `node` are what a graph run would derive a seed from
    when the stage has no `seed` of its own. Lets every stage be called from Python
    directly (tests, notebooks, sweeps).
    """
    from ..device import get_device
    from . import get_stage

    from .checks import check_stage_inputs
    cls = get_stage(stage_name)
    model = params if params is not None else cls.Params(**param_values)
    check_stage_inputs(cls, inputs, model, view=view)
    dev = get_device(device)
    ctx = RunContext(device=dev, view=view, scene=scene, base_seed=base_seed,
                     node=node or stage_name.split(".")[-1])
    images = {k: Image.from_value(v) for k, v in inputs.items() if v is not None}
    t0 = time.perf_counter()
    out = cls().run(ctx, images, model)
    result = {k: v.value(ctx) for k, v in out.items() if v is not None}
    dev.queue.finish()
    result["_device_ms"] = sum(event_ms(e) for e in ctx.events)
    result["_host_ms"] = (time.perf_counter() - t0) * 1e3
    for img in list(images.values()) + list(out.values()):
        if img is not None:
            img.release()
    return result
