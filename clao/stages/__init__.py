"""The stage registry: `get_stage("family.name")`, `stage_names()`, `has_stage(name)`.

Every stage, clao's own included, comes through one mechanism: the `clao.stages`
entry-point group. clao declares one entry point, `clao = "clao.stages:load_builtins"`,
whose loader imports every module of `clao/stages/` (found with `pkgutil`, so a new
built-in module needs no list to edit and no reinstall of an editable checkout). Another
package declares its own, e.g. in its `pyproject.toml`:

    [project.entry-points."clao.stages"]
    crease = "clao_ao_example"

The value may be a module (importing it runs its `@register` decorators), a `Stage`
subclass, or a callable loader that returns stage classes (or registers them itself).

Loading happens once, on first use, and is all or nothing: a plugin that fails to import,
or that registers a name already taken, raises `PluginError` (exit 3: the installed
environment is broken, not the user's input) naming the plugin, and the registry stays
empty rather than half-loaded; later look-ups raise the same error. If clao's own entry
point is missing from stale installation metadata, the built-ins are loaded directly, and
no module is ever imported twice (Python's module cache; a class is registered once).
"""
from __future__ import annotations

import importlib
import pkgutil
import types
from importlib.metadata import EntryPoint, entry_points
from ..errors import EnvironmentProblem
from .base import FAMILIES, Image, Port, RunContext, Stage, StageParams, View, run_stage

GROUP = "clao.stages"
BUILTIN_ENTRY_POINT = "clao.stages:load_builtins"
_NOT_STAGE_MODULES = {"base"}         # modules of clao/stages/ that define no stage


class PluginError(EnvironmentProblem):
    """A stage plugin failed to load or clashes with another (exit 3)."""


_REGISTRY: dict[str, type[Stage]] = {}
_OWNER: dict[str, str] = {}                       # stage name -> who registered it
_BY_MODULE: dict[str, list[type[Stage]]] = {}     # every @register ever, by defining module
_DIRECT: list[type[Stage]] = []                   # registered outside any plugin load
_collecting: list[type[Stage]] | None = None      # a plugin load in progress collects here
_LOADED = False
_LOAD_ERROR: PluginError | None = None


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


def stage_modules(package) -> list[str]:
    """Every stage module of a package (its non-private modules and subpackages)."""
    return [f"{package.__name__}.{m.name}" for m in pkgutil.iter_modules(package.__path__)
            if not m.name.startswith("_") and m.name not in _NOT_STAGE_MODULES]


def load_package(package_name: str) -> list[type[Stage]]:
    """Import every module of a package; the stages they define with `@register`."""
    package = importlib.import_module(package_name)
    found: list[type[Stage]] = []
    for name in stage_modules(package):
        importlib.import_module(name)
        for module, classes in list(_BY_MODULE.items()):
            if module == name or module.startswith(name + "."):    # a stage subpackage
                found.extend(c for c in classes if c not in found)
    return found


def load_builtins() -> list[type[Stage]]:
    """clao's own stages: every module of clao/stages/ (the `clao` entry point's loader)."""
    return load_package(__name__)


def _entry_points() -> list[EntryPoint]:
    """The group's entry points, clao's own first, each value once."""
    eps, seen = [], set()
    for ep in sorted(entry_points(group=GROUP),
                     key=lambda e: (not _is_clao_own(e), _dist_name(e), e.name)):
        if ep.value not in seen:
            seen.add(ep.value)
            eps.append(ep)
    return eps


def _is_clao_own(ep: EntryPoint) -> bool:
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


def _load_plugin(ep: EntryPoint) -> list[type[Stage]] | None:
    """The plugin's stage classes; None for clao's own entry point when its metadata is
    stale (the fallback then loads the built-ins)."""
    global _collecting
    collected: list[type[Stage]] = []
    _collecting = collected
    try:
        try:
            value = ep.load()
        except (ImportError, AttributeError) as exc:
            if _is_clao_own(ep) and ep.value != BUILTIN_ENTRY_POINT:
                return None             # stale metadata of an older clao: not a plugin
            raise _plugin_failed(ep, exc) from exc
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
    """Load every plugin once; commit all of them or none."""
    global _LOADED, _LOAD_ERROR, _collecting
    if _LOADED:
        return
    if _LOAD_ERROR is not None:
        raise _LOAD_ERROR
    staged: dict[str, type[Stage]] = {}
    owners: dict[str, str] = {}
    try:
        builtins_loaded = False
        for ep in _entry_points():
            classes = _load_plugin(ep)
            if classes is None:
                continue
            builtins_loaded = builtins_loaded or ep.value == BUILTIN_ENTRY_POINT
            owner = "clao" if ep.value == BUILTIN_ENTRY_POINT else _plugin_label(ep)
            for cls in classes:
                _add(staged, owners, cls, owner)
        if not builtins_loaded:          # clao's entry point absent from stale metadata
            _collecting = []
            try:
                classes = _classes_of(load_builtins, __name__, _collecting)
            finally:
                _collecting = None
            for cls in classes:
                _add(staged, owners, cls, "clao")
        for cls in _DIRECT:
            _add(staged, owners, cls, cls.__module__)
    except PluginError as exc:
        _LOAD_ERROR = exc
        raise
    _REGISTRY.clear()
    _REGISTRY.update(staged)
    _OWNER.clear()
    _OWNER.update(owners)
    _LOADED = True


def stage_names() -> list[str]:
    _load()
    return sorted(_REGISTRY)


def get_stage(name: str) -> type[Stage]:
    _load()
    try:
        return _REGISTRY[name]
    except KeyError:
        from ..errors import UnknownStageError
        from ..yamlio import did_you_mean
        raise UnknownStageError(f"no stage named {name!r}",
                                fix=did_you_mean(name, _REGISTRY) or
                                f"stages: {', '.join(sorted(_REGISTRY))}") from None


def has_stage(name: str) -> bool:
    _load()
    return name in _REGISTRY


def stages_of_family(family: str) -> list[type[Stage]]:
    """Every registered stage of a family (`ao`, `filter`, ...), sorted by name."""
    _load()
    return [_REGISTRY[n] for n in sorted(_REGISTRY) if _REGISTRY[n].family() == family]


def stage_owner(name: str) -> str:
    """Who registered a stage: `clao`, or the plugin's entry point."""
    _load()
    return _OWNER[name]


__all__ = ["Image", "Port", "RunContext", "Stage", "StageParams", "View", "register",
           "get_stage", "stage_names", "has_stage", "stages_of_family", "stage_owner",
           "run_stage", "load_builtins", "load_package", "PluginError"]
