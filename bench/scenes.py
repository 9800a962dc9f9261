"""Scene files for benchmarks that use the real meshes in ../shared/scenes (not packaged:
a user's checkout lacks them). Each function writes a scene YAML and returns its path, or
None when the meshes are absent."""
from __future__ import annotations

import tempfile
from pathlib import Path

import os

# ../shared/scenes beside the checkout; $CLAO_SHARED_SCENES where the meshes lie elsewhere
SHARED = Path(os.environ.get("CLAO_SHARED_SCENES") or
              Path(__file__).resolve().parents[1].parent / "shared" / "scenes")

SCENES = {
    "sponza": """\
name: sponza
camera: {{position: [-11.0, 2.2, -0.4], look_at: [6.0, 4.0, 0.6], fov_y: 65, near: 0.05, far: 200}}
image: {{width: 1280, height: 720}}
objects:
  - {{mesh: {dir}/sponza_dabrovic.obj, material: {{albedo: [0.75, 0.72, 0.66]}}}}
lights:
  - {{type: directional, direction: [0.3, -1.0, 0.2], intensity: 0.8}}
""",
    "dragon": """\
name: dragon
camera: {{position: [0.0, 7.0, 18.0], look_at: [0.0, 4.0, 0.0], fov_y: 50, near: 0.05, far: 200}}
image: {{width: 1280, height: 720}}
objects:
  - {{mesh: {dir}/dragon.obj, normals: smooth, material: {{albedo: [0.8, 0.7, 0.5]}}}}
  - {{primitive: plane, size: [60, 60], material: {{albedo: [0.7, 0.7, 0.7]}}}}
lights:
  - {{type: directional, direction: [-0.4, -1.0, -0.5], intensity: 0.8}}
""",
    "sponza_orbit": """\
name: sponza_orbit
camera_path: {{orbit: {{center: [0.0, 3.0, 0.0], radius: 3.0, height: 0.5, turns: 1.0}},
               fov_y: 65, near: 0.05, far: 200}}
image: {{width: 640, height: 360}}
ao_radius: 1.5
objects:
  - {{mesh: {dir}/sponza_dabrovic.obj, material: {{albedo: [0.75, 0.72, 0.66]}}}}
lights:
  - {{type: directional, direction: [0.3, -1.0, 0.2], intensity: 0.8}}
""",
    "cornell": """\
name: cornell
camera: {{position: [0.0, 1.0, 3.9], look_at: [0.0, 1.0, 0.0], fov_y: 39, near: 0.05, far: 100}}
image: {{width: 1280, height: 720}}
objects:
  - {{mesh: {dir}/cornell_box.obj, normals: face}}
lights:
  - {{type: point, position: [0.0, 1.9, 0.0], intensity: 0.9}}
""",
}


def scene_file(name: str) -> Path | None:
    if not SHARED.is_dir():
        return None
    out = Path(tempfile.gettempdir()) / f"clao_bench_{name}.yaml"
    out.write_text(SCENES[name].format(dir=SHARED))
    return out
