"""The stage registry. clao's stages and other packages' (entry-point group `clao.stages`)
register themselves with `@register`; `get_stage(name)` finds one by `family.name`."""
from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from .base import FAMILIES, Image, Port, RunContext, Stage, StageParams, View, run_stage

_REGISTRY: dict[str, type[Stage]] = {}
_LOADED = False

BUILTIN_MODULES = ("gbuffer_embree", "gbuffer_load", "gbuffer_raycast", "ssao", "hbao",
                   "gtao", "vbao", "sao", "rtao", "rtao_embree", "bilateral", "xegtao_denoise",
                   "hbao_blur", "depth_mip", "blinn_phong")


def register(cls: type[Stage]) -> type[Stage]:
    family = cls.name.split(".", 1)[0]
    if "." not in cls.name or family not in FAMILIES:
        raise ValueError(f"stage name {cls.name!r} must be family.name, family in {FAMILIES}")
    _REGISTRY[cls.name] = cls
    return cls


def _load() -> None:
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    for mod in BUILTIN_MODULES:
        try:
            importlib.import_module(f"{__name__}.{mod}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{mod}":
                raise
    for ep in entry_points(group="clao.stages"):
        obj = ep.load()
        if isinstance(obj, type) and issubclass(obj, Stage):
            register(obj)
        elif callable(obj):
            obj(register)


def stage_names() -> list[str]:
    _load()
    return sorted(_REGISTRY)


def get_stage(name: str) -> type[Stage]:
    _load()
    return _REGISTRY[name]


def has_stage(name: str) -> bool:
    _load()
    return name in _REGISTRY


__all__ = ["Image", "Port", "RunContext", "Stage", "StageParams", "View", "register",
           "get_stage", "stage_names", "has_stage", "run_stage"]
