"""A mesh's own colours as albedo (`material: {albedo: mesh}`): OBJ materials (`Kd`, linear),
textures and vertex colours (sRGB-decoded), per face, in both G-buffer stages; and the
mistakes `albedo: mesh` can make (a primitive, a mesh without colours), exit 2 with the line."""
from __future__ import annotations

import textwrap

import numpy as np
import pytest

import clao
from clao.errors import SceneError
from clao.graph.spec import graph_from_text
from clao.scene import load_scene, srgb_decode

# two quads facing +z, side by side with a gap: x in [-1.1, -0.1] and [0.1, 1.1]
QUADS_OBJ = """\
{head}
v -1.1 -0.5 0
v -0.1 -0.5 0
v -0.1 0.5 0
v -1.1 0.5 0
v 0.1 -0.5 0
v 1.1 -0.5 0
v 1.1 0.5 0
v 0.1 0.5 0
{vt}
{left}
f 1{t1} 2{t2} 3{t3} 4{t4}
{right}
f 5{t5} 6{t6} 7{t7} 8{t8}
"""


def _quads(tmp_path, *, head="", left="", right="", uv=None, name="quads.obj"):
    """The two quads as an OBJ; `uv` gives each of the 8 corners a texture coordinate."""
    ts = {f"t{i + 1}": "" for i in range(8)}
    vt = ""
    if uv is not None:
        vt = "\n".join(f"vt {u} {v}" for u, v in uv)
        ts = {f"t{i + 1}": f"/{i + 1}" for i in range(8)}
    p = tmp_path / name
    p.write_text(QUADS_OBJ.format(head=head, vt=vt, left=left, right=right, **ts))
    return p


def _scene_yaml(tmp_path, mesh, material="{albedo: mesh}"):
    p = tmp_path / "s.yaml"
    p.write_text(textwrap.dedent(f"""\
        camera: {{position: [0, 0, 3], look_at: [0, 0, 0], fov_y: 40}}
        image: {{width: 40, height: 16}}
        objects:
          - mesh: {mesh.name}
            material: {material}
        """))
    return p


def _albedo_image(scene, stage="gbuffer.embree", device=None):
    graph = graph_from_text(f"name: gb\nnodes:\n  gbuffer: {{stage: {stage}}}\n"
                            "outputs: {albedo: gbuffer.albedo, mask: gbuffer.mask}\n",
                            "<gbuffer graph>")
    out = clao.render(scene, graph, device=device).outputs
    return out["albedo"], out["mask"]


def _halves(albedo, mask):
    """Mean albedo over the hit pixels of the image's left and right halves."""
    w = albedo.shape[1]
    left, right = mask[:, : w // 2] > 0, mask[:, w // 2:] > 0
    assert left.sum() > 20 and right.sum() > 20
    return albedo[:, : w // 2][left].mean(0), albedo[:, w // 2:][right].mean(0)


RED, GREEN = (0.6, 0.1, 0.05), (0.1, 0.5, 0.2)


def _two_materials(tmp_path):
    (tmp_path / "quads.mtl").write_text(
        f"newmtl red\nKd {RED[0]} {RED[1]} {RED[2]}\n"
        f"newmtl green\nKd {GREEN[0]} {GREEN[1]} {GREEN[2]}\n")
    return _quads(tmp_path, head="mtllib quads.mtl", left="usemtl red", right="usemtl green")


class TestMaterials:
    def test_kd_is_linear_per_face(self, tmp_path):
        scene = load_scene(_scene_yaml(tmp_path, _two_materials(tmp_path)))
        left, right = _halves(*_albedo_image(scene))
        np.testing.assert_allclose(left, RED, atol=1 / 255)       # Kd 8-bit, not decoded
        np.testing.assert_allclose(right, GREEN, atol=1 / 255)

    def test_raycast_gbuffer_agrees(self, tmp_path, device):
        scene = load_scene(_scene_yaml(tmp_path, _two_materials(tmp_path)))
        a, mask_a = _albedo_image(scene, "gbuffer.raycast", device)
        b, mask_b = _albedo_image(scene)
        both = (mask_a > 0) & (mask_b > 0)
        np.testing.assert_array_equal(a[both], b[both])
        left, right = _halves(a, mask_a)
        np.testing.assert_allclose(left, RED, atol=1 / 255)
        np.testing.assert_allclose(right, GREEN, atol=1 / 255)

    def test_without_albedo_mesh_the_given_albedo_stands(self, tmp_path):
        path = _scene_yaml(tmp_path, _two_materials(tmp_path), "{albedo: [0.3, 0.3, 0.3]}")
        left, right = _halves(*_albedo_image(load_scene(path)))
        np.testing.assert_allclose([left, right], 0.3, atol=1e-6)

    def test_gltf_base_colour_is_linear(self, tmp_path):
        import trimesh
        from trimesh.visual import TextureVisuals
        from trimesh.visual.material import PBRMaterial
        m = trimesh.creation.box()
        m.visual = TextureVisuals(material=PBRMaterial(baseColorFactor=[0.2, 0.4, 0.6, 1.0]))
        m.export(tmp_path / "box.glb")
        obj = load_scene(_scene_yaml(tmp_path, tmp_path / "box.glb")).objects[0]
        np.testing.assert_allclose(obj.face_albedo, np.broadcast_to([0.2, 0.4, 0.6],
                                                                    (12, 3)), atol=1 / 255)

    def test_texture_is_srgb_decoded(self, tmp_path):
        import imageio.v3 as iio
        texels = np.array([[[200, 40, 20], [30, 180, 90]]], np.uint8)     # left | right
        iio.imwrite(tmp_path / "tex.png", texels)
        (tmp_path / "quads.mtl").write_text("newmtl t\nKd 1 1 1\nmap_Kd tex.png\n")
        uv = [(0.25, 0.5)] * 4 + [(0.75, 0.5)] * 4
        mesh = _quads(tmp_path, head="mtllib quads.mtl", left="usemtl t", uv=uv)
        left, right = _halves(*_albedo_image(load_scene(_scene_yaml(tmp_path, mesh))))
        np.testing.assert_allclose(left, srgb_decode(texels[0, 0] / 255), atol=1e-3)
        np.testing.assert_allclose(right, srgb_decode(texels[0, 1] / 255), atol=1e-3)


class TestVertexColours:
    def _ply(self, tmp_path, colours):
        import trimesh
        v = np.array([[-1.1, -0.5, 0], [-0.1, -0.5, 0], [-0.1, 0.5, 0], [-1.1, 0.5, 0],
                      [0.1, -0.5, 0], [1.1, -0.5, 0], [1.1, 0.5, 0], [0.1, 0.5, 0]])
        f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
        m = trimesh.Trimesh(v, f, vertex_colors=np.asarray(colours, np.uint8), process=False)
        path = tmp_path / "coloured.ply"
        m.export(path)
        return path

    def test_decoded_and_averaged_per_face(self, tmp_path):
        red, green = [220, 40, 30, 255], [40, 200, 60, 255]
        path = self._ply(tmp_path, [red] * 4 + [green] * 4)
        left, right = _halves(*_albedo_image(load_scene(_scene_yaml(tmp_path, path))))
        np.testing.assert_allclose(left, srgb_decode(np.array(red[:3]) / 255), atol=1e-4)
        np.testing.assert_allclose(right, srgb_decode(np.array(green[:3]) / 255), atol=1e-4)

    def test_a_face_is_the_mean_of_its_decoded_corners(self, tmp_path):
        corners = [[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255], [255, 255, 255, 255]]
        path = self._ply(tmp_path, corners * 2)
        obj = load_scene(_scene_yaml(tmp_path, path)).objects[0]
        decoded = srgb_decode(np.array(corners)[:, :3] / 255)
        np.testing.assert_allclose(obj.face_albedo[0], decoded[[0, 1, 2]].mean(0), atol=1e-6)


class TestMistakes:
    def test_mesh_without_colours(self, tmp_path):
        path = _scene_yaml(tmp_path, _quads(tmp_path))
        with pytest.raises(SceneError) as info:
            load_scene(path)
        e = info.value
        assert e.line == 4 and "no materials" in e.message and "albedo: [r, g, b]" in e.fix

    def test_texture_coordinates_without_a_material_are_no_colours(self, tmp_path):
        """trimesh gives such a file a grey stand-in material: not the mesh's colour."""
        mesh = _quads(tmp_path, uv=[(0.5, 0.5)] * 8)
        with pytest.raises(SceneError, match="no materials"):
            load_scene(_scene_yaml(tmp_path, mesh))

    def test_primitive(self, tmp_path):
        p = tmp_path / "s.yaml"
        p.write_text("objects:\n  - primitive: sphere\n    material: {albedo: mesh}\n")
        with pytest.raises(SceneError) as info:
            load_scene(p)
        assert info.value.line == 2 and "primitive" in info.value.message

    def test_misspelt(self, tmp_path):
        with pytest.raises(SceneError) as info:
            load_scene(_scene_yaml(tmp_path, _quads(tmp_path), "{albedo: meshes}"))
        assert info.value.line == 5 and "albedo" in info.value.message
