"""Frames: camera paths, `render --frames`, motion vectors (kernel vs twin, and that they
reproject a surface point onto itself), the per-frame noise, and the plan's view of
stateful stages. Small images (<= 96x64) on every device."""
from __future__ import annotations

import json

import numpy as np
import pytest

import clao
from clao.cli import main
from clao.errors import SceneError
from clao.reference.motion import motion_vectors, previous_from_current
from clao.scene import scene_from_dict
from clao.graph.spec import graph_from_text

from seeds import get_seed, seed_note

OBJECTS = [{"primitive": "plane", "size": [8, 8]},
           {"primitive": "sphere", "radius": 0.6, "subdivisions": 3,
            "transform": {"translate": [0, 0.6, 0]}},
           {"primitive": "box", "extents": [1, 1, 1], "transform": {"translate": [1.4, 0.5, 0.3]}}]
ORBIT = {"orbit": {"center": [0, 0.5, 0], "radius": 4, "height": 2, "turns": 0.25},
         "fov_y": 50}


def orbit_scene(width=64, height=48, path=ORBIT):
    return scene_from_dict({"camera_path": path, "image": {"width": width, "height": height},
                            "objects": OBJECTS})


def write_scene(tmp_path, path=ORBIT, name="orbit.yaml"):
    import yaml
    f = tmp_path / name
    f.write_text(yaml.safe_dump({"camera_path": path, "image": {"width": 64, "height": 48},
                                 "objects": OBJECTS}))
    return f


class TestCameraPath:
    def test_orbit_positions(self):
        s = orbit_scene()
        cams = [s.frame_camera(k, 3) for k in range(3)]
        np.testing.assert_allclose(cams[0].position, [0, 2.5, 4], atol=1e-12)
        np.testing.assert_allclose(cams[2].position, [4, 2.5, 0], atol=1e-12)
        r = [np.hypot(c.position[0], c.position[2]) for c in cams]
        np.testing.assert_allclose(r, 4.0)
        assert all(np.allclose(c.look_at, [0, 0.5, 0]) for c in cams)
        assert s.camera.position.tolist() == cams[0].position.tolist()   # still render: start

    def test_keys_are_passed_through_and_the_motion_is_smooth(self):
        keys = [{"time": 0, "position": [0, 1, 5], "look_at": [0, 0, 0]},
                {"time": 1, "position": [1, 1, 5], "look_at": [0, 0, 0]},
                {"time": 3, "position": [3, 1, 4], "look_at": [0, 0.5, 0]}]
        s = orbit_scene(path={"keys": keys})
        path = s.camera_path
        for k in keys:                      # frame k/(N-1) lands on the key at its time
            c = path.at(k["time"] / 3)
            np.testing.assert_allclose(c.position, k["position"], atol=1e-12)
            np.testing.assert_allclose(c.look_at, k["look_at"], atol=1e-12)
        # C1 at the inner key: the velocity from the left equals the one from the right
        h = 1e-6
        left = (path.at(1 / 3).position - path.at(1 / 3 - h).position) / h
        right = (path.at(1 / 3 + h).position - path.at(1 / 3).position) / h
        np.testing.assert_allclose(left, right, rtol=1e-4, atol=1e-4)

    def test_still_camera_gives_n_equal_frames(self):
        s = scene_from_dict({"objects": OBJECTS})
        assert all(np.array_equal(s.frame_camera(k, 4).position, s.camera.position)
                   for k in range(4))

    @pytest.mark.parametrize("path, words", [
        ({"keys": [{"time": 1, "position": [0, 1, 5], "look_at": [0, 0, 0]},
                   {"time": 1, "position": [1, 1, 5], "look_at": [0, 0, 0]}]}, "increase"),
        ({"orbit": {"radius": 2}, "keys": [{"time": 0, "position": [0, 1, 5],
                                            "look_at": [0, 0, 0]}]}, "either keys"),
        ({"orbit": {"radius": -1}}, "radius"),
        ({"orbit": {"radius": 2, "height": 0}, "up": [1, 0, 0]}, "up"),
    ])
    def test_bad_paths_are_scene_errors(self, path, words):
        with pytest.raises(SceneError) as e:
            orbit_scene(path=path)
        assert words in str(e.value)

    def test_bad_path_on_the_command_line_names_the_file(self, tmp_path, capsys):
        f = write_scene(tmp_path, {"keys": [{"time": 0, "position": [0, 1, 5],
                                             "look_at": [0, 0, 0]},
                                            {"time": -1, "position": [1, 1, 5],
                                             "look_at": [0, 0, 0]}]})
        code = main(["render", str(f), "--frames", "2", "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert code == 2 and "orbit.yaml" in err and "increase" in err
        assert "Traceback" not in err and not (tmp_path / "o").exists()


class TestMotion:
    def test_kernel_matches_twin(self, device, gbuffer_small):
        from clao.core.context import RunContext
        from clao.core.image import Image
        from clao.stages.gbuffer_raycast import cl_float4
        seed = get_seed()
        rng = np.random.default_rng(seed)
        g, view = gbuffer_small
        a = rng.uniform(-0.2, 0.2, 3)
        c, s = np.cos(a), np.sin(a)
        rot = np.array([[c[1], 0, s[1]], [0, 1, 0], [-s[1], 0, c[1]]]) @ \
            np.array([[1, 0, 0], [0, c[0], -s[0]], [0, s[0], c[0]]])
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = rot, rng.uniform(-0.3, 0.3, 3)
        want = motion_vectors(g["position"], g["depth"], view, m)
        ctx = RunContext(device=device, view=view, node="motion")
        pos, dep = Image.from_host(g["position"]), Image.from_host(g["depth"])
        out = ctx.alloc(g["depth"].shape + (2,))
        k = device.kernel("motion.cl", "gbuffer_motion")
        ctx.launch_image(k, view.width, view.height, pos.device_buffer(ctx),
                         dep.device_buffer(ctx), out.buf, *view.kernel_args(),
                         *(cl_float4(np.asarray(r, np.float32)) for r in m[:3]))
        got = out.host_array(ctx)
        for img in (pos, dep, out):
            img.release()
        err = np.abs(got - want).max()
        assert err < 2e-3, f"motion kernel vs twin: max |diff| {err} px {seed_note(seed)}"
        assert np.all(got[g["mask"] == 0] == 0)

    def test_motion_reprojects_onto_the_same_surface_point(self):
        """Frame 1's pixel + its motion, looked up (bilinearly) in frame 0's G-buffer, is the
        same world point, on an orbit; an independent check of the sign and the pixel
        convention, from the two frames' G-buffers and cameras only."""
        scene = orbit_scene(96, 64)
        r = clao.render(scene, "gtao", device="cpu", frames=12,
                        outputs=["gbuffer.position", "gbuffer.motion", "gbuffer.depth"])
        f0, f1 = r.frames[:2]
        m = f1.outputs["gbuffer.motion"]
        assert np.all(f0.outputs["gbuffer.motion"] == 0)        # a first frame
        inv1 = np.linalg.inv(f1.camera.view_matrix)
        inv0 = np.linalg.inv(f0.camera.view_matrix)
        world1 = f1.outputs["gbuffer.position"].astype(np.float64) @ inv1[:3, :3].T + inv1[:3, 3]
        world0 = f0.outputs["gbuffer.position"].astype(np.float64) @ inv0[:3, :3].T + inv0[:3, 3]
        d0, d1 = f0.outputs["gbuffer.depth"], f1.outputs["gbuffer.depth"]
        h, w = d1.shape
        ii, jj = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        x, y = jj + m[..., 0], ii + m[..., 1]                   # among centres k + 0.5
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        fx, fy = (x - x0)[..., None], (y - y0)[..., None]
        ok = np.isfinite(d1) & (x0 >= 0) & (y0 >= 0) & (x0 + 1 < w) & (y0 + 1 < h)
        x0, y0 = np.clip(x0, 0, w - 2), np.clip(y0, 0, h - 2)
        taps = [(y0, x0), (y0, x0 + 1), (y0 + 1, x0), (y0 + 1, x0 + 1)]
        dt = np.stack([d0[a, b] for a, b in taps])
        with np.errstate(invalid="ignore"):
            ok &= np.isfinite(dt).all(0) & (dt.max(0) - dt.min(0) < 0.05 * dt.min(0))
        p = ((1 - fx) * (1 - fy) * world0[taps[0]] + fx * (1 - fy) * world0[taps[1]]
             + (1 - fx) * fy * world0[taps[2]] + fx * fy * world0[taps[3]])
        dist = np.linalg.norm(p - world1, axis=-1)[ok] / d1[ok]
        assert ok.mean() > 0.4
        assert np.median(dist) < 2e-3, np.median(dist)
        assert np.abs(m).max() > 1.0                                 # the camera did move

    def test_raycast_and_embree_agree(self, device):
        scene = orbit_scene(64, 48)
        out = {}
        for stage in ("gbuffer.raycast", "gbuffer.embree"):
            g = graph_from_text(
                f"name: m\nnodes:\n  gbuffer: {{stage: {stage}}}\n"
                "outputs: {motion: gbuffer.motion, mask: gbuffer.mask}\n", "<m>")
            r = clao.render(scene, g, device=device, frames=2)
            out[stage] = r.frames[1].outputs
        both = (out["gbuffer.raycast"]["mask"] > 0) & (out["gbuffer.embree"]["mask"] > 0)
        diff = np.abs(out["gbuffer.raycast"]["motion"] - out["gbuffer.embree"]["motion"])
        assert np.median(diff[both]) < 1e-3 and np.abs(out["gbuffer.embree"]["motion"]).max() > 1

    def test_identity_gives_zero(self, gbuffer_small):
        g, view = gbuffer_small
        vm = np.eye(4)
        assert np.all(motion_vectors(g["position"], g["depth"], view,
                                     previous_from_current(vm, vm)) == 0)


class TestRenderFrames:
    def test_cli_writes_every_frame_sheet_preview_and_report(self, tmp_path, capsys):
        f = write_scene(tmp_path)
        out = tmp_path / "o"
        code = main(["render", str(f), "--graph", "gtao_temporal", "--frames", "3",
                     "--out", str(out), "--device", "cpu", "--output", "ao",
                     "--output", "gbuffer.motion"])
        text = capsys.readouterr()
        assert code == 0, text.err
        for k in range(3):
            d = out / "frames" / f"{k:04d}"
            assert (d / "ao.npy").is_file() and (d / "ao.png").is_file()
            assert (d / "gbuffer.motion.npy").is_file() and (d / "report.json").is_file()
            assert np.load(d / "gbuffer.motion.npy").shape == (48, 64, 2)
        assert (out / "contact.png").is_file() and (out / "preview.gif").is_file()
        import imageio.v3 as iio
        assert iio.imread(out / "preview.gif").shape[0] == 3
        rep = json.loads((out / "report.json").read_text())
        assert rep["frames"] == 3 and len(rep["per_frame"]) == 3 and rep["camera_path"]
        assert rep["stateful"] == {"temporal": ["ao", "length", "depth", "normal"]}
        assert rep["total_device_ms"] == pytest.approx(
            sum(p["total_device_ms"] for p in rep["per_frame"]))
        assert not [p for p in out.iterdir() if p.name.startswith(".")]

    def test_frame_zero_is_the_single_render(self):
        """Per-frame noise is 0 at frame 0: the first frame equals a still render."""
        scene = orbit_scene()
        for graph in ("gtao", "ssao", "hbao", "vbao", "sao"):
            still = clao.render(scene, graph, device="cpu", outputs=["ao"]).outputs["ao"]
            seq = clao.render(scene, graph, device="cpu", outputs=["ao"], frames=2)
            assert np.array_equal(seq.frames[0].outputs["ao"], still), graph
            assert not np.array_equal(seq.frames[1].outputs["ao"], still), graph

    def test_frames_against_per_frame_references(self, tmp_path, capsys, monkeypatch):
        """`render --frames N --reference S`: each frame against the reference of its own
        camera, written as a single `render --reference` writes it (error images,
        reference.npy) with the metrics in its report.json; DIR/report.json holds the
        means over frames, each frame's MAE and the temporal metrics. Frame 1's reference
        equals one computed afresh (another cache) by `render --reference` of a still scene
        at frame 1's camera (within 1e-6: the same estimator and seed), and the MAE is the
        frame's AO against it."""
        import yaml
        monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
        path = {**ORBIT, "orbit": {**ORBIT["orbit"], "turns": 0.05}}
        f = tmp_path / "orbit.yaml"
        f.write_text(yaml.safe_dump({"camera_path": path, "image": {"width": 32,
                                     "height": 24}, "objects": OBJECTS}))
        out = tmp_path / "o"
        code = main(["render", str(f), "--graph", "gtao", "--frames", "3", "--reference",
                     "16", "--out", str(out), "--device", "cpu", "--no-progress"])
        text = capsys.readouterr()
        assert code == 0, text.err
        assert "against each frame's reference" in text.out
        rep = json.loads((out / "report.json").read_text())
        maes = []
        for k in range(3):
            d = out / "frames" / f"{k:04d}"
            for name in ("ao_error.png", "compare.png", "reference.npy", "reference.png"):
                assert (d / name).is_file(), (k, name)
            assert not (d / "gbuffer.depth.npy").exists()   # read for the metrics, not written
            fr = json.loads((d / "report.json").read_text())["reference"]
            assert fr["samples"] == 16 and fr["mae"] > 0
            assert rep["per_frame"][k]["mae"] == fr["mae"]
            maes.append(fr["mae"])
        assert rep["reference"]["mae_frames"] == pytest.approx(maes, abs=1e-9)
        assert rep["reference"]["mean"]["mae"] == pytest.approx(np.mean(maes), abs=1e-9)
        assert rep["reference"]["camera_still"] is False
        assert rep["reference"]["temporal_instability"] is not None
        # frame 1's reference, afresh: a still scene at frame 1's camera
        cam = json.loads((out / "frames" / "0001" / "report.json").read_text())["camera"]
        still = tmp_path / "still.yaml"
        still.write_text(yaml.safe_dump({"camera": cam, "image": {"width": 32, "height": 24},
                                         "objects": OBJECTS}))
        monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache2"))
        code = main(["render", str(still), "--graph", "gtao", "--reference", "16", "--out",
                     str(tmp_path / "one"), "--device", "cpu", "--no-progress"])
        assert code == 0, capsys.readouterr().err
        d1 = out / "frames" / "0001"
        again = np.load(tmp_path / "one" / "reference.npy")
        assert np.abs(np.load(d1 / "reference.npy") - again).max() <= 1e-6
        from clao.evidence.metrics import compare
        gmask = clao.render(str(still), "gtao", device="cpu",
                            outputs=["gbuffer.mask"]).outputs["gbuffer.mask"]
        m = compare(np.load(d1 / "ao.npy"), again, gmask)
        assert maes[1] == pytest.approx(m["mae"], abs=1e-6)

    def test_bad_frames_value(self, tmp_path, capsys):
        code = main(["render", "--frames", "0", "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert code == 2 and "--frames" in err and not (tmp_path / "o").exists()
        with pytest.raises(clao.errors.UserError):
            clao.render("demo", frames=-1)


class TestNoise:
    def test_frame_zero_tables_are_the_still_ones(self):
        from clao.reference.noise import slice_directions, step_jitter
        assert np.array_equal(slice_directions(2, 5, frame=0), slice_directions(2, 5))
        assert np.array_equal(step_jitter(5, 0), step_jitter(5))
        assert not np.array_equal(step_jitter(5, 1), step_jitter(5))

    def test_frames_stratify_each_pixels_rotation(self):
        """Over 2^m frames each pixel's slice angle xi_1 is stratified exactly (spacing
        2^-m, as GTAO's 2^m slices), and its step offset xi_2 over 9 frames by thirds."""
        from clao.reference.noise import r2_noise
        for frames in (2, 4, 8):
            xi = np.stack([r2_noise(3, f)[..., 0] for f in range(frames)], -1)
            s = np.sort(xi, -1)
            gaps = np.concatenate([np.diff(s, axis=-1), (s[..., :1] + 1 - s[..., -1:])], -1)
            np.testing.assert_allclose(gaps, 1.0 / frames, atol=1e-12)
        xi2 = np.stack([r2_noise(3, f)[..., 1] for f in range(9)], -1)
        s = np.sort(xi2, -1)
        gaps = np.concatenate([np.diff(s, axis=-1), (s[..., :1] + 1 - s[..., -1:])], -1)
        np.testing.assert_allclose(gaps, 1.0 / 9, atol=1e-12)

    def test_ssao_noise_turns_and_keeps_lengths(self):
        from clao.stages.ssao import sample_arrays
        k0, n0 = sample_arrays(8, 4, 9)
        k1, n1 = sample_arrays(8, 4, 9, frame=3)
        assert np.array_equal(k0, k1) and not np.array_equal(n0, n1)
        np.testing.assert_allclose(np.linalg.norm(n0, axis=-1), np.linalg.norm(n1, axis=-1),
                                   rtol=1e-6)


class TestPlanState:
    def test_plan_lists_state_and_counts_its_memory(self):
        from clao.graph.plan import make_plan
        from clao.graph.spec import load_graph
        g = load_graph("gtao_temporal")
        plan = make_plan(g)
        assert list(plan.state) == ["temporal"]
        assert "keeps across frames" in plan.describe() and "peripheries=2" in plan.to_dot()
        assert plan.state_bytes(64, 48) == 64 * 48 * 4 * 6
        params = g.validated_params()
        culled = make_plan(g, ["ao_raw"])
        assert culled.state == {} and "temporal" in culled.culled
        assert plan.memory_needed(params, 64, 48).device > \
            culled.memory_needed(params, 64, 48).device
