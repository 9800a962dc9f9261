"""The one check of what a stage is given, before it runs (`run_stage`, the graph runner and
any direct call of `Stage.run`): the inputs' names, those its ports and its parameters
need, and their shapes against the ports, as user errors that say which port and shape."""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .stage import Stage
    from .view import View

KIND_SHAPES = {"scalar": "H x W", "vec2": "H x W x 2", "vec3": "H x W x 3",
               "mip": "a MIP chain over H x W"}
VEC_CHANNELS = {"vec2": 2, "vec3": 3}


def needed_inputs(cls: type[Stage], params) -> dict[str, str | None]:
    """Every input the stage needs with these parameters: {port: None for a required port,
    else the parameter that needs the optional one}."""
    need: dict[str, str | None] = {p: None for p, s in cls.inputs.items() if not s.optional}
    if params is not None:
        need.update(cls.required_inputs(params))
    return need


def drop_hint(params, param: str) -> str:
    """How to stop a parameter needing its input: turn a switch off, or change the value."""
    return f"turn {param} off" if isinstance(getattr(params, param, None), bool) \
        else f"change {param}"


def _shape(value) -> tuple[tuple[int, ...], bool]:
    """(shape, is a MIP chain) of an `Image`, an array, or a list of MIP levels."""
    if hasattr(value, "is_mip"):
        return tuple(value.shape), bool(value.is_mip)
    if isinstance(value, (list, tuple)):
        return (np.shape(value[0]) if len(value) else ()), True
    return np.shape(value), False


def check_stage_inputs(cls: type[Stage], inputs: dict[str, Any], params,
                       view: View | None = None, node: str = "") -> None:
    """The values given to a stage fit it: known port names; every required port and every
    optional one its parameters need; H x W for scalars, H x W x 3 for vectors, a chain
    over H x W for MIP ports; one H x W for all (the view's, if given)."""
    from ..errors import InputShapeError, MissingInputError, UserError
    from ..yamlio import did_you_mean
    who = f"stage {cls.name}" + (f" (node {node!r})" if node else "")
    for port in inputs:
        if port not in cls.inputs:
            raise UserError(f"{who} has no input {port!r}",
                            fix=did_you_mean(port, cls.inputs) or
                            f"inputs: {', '.join(cls.inputs) or 'none'}")
    for port, param in needed_inputs(cls, params).items():
        if inputs.get(port) is None:
            raise MissingInputError(
                f"{who} needs input {port!r}" + (f" for {param}" if param else ""),
                fix=f"pass {port}, or {drop_hint(params, param)}" if param else
                f"pass every required input: {', '.join(needed_inputs(cls, None))}")
    sizes = {"": (view.height, view.width)} if view is not None else {}
    sizes_of = {"": "the view"} if view is not None else {}
    for port, value in inputs.items():
        if value is None:
            continue
        kind = cls.inputs[port].kind
        shape, is_mip = _shape(value)
        ok = (is_mip == (kind == "mip") and len(shape) == (3 if kind in VEC_CHANNELS else 2)
              and (kind not in VEC_CHANNELS or shape[2] == VEC_CHANNELS[kind]))
        if not ok:
            got = f"a MIP chain over {shape}" if is_mip else f"shape {shape}"
            raise InputShapeError(f"{who}: input {port!r} is {got}, expected "
                                  f"{KIND_SHAPES[kind]}",
                                  fix=f"give {port} as {KIND_SHAPES[kind]}")
        group = cls.inputs[port].resolution
        size = sizes.get(group)
        if size is None:
            sizes[group], sizes_of[group] = tuple(shape[:2]), f"input {port!r}"
        elif tuple(shape[:2]) != size:
            raise InputShapeError(
                f"{who}: input {port!r} is {shape[1]}x{shape[0]} (W x H), but "
                f"{sizes_of[group]} is {size[1]}x{size[0]}",
                fix="give every input, and the view, the same width and height" if not group
                else f"give the {group}-resolution inputs "
                     f"({', '.join(p for p, q in cls.inputs.items() if q.resolution == group)})"
                     " one width and height")
