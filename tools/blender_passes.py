"""Render tests/data/blender/scene.yaml's scene with Blender (Cycles) into multilayer EXR
pass files that clao's `gbuffer.load` reads with `--conventions blender`, with the
cameras and conventions files beside them.

    pip install bpy            # Blender as a Python module (or run inside Blender:
                               # blender -b -P tools/blender_passes.py -- OUT_DIR)
    python tools/blender_passes.py OUT_DIR [--frames N]

Writes OUT_DIR/frame.0001.exr … (1 sample a pixel, the narrowest pixel filter, so each
pixel is its centre's sample, as clao's G-buffers are), OUT_DIR/cameras.yaml (each frame's
world → view matrix and fov_y) and OUT_DIR/conventions.yaml (`preset: blender`, the
cameras). Passes: Depth (view z), Normal (world), DiffCol, Vector (motion), AO (Cycles'
AO pass at the scene's ao_radius; noisy at 1 sample, for the pipeline, not for accuracy).

The scene is built from the same YAML as clao's (planes and boxes only: Blender's and
clao's triangles are then the same), mapping clao's Y-up (x, y, z) to Blender's Z-up
(x, -z, y); Blender's camera looks down its local -Z with +Y up, as clao's view space.
tests/test_gbuffer_import.py::test_blender_passes_match_embree compares the files with
clao's Embree G-buffer of the same scene (and so checks that Depth is view z, not ray
length, that Normal is world space and the Vector pass's sign).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
SCENE = HERE.parent / "tests" / "data" / "blender" / "scene.yaml"
# clao Y-up → Blender Z-up, acting on column vectors
C2B = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], float)


def clao_transform(t: dict | None) -> np.ndarray:
    """clao's M = T · Rz · Ry · Rx · S (degrees), as clao.scene builds it."""
    t = t or {}
    s = t.get("scale", 1.0)
    s = [s] * 3 if not isinstance(s, list) else s
    rx, ry, rz = (math.radians(a) for a in t.get("rotate", [0, 0, 0]))

    def rot(axis, a):
        c, s_ = math.cos(a), math.sin(a)
        m = np.eye(4)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s_, s_, c
        return m
    tr = np.eye(4)
    tr[:3, 3] = t.get("translate", [0, 0, 0])
    return tr @ rot(2, rz) @ rot(1, ry) @ rot(0, rx) @ np.diag([*s, 1.0])


def primitive_mesh(obj: dict):
    """(vertices (V, 3), faces) of a clao plane or box in its object space."""
    if obj["primitive"] == "plane":
        sx, sz = obj.get("size", [1, 1])
        v = [[-sx / 2, 0, -sz / 2], [sx / 2, 0, -sz / 2], [sx / 2, 0, sz / 2],
             [-sx / 2, 0, sz / 2]]
        return np.array(v, float), [(0, 3, 2, 1)]
    if obj["primitive"] == "box":
        ex, ey, ez = (e / 2 for e in obj.get("extents", [1, 1, 1]))
        v = np.array([[x, y, z] for x in (-ex, ex) for y in (-ey, ey) for z in (-ez, ez)])
        faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
                 (1, 5, 7, 3)]
        return v, faces
    raise SystemExit(f"{obj['primitive']}: only planes and boxes keep Blender's and clao's "
                     "triangles the same")


def view_matrix(position, look_at, up) -> np.ndarray:
    f = np.subtract(look_at, position)
    f = f / np.linalg.norm(f)
    r = np.cross(f, up)
    r = r / np.linalg.norm(r)
    u = np.cross(r, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = r, u, -f
    m[:3, 3] = -m[:3, :3] @ np.asarray(position, float)
    return m


def main(argv=None) -> int:
    import bpy
    from mathutils import Matrix

    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--frames", type=int, default=2)
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    data = yaml.safe_load(SCENE.read_text())
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    for obj in data["objects"]:
        v, faces = primitive_mesh(obj)
        m = C2B @ clao_transform(obj.get("transform"))
        vw = (np.c_[v, np.ones(len(v))] @ m.T)[:, :3]
        mesh = bpy.data.meshes.new(obj["name"])
        mesh.from_pydata([tuple(p) for p in vw], [], faces)
        mesh.update()
        mat = bpy.data.materials.new(obj["name"])
        mat.use_nodes = True
        bsdf = mat.node_tree.nodes["Principled BSDF"]
        bsdf.inputs["Base Color"].default_value = (*obj["material"]["albedo"], 1.0)
        mesh.materials.append(mat)
        scene.collection.objects.link(bpy.data.objects.new(obj["name"], mesh))
    cam_data = bpy.data.cameras.new("camera")
    cam_data.sensor_fit = "VERTICAL"
    cam = data["camera"]
    cam_data.angle_y = math.radians(cam["fov_y"])
    cam_data.clip_start, cam_data.clip_end = cam["near"], cam["far"]
    cam_obj = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam_obj)
    scene.camera = cam_obj
    w, h = data["image"]["width"], data["image"]["height"]
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
    r.film_transparent = True
    r.use_motion_blur = False            # the Vector pass needs it off
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.filter_width = 0.01     # the narrowest pixel filter: each sample at a centre
    scene.cycles.seed = 0
    world = bpy.data.worlds.new("world")
    scene.world = world
    world.light_settings.distance = float(data.get("ao_radius", 0.5))
    layer = scene.view_layers[0]
    layer.use_pass_z = layer.use_pass_normal = layer.use_pass_diffuse_color = True
    layer.use_pass_vector = layer.use_pass_ambient_occlusion = True
    r.image_settings.file_format = "OPEN_EXR_MULTILAYER"
    r.image_settings.color_depth = "32"
    r.image_settings.exr_codec = "ZIP"
    entries = []
    eye, target = np.asarray(cam["position"], float), np.asarray(cam["look_at"], float)
    for k in range(args.frames):
        # frame k: the camera swung a few degrees about the target (motion vectors non-zero)
        a = math.radians(4.0 * k)
        rel = eye - target
        pos = target + np.array([rel[0] * math.cos(a) + rel[2] * math.sin(a), rel[1],
                                 -rel[0] * math.sin(a) + rel[2] * math.cos(a)])
        vm = view_matrix(pos, target, cam["up"])
        cam_world_b = C2B @ np.linalg.inv(vm)          # camera → Blender world
        frame = k + 1
        scene.frame_set(frame)
        cam_obj.matrix_world = Matrix([list(row) for row in cam_world_b])
        cam_obj.keyframe_insert("location", frame=frame)
        cam_obj.keyframe_insert("rotation_euler", frame=frame)
    for k in range(args.frames):
        frame = k + 1
        scene.frame_set(frame)
        # what a user exports: Blender's own world → camera matrix of the frame (Blender's
        # camera space is clao's view space; its world is Blender's Z-up one, in which the
        # Normal pass is written)
        w2c = np.array(cam_obj.matrix_world.inverted(), dtype=float)
        entries.append({"frame": frame, "view_matrix": np.round(w2c, 9).tolist(),
                        "projection": {"fov_y": math.degrees(cam_data.angle_y)}})
        r.filepath = str(out / f"frame.{frame:04d}.exr")
        bpy.ops.render.render(write_still=True)
    (out / "cameras.yaml").write_text(yaml.safe_dump(entries, sort_keys=False))
    (out / "conventions.yaml").write_text("preset: blender\ncameras: cameras.yaml\n")
    print(f"wrote {args.frames} frames, cameras.yaml and conventions.yaml to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
