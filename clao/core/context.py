"""`RunContext`: what a stage sees while it runs (device, camera, seed, schedule, launcher)."""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field, replace
from typing import Any

from ..device import Device
from .image import Image
from .ports import mip_shapes
from .schedule import Schedule
from .view import View


@dataclass
class RunContext:
    """What a stage sees while it runs: the device, the camera, its seed, its schedule (the
    runner sets it before `run`: `choose_schedule`), a launcher that follows the schedule.
    `forced_schedule` is a run-wide forcing of schedule knobs (bench's `--schedule`).
    A stage called with a context whose schedule was chosen for another (a test, a stage
    running another) chooses its own for the call (`Stage.run`'s wrapper)."""
    device: Device
    view: View | None = None
    scene: Any = None
    base_seed: int = 0
    node: str = ""
    progress: bool = False
    events: list = field(default_factory=list)
    transfer_events: list = field(default_factory=list)
    schedule: Schedule = field(default_factory=Schedule)
    schedule_owner: Any = None       # the stage class `schedule` was chosen for
    forced_schedule: dict = field(default_factory=dict)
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

    def use_schedule(self, stage_cls, params) -> Schedule:
        """Choose and set the schedule of `stage_cls` with `params` on this device."""
        from .schedule import choose_schedule
        forced = {**self.forced_schedule, **params.forced_schedule()} \
            if hasattr(params, "forced_schedule") else dict(self.forced_schedule)
        self.schedule = choose_schedule(stage_cls, params, self.device, forced)
        self.schedule_owner = stage_cls
        return self.schedule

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

    def launch_image(self, kernel, width: int, height: int, *args, one_pixel: bool = False):
        """Launch over a width x height image as the schedule says (work-group shape,
        pixels per work-item, padded grid). `one_pixel`: the kernel is written one pixel a
        work-item (a helper pass of a stage whose own kernels run in lanes), so the grid
        has a work-item a pixel whatever the schedule's pixels_per_item."""
        sched = replace(self.schedule, pixels_per_item=None) if one_pixel else self.schedule
        grid, _ = sched.grid(width, height)
        return self.launch(kernel, grid, self.schedule.local, *args)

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
