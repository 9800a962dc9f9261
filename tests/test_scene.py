"""Scene files: primitives, transforms, meshes, and every bad input naming its line."""
from __future__ import annotations

import textwrap

import numpy as np
import pytest

from clao.errors import SceneError
from clao.scene import TransformSpec, load_scene, transform_matrix


def _write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def _err(tmp_path, text) -> SceneError:
    with pytest.raises(SceneError) as info:
        load_scene(_write(tmp_path, text))
    return info.value


def test_demo_loads():
    s = load_scene("demo")
    assert s.triangle_count > 1000 and s.lights and s.effects == {"ao": True, "shading": True}


def test_thin_scene_loads_with_thin_boxes_and_single_triangle_blades():
    """The packaged thin-geometry scene (bench/suite.yaml's held-out `thin`): pickets 2 cm
    thick, and grass blades that are single triangles (no thickness at all)."""
    s = load_scene("thin")
    by_name = {o.name: o for o in s.objects}
    grass = by_name["grass"]
    assert len(grass.faces) >= 100 and len(grass.vertices) == 3 * len(grass.faces)
    edges = grass.vertices[grass.faces]
    assert (np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1) < 0.013).all()   # thin bases
    pickets = [o for n, o in by_name.items() if n.startswith("picket_")]
    assert len(pickets) > 20
    ext = pickets[0].vertices.max(0) - pickets[0].vertices.min(0)
    assert np.isclose(ext.min(), 0.02, atol=1e-6)


def test_transform_order_is_T_R_S():
    m = transform_matrix(TransformSpec(translate=(1, 2, 3), rotate=(90, 0, 0), scale=2))
    p = m @ np.array([0, 1, 0, 1.0])          # scale → (0,2,0); Rx(90) → (0,0,2); +T
    assert np.allclose(p[:3], [1, 2, 5])
    m = transform_matrix(TransformSpec(rotate=(90, 90, 0)))   # X first, then Y
    assert np.allclose(m[:3, :3] @ [0, 1, 0], [1, 0, 0], atol=1e-12)


def test_matrix_transform_and_normals(tmp_path):
    s = load_scene(_write(tmp_path, """\
        objects:
          - primitive: plane
            size: [2, 2]
            transform: {matrix: [[1,0,0,0],[0,1,0,3],[0,0,1,0],[0,0,0,1]]}
        """))
    assert np.allclose(s.objects[0].vertices[:, 1], 3)
    n = s.corner_normals()
    assert np.allclose(n[..., 1], 1)


def test_mesh_relative_path(tmp_path):
    import trimesh
    trimesh.creation.box().export(tmp_path / "cube.stl")
    s = load_scene(_write(tmp_path, "objects:\n  - {mesh: cube.stl}\n"))
    assert s.triangle_count == 12 and not s.objects[0].smooth


class TestBadInput:
    def test_unknown_key_did_you_mean(self, tmp_path):
        e = _err(tmp_path, "camera: {fov: 50}\n")
        assert e.line == 1 and "fov_y" in e.fix

    def test_unknown_nested_key_line(self, tmp_path):
        e = _err(tmp_path, "objects:\n  - primitive: sphere\n    radiuss: 1\n")
        assert e.line == 3 and "radius" in e.fix

    def test_wrong_type(self, tmp_path):
        e = _err(tmp_path, "image:\n  width: wide\n  height: 10\n")
        assert e.line == 2 and "width" in e.message

    def test_zero_size_image(self, tmp_path):
        e = _err(tmp_path, "image: {width: 0, height: 10}\n")
        assert "width" in e.message

    def test_missing_mesh(self, tmp_path):
        e = _err(tmp_path, "objects:\n  - {primitive: plane}\n  - {mesh: nope.obj}\n")
        assert e.line == 3 and "not found" in e.message

    def test_unsupported_format(self, tmp_path):
        (tmp_path / "m.xyzzy").write_text("hello")
        e = _err(tmp_path, "objects:\n  - {mesh: m.xyzzy}\n")
        assert "cannot load mesh" in e.message and e.line == 2

    def test_mesh_without_faces(self, tmp_path):
        (tmp_path / "pts.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
        e = _err(tmp_path, "objects:\n  - {mesh: pts.obj}\n")
        assert "no triangles" in e.message or "cannot load" in e.message

    def test_nan_vertices_rejected(self, tmp_path):
        (tmp_path / "nan.obj").write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
        e = _err(tmp_path, "objects:\n  - {mesh: nan.obj}\n")
        assert "NaN" in e.message and "line 2" in e.message     # not "no triangles"

    def test_both_mesh_and_primitive(self, tmp_path):
        e = _err(tmp_path, "objects:\n  - {primitive: box, mesh: a.obj}\n")
        assert "exactly one" in e.message

    def test_camera_degenerate(self, tmp_path):
        e = _err(tmp_path, "camera: {position: [0,0,0], look_at: [0,0,0]}\n")
        assert "look_at" in e.message

    def test_malformed_yaml(self, tmp_path):
        e = _err(tmp_path, "camera: [1, 2\n")
        assert "not valid YAML" in e.message

    def test_unknown_packaged_name(self):
        with pytest.raises(SceneError, match="no scene file or packaged scene"):
            load_scene("no_such_scene")

    def test_point_light_needs_position(self, tmp_path):
        e = _err(tmp_path, "lights:\n  - {type: point}\n")
        assert "position" in e.message and e.line == 2
