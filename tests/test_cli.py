"""The command line end to end on PoCL at small sizes: outputs, report, exit codes, and
the one-line errors for bad input (no traceback, nothing half-written)."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
from clao.cli import main

SMALL = "64x40"


def _run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


class TestRender:
    def test_demo_end_to_end(self, tmp_path, capsys):
        code, out, err = _run(["render", "--size", SMALL, "--out", str(tmp_path),
                               "--device", "cpu"], capsys)
        assert code == 0, err
        for name in ("ao_raw", "ao", "image", "image_no_ao"):
            arr = np.load(tmp_path / f"{name}.npy")
            assert arr.dtype == np.float32 and arr.shape[:2] == (40, 64)
            assert np.isfinite(arr).all()
            assert (tmp_path / f"{name}.png").is_file()
        rep = json.loads((tmp_path / "report.json").read_text())
        assert [s["node"] for s in rep["stages"]] == ["gbuffer", "ssao", "blur_x", "blur_y",
                                                      "shade", "shade_no_ao"]
        assert rep["stages"][0]["device_ms"] is None and rep["stages"][1]["device_ms"] > 0
        assert rep["size"] == [64, 40] and rep["device"]["type"] == "CPU"
        ao = np.load(tmp_path / "ao.npy")
        assert 0.0 <= ao.min() and ao.max() <= 1.0 and ao.min() < 0.9  # corners occlude
        assert "device ms" in out and "report.json" in out
        assert not list(tmp_path.glob("*.tmp"))

    def test_output_selection_culls(self, tmp_path, capsys):
        code, out, err = _run(["render", "--size", SMALL, "--out", str(tmp_path),
                               "--output", "ao_raw", "--output", "gbuffer.mask"], capsys)
        assert code == 0, err
        rep = json.loads((tmp_path / "report.json").read_text())
        assert [s["node"] for s in rep["stages"]] == ["gbuffer", "ssao"]
        assert {c["node"] for c in rep["culled"]} == {"blur_x", "blur_y", "shade", "shade_no_ao"}
        assert (tmp_path / "gbuffer.mask.npy").is_file() and not (tmp_path / "ao.npy").exists()

    def test_effects_off(self, tmp_path, capsys):
        scene = tmp_path / "s.yaml"
        from clao.resources import scenes_dir
        text = (scenes_dir() / "demo.yaml").read_text().replace(
            "effects: {ao: true, shading: true}", "effects: {ao: false, shading: true}")
        scene.write_text(text)
        code, out, err = _run(["render", str(scene), "--size", SMALL, "--out",
                               str(tmp_path / "o")], capsys)
        assert code == 0, err
        rep = json.loads((tmp_path / "o" / "report.json").read_text())
        assert [s["node"] for s in rep["stages"]] == ["gbuffer", "shade", "shade_no_ao"]
        img = np.load(tmp_path / "o" / "image.npy")
        ref = np.load(tmp_path / "o" / "image_no_ao.npy")
        assert np.allclose(img, ref)          # AO = 1 where the AO nodes are culled
        assert {d["output"] for d in rep["not_written"]} == {"ao", "ao_raw"}

    def test_set_and_seed_are_deterministic(self, tmp_path, capsys):
        args = ["render", "--size", SMALL, "--output", "ao_raw", "--set", "ssao.samples=8",
                "--seed", "3"]
        assert _run(args + ["--out", str(tmp_path / "a")], capsys)[0] == 0
        assert _run(args + ["--out", str(tmp_path / "b")], capsys)[0] == 0
        a, b = (np.load(tmp_path / d / "ao_raw.npy") for d in "ab")
        assert np.array_equal(a, b)
        rep = json.loads((tmp_path / "a" / "report.json").read_text())
        assert rep["stages"][1]["params"]["samples"] == 8 and rep["seed"] == 3

    def test_api(self):
        import clao
        r = clao.render("demo", graph="ssao", device="cpu", size=(48, 32),
                        overrides={"ssao.samples": 8}, outputs=["ao"], seed=0)
        assert r.outputs["ao"].shape == (32, 48) and r.report["graph"] == "ssao"


class TestCommands:
    def test_devices(self, capsys):
        code, out, _ = _run(["devices"], capsys)
        assert code == 0 and "platform 0" in out

    def test_graph_show_and_dot(self, tmp_path, capsys):
        dot = tmp_path / "g.dot"
        code, out, _ = _run(["graph", "show", "ssao", "--output", "ao_raw", "--dot", str(dot)],
                            capsys)
        assert code == 0 and "culled" in out and "blur_x" in out
        assert dot.read_text().startswith("digraph")

    def test_validate(self, capsys):
        from clao.resources import graphs_dir, scenes_dir
        code, out, _ = _run(["validate", str(scenes_dir() / "demo.yaml"),
                             str(graphs_dir() / "ssao.yaml")], capsys)
        assert code == 0 and "valid scene" in out and "valid graph" in out


class TestErrors:
    def _bad(self, args, capsys, code=2):
        got, out, err = _run(args, capsys)
        assert got == code, err
        assert "Traceback" not in err and err.count("\n") == 1
        return err

    def test_unknown_graph(self, capsys):
        err = self._bad(["render", "--graph", "nope"], capsys)
        assert "ssao" in err

    def test_bad_set(self, capsys):
        err = self._bad(["render", "--size", SMALL, "--set", "ssao.radius=0"], capsys)
        assert "radius" in err

    def test_unknown_device(self, capsys):
        err = self._bad(["render", "--device", "no-such-gpu-name"], capsys)
        assert "clao devices" in err or "present" in err

    def test_bad_size(self, capsys):
        self._bad(["render", "--size", "0x10"], capsys)
        self._bad(["render", "--size", "big"], capsys)

    def test_unknown_output(self, capsys):
        err = self._bad(["render", "--size", SMALL, "--output", "imgae"], capsys)
        assert "image" in err

    def test_bad_scene_line(self, tmp_path, capsys):
        p = tmp_path / "bad.yaml"
        p.write_text(textwrap.dedent("""\
            camera: {fov_y: 50}
            objects:
              - {primitive: sphere, radius: -1}
            """))
        err = self._bad(["render", str(p), "--out", str(tmp_path / "o")], capsys)
        assert f"{p}:3:" in err
        assert not (tmp_path / "o").exists()

    def test_validate_bad_graph(self, tmp_path, capsys):
        p = tmp_path / "g.yaml"
        p.write_text("nodes:\n  gbuffer: {stage: gbuffer.embre}\noutputs: {m: gbuffer.mask}\n")
        err = self._bad(["validate", str(p)], capsys)
        assert ":2:" in err and "gbuffer.embree" in err

    def test_debug_shows_traceback(self):
        proc = subprocess.run([sys.executable, "-m", "clao", "--debug", "render", "--graph",
                               "nope"], capture_output=True, text=True)
        assert proc.returncode != 0 and "Traceback" in proc.stderr


def test_gbuffer_load_roundtrip(tmp_path):
    """A user's own G-buffer: save the demo's, load it back through gbuffer.load."""
    import clao
    from clao.scene import load_scene
    r = clao.render("demo", size=(48, 32), outputs=["gbuffer.depth", "gbuffer.normal",
                                                     "gbuffer.albedo", "ao_raw"])
    depth = r.outputs["gbuffer.depth"].copy()
    depth[0, 0] = np.nan                      # a user's NaN becomes background
    np.savez(tmp_path / "gb.npz", depth=depth, normal=r.outputs["gbuffer.normal"],
             albedo=r.outputs["gbuffer.albedo"], fov_y=load_scene("demo").camera.fov_y)
    graph = tmp_path / "load.yaml"
    from clao.resources import graphs_dir
    text = (graphs_dir() / "ssao.yaml").read_text().replace(
        "gbuffer: {stage: gbuffer.embree}",
        f"gbuffer: {{stage: gbuffer.load, params: {{path: '{tmp_path / 'gb.npz'}'}}}}")
    graph.write_text(text)
    r2 = clao.render("demo", graph=str(graph), outputs=["ao_raw", "gbuffer.mask"])
    assert r2.report["size"] == [48, 32]
    assert r2.outputs["gbuffer.mask"][0, 0] == 0 and r2.outputs["ao_raw"][0, 0] == 1
    diff = np.abs(r2.outputs["ao_raw"] - r.outputs["ao_raw"])[1:, 1:]
    assert np.mean(diff > 1e-3) < 0.02       # same G-buffer up to the reconstructed position
