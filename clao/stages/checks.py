"""Checks on what a caller gives a stage directly (`run_stage`): the arrays' names and
shapes against the stage's ports, as user errors that say which port and what shape."""
from __future__ import annotations

import numpy as np

from .base import Stage, View


def check_stage_inputs(cls: type[Stage], inputs: dict[str, np.ndarray],
                       view: View | None) -> None:
    """The arrays given to a stage match its ports: known names, every required port,
    H x W for scalars and H x W x 3 for vectors, one H x W for all (the view's if given)."""
    from ..errors import InputShapeError, UserError
    from ..yamlio import did_you_mean
    for port in inputs:
        if port not in cls.inputs:
            raise UserError(f"stage {cls.name} has no input {port!r}",
                            fix=did_you_mean(port, cls.inputs) or
                            f"inputs: {', '.join(cls.inputs) or 'none'}")
    missing = [p for p, spec in cls.inputs.items()
               if not spec.optional and inputs.get(p) is None]
    if missing:
        raise UserError(f"stage {cls.name} needs input {', '.join(map(repr, missing))}",
                        fix=f"pass every required input: "
                            f"{', '.join(p for p, s in cls.inputs.items() if not s.optional)}")
    size = (view.height, view.width) if view is not None else None
    for port, array in inputs.items():
        if array is None:
            continue
        kind = cls.inputs[port].kind
        if kind not in ("scalar", "vec3"):
            continue                      # a stage's own kind of port: its own checks
        shape = np.shape(array)
        want = "H x W x 3" if kind == "vec3" else "H x W"
        ok = len(shape) == 3 and shape[2] == 3 if kind == "vec3" else len(shape) == 2
        if not ok:
            raise InputShapeError(f"stage {cls.name}: input {port!r} has shape {shape}, "
                                  f"expected {want}", fix=f"give {port} as a {want} array")
        if size is None:
            size = tuple(shape[:2])
        elif tuple(shape[:2]) != size:
            raise InputShapeError(
                f"stage {cls.name}: input {port!r} is {shape[1]}x{shape[0]} (W x H), the "
                f"{'view' if view is not None else 'other inputs'} {size[1]}x{size[0]}",
                fix="give every input, and the view, the same width and height")
