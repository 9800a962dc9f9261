"""The stage registry: `get_stage("family.name")`, `stage_names()`, `has_stage(name)`.

clao's own stages are the `@register` classes of the modules of `clao/stages/`. Their
names come from `index.builtin_index`, which reads the modules' source without importing
them, so listing every name imports no stage module, and `get_stage` imports only the
module of the stage asked for: a command pays for the stages its graph uses, not for
numba or Embree. A new module needs no list to edit and no reinstall of an editable
checkout.

Other packages' stages come through the `clao.stages` entry-point group. A package
declares one, e.g. in its `pyproject.toml`:

    [project.entry-points."clao.stages"]
    crease = "clao_ao_example"

The value may be a module (importing it runs its `@register` decorators), a `Stage`
subclass, or a callable loader that returns stage classes (or registers them itself).
An entry point of clao's own (the metadata of an older install) is ignored.

Plugins load once, on the registry's first use, and all or nothing: a plugin that fails
to import, or that registers a name already taken (a built-in's included), raises
`PluginError` (exit 3: the installed environment is broken, not the user's input) naming
the plugin, and no plugin stage is registered; later look-ups raise the same error.
"""
from __future__ import annotations

import importlib
import pkgutil
import types
from importlib.metadata import EntryPoint, entry_points
from ..errors import EnvironmentProblem, InternalError
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import (ROLE_AO_RADIUS, ROLE_LENGTH, ROLE_SEED, StageParams, param,
                           param_roles, params_with_role, tuning_space)
from ..core.ports import FAMILIES, Port, mip_shapes
from ..core.runner import run_stage_class
from ..core.stage import Stage
from ..core.view import View
from ..core.work import Work, per_pixel_work
from .index import BuiltinStage, builtin_index

GROUP = "clao.stages"
_NOT_STAGE_MODULES = {"base"}         # modules of a package that `load_package` skips


class PluginError(EnvironmentProblem):
    """A stage plugin failed to load or clashes with another (exit 3)."""


_REGISTRY: dict[str, type[Stage]] = {}           # resolved: imported built-ins, plugins
_OWNER: dict[str, str] = {}                       # stage name -> who registered it
_BY_MODULE: dict[str, list[type[Stage]]] = {}     # every @register ever, by defining module
_DIRECT: list[type[Stage]] = []                   # registered outside any plugin load
_collecting: list[type[Stage]] | None = None      # a plugin load in progress collects here
_LOADED = False
_LOAD_ERROR: PluginError | None = None
_INDEX: dict[str, BuiltinStage] | None = None


def _builtins() -> dict[str, BuiltinStage]:
    global _INDEX
    if _INDEX is None:
        _INDEX = builtin_index()
    return _INDEX


def _check_name(cls: type[Stage]) -> None:
    family = cls.name.split(".", 1)[0]
    if "." not in cls.name or family not in FAMILIES:
        raise ValueError(f"stage name {cls.name!r} ({cls.__module__}.{cls.__qualname__}) "
                         f"must be family.name, family one of {', '.join(FAMILIES)}")


def register(cls: type[Stage]) -> type[Stage]:
    """Class decorator: make `cls` a stage, found by `cls.name`."""
    _check_name(cls)
    _BY_MODULE.setdefault(cls.__module__, [])
    if cls not in _BY_MODULE[cls.__module__]:
        _BY_MODULE[cls.__module__].append(cls)
    if _collecting is not None:
        _collecting.append(cls)
    elif _LOADED:
        _add(_REGISTRY, _OWNER, cls, f"{cls.__module__}")
    else:
        _DIRECT.append(cls)
    return cls


def _label(cls: type[Stage]) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _add(registry: dict, owners: dict, cls: type[Stage], owner: str) -> None:
    """Register a stage class; those the index names are clao's own, found through it
    (a plugin may import their modules, or pass their classes on)."""
    builtin = _builtins().get(cls.name)
    if builtin is not None and builtin.label == _label(cls):
        return
    if builtin is not None:
        raise PluginError(
            f"stage {cls.name!r} is registered twice: by clao ({builtin.label}) "
            f"and by {owner} ({_label(cls)})",
            fix="uninstall the package that registers it, or rename its stage")
    old = registry.get(cls.name)
    if old is cls:
        return
    if old is not None:
        raise PluginError(
            f"stage {cls.name!r} is registered twice: by {owners[cls.name]} ({_label(old)}) "
            f"and by {owner} ({_label(cls)})",
            fix="uninstall one of the two packages, or rename one stage")
    registry[cls.name] = cls
    owners[cls.name] = owner


def _import_builtin(name: str) -> type[Stage]:
    """The class of built-in stage `name`, importing its module (once)."""
    where = _builtins()[name]
    try:
        importlib.import_module(where.module)
    except ImportError as exc:
        detail = " ".join(str(exc).split()) or "(no message)"
        raise EnvironmentProblem(f"stage {name!r} ({where.module}) failed to import: "
                                 f"{exc.__class__.__name__}: {detail}",
                                 fix="reinstall clao with its dependencies "
                                     "(`pip install --force-reinstall clao`)") from exc
    for cls in _BY_MODULE.get(where.module, ()):
        if cls.name == name:
            return cls
    raise InternalError(f"{where.label} did not register stage {name!r} when imported",
                        file=where.file, line=where.line,
                        fix="decorate it with @register and set its `name` only in its body")


def stage_modules(package) -> list[str]:
    """Every stage module of a package (its non-private modules and subpackages)."""
    return [f"{package.__name__}.{m.name}" for m in pkgutil.iter_modules(package.__path__)
            if not m.name.startswith("_") and m.name not in _NOT_STAGE_MODULES]


def load_package(package_name: str) -> list[type[Stage]]:
    """Import every module of a package; the stages they define with `@register`. A
    plugin's loader may use it for a package of stage modules."""
    package = importlib.import_module(package_name)
    found: list[type[Stage]] = []
    for name in stage_modules(package):
        importlib.import_module(name)
        for module, classes in list(_BY_MODULE.items()):
            if module == name or module.startswith(name + "."):    # a stage subpackage
                found.extend(c for c in classes if c not in found)
    return found


def load_builtins() -> list[type[Stage]]:
    """Every one of clao's own stages, each module imported (once), sorted by name."""
    return [_import_builtin(name) for name in sorted(_builtins())]


def _entry_points() -> list[EntryPoint]:
    """The group's entry points of other packages, each value once."""
    eps, seen = [], set()
    for ep in sorted(entry_points(group=GROUP), key=lambda e: (_dist_name(e), e.name)):
        if ep.value not in seen and not _is_clao_own(ep):
            seen.add(ep.value)
            eps.append(ep)
    return eps


def _is_clao_own(ep: EntryPoint) -> bool:
    # clao declares no entry point for its own stages (the index finds them); one in the
    # metadata is an older install's, whose loader would import every stage module
    return _dist_name(ep) == "clao" or ep.module.split(".")[0] == "clao"


def _dist_name(ep: EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return (dist.name if dist is not None else "") or ""


def _plugin_label(ep: EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    source = f", from {dist.name} {dist.version}" if dist is not None else ""
    return f"plugin {ep.name!r} ({GROUP} entry point {ep.value}{source})"


def _classes_of(value, module_prefix: str, collected: list) -> list[type[Stage]]:
    """The stages a loaded entry point brought: registered while it loaded, defined in its
    module tree with @register, or given back by it."""
    found = list(collected)
    for module, classes in list(_BY_MODULE.items()):
        if module == module_prefix or module.startswith(module_prefix + "."):
            found.extend(classes)
    if isinstance(value, type):
        if not issubclass(value, Stage):
            raise TypeError(f"{value!r} is not a clao Stage subclass")
        found.append(value)
    elif callable(value) and not isinstance(value, types.ModuleType):
        returned = value()
        if returned is not None:
            returned = list(returned)
            for cls in returned:
                if not (isinstance(cls, type) and issubclass(cls, Stage)):
                    raise TypeError(f"its loader returned {cls!r}, not a Stage subclass")
                _check_name(cls)
            found.extend(returned)
    unique: list[type[Stage]] = []
    for cls in found:
        if cls not in unique:
            unique.append(cls)
    return unique


def _load_plugin(ep: EntryPoint) -> list[type[Stage]]:
    """The plugin's stage classes."""
    global _collecting
    collected: list[type[Stage]] = []
    _collecting = collected
    try:
        try:
            value = ep.load()
        except Exception as exc:
            raise _plugin_failed(ep, exc) from exc
        try:
            return _classes_of(value, ep.module, collected)
        except PluginError:
            raise
        except Exception as exc:
            raise _plugin_failed(ep, exc) from exc
    finally:
        _collecting = None


def _plugin_failed(ep: EntryPoint, exc: BaseException) -> PluginError:
    detail = " ".join(str(exc).split()) or "(no message)"
    package = _dist_name(ep) or "<the package that provides it>"
    return PluginError(f"{_plugin_label(ep)} failed to load: {exc.__class__.__name__}: "
                       f"{detail}", fix=f"fix or reinstall {package}, or uninstall it "
                       f"(`pip uninstall {package}`)")


def _load() -> None:
    """Read the built-in index and load every plugin, once; commit all plugins or none."""
    global _LOADED, _LOAD_ERROR
    if _LOADED:
        return
    if _LOAD_ERROR is not None:
        raise _LOAD_ERROR
    _builtins()
    staged: dict[str, type[Stage]] = {}
    owners: dict[str, str] = {}
    try:
        for ep in _entry_points():
            for cls in _load_plugin(ep):
                _add(staged, owners, cls, _plugin_label(ep))
        for cls in _DIRECT:
            _add(staged, owners, cls, cls.__module__)
    except PluginError as exc:
        _LOAD_ERROR = exc
        raise
    _REGISTRY.update(staged)
    _OWNER.update(owners)
    _LOADED = True


def stage_names() -> list[str]:
    """Every stage's name, clao's and plugins'; imports no built-in stage module."""
    _load()
    return sorted(set(_builtins()) | set(_REGISTRY))


def get_stage(name: str) -> type[Stage]:
    _load()
    cls = _REGISTRY.get(name)
    if cls is not None:
        return cls
    if name in _builtins():
        cls = _REGISTRY[name] = _import_builtin(name)
        _OWNER[name] = "clao"
        return cls
    from ..errors import UnknownStageError
    from ..yamlio import did_you_mean
    names = stage_names()
    raise UnknownStageError(f"no stage named {name!r}",
                            fix=did_you_mean(name, names) or f"stages: {', '.join(names)}")


def has_stage(name: str) -> bool:
    _load()
    return name in _builtins() or name in _REGISTRY


def stages_of_family(family: str) -> list[type[Stage]]:
    """Every stage of a family (`ao`, `filter`, ...), sorted by name; imports those."""
    return [get_stage(n) for n in stage_names() if n.split(".", 1)[0] == family]


def run_stage(stage_name: str, inputs: dict, view: View | None, device=None, **kw) -> dict:
    """Run the stage named `stage_name` on numpy arrays, without a graph: `{port: array}` in,
    `{port: array}` out, plus `_device_ms` and `_host_ms` (`clao.core.runner.run_stage_class`
    says what the keywords are)."""
    return run_stage_class(get_stage(stage_name), inputs, view, device, **kw)


def stage_owner(name: str) -> str:
    """Who registered a stage: `clao`, or the plugin's entry point."""
    _load()
    return "clao" if name in _builtins() else _OWNER[name]


__all__ = ["Image", "Port", "RunContext", "Stage", "StageParams", "View", "register", "param",
           "ROLE_AO_RADIUS", "ROLE_LENGTH", "ROLE_SEED", "param_roles", "params_with_role",
           "tuning_space", "mip_shapes", "FAMILIES", "Work", "per_pixel_work",
           "get_stage", "stage_names", "has_stage", "stages_of_family", "stage_owner",
           "run_stage", "load_builtins", "load_package", "PluginError"]
