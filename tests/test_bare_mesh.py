"""A bare mesh that looks right: an AO radius scaled to the mesh (5 % of its bounding-box
diagonal) for every AO node and the reference, written into scene.yaml; an interior (a mesh
that encloses its centre) framed from inside with no ground plane; albedo from the mesh's
own materials; and the written scene.yaml rendering the same image."""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

import clao
from clao.cli import main
from clao.scene import AO_RADIUS_FRACTION, INTERIOR_FOV_Y, load_scene

SIZE = "96x64"


def _box(extents, inward=False, drop_side=None):
    """A box mesh; `inward`: faces turned to its inside (a room); `drop_side` (+z or -x,
    ...): that wall left out (an open side)."""
    import trimesh
    m = trimesh.creation.box(extents=extents)
    if inward:
        m.invert()
    if drop_side:
        axis = "xyz".index(drop_side[1])
        sign = 1.0 if drop_side[0] == "+" else -1.0
        wall = np.all(np.isclose(m.vertices[m.faces][:, :, axis] * sign, extents[axis] / 2),
                      axis=1)
        m.update_faces(~wall)
    return m


def _write(tmp_path, mesh, name="room.obj"):
    path = tmp_path / name
    mesh.export(path)
    return path


def _render(path, out, *extra):
    return main(["render", str(path), "--size", SIZE, "--out", str(out), "--no-progress",
                 *extra])


def _inside(point, lo, hi) -> bool:
    return bool(np.all(point >= lo) and np.all(point <= hi))


class TestInterior:
    def test_a_closed_room_is_seen_from_inside(self, tmp_path):
        room = _box((6.0, 3.0, 4.0), inward=True)
        scene = load_scene(_write(tmp_path, room))
        assert len(scene.objects) == 1                        # no ground plane
        c = scene.camera
        assert _inside(c.position, *room.bounds) and c.fov_y == INTERIOR_FOV_Y
        view = (c.look_at - c.position) / np.linalg.norm(c.look_at - c.position)
        assert np.allclose(np.abs(view), [1, 0, 0], atol=1e-6)     # along the longest extent
        # a bit below the middle, and backed away from the centre against the view
        assert -1.5 < c.position[1] < 0.0 and np.dot(c.position, view) < -1.0

    def test_an_open_side_is_where_it_is_seen_from(self, tmp_path):
        """A room missing its +z wall (the Cornell box's open front) is looked into through
        the opening, though x is its longest extent."""
        room = _box((6.0, 3.0, 4.0), inward=True, drop_side="+z")
        scene = load_scene(_write(tmp_path, room))
        c = scene.camera
        view = c.look_at - c.position
        assert len(scene.objects) == 1 and view[2] < 0 and abs(view[0]) < 1e-6
        assert _inside(c.position, *room.bounds) and c.position[2] > 1.0

    def test_the_camera_is_not_put_inside_a_solid(self, tmp_path):
        """A solid block stands where the first eye height (0.4 of the room's height) would
        be: the camera goes to the next height that is in the open."""
        import trimesh
        room = _box((6.0, 3.0, 4.0), inward=True)
        block = _box((1.0, 1.35, 1.0))            # y from -1.5 to -0.15 (0.45 of the height)
        block.apply_translation([0.0, -1.5 + 1.35 / 2, 0.0])
        scene = load_scene(_write(tmp_path, trimesh.util.concatenate([room, block])))
        c = scene.camera
        assert len(scene.objects) == 1
        assert not _inside(c.position, *block.bounds)
        assert c.position[1] == pytest.approx(0.0)                 # 0.5 of the height

    def test_a_solid_object_is_not_an_interior(self, tmp_path):
        """From inside a closed object every ray hits it, but from the back: an object."""
        scene = load_scene(_write(tmp_path, _box((2.0, 1.0, 1.0)), "block.obj"))
        assert [o.name for o in scene.objects] == ["block", "ground"]
        assert not _inside(scene.camera.position, *_box((2.0, 1.0, 1.0)).bounds)

    def test_renders_mostly_geometry_and_round_trips(self, tmp_path):
        room = _box((6.0, 3.0, 4.0), inward=True, drop_side="+z")
        path = _write(tmp_path, room)
        out, again = tmp_path / "out", tmp_path / "again"
        outputs = ["--output", "ao", "--output", "image", "--output", "gbuffer.mask"]
        assert _render(path, out, *outputs) == 0
        assert np.load(out / "gbuffer.mask.npy").mean() > 0.95
        assert _render(out / "scene.yaml", again, *outputs) == 0
        for name in ("ao", "image", "gbuffer.mask"):
            assert np.array_equal(np.load(out / f"{name}.npy"), np.load(again / f"{name}.npy"))


def _diagonal(path) -> float:
    import trimesh
    lo, hi = trimesh.load(str(path), force="mesh").bounds
    return float(np.linalg.norm(hi - lo))


def _stage_params(out, node) -> dict:
    rep = json.loads((out / "report.json").read_text())
    return next(s["params"] for s in rep["stages"] if s["node"] == node)


class TestRadius:
    @pytest.fixture
    def scan(self, tmp_path):
        """A 15 cm ellipsoid, off the origin, as a user's scan would be."""
        import trimesh
        m = trimesh.creation.icosphere(subdivisions=2, radius=0.075)
        m.apply_scale([1.0, 0.8, 0.6])
        m.apply_translation([3.0, 1.2, -2.0])
        return _write(tmp_path, m, "scan.obj")

    def test_scaled_to_the_mesh_and_written(self, scan, tmp_path):
        assert _render(scan, tmp_path / "o", "--output", "ao") == 0
        written = yaml.safe_load((tmp_path / "o" / "scene.yaml").read_text())
        assert written["ao_radius"] == pytest.approx(AO_RADIUS_FRACTION * _diagonal(scan),
                                                     rel=5e-3)
        assert _stage_params(tmp_path / "o", "ssao")["radius"] == written["ao_radius"]

    @pytest.mark.parametrize("graph,node,param", [("gtao", "gtao", "radius"),
                                                  ("hbao", "hbao", "radius"),
                                                  ("sao", "sao", "radius"),
                                                  ("vbao", "vbao", "radius"),
                                                  ("rtao", "rtao", "max_distance")])
    def test_every_technique_and_the_reference_use_it(self, scan, tmp_path, graph, node,
                                                      param):
        out = tmp_path / graph
        extra = ["--set", "rtao.samples=4"] if graph == "rtao" else []
        assert _render(scan, out, "--graph", graph, "--output", "ao", *extra) == 0
        written = yaml.safe_load((out / "scene.yaml").read_text())["ao_radius"]
        assert _stage_params(out, node)[param] == written

    def test_set_still_wins(self, scan, tmp_path):
        out = tmp_path / "o"
        assert _render(scan, out, "--graph", "gtao", "--output", "ao", "--set",
                       "gtao.radius=0.05") == 0
        assert _stage_params(out, "gtao")["radius"] == 0.05

    def test_ssao_sees_occluders_at_the_mesh_scale(self, scan, tmp_path):
        """The graph's SSAO bias (0.025) is larger than this mesh's radius: unscaled, SSAO
        finds next to no occluder (mean AO 0.9997); scaled with the radius, it tests at the
        mesh's scale. Shown with the seed's depth test (`nearest`), where the bias alone
        separates a surface from its own taps: scaled, that test darkens this faceted
        ellipsoid (mean 0.905, ray-traced truth 0.995); the default `gradient` test gives
        0.9995 there."""
        out = tmp_path / "o"
        nearest = ("--set", "ssao.depth_test=nearest")
        assert _render(scan, out, "--output", "ao_raw", *nearest) == 0
        assert np.load(out / "ao_raw.npy").mean() < 0.95
        assert _render(scan, out, "--output", "ao_raw", "--set", "ssao.bias=0.025",
                       *nearest) == 0
        assert np.load(out / "ao_raw.npy").mean() > 0.99


class TestSharedMeshes:
    @pytest.mark.parametrize("name", ["stanford-bunny", "dragon", "spot"])
    def test_objects_get_a_ground_and_a_radius_of_their_size(self, shared_scenes, name):
        path = shared_scenes / f"{name}.obj"
        scene = load_scene(path)
        assert [o.name for o in scene.objects][1:] == ["ground"]
        assert scene.ao_radius == pytest.approx(AO_RADIUS_FRACTION * _diagonal(path),
                                                rel=5e-3)       # 3 significant figures

    def test_dragon_and_bunny_radii_differ_by_their_sizes(self, shared_scenes):
        bunny = load_scene(shared_scenes / "stanford-bunny.obj").ao_radius
        dragon = load_scene(shared_scenes / "dragon.obj").ao_radius
        assert 0.005 < bunny < 0.03 and 0.4 < dragon < 2.0

    @pytest.mark.parametrize("name", ["sponza_dabrovic", "cornell_box"])
    def test_interiors_are_seen_from_inside(self, shared_scenes, tmp_path, name):
        path = shared_scenes / f"{name}.obj"
        scene = load_scene(path)
        lo = np.min([o.vertices.min(0) for o in scene.objects], axis=0)
        hi = np.max([o.vertices.max(0) for o in scene.objects], axis=0)
        assert len(scene.objects) == 1 and _inside(scene.camera.position, lo, hi)
        assert _render(path, tmp_path, "--output", "gbuffer.mask") == 0
        assert np.load(tmp_path / "gbuffer.mask.npy").mean() > 0.85

    def test_cornell_box_has_its_red_and_green_walls(self, shared_scenes, tmp_path):
        path = shared_scenes / "cornell_box.obj"
        out, again = tmp_path / "o", tmp_path / "again"
        outputs = ["--output", "gbuffer.albedo", "--output", "image", "--output", "ao"]
        assert _render(path, out, *outputs) == 0
        albedo = np.load(out / "gbuffer.albedo.npy")
        h, w = albedo.shape[:2]
        band = albedo[h // 3: 2 * h // 3]                  # the walls, not floor or ceiling
        left, right = band[:, : w // 8].mean((0, 1)), band[:, -w // 8:].mean((0, 1))
        assert left[0] > 3 * left[1] and right[1] > 2 * right[0]
        written = yaml.safe_load((out / "scene.yaml").read_text())
        assert written["objects"][0]["material"] == {"albedo": "mesh"}
        assert _render(out / "scene.yaml", again, *outputs) == 0
        for name in ("gbuffer.albedo", "image", "ao"):
            assert np.array_equal(np.load(out / f"{name}.npy"), np.load(again / f"{name}.npy"))


def test_meshes_without_colours_write_no_material(tmp_path):
    out = tmp_path / "o"
    assert _render(_write(tmp_path, _box((2.0, 1.0, 1.0))), out, "--output", "ao") == 0
    written = yaml.safe_load((out / "scene.yaml").read_text())
    assert "material" not in written["objects"][0]


def test_written_scene_says_how_its_radius_was_chosen(tmp_path):
    r = clao.render(str(_write(tmp_path, _box((2.0, 1.0, 1.0)))), size=(16, 8),
                    outputs=["ao"], out_dir=tmp_path / "o")
    assert r.outputs["ao"].shape == (8, 16)
    text = (tmp_path / "o" / "scene.yaml").read_text()
    assert "ao_radius: 5% of the mesh's bounding-box diagonal" in text
    assert "&id" not in text                  # plain YAML, no anchors for a user to untangle
