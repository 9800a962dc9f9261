"""The ray-traced reference AO, computed once and cached on disk, keyed by content.

A reference answers: what is the true accessibility of this scene, from this camera, at
this size, within this distance? So its cache key is everything that answer depends on and
nothing else:

- the geometry's content (the world-space triangles and the normals the stages use: mesh
  bytes, transforms and normals mode all land there; albedo and lights do not);
- the camera, near and far included, and the image size;
- the G-buffer stage and its parameters;
- the reference's parameters (samples, `max_distance` = the technique's AO radius,
  weighting) and seed;
- the estimator's version: a hash of the sources that compute it (kernels, stage modules,
  sampling), so that a change to the estimator never serves a stale answer.

Which stage computed it (`ao.rtao` on a GPU, `ao.rtao_embree` on the host when only a CPU
is present) is not in the key: both are the same estimator over the same sample points.

The cache folder is `$CLAO_CACHE`, else the platform's user cache folder (platformdirs),
then `references/`. Only the client reads and writes it (a cache folder is per host);
workers compute references and hand them back.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib
import io
import json
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import GraphError
from ..stages.base import ROLE_AO_RADIUS, params_with_role

REFERENCE_SAMPLES = 1024
REFERENCE_SEED = 0
WEIGHTING = "cosine"

# What computes a reference: hashed into every key (see `estimator_version`).
_ESTIMATOR_KERNELS = ("rtao.cl", "bvh.h", "sampling.h", "common.h")
_ESTIMATOR_MODULES = ("clao.stages.rtao", "clao.stages.rtao_embree", "clao.jit.rtao_embree",
                      "clao.reference.sampling", "clao.accel.bvh", "clao.accel.upload",
                      "clao.embree")


def cache_dir() -> Path:
    """`$CLAO_CACHE`, else the user cache folder of the platform (platformdirs)."""
    env = os.environ.get("CLAO_CACHE")
    if env:
        return Path(env).expanduser()
    import platformdirs
    return Path(platformdirs.user_cache_dir("clao", appauthor=False))


def _hash_files(paths) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).name.encode())
        try:
            h.update(Path(p).read_bytes())
        except OSError:
            h.update(b"<missing>")
    return h.hexdigest()


@lru_cache(maxsize=None)
def _module_source_hash(module: str) -> str:
    mod = importlib.import_module(module)
    return _hash_files([mod.__file__])


@lru_cache(maxsize=1)
def estimator_version() -> str:
    """A hash of the reference estimator's sources (kernels and Python modules)."""
    from ..resources import kernels_dir
    h = hashlib.sha256(_hash_files(kernels_dir() / k for k in _ESTIMATOR_KERNELS).encode())
    for m in _ESTIMATOR_MODULES:
        h.update(_module_source_hash(m).encode())
    return h.hexdigest()[:16]


def kernel_sources_hash() -> str:
    """A hash of every packaged kernel source (provenance of timings)."""
    from ..resources import kernels_dir
    return _hash_files(sorted(kernels_dir().glob("*.[ch]*")))[:16]


# ---- the graph's technique: found by roles, never by name --------------------------------
def gbuffer_node(graph) -> str:
    """The graph's G-buffer node (docs/graph-format.md: named `gbuffer`; else its one `gbuffer` family node)."""
    if "gbuffer" in graph.nodes:
        return "gbuffer"
    roots = [n for n, s in graph.nodes.items() if s.stage_cls.family() == "gbuffer"]
    return roots[0]


def ao_node(graph, output: str = "ao") -> str:
    """The node whose AO radius defines what `output` estimates: the nearest node upstream
    of `output` (itself included) that declares a parameter of role `ao_radius`."""
    if output not in graph.outputs:
        raise GraphError(f"graph {graph.name!r} has no output {output!r} to compare with the "
                         "reference", file=graph.file,
                         fix=f"give the graph an output named {output!r} (its AO)")
    start = graph.outputs[output][0]
    frontier, seen = [start], set()
    while frontier:                       # breadth first: the nearest declaring node wins
        nxt = []
        for node in frontier:
            if node in seen:
                continue
            seen.add(node)
            spec = graph.nodes[node]
            if params_with_role(spec.stage_cls.Params, ROLE_AO_RADIUS):
                return node
            nxt.extend(src for src, _ in spec.inputs.values())
        frontier = nxt
    raise GraphError(f"graph {graph.name!r}: nothing upstream of output {output!r} declares "
                     "an AO radius (a parameter of role ao_radius)", file=graph.file,
                     fix="declare the AO stage's radius with param(..., role='ao_radius')")


def ao_radius(graph, params: dict) -> tuple[str, str, float]:
    """(node, parameter, value) of the technique's AO radius under validated `params`."""
    node = ao_node(graph)
    name = params_with_role(graph.nodes[node].stage_cls.Params, ROLE_AO_RADIUS)[0]
    return node, name, float(getattr(params[node], name))


# ---- keys -------------------------------------------------------------------------------
def geometry_hash(scene) -> str:
    """Content hash of what the AO depends on in the geometry: world-space triangles and the
    corner normals the G-buffer interpolates (mesh bytes, transforms, normals mode)."""
    return scene.cached("clao.geometry_hash", lambda: hashlib.sha256(
        np.ascontiguousarray(scene.triangles(), np.float32).tobytes()
        + np.ascontiguousarray(scene.corner_normals(), np.float32).tobytes()).hexdigest())


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else str(v)


@dataclass(frozen=True)
class ReferenceRequest:
    """A plain, pickleable description of one reference: which scene (a path or a packaged
    name), camera, size, G-buffer stage, radius and estimator settings."""
    scene: str
    camera: int
    size: tuple[int, int]
    gbuffer_stage: str
    gbuffer_params: tuple = ()            # sorted (name, value) pairs
    max_distance: float = math.inf
    samples: int = REFERENCE_SAMPLES
    seed: int = REFERENCE_SEED
    weighting: str = WEIGHTING
    key: str = ""                         # filled by `with_key`

    def with_key(self, scene_obj) -> "ReferenceRequest":
        return dataclasses.replace(self, key=reference_key(scene_obj, self))


def reference_key(scene, req: ReferenceRequest) -> str:
    """sha256 of everything the reference AO depends on (see the module docstring); `scene`
    is the loaded scene, already seen through the request's camera."""
    c = scene.camera
    content = {
        "geometry": geometry_hash(scene),
        "camera": {"position": [_num(x) for x in c.position],
                   "look_at": [_num(x) for x in c.look_at], "up": [_num(x) for x in c.up],
                   "fov_y": _num(c.fov_y), "near": _num(c.near), "far": _num(c.far)},
        "size": [int(req.size[0]), int(req.size[1])],
        "gbuffer": {"stage": req.gbuffer_stage,
                    "params": {k: (_num(v) if isinstance(v, float) else v)
                               for k, v in req.gbuffer_params}},
        "reference": {"samples": int(req.samples), "max_distance": _num(req.max_distance),
                      "weighting": req.weighting, "seed": int(req.seed)},
        "estimator": estimator_version(),
    }
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


# ---- the data and the cache -------------------------------------------------------------
@dataclass
class Reference:
    """Reference AO (H x W float32), its per-pixel standard error and the G-buffer mask,
    with `meta`: key, stage, device, samples, radius, ms, noise_floor."""
    ao: np.ndarray
    stderr: np.ndarray
    mask: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def key(self) -> str:
        return self.meta.get("key", "")


class ReferenceCache:
    """References on disk, one `.npz` per key under `folder` (default: `cache_dir()`)."""

    def __init__(self, folder: str | Path | None = None):
        self.folder = Path(folder) if folder is not None else cache_dir() / "references"

    def path(self, key: str) -> Path:
        return self.folder / key[:2] / f"{key}.npz"

    def get(self, key: str) -> Reference | None:
        p = self.path(key)
        if not p.is_file():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                return Reference(z["ao"].copy(), z["stderr"].copy(), z["mask"].copy(), meta)
        except (OSError, ValueError, KeyError):      # a damaged entry is a miss
            return None

    def put(self, ref: Reference) -> Path:
        p = self.path(ref.key)
        p.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        np.savez_compressed(buf, ao=ref.ao.astype(np.float32),
                            stderr=ref.stderr.astype(np.float32),
                            mask=ref.mask.astype(np.float32), meta=json.dumps(ref.meta))
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(buf.getvalue())
            os.replace(tmp, p)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return p


# ---- computing one ----------------------------------------------------------------------
def reference_stage(device) -> str:
    """`ao.rtao` on a GPU; `ao.rtao_embree` (host, every core) on a CPU-only machine."""
    return "ao.rtao" if device.type == "GPU" else "ao.rtao_embree"


def fastest_device_spec() -> str | None:
    """A GPU that can build, when one is present (the reference's device), else None (the
    default)."""
    from ..device import _type_name, usable_devices
    for pi, di, _, dev in usable_devices():
        if _type_name(dev) == "GPU":
            return f"{pi}:{di}"
    return None


def reference_graph(req: ReferenceRequest, stage: str):
    import yaml
    from ..graph.spec import graph_from_text
    data = {"name": "reference",
            "nodes": {"gbuffer": {"stage": req.gbuffer_stage, "params": dict(req.gbuffer_params)},
                      "rtao": {"stage": stage,
                               "inputs": {"position": "gbuffer.position",
                                          "normal": "gbuffer.normal", "depth": "gbuffer.depth"},
                               "params": {"samples": int(req.samples),
                                          "max_distance": float(req.max_distance),
                                          "weighting": req.weighting, "seed": int(req.seed)}}},
            "outputs": {"ao": "rtao.ao", "stderr": "rtao.stderr", "mask": "gbuffer.mask"}}
    return graph_from_text(yaml.safe_dump(data), "<reference graph>")


def compute_reference(req: ReferenceRequest, *, device=None, scene=None,
                      progress: bool = False) -> Reference:
    """Render the reference for `req` (on `device`; default `fastest_device_spec()`)."""
    from ..api import render
    from ..device import get_device
    from .jobs import load_scene_cached
    from .metrics import noise_floor

    dev = get_device(device if device is not None else fastest_device_spec())
    scene_obj = scene if scene is not None else load_scene_cached(req.scene, req.camera)
    stage = reference_stage(dev)
    t0 = time.perf_counter()
    result = render(scene_obj, reference_graph(req, stage), device=dev, size=req.size,
                    outputs=["ao", "stderr", "mask"], seed=req.seed, progress=progress)
    ms = (time.perf_counter() - t0) * 1e3
    out = result.outputs
    key = req.key or reference_key(scene_obj, req)
    meta = {"key": key, "stage": stage, "device": dev.name, "driver": dev.info()["driver"],
            "samples": int(req.samples), "max_distance": _num(req.max_distance),
            "weighting": req.weighting, "seed": int(req.seed), "size": list(req.size),
            "scene": req.scene, "camera": int(req.camera), "ms": ms,
            "noise_floor": noise_floor(out["stderr"], out["mask"]),
            "estimator": estimator_version()}
    return Reference(out["ao"], out["stderr"], out["mask"], meta)


def get_reference(req: ReferenceRequest, cache: ReferenceCache | None = None, *,
                  device=None, scene=None, progress: bool = False) -> tuple[Reference, bool]:
    """(reference, was it cached) for `req`: from the cache, else computed and stored."""
    cache = cache or ReferenceCache()
    if not req.key:
        from .jobs import load_scene_cached
        req = req.with_key(scene if scene is not None else load_scene_cached(req.scene,
                                                                             req.camera))
    hit = cache.get(req.key)
    if hit is not None:
        return hit, True
    ref = compute_reference(req, device=device, scene=scene, progress=progress)
    cache.put(ref)
    return ref, False
