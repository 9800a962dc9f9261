"""SPEC's contract as a user sees it, at tiny sizes: flags the command line must accept
and what they mean."""
from __future__ import annotations

import json
import textwrap

import numpy as np
from clao.cli import main

SMALL = "48x32"


def _two_camera_scene(tmp_path):
    path = tmp_path / "two.yaml"
    path.write_text(textwrap.dedent("""\
        cameras:
          - {position: [0, 1, 4], look_at: [0, 0.5, 0], fov_y: 60}
          - {position: [4, 3, 0], look_at: [0, 0, 0], fov_y: 40}
        image: {width: 48, height: 32}
        objects:
          - primitive: plane
            size: [6, 6]
          - primitive: box
            extents: [1, 1, 1]
            transform: {translate: [0, 0.5, 0]}
        """))
    return path


def test_render_camera_picks_the_view(tmp_path, capsys):
    scene = _two_camera_scene(tmp_path)
    depths = []
    for k in (0, 1):
        out = tmp_path / f"cam{k}"
        code = main(["render", str(scene), "--graph", "rtao", "--camera", str(k),
                     "--set", "rtao.samples=4", "--output", "gbuffer.depth",
                     "--out", str(out), "--device", "cpu"])
        assert code == 0, capsys.readouterr().err
        rep = json.loads((out / "report.json").read_text())
        assert rep["camera"] == k
        depths.append(np.load(out / "gbuffer.depth.npy"))
    assert not np.array_equal(depths[0], depths[1])


def test_render_camera_out_of_range_is_a_user_error(tmp_path, capsys):
    scene = _two_camera_scene(tmp_path)
    out = tmp_path / "out"
    code = main(["render", str(scene), "--camera", "2", "--size", SMALL, "--out", str(out),
                 "--device", "cpu"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "two.yaml" in err and "0..1" in err
    assert not out.exists()
