"""Validate YAML data against pydantic models, turning the first error into one line that
names the file, the YAML line and the fix (with "did you mean" for unknown keys)."""
from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ValidationError

from .errors import UserError
from .yamlio import LDict, LList, did_you_mean


def line_at(data: Any, loc: tuple) -> int | None:
    """The YAML line of the value at `loc` (a pydantic error location) inside `data`."""
    line = getattr(data, "line", None)
    node = data
    for part in loc:
        if isinstance(node, LDict) and part in node:
            line = node.value_lines.get(part, node.key_line(part))
            if isinstance(node[part], (LDict, LList)):
                line = node.key_line(part)
            node = node[part]
        elif isinstance(node, LDict):
            return node.key_line(part) if part in node.key_lines else line
        elif isinstance(node, LList) and isinstance(part, int) and 0 <= part < len(node):
            line = node.item_line(part)
            node = node[part]
        else:
            break
    return line


def _fields_at(model: type[BaseModel], loc: tuple) -> list[str]:
    """Field names of the (sub)model that holds the last key of `loc`, for suggestions."""
    current: Any = model
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        fields = getattr(current, "model_fields", None)
        if not fields or part not in fields:
            return []
        ann = fields[part].annotation
        current = _inner_model(ann)
        if current is None:
            return []
    return list(getattr(current, "model_fields", {}) or [])


def _inner_model(ann):
    import typing
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in typing.get_args(ann):
        found = _inner_model(arg)
        if found is not None:
            return found
    return None


def describe_error(err: dict, model: type[BaseModel], what: str) -> tuple[str, str]:
    loc = tuple(err.get("loc", ()))
    dotted = ".".join(str(p) for p in loc) or what
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        key = loc[-1] if loc else "?"
        choices = _fields_at(model, loc)
        hint = did_you_mean(str(key), choices)
        allowed = ", ".join(choices)
        parent = ".".join(str(x) for x in loc[:-1])
        return (f"unknown key {key!r} in {parent or what}",
                hint or (f"allowed keys: {allowed}" if allowed else "remove it"))
    if kind == "missing":
        parent = ".".join(str(x) for x in loc[:-1]) or what
        return f"{dotted}: required but missing", f"add {loc[-1]!s} to {parent}"
    msg = err.get("msg", "invalid value")
    got = err.get("input")
    got_text = "" if isinstance(got, (dict, list)) else f" (got {got!r})"
    return f"{dotted}: {msg}{got_text}", f"change {dotted} in {what}"


def validate(model: type[BaseModel], data: Any, *, file: str, what: str,
             error_cls=UserError, loc_prefix: tuple = (), base_data: Any = None):
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        message, fix = describe_error(err, model, what)
        loc = loc_prefix + tuple(err.get("loc", ()))
        line = line_at(base_data if base_data is not None else data, loc)
        error = error_cls(message, file=file, line=line, fix=fix)
        error.loc = loc
        raise error from None
