"""clao: ambient occlusion on OpenCL, as a graph of stages, measured against ray tracing."""
from __future__ import annotations

from ._version import __version__  # noqa: E402

from .errors import ClaoError, EnvironmentProblem, UserError  # noqa: E402

__all__ = ["render", "sweep", "load_sweep", "Result", "ClaoError", "UserError", "EnvironmentProblem", "__version__"]

# The API's names, and submodules used as attributes (`clao.scene.load_scene` after
# `import clao`), load on first use: `clao.api` imports numpy, networkx and pydantic, which
# `clao --help` (or any `import clao.X`) should not have to pay for.
_FROM_API = ("render", "sweep", "load_sweep", "Result")


def __getattr__(name: str):
    if name in _FROM_API:
        from . import api
        return getattr(api, name)
    if not name.startswith("__"):
        import importlib
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
