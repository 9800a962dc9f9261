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


@dataclass(frozen=True)
class Port:
    kind: str = "scalar"          # "scalar" (H x W) or "vec3" (H x W x 3)
    optional: bool = False
    doc: str = ""
    encoding: str = ""            # PNG: "unit" (grey, [0,1]), "color" (sRGB), "normal", "range"

    @property
    def png_encoding(self) -> str:
        return self.encoding or ("color" if self.kind == "vec3" else "unit")

    @property
    def channels(self) -> int:
        return 3 if self.kind == "vec3" else 1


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
    """An H x W (x 3) float32 image on the host, the device, or both."""

    def __init__(self, shape, host: np.ndarray | None = None, buf=None):
        self.shape = tuple(int(s) for s in shape)
        self.host = host
        self.buf = buf

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape)) * 4

    @classmethod
    def from_host(cls, array: np.ndarray) -> "Image":
        a = np.ascontiguousarray(array, dtype=np.float32)
        return cls(a.shape, host=a)

    def device_buffer(self, ctx: "RunContext"):
        if self.buf is None:
            self.buf, event = ctx.device.upload(self.host)
            ctx.record_transfer(event)
        return self.buf

    def host_array(self, ctx: "RunContext") -> np.ndarray:
        if self.host is None:
            self.host, event = ctx.device.download(self.buf, self.shape)
            ctx.record_transfer(event)
        return self.host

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
        exactly 1; slice-based methods (HBAO, GTAO, VBAO) declare 0.02, the issue's flat-floor
        tolerance, because their horizon quantisation is not exact.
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

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        run = cls.__dict__.get("run")
        if run is not None and not getattr(run, "_clao_kernel_scoped", False):
            # every run sees its own stage's kernel folders, however it is called (graph
            # runner, run_stage, a stage running another), and no stage sees another's
            @functools.wraps(run)
            def scoped_run(self, *args, **kw):
                with using_kernel_dirs(type(self).kernel_dirs()):
                    return run(self, *args, **kw)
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
    out, plus `_device_ms` and `_host_ms`.

    Parameters come as keywords (`samples=16`, `seed=3`: a node's own seed) or as a ready
    `params` model. `base_seed` and `node` are what a graph run would derive a seed from
    when the stage has no `seed` of its own. Lets every stage be called from Python
    directly (tests, notebooks, sweeps).
    """
    from ..device import get_device
    from . import get_stage

    from .checks import check_stage_inputs
    cls = get_stage(stage_name)
    check_stage_inputs(cls, inputs, view)
    dev = get_device(device)
    ctx = RunContext(device=dev, view=view, scene=scene, base_seed=base_seed,
                     node=node or stage_name.split(".")[-1])
    model = params if params is not None else cls.Params(**param_values)
    images = {k: Image.from_host(v) for k, v in inputs.items() if v is not None}
    t0 = time.perf_counter()
    out = cls().run(ctx, images, model)
    result = {k: v.host_array(ctx) for k, v in out.items() if v is not None}
    dev.queue.finish()
    result["_device_ms"] = sum(event_ms(e) for e in ctx.events)
    result["_host_ms"] = (time.perf_counter() - t0) * 1e3
    for img in list(images.values()) + list(out.values()):
        if img is not None:
            img.release()
    return result
