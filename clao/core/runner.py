"""Run one stage class on numpy arrays, without a graph (tests, notebooks, a stage's
convenience function). The registry's `clao.stages.run_stage` takes a stage's name."""
from __future__ import annotations

import time

import numpy as np

from ..device import Device, event_ms
from .checks import check_stage_inputs
from .context import RunContext
from .image import Image
from .schedule import split_schedule
from .view import View


def run_stage_class(cls, inputs: dict[str, np.ndarray], view: View | None,
                    device: Device | str | None = None, *, scene=None, base_seed: int = 0,
                    node: str | None = None, params=None, schedule: dict | None = None,
                    **param_values) -> dict:
    """Run one stage on numpy arrays, without a graph: `{port: array}` in, `{port: array}`
    out, plus `_device_ms` and `_host_ms`. A "mip" port takes and gives a list of levels.

    Parameters come as keywords (`samples=16`, `seed=3`: a node's own seed) or as a ready
    `params` model. `base_seed` and `node` are what a graph run would derive a seed from
    when the stage has no `seed` of its own. Schedule knobs (`pixels_per_item=1`,
    `local="8x8"`, ...; `clao.core.schedule`) may come among the keywords or as `schedule`;
    the schedule used is returned as `_schedule`. Lets every stage be called from Python
    directly (tests, notebooks, sweeps).
    """
    from ..device import get_device
    values, forced = split_schedule(cls, param_values)
    model = params if params is not None else cls.Params(**values)
    if forced or schedule:
        model = model.with_schedule({**forced, **(schedule or {})})
    check_stage_inputs(cls, inputs, model, view=view)
    dev = get_device(device)
    ctx = RunContext(device=dev, view=view, scene=scene, base_seed=base_seed,
                     node=node or cls.name.split(".")[-1])
    images = {k: Image.from_value(v) for k, v in inputs.items() if v is not None}
    ctx.use_schedule(cls, model)
    t0 = time.perf_counter()
    out = cls().run(ctx, images, model)
    result = {k: v.value(ctx) for k, v in out.items() if v is not None}
    dev.queue.finish()
    result["_device_ms"] = sum(event_ms(e) for e in ctx.events)
    result["_host_ms"] = (time.perf_counter() - t0) * 1e3
    shape = next((img.shape for img in images.values()), None) or \
        ((view.height, view.width) if view is not None else None)
    result["_schedule"] = ctx.schedule.report(*(shape[1::-1] if shape else (None, None)))
    for img in list(images.values()) + list(out.values()):
        if img is not None:
            img.release()
    return result
