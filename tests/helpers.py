"""Helpers several test modules share (test modules do not import each other): random and
closed-form inputs, world-space views of a rendered G-buffer, the real-mesh scenes, and the
depth-normals header's own kernel. Fixtures live in conftest.py."""
from __future__ import annotations

import os

import numpy as np

from clao.scene import scene_from_dict
from clao.stages import Image, RunContext, View


# ---- G-buffers ------------------------------------------------------------------------
def random_gbuffer(width=37, height=23, seed=0, fov_y=60.0, background=0.1):
    """Blocky random depths (3x3-pixel blocks in [1, 4]), random camera-facing normals,
    `background` fraction of background pixels. Positions lie on their pixels' rays."""
    rng = np.random.default_rng(seed)
    view = View(width, height, fov_y, 0.05, 1000.0)
    t = np.tan(np.radians(fov_y) / 2)
    j, i = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    ray = np.stack([(2 * j / width - 1) * width / height * t, (1 - 2 * i / height) * t,
                    -np.ones_like(j)], -1)
    blocks = rng.uniform(1.0, 4.0, (height // 3 + 1, width // 3 + 1))
    depth = np.kron(blocks, np.ones((3, 3)))[:height, :width]
    depth = depth + rng.uniform(0, 0.05, depth.shape)
    mask = rng.random((height, width)) >= background
    n = rng.normal(size=(height, width, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where((n * ray).sum(-1, keepdims=True) > 0, -n, n)     # face the camera
    pos = ray * depth[..., None]
    gb = {"position": np.where(mask[..., None], pos, 0.0),
              "normal": np.where(mask[..., None], n, 0.0),
              "depth": np.where(mask, depth, np.inf), "mask": mask.astype(float)}
    return {k: v.astype(np.float32) for k, v in gb.items()}, view


# ---- scenes with closed forms (test_rtao, test_sao) -----------------------------------
def wall_scene(h=1.0, length=1000.0):
    """Floor y = 0; a wall (zero thickness) in the plane x = 0 from y = 0 to h, |z| < L/2."""
    return scene_from_dict({
        "camera": {"position": [3.0, 2.5, 0.3], "look_at": [1.0, 0.0, 0.0], "fov_y": 60,
                   "near": 0.01, "far": 200},
        "objects": [
            {"primitive": "plane", "size": [80, 80]},
            {"primitive": "plane", "size": [h, length],
             "transform": {"rotate": [0, 0, 90], "translate": [0, h / 2, 0]}}]})


def slot_scene(w=1.0, h=0.7, length=1000.0):
    """Floor y = 0 and two walls of height h at x = 0 and x = w: a slot of width w."""
    walls = [{"primitive": "plane", "size": [h, length],
              "transform": {"rotate": [0, 0, 90], "translate": [x, h / 2, 0]}} for x in (0, w)]
    return scene_from_dict({
        "camera": {"position": [w / 2 + 0.3, 2.2, 1.2], "look_at": [w / 2, 0.0, 0.0],
                   "fov_y": 50, "near": 0.01, "far": 200},
        "objects": [{"primitive": "plane", "size": [80, 80]}, *walls]})


# ---- a rendered G-buffer in world space ------------------------------------------------
def world(scene, out):
    """World-space positions and normals (float64) of the G-buffer pixels, and the mask."""
    inv = np.linalg.inv(scene.camera.view_matrix)
    p = out["gbuffer.position"].astype(np.float64) @ inv[:3, :3].T + inv[:3, 3]
    n = out["gbuffer.normal"].astype(np.float64) @ inv[:3, :3].T
    return p, n, out["gbuffer.mask"] > 0.5


def on_floor(p, n, mask, tol=1e-3):
    """Pixels on the plane y = 0 with an upward normal."""
    return mask & (np.abs(p[..., 1]) < tol) & (n[..., 1] > 0.999)


# ---- the real meshes of ../shared/scenes (tests pass the folder from `shared_scenes`) ---
def real_scene(shared, name):
    cams = {
        "cornell": ({"position": [0.0, 1.0, 3.9], "look_at": [0.0, 1.0, 0.0], "fov_y": 39},
                    [{"mesh": str(shared / "cornell_box.obj"), "normals": "face"}]),
        "bunny": ({"position": [0.12, 0.16, 0.3], "look_at": [-0.01, 0.09, 0.0],
                   "fov_y": 40, "near": 0.005},
                  [{"mesh": str(shared / "stanford-bunny.obj"), "normals": "smooth"},
                   {"primitive": "plane", "size": [1, 1],
                    "transform": {"translate": [0, 0.0335, 0]}}]),
        "sponza": ({"position": [-11.0, 2.2, -0.4], "look_at": [6.0, 4.0, 0.6], "fov_y": 65},
                   [{"mesh": str(shared / "sponza_dabrovic.obj")}]),
    }
    camera, objects = cams[name]
    return scene_from_dict({"name": name, "camera": camera, "objects": objects})


# ---- kernels/depth_normals.cl ----------------------------------------------------------
def kernel_normals(depth, view, device):
    """kernels/depth_normals.cl (the header's own kernel) on `depth`."""
    ctx = RunContext(device=device, view=view)
    h, w = depth.shape
    src = Image.from_host(depth)
    out = ctx.alloc((h, w, 3))
    kern = device.kernel("depth_normals.cl", "normals_from_depth")
    _, _, at, t, shx, shy = view.kernel_args()
    ctx.launch_image(kern, w, h, src.device_buffer(ctx), out.buf, np.int32(w), np.int32(h),
                     at, t, shx, shy)
    result = out.host_array(ctx).copy()
    src.release()
    out.release()
    return result


# a plane with a box on it, and random depth with background: the depth-MIP tests'
PLANE_SCENE = {
    "camera": {"position": [0.0, 2.0, 4.0], "look_at": [0.0, 0.0, 0.0], "fov_y": 60},
    "image": {"width": 40, "height": 24},
    "objects": [{"primitive": "plane", "size": [4, 4]},
                {"primitive": "box", "extents": [0.6, 0.6, 0.6],
                 "transform": {"translate": [0, 0.3, 0]}}]}


def random_depth(h, w, seed, background=0.15):
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.5, 20.0, (h, w))
    d[rng.random((h, w)) < background] = np.inf
    return d.astype(np.float32)


def pythonpath(*first) -> str:
    """$PYTHONPATH for a subprocess: `first`, then the folders the running one adds (an
    offline machine's packages unpacked into a folder), without repeats."""
    have = [str(p) for p in first]
    rest = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and p not in have]
    return os.pathsep.join(have + rest)


# ---- simple scenes where the right answer is known -------------------------------------
# An open floor seen from 1 unit above towards the horizon, and a wall at 60 degrees: AO 1
# everywhere (nothing occludes), the scenes of tests/test_artefacts.py and
# bench/bench_artefacts.py.
ARTEFACT_SIZE = {"width": 320, "height": 180}
FLOOR = {"camera": {"position": [0, 1, 0], "look_at": [0, 0.6, -3], "fov_y": 60,
                    "near": 0.05, "far": 1000},
         "image": ARTEFACT_SIZE, "objects": [{"primitive": "plane", "size": [200, 200]}]}
WALL = {"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "fov_y": 60, "near": 0.05,
                   "far": 1000},
        "image": ARTEFACT_SIZE, "objects": [{"primitive": "plane", "size": [200, 200],
                                    "transform": {"rotate": [90, 60, 0]}}]}

# Three thin poles and a thin rail over a floor: occluders a depth buffer sees as infinitely
# thick (tests/test_slice_options.py, bench/bench_slice_options.py).
POLES = {
    "camera": {"position": [0.0, 1.0, 2.2], "look_at": [0.0, 0.2, 0.0], "fov_y": 45,
               "near": 0.01, "far": 100},
    "objects": [{"primitive": "plane", "size": [40, 40]},
                *[{"primitive": "box", "extents": [0.05, 1.2, 0.05],
                   "transform": {"translate": [x, 0.6, 0.0]}} for x in (-0.4, 0.0, 0.4)],
                {"primitive": "box", "extents": [1.6, 0.04, 0.04],
                 "transform": {"translate": [0.0, 0.25, 0.5]}}]}


def odd_width_images(seed: int, nan_share: float = 0.0):
    """(width, height, depth, src) at widths that are not multiples of 8 (1, 9, 37, 70; the
    lanes' partial last work-item), depth in [1, 4] with 15 % background, AO src in [0, 1)
    (a share `nan_share` of it NaN), from `seed`, printed."""
    rng = np.random.default_rng(seed)
    print(f"seed {seed}")
    for w, h in [(1, 3), (9, 1), (37, 23), (70, 9)]:
        depth = rng.uniform(1.0, 4.0, (h, w)).astype(np.float32)
        depth[rng.random((h, w)) < 0.15] = np.inf
        src = rng.random((h, w)).astype(np.float32)
        if nan_share:
            src[rng.random((h, w)) < nan_share] = np.nan
        yield w, h, depth, src
