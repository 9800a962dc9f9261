"""Where packaged kernels, graphs and scenes live, in a checkout and after `pip install .`."""
from __future__ import annotations

import contextlib
import importlib
import importlib.resources
from contextvars import ContextVar
from pathlib import Path

_REPO = Path(__file__).resolve().parent.parent


def _folder(kind: str) -> Path:
    in_checkout = _REPO / kind
    if in_checkout.is_dir() and (_REPO / "pyproject.toml").is_file():
        return in_checkout
    return Path(__file__).resolve().parent / kind     # installed as clao/<kind>/


def kernels_dir() -> Path:
    return _folder("kernels")


# Kernel folders of the stage that is running, searched before clao's own kernels/ (which
# always comes last, so a plugin's kernel can `#include "common.h"`). Set around every
# `Stage.run` from the stage's `kernel_package` (see `Stage.kernel_dirs`).
_STAGE_KERNEL_DIRS: ContextVar[tuple[Path, ...]] = ContextVar("clao_stage_kernel_dirs",
                                                              default=())


def stage_kernel_dirs() -> tuple[Path, ...]:
    """The running stage's own kernel folders (empty for clao's stages)."""
    return _STAGE_KERNEL_DIRS.get()


@contextlib.contextmanager
def using_kernel_dirs(dirs):
    """Within the block, kernels are looked up in `dirs` first, then in clao's kernels/."""
    token = _STAGE_KERNEL_DIRS.set(tuple(Path(d) for d in dirs))
    try:
        yield
    finally:
        _STAGE_KERNEL_DIRS.reset(token)


def package_dir(package: str) -> Path:
    """The folder of an importable package on disk (a plugin's kernels are package data)."""
    from .errors import EnvironmentProblem
    try:
        root = importlib.resources.files(importlib.import_module(package))
    except Exception as exc:
        raise EnvironmentProblem(f"kernel package {package!r} cannot be imported ({exc})",
                                 fix="install the package that provides the stage") from None
    path = Path(str(root))
    if not path.is_dir():
        raise EnvironmentProblem(f"kernel package {package!r} is not a folder on disk ({root})",
                                 fix="install the package unzipped (pip installs it so)")
    return path


def graphs_dir() -> Path:
    return _folder("graphs")


def scenes_dir() -> Path:
    return _folder("scenes")


def packaged_names(kind: str) -> list[str]:
    return sorted(p.stem for p in _folder(kind).glob("*.yaml"))


def resolve_named(kind: str, name_or_path: str | Path) -> Path | None:
    """A path if it exists, else the packaged `kind/<name>.yaml`, else None."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    packaged = _folder(kind) / f"{name_or_path}.yaml"
    if packaged.is_file():
        return packaged
    return None


def user_cache_dir() -> Path:
    """`$CLAO_CACHE`, else the user cache folder of the platform (platformdirs): cached
    references and device probe verdicts."""
    import os
    env = os.environ.get("CLAO_CACHE")
    if env:
        return Path(env).expanduser()
    import platformdirs
    return Path(platformdirs.user_cache_dir("clao", appauthor=False))
