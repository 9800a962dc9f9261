"""Scenes and graphs as the evidence jobs load them: once per process (reloaded when their
file changes), and their content hashes for the reference cache and row provenance."""
from __future__ import annotations

import hashlib
from pathlib import Path


_SCENES: dict = {}
_GRAPHS: dict = {}


def _mtime(source: str) -> float:
    try:
        return Path(source).stat().st_mtime
    except OSError:
        return 0.0


def load_scene_cached(source: str, camera: int = 0):
    """The scene at `source` (a path or a packaged name) through camera `camera`, loaded
    once per process (reloaded when the file changes)."""
    from ..scene import load_scene
    stamp = _mtime(source)
    hit = _SCENES.get(source)
    if hit is None or hit[0] != stamp:
        hit = (stamp, load_scene(source))
        _SCENES[source] = hit
    return hit[1].with_camera(camera)


def load_graph_cached(source: str):
    from ..graph.spec import load_graph
    stamp = _mtime(source)
    hit = _GRAPHS.get(source)
    if hit is None or hit[0] != stamp:
        hit = (stamp, load_graph(source))
        _GRAPHS[source] = hit
    return hit[1]


def file_digest(source: str) -> str:
    """Content hash of a scene or graph file (a packaged name hashes its packaged file)."""
    from ..resources import resolve_named
    for kind in ("graphs", "scenes"):
        p = resolve_named(kind, source)
        if p is not None:
            return hashlib.sha256(Path(p).read_bytes()).hexdigest()[:16]
    return "missing"
