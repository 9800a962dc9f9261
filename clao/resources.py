"""Where packaged kernels, graphs and scenes live, in a checkout and after `pip install .`."""
from __future__ import annotations

from pathlib import Path

_REPO = Path(__file__).resolve().parent.parent


def _folder(kind: str) -> Path:
    in_checkout = _REPO / kind
    if in_checkout.is_dir() and (_REPO / "pyproject.toml").is_file():
        return in_checkout
    return Path(__file__).resolve().parent / kind     # installed as clao/<kind>/


def kernels_dir() -> Path:
    return _folder("kernels")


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
