"""`Stage`: one node kind of a graph: declared ports, a parameter model, and a `run`
that enqueues work through its `RunContext`."""
from __future__ import annotations

import functools
from typing import Any, ClassVar

from ..resources import package_dir, using_kernel_dirs
from .checks import check_stage_inputs
from .context import RunContext
from .image import Image
from .params import StageParams
from .ports import Port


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
        exactly 1; the slice and obscurance methods declare what float32 rounding and their
        resampling leave (HBAO, GTAO, VBAO 2e-3: gtao_half's upsampling; SAO 1e-4).
    `open_plane_params`: parameter values under which that promise holds at grazing
        incidence (e.g. `{"depth_test": "plane"}` for a depth test); {} means the defaults.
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
    # the schedule knobs (`clao.core.schedule.KNOBS`) that apply to this stage's kernels;
    # each may be forced as a node parameter of the same name
    schedule_knobs: ClassVar[tuple[str, ...]] = ("local",)
    # pixels per work-item (knob `pixels_per_item`) on SIMD devices whose compiler vectorises
    # one-pixel work-items across work-items itself (`schedule.implicit_vectoriser`), where
    # that differs from the other SIMD devices' 8; None: 8 there too
    pixels_per_item_implicit: ClassVar[int | None] = None
    # the slice taps' reads on SIMT GPUs (knob `taps`: "planar" or "packed"), as measured
    simt_taps: ClassVar[str] = "planar"

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        run = cls.__dict__.get("run")
        if run is not None and not getattr(run, "_clao_kernel_scoped", False):
            # however a stage is called (graph runner, run_stage, a stage running another),
            # its inputs are checked first (`check_stage_inputs`: one error for every
            # stage), and it sees its own kernel folders and no other stage's
            @functools.wraps(run)
            def scoped_run(self, ctx, inputs, params, *args, **kw):
                check_stage_inputs(type(self), inputs, params, node=ctx.node)
                if ctx.schedule_owner is not type(self):   # not chosen for this stage
                    saved = ctx.schedule, ctx.schedule_owner
                    ctx.use_schedule(type(self), params)
                    try:
                        with using_kernel_dirs(type(self).kernel_dirs()):
                            return run(self, ctx, inputs, params, *args, **kw)
                    finally:
                        ctx.schedule, ctx.schedule_owner = saved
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
    def loop_trips(cls, params) -> dict[str, int]:
        """{loop: trip count} of the kernel loops whose counts the `loops` knob compiles in
        or passes at run time (`ao.gtao`: slices and steps)."""
        return {}

    @classmethod
    def work(cls, params, width: int, height: int, scene=None, inputs=None):
        """What one run at width x height asks of the device (`clao.core.work.Work`: bytes
        streamed, taps and their bytes, FLOPs), from the parameters (and, where the work
        depends on them, the scene (Blinn-Phong's lights) and the set of input ports the
        node connects (`inputs`; None: all of them; SAO rebuilds normals from depth without
        one); the formula is stated beside the kernel, in its file's header comment.
        None: not stated (host stages, plugins that do not say); `clao bench` then prints
        no bound."""
        return None

    @classmethod
    def produced_size(cls, params) -> tuple[int, int] | None:
        """(W, H) of the images this stage makes when it does not follow the scene's camera
        (a G-buffer read from a file); None otherwise. Called after `prepare`."""
        return None

    def run(self, ctx: RunContext, inputs: dict[str, Image], params) -> dict[str, Image]:
        raise NotImplementedError
