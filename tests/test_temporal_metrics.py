"""Temporal metrics (`clao.evidence.temporal`) on constructed sequences, and the sweep's
frames axis end to end: rows with the temporal columns and a playback, per-frame
references from the cache on a second run."""
from __future__ import annotations

import json

import numpy as np
import pytest

from clao.evidence.temporal import temporal_metrics, visible_in_both

from seeds import get_seed, seed_note


def _still_gbuffers(n, h=16, w=20):
    ii, jj = np.indices((h, w))
    depth = np.full((h, w), 4.0)
    pos = np.zeros((h, w, 3))
    pos[..., 2] = -4.0
    g = {"depth": depth, "position": pos, "motion": np.zeros((h, w, 2)),
         "mask": np.ones((h, w))}
    return [dict(g) for _ in range(n)]


class TestMetrics:
    def test_still_camera_flicker_and_convergence(self):
        seed = get_seed()
        rng = np.random.default_rng(seed)
        n = 6
        gb = _still_gbuffers(n)
        truth = np.full((16, 20), 0.7)
        ao = [truth + rng.normal(0, 0.1, truth.shape) / (k + 1) for k in range(n)]
        vm = [np.eye(4)] * n
        tm = temporal_metrics(ao, [truth] * n, gb, vm)
        assert tm.still and tm.temporal_instability is None
        assert tm.flicker_reference == pytest.approx(0.0, abs=1e-12)
        want = np.std(np.stack(ao[n // 2:]), axis=0).mean()      # the settled half
        assert tm.flicker == pytest.approx(want), seed_note(seed)
        assert tm.mae_frames[0] > tm.mae_frames[-1]                  # converging
        assert tm.ghosting is None and tm.ghost_pixels == 0          # nothing disoccluded
        same = temporal_metrics([truth] * n, [truth] * n, gb, vm)
        assert same.flicker == pytest.approx(0.0, abs=1e-12) and same.mae_frames == [0.0] * n

    def test_moving_camera_instability_and_ghosting(self):
        """A camera sliding one pixel a frame (motion -1 in x, a plane at depth 4): the
        reference is stable along the motion, a technique that repeats one fixed pattern
        in screen space is not; a strip newly seen at the edge is disoccluded."""
        n, h, w = 5, 12, 24
        gb = _still_gbuffers(n, h, w)
        pixel = 2 * np.tan(np.radians(30)) / h * 4.0      # world size of a pixel at z = 4
        vms = []
        for k in range(n):                   # the camera moves one pixel a frame along +x
            v = np.eye(4)
            v[0, 3] = -k * pixel
            vms.append(v)
        for g in gb[1:]:                     # so a point was one pixel further right before
            g["motion"] = np.zeros((h, w, 2))
            g["motion"][..., 0] = 1.0
        jj = np.indices((h, w))[1]
        truth = [((jj + k) % 5) / 5.0 for k in range(n)]     # moves with the world
        fixed = [(jj % 5) / 5.0 for k in range(n)]           # stuck to the screen
        tm = temporal_metrics(fixed, truth, gb, vms)
        assert not tm.still
        assert tm.temporal_instability is not None and tm.temporal_instability > 0.1
        same = temporal_metrics(truth, truth, gb, vms)
        assert same.temporal_instability == pytest.approx(0.0, abs=1e-12)
        assert same.ghosting == 0.0 and same.ghost_pixels > 0
        # the newly seen strip (the last column, whose previous position is off screen)
        ci, cj, ok = visible_in_both(gb[1], gb[0], vms[0] @ np.linalg.inv(vms[1]))
        assert not ok[:, -1].any() and ok[:, :-1].all()


class TestSweepFrames:
    def test_sweep_frames_rows_and_cache(self, tmp_path, monkeypatch, capsys):
        from clao.cli import main
        monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
        scene = tmp_path / "s.yaml"
        scene.write_text(
            "camera_path: {orbit: {center: [0, 0.4, 0], radius: 3, height: 1.5, "
            "turns: 0.05}, fov_y: 50}\n"
            "image: {width: 40, height: 30}\nao_radius: 0.5\n"
            "objects:\n  - {primitive: plane, size: [6, 6]}\n"
            "  - {primitive: sphere, radius: 0.5, transform: {translate: [0, 0.5, 0]}}\n")
        args = ["sweep", str(scene), "--graph", "gtao_temporal", "--frames", "3",
                "--grid", "temporal.max_frames=32",
                "--reference-samples", "8", "--runs", "1", "--workers", "0",
                "--no-progress"]
        code = main(args + ["--out", str(tmp_path / "a")])
        out = capsys.readouterr()
        assert code == 0, out.err
        rows = json.loads((tmp_path / "a" / "sweep.json").read_text())["rows"]
        assert len(rows) == 1
        r = rows[0]
        assert r["frames"] == 3 and len(r["mae_frames"]) == 3 and not r["camera_still"]
        assert r["temporal_instability"] is not None and r["ghost_pixels"] >= 0
        assert r["mae"] == pytest.approx(r["mae_frames"][-1])
        assert r["frame_references_cached"] == 0 and len(r["reference_keys"]) == 3
        assert len(set(r["reference_keys"])) == 3                 # one per camera
        assert (tmp_path / "a" / r["images"]["playback"]).is_file()
        code = main(args + ["--out", str(tmp_path / "b")])
        out = capsys.readouterr()
        assert code == 0, out.err
        assert "0 to compute" in out.out
        r2 = json.loads((tmp_path / "b" / "sweep.json").read_text())["rows"][0]
        assert r2["frame_references_cached"] == 2 and r2["frame_references_ms"] == 0.0
        assert r2["mae_frames"] == r["mae_frames"]
        assert main(["report", str(tmp_path / "b")]) == 0
        html = (tmp_path / "b" / "report.html").read_text()
        assert "Frame sequences" in html and "data:image/gif;base64" in html

    def test_bad_frames_in_a_sweep_file(self, tmp_path, capsys):
        from clao.cli import main
        f = tmp_path / "sw.yaml"
        f.write_text("scenes: [demo]\ngraphs: [gtao]\nframes: [0]\n")
        code = main(["sweep", str(f), "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert code == 2 and "frames" in err and "sw.yaml" in err
        assert not (tmp_path / "o").exists()
