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
- the estimator's version: a hash of the sources that compute it, so that a change to the
  estimator never serves a stale answer: the modules of the reference stages and of the
  G-buffer stage that makes their inputs, every clao module those import (the BVH
  builders of `clao.accel` among them), and each kernel those modules name with every
  header it includes, found from the code itself (`estimator_sources`).

A technique whose AO node has GTAO's falloff on (a boolean `falloff` beside a
`falloff_range`) is compared with the reference of that definition (`falloff_range` in the
request and the key: the ray-traced stages' `falloff: true`); every other one with the hard
cut at the radius. `definition_label` names which, for the rows.

The screen-space reference (`screen_reference_graph`) is the same idea for the depth buffer:
`ao.ssrt` converged on the same G-buffer (SCREEN_RAYS rays a pixel, the texel walk, steps of
at most one pixel, thickness = the radius, one layer), what an exact ray tracer sees of the
depth buffer under that thickness model; cached beside the references, keyed the same way
its estimator's sources in every key. It is computed with the ray-traced one, on the same
device, and travels with it (`Reference.screen`).

Which stage computed it (`ao.rtao` on a GPU, `ao.rtao_embree` on the host when only a CPU
is present) is not in the key: both are the same estimator over the same sample points.

The cache folder is `$CLAO_CACHE`, else the platform's user cache folder (platformdirs),
then `references/`. Only the client reads and writes it (a cache folder is per host);
workers compute references and hand them back.
"""
from __future__ import annotations

import ast
import dataclasses
import hashlib
import importlib
import importlib.util
import io
import json
import math
import re
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path


import numpy as np

from ..files import write_atomic

REFERENCE_SAMPLES = 1024
REFERENCE_SEED = 0
WEIGHTING = "cosine"

# The stages that compute a reference: both are the same estimator (see the docstring).
REFERENCE_STAGES = ("ao.rtao", "ao.rtao_embree")
_KERNEL_NAME = re.compile(r"[\w.-]+\.cl")     # a string constant naming a kernel file


def cache_dir() -> Path:
    """`$CLAO_CACHE`, else the user cache folder of the platform (platformdirs)."""
    from ..resources import user_cache_dir
    return user_cache_dir()


def _hash_files(paths) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).name.encode())
        h.update(_read(p))
    return h.hexdigest()


def _read(path) -> bytes:
    """A source file's bytes, as hashed into the key."""
    try:
        return Path(path).read_bytes()
    except OSError:
        return b"<missing>"


def _module_file(name: str) -> str | None:
    """The source file of module `name`, or None if `name` is not a module (`from . import
    register` names a function of the package)."""
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, AttributeError, ValueError):
        return None
    return spec.origin if spec is not None and spec.has_location else None


def _imports(name: str, source: bytes) -> set[str]:
    """Every name module `name` imports, at its top or inside functions, made absolute;
    `from . import x` gives both the package and `package.x`."""
    is_package = Path(_module_file(name) or "").name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = (importlib.util.resolve_name("." * node.level + (node.module or ""), package)
                    if node.level else node.module)
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
    return found


def estimator_sources(stages) -> tuple[dict[str, bytes], dict[str, str]]:
    """What computes the answer of stages `stages` (names): ({module: source} for their
    modules and every module of clao, or of their own packages, that those import, however
    deep; {kernel file: its source with every `#include` written in, as the device builds
    it} for each `.cl` file those modules name). Found from the code itself, so a new
    header or module is never left out: one too many only costs a recomputation."""
    from ..device import resolve_includes
    from ..resources import kernels_dir
    from ..stages import get_stage
    classes = [get_stage(n) for n in stages]
    roots = [c.__module__ for c in classes]
    packages = {"clao"} | {r.split(".")[0] for r in roots}
    modules: dict[str, bytes] = {}
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in modules:
            continue
        modules[name] = _read(_module_file(name))
        todo.extend(n for n in _imports(name, modules[name])
                    if n.split(".")[0] in packages and _module_file(n))
    search = tuple(d for c in classes for d in c.kernel_dirs())
    names = sorted({node.value for source in modules.values()
                    for node in ast.walk(ast.parse(source))
                    if isinstance(node, ast.Constant) and isinstance(node.value, str)
                    and _KERNEL_NAME.fullmatch(node.value)})
    kernels: dict[str, str] = {}
    for k in names:
        path = next((d / k for d in (*search, kernels_dir()) if (d / k).is_file()), None)
        try:
            kernels[k] = resolve_includes(path, search=search) if path else "<missing>"
        except OSError:                   # a missing header: the build will say which
            kernels[k] = "<missing header>"
    return modules, kernels


@lru_cache(maxsize=None)
def estimator_version(gbuffer_stage: str | None = None) -> str:
    """A hash of what computes a reference: the reference stages and the G-buffer stage
    that makes their inputs (`estimator_sources`)."""
    return _sources_hash(REFERENCE_STAGES + ((gbuffer_stage,) if gbuffer_stage else ()))


def _sources_hash(stages) -> str:
    """16 hex digits of the stages' module and kernel sources (`estimator_sources`)."""
    modules, kernels = estimator_sources(tuple(stages))
    h = hashlib.sha256()
    for name, source in sorted(modules.items()):
        h.update(f"module {name} {len(source)}\n".encode() + source)
    for name, text in sorted(kernels.items()):
        data = text.encode()
        h.update(f"kernel {name} {len(data)}\n".encode() + data)
    return h.hexdigest()[:16]


def kernel_sources_hash() -> str:
    """A hash of every packaged kernel source (provenance of timings)."""
    from ..resources import kernels_dir
    return _hash_files(sorted(kernels_dir().glob("*.[ch]*")))[:16]


# ---- the graph's technique: found by roles, never by name --------------------------------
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
    falloff_range: float | None = None    # GTAO's falloff over this fraction; None: hard cut
    key: str = ""                         # filled by `with_key`
    frame: int = 0                        # of `frames`: the camera on the scene's path
    frames: int = 1

    def seen(self, scene_obj):
        """The scene as this request sees it: through frame `frame` of `frames`."""
        return scene_obj.with_frame(self.frame, self.frames) if self.frames > 1 else scene_obj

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
        "estimator": estimator_version(req.gbuffer_stage),
        "screen": {"rays": SCREEN_RAYS, "estimator": screen_estimator_version(req.gbuffer_stage)},
    }
    if req.falloff_range is not None:     # absent for the hard cut: earlier keys stay valid
        content["reference"]["falloff_range"] = _num(req.falloff_range)
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


def definition_label(falloff_range: float | None) -> str:
    """Which AO definition a reference estimates (sweep rows' `reference_definition`)."""
    if falloff_range is None:
        return "hard cut at the radius"
    return f"GTAO falloff over {falloff_range:g} of the radius"


# ---- the data and the cache -------------------------------------------------------------
@dataclass
class Reference:
    """Reference AO (H x W float32), its per-pixel standard error and the G-buffer mask,
    with `meta`: key, stage, device, samples, radius, ms, noise_floor; `screen`: the
    screen-space reference of the same G-buffer and radius (H x W; None without a finite
    radius), described by meta["screen"]."""
    ao: np.ndarray
    stderr: np.ndarray
    mask: np.ndarray
    meta: dict = field(default_factory=dict)
    screen: np.ndarray | None = None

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
                screen = z["screen"].copy() if "screen" in z.files else None
                return Reference(z["ao"].copy(), z["stderr"].copy(), z["mask"].copy(), meta,
                                 screen)
        except (OSError, ValueError, KeyError):      # a damaged entry is a miss
            return None

    def put(self, ref: Reference) -> Path:
        p = self.path(ref.key)
        p.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        np.savez_compressed(buf, ao=ref.ao.astype(np.float32),
                            stderr=ref.stderr.astype(np.float32),
                            mask=ref.mask.astype(np.float32), meta=json.dumps(ref.meta),
                            **({"screen": ref.screen.astype(np.float32)}
                               if ref.screen is not None else {}))
        return write_atomic(p, lambda tmp: Path(tmp).write_bytes(buf.getvalue()))


# ---- computing one ----------------------------------------------------------------------
def reference_stage(device) -> str:
    """`ao.rtao` on a GPU; `ao.rtao_embree` (host, every core) on a CPU-only machine."""
    return "ao.rtao" if device.type == "GPU" else "ao.rtao_embree"


def fastest_device_spec() -> str | None:
    """A GPU when one is present (the reference's device), else None (the default)."""
    from ..device import _type_name, all_devices
    for pi, di, _, dev in all_devices():
        if _type_name(dev) == "GPU":
            return f"{pi}:{di}"
    return None


def reference_graph(req: ReferenceRequest, stage: str):
    import yaml
    from ..graph.spec import graph_from_text
    from ..stages import get_stage
    inputs = {"position": "gbuffer.position", "normal": "gbuffer.normal",
              "depth": "gbuffer.depth"}
    # the G-buffer's own hit triangles, where it has them, spare the host reference its
    # camera-ray pre-pass (clao.stages.rtao_embree)
    if "primitive" in get_stage(stage).inputs and \
            "primitive" in get_stage(req.gbuffer_stage).outputs:
        inputs["primitive"] = "gbuffer.primitive"
    data = {"name": "reference",
            "nodes": {"gbuffer": {"stage": req.gbuffer_stage, "params": dict(req.gbuffer_params)},
                      "rtao": {"stage": stage,
                               "inputs": inputs,
                               "params": {"samples": int(req.samples),
                                          "max_distance": float(req.max_distance),
                                          "weighting": req.weighting, "seed": int(req.seed),
                                          **({"falloff": True,
                                              "falloff_range": float(req.falloff_range)}
                                             if req.falloff_range is not None else {})}}},
            "outputs": {"ao": "rtao.ao", "stderr": "rtao.stderr", "mask": "gbuffer.mask"}}
    return graph_from_text(yaml.safe_dump(data), "<reference graph>")


def compute_reference(req: ReferenceRequest, *, device=None, scene=None,
                      progress: bool = False) -> Reference:
    """Render the reference for `req` (on `device`; default `fastest_device_spec()`)."""
    from ..rendering import render
    from ..device import get_device
    from .inputs import load_scene_cached
    from .metrics import noise_floor

    dev = get_device(device if device is not None else fastest_device_spec())
    scene_obj = scene if scene is not None else req.seen(load_scene_cached(req.scene,
                                                                              req.camera))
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
            "estimator": estimator_version(req.gbuffer_stage),
            "definition": definition_label(req.falloff_range)}
    screen = None
    if math.isfinite(req.max_distance):
        t1 = time.perf_counter()
        screen = render(scene_obj, screen_reference_graph(req), device=dev, size=req.size,
                        outputs=["ao"], seed=REFERENCE_SEED).outputs["ao"]
        meta["screen"] = {"stage": SCREEN_STAGE, "rays": SCREEN_RAYS, "march": "linear",
                          "thickness": "radius", "layers": 1,
                          "ms": (time.perf_counter() - t1) * 1e3,
                          "estimator": screen_estimator_version(req.gbuffer_stage)}
    return Reference(out["ao"], out["stderr"], out["mask"], meta, screen)


def get_reference(req: ReferenceRequest, cache: ReferenceCache | None = None, *,
                  device=None, scene=None, progress: bool = False) -> tuple[Reference, bool]:
    """(reference, was it cached) for `req`: from the cache, else computed and stored."""
    cache = cache or ReferenceCache()
    if not req.key:
        from .inputs import load_scene_cached
        req = req.with_key(scene if scene is not None else req.seen(
            load_scene_cached(req.scene, req.camera)))
    hit = cache.get(req.key)
    if hit is not None:
        return hit, True
    ref = compute_reference(req, device=device, scene=scene, progress=progress)
    cache.put(ref)
    return ref, False


# ---- the screen-space reference ---------------------------------------------------------
SCREEN_STAGE = "ao.ssrt"
SCREEN_RAYS = 256


@lru_cache(maxsize=None)
def screen_estimator_version(gbuffer_stage: str | None = None) -> str:
    """A hash of what computes the screen-space reference (ao.ssrt and the G-buffer stage)."""
    return _sources_hash((SCREEN_STAGE,) + ((gbuffer_stage,) if gbuffer_stage else ()))


def screen_reference_graph(req: ReferenceRequest):
    import yaml
    from ..graph.spec import graph_from_text
    radius = float(req.max_distance)
    data = {"name": "screen_reference",
            "nodes": {"gbuffer": {"stage": req.gbuffer_stage, "params": dict(req.gbuffer_params)},
                      "ssrt": {"stage": SCREEN_STAGE,
                               "inputs": {"position": "gbuffer.position",
                                          "normal": "gbuffer.normal", "depth": "gbuffer.depth"},
                               "params": {"rays": SCREEN_RAYS, "radius": radius,
                                          "thickness": radius, "march": "linear",
                                          "seed": REFERENCE_SEED}}},
            "outputs": {"ao": "ssrt.ao", "mask": "gbuffer.mask"}}
    return graph_from_text(yaml.safe_dump(data), "<screen-space reference graph>")
