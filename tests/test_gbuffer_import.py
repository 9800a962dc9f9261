"""G-buffers from elsewhere (clao.io, gbuffer.load, --gbuffer/--conventions/--exr): a clao
G-buffer written in every supported convention and read back gives the AO of the original
on every packaged screen-space graph, within what the convention's precision allows
(stated per case in CASES); bad files are one line, exit 2, nothing written."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import clao
from clao.io.decode import (depth_row, device_depth_of, octahedral_decode,
                            octahedral_encode, pixel_rays, projection_matrix, view_depth_of)
from clao.io.exr import read_exr, write_exr
from clao.io.export import write_outputs_exr
from clao.io.formats import write_pfm

from seeds import get_seed, seed_note

SIZE = (64, 48)
SCREEN_SPACE = ("ssao", "hbao", "gtao", "sao", "vbao")
PORTS = ("position", "depth", "normal", "albedo", "mask")
NEAR, FAR = 0.05, 100.0
_ORIGINALS: dict = {}


def loaded_graph(graph: str, path, conventions=None, frame: int = 0):
    """A packaged graph with its G-buffer node replaced by gbuffer.load of `path`."""
    from clao.graph.spec import load_graph
    from clao.graph.imported import imported_graph
    return imported_graph(load_graph(graph), str(path),
                          None if conventions is None else str(conventions), frame)


def original(device):
    """The demo's Embree G-buffer at 64x48, its View, and the AO of every screen-space
    graph on it, on `device` (computed once per device)."""
    key = device.info()["name"] + device.info()["platform"]
    if key not in _ORIGINALS:
        r = clao.render("demo", size=SIZE, device=device,
                        outputs=[f"gbuffer.{p}" for p in PORTS])
        gb = {p: r.outputs[f"gbuffer.{p}"] for p in PORTS}
        ao = {g: clao.render("demo", graph=g, size=SIZE, device=device,
                             outputs=["ao"]).outputs["ao"] for g in SCREEN_SPACE}
        _ORIGINALS[key] = (gb, r.view, ao)
    return _ORIGINALS[key]


def ao_of(path, device, conventions=None, graphs=SCREEN_SPACE) -> dict:
    return {g: clao.render("demo", graph=loaded_graph(g, path, conventions), device=device,
                           outputs=["ao"]).outputs["ao"] for g in graphs}


def write_conventions(tmp: Path, name: str, text: str) -> Path:
    p = tmp / f"{name}.yaml"
    p.write_text(text)
    return p


# ---- the conversions themselves (float64, no device) ------------------------------------
@pytest.mark.parametrize("kind,reversed_z,far", [("ndc_gl", False, 100.0),
                                                 ("ndc_gl", False, math.inf),
                                                 ("ndc_gl", True, 100.0),
                                                 ("ndc_d3d", False, 100.0),
                                                 ("ndc_d3d", False, math.inf),
                                                 ("ndc_d3d", True, 100.0),
                                                 ("ndc_d3d", True, math.inf)])
def test_device_depth_row_maps_near_and_far_to_the_ends_and_inverts(kind, reversed_z, far):
    p22, p23 = depth_row(kind, NEAR, far, reversed_z)
    lo = -1.0 if kind == "ndc_gl" else 0.0
    ends = (1.0, lo) if reversed_z else (lo, 1.0)
    assert device_depth_of(np.array(NEAR), p22, p23) == pytest.approx(ends[0], abs=1e-12)
    at_far = device_depth_of(np.array(far), p22, p23) if math.isfinite(far) else -p22
    assert at_far == pytest.approx(ends[1], abs=1e-12)
    seed = get_seed()
    d = np.random.default_rng(seed).uniform(NEAR, 99.0, 1000)
    back = view_depth_of(device_depth_of(d, p22, p23), p22, p23)
    assert np.allclose(back, d, rtol=1e-9), seed_note(seed)
    # the matrix built from the same numbers has that depth row and the symmetric frustum
    m = projection_matrix(60.0, 4 / 3, kind, NEAR, far, reversed_z)
    assert (m[2, 2], m[2, 3]) == (p22, p23) and m[0, 2] == m[1, 2] == 0


def test_octahedral_round_trip():
    seed = get_seed()
    v = np.random.default_rng(seed).normal(size=(5000, 3))
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    e = octahedral_encode(v)
    assert np.abs(e).max() <= 1.0 + 1e-12
    assert np.abs(octahedral_decode(e) - v).max() < 1e-12, seed_note(seed)


# ---- every convention round-trips (AO on every screen-space graph) -----------------------
def _encode(case: str, gb: dict, view, tmp: Path):
    """(file, conventions file or None, (within, share, largest)) for the demo's G-buffer
    written in convention `case`: at least `share` of the pixels have AO within `within` of
    the original's, and none differs by more than `largest`."""
    d = gb["depth"].astype(np.float64)
    m = gb["mask"] > 0.5
    n = gb["normal"].astype(np.float64)
    fov = view.fov_y
    proj = f"projection: {{fov_y: {fov!r}}}\n"
    chans = lambda z, nn, dt=np.float32: {          # noqa: E731 - plain layout channels
        "Z": z.astype(dt), "N.X": nn[..., 0].astype(dt), "N.Y": nn[..., 1].astype(dt),
        "N.Z": nn[..., 2].astype(dt), "M": gb["mask"].astype(dt)}
    exact = (1e-5, 1.0, 1e-5)
    # half floats (11 significant bits: ~5e-4 relative depth, normals ~1e-3 off) and 8-bit
    # packed normals (1/255 steps): a normal that moves flips single samples of SSAO's and
    # the slice methods' tests, so AO moves in steps of 1/samples at some pixels
    coarse = (1e-2, 0.99, 0.1)
    if case == "view_z":
        write_exr(tmp / "f.exr", chans(gb["depth"], n))
        return tmp / "f.exr", write_conventions(tmp, case, "preset: plain\n" + proj), exact
    if case == "distance":
        rays = pixel_rays(*SIZE, fov)
        length = np.where(m, d / -rays[..., 2], np.inf)
        write_exr(tmp / "f.exr", chans(length, n))
        return tmp / "f.exr", write_conventions(tmp, case, "preset: plain\ndepth: distance\n"
                                                + proj), exact
    if case.startswith("ndc"):
        kind, rev, far = {"ndc_d3d": ("ndc_d3d", False, FAR),
                          "ndc_d3d_reversed_inf": ("ndc_d3d", True, math.inf),
                          "ndc_gl": ("ndc_gl", False, FAR),
                          "ndc_gl_inf": ("ndc_gl", False, math.inf),
                          "ndc_d3d_matrix": ("ndc_d3d", True, FAR)}[case]
        p22, p23 = depth_row(kind, NEAR, far, rev)
        clear = (-1.0 if kind == "ndc_gl" else 0.0) if rev else 1.0
        zn = np.where(m, device_depth_of(d, p22, p23), clear)
        write_exr(tmp / "f.exr", chans(zn, n))
        far_text = ".inf" if math.isinf(far) else repr(far)
        if case == "ndc_d3d_matrix":
            mat = projection_matrix(fov, SIZE[0] / SIZE[1], kind, NEAR, far, rev)
            text = (f"preset: plain\ndepth: {kind}\nreversed_z: true\n"
                    f"projection: {{matrix: {mat.tolist()}}}\n")
        else:
            text = (f"preset: plain\ndepth: {kind}\nreversed_z: {str(rev).lower()}\n"
                    f"near: {NEAR}\nfar: {far_text}\n" + proj)
        # float32 device depth: standard-Z with a finite far plane loses the most at
        # distance (the demo's far wall at ~8 units: ~1e-4 relative depth); reversed-Z
        # with an infinite far plane keeps float32's relative precision
        # with an infinite far plane keeps float32's relative precision: there ≥ 99.5 % of
        # pixels within 1e-3 and none off by more than 1e-2
        tol = exact if case == "ndc_d3d_reversed_inf" else (1e-3, 0.995, 1e-2)
        return tmp / "f.exr", write_conventions(tmp, case, text), tol
    if case == "half":
        # half floats: 11 significant bits, ~5e-4 relative depth and normal error
        write_exr(tmp / "f.exr", chans(gb["depth"], n, np.float16))
        return tmp / "f.exr", write_conventions(tmp, case, "preset: plain\n" + proj), coarse
    if case == "world_normals":
        from clao.scene import load_scene
        vm = load_scene("demo").camera.view_matrix
        nw = n @ vm[:3, :3]                            # view → world (R orthonormal)
        write_exr(tmp / "f.exr", chans(gb["depth"], nw))
        return tmp / "f.exr", write_conventions(
            tmp, case, "preset: plain\nnormals: world\n" + proj +
            f"view_matrix: {vm.tolist()}\n"), exact
    if case == "packed01_8bit":
        # 8-bit packed normals: 1/255 steps, up to ~0.4 degrees off
        packed = np.round((n * 0.5 + 0.5) * 255).astype(np.uint8)
        folder = tmp / "frame"
        folder.mkdir()
        np.save(folder / "depth.npy", gb["depth"])
        np.save(folder / "normal.npy", packed)
        np.save(folder / "mask.npy", gb["mask"])
        return folder, write_conventions(
            tmp, case, "channels: {depth: depth, normal: normal, mask: mask}\n"
            "normal_encoding: packed01\n" + proj), coarse
    if case == "octahedral_pfm":
        folder = tmp / "frame"
        folder.mkdir()
        write_pfm(folder / "depth.pfm", gb["depth"])
        oct_ = np.concatenate([octahedral_encode(n), np.zeros(n.shape[:2] + (1,))], -1)
        write_pfm(folder / "oct.pfm", oct_)
        np.save(folder / "mask.npy", gb["mask"])
        return folder, write_conventions(
            tmp, case, "channels: {depth: depth, normal: [oct.X, oct.Y], mask: mask}\n"
            "normal_encoding: octahedral\n" + proj), exact
    if case == "npz_layout":
        np.savez(tmp / "g.npz", depth=gb["depth"], normal=gb["normal"], mask=gb["mask"],
                 fov_y=fov)
        return tmp / "g.npz", None, exact
    raise AssertionError(case)


CASES = ("view_z", "distance", "ndc_d3d", "ndc_d3d_reversed_inf", "ndc_gl", "ndc_gl_inf",
         "ndc_d3d_matrix", "half", "world_normals", "packed01_8bit", "octahedral_pfm",
         "npz_layout")


@pytest.mark.parametrize("case", CASES)
def test_convention_round_trip_gives_the_same_ao(case, tmp_path, device):
    """Written in `case`, read back, the AO of each screen-space graph matches the
    original's within the case's stated precision (`_encode`): float32 view depth, ray
    length, reversed-Z infinite device depth and float normals in any space or encoding:
    every pixel within 1e-5."""
    gb, view, want = original(device)
    path, conv, (within, share, largest) = _encode(case, gb, view, tmp_path)
    got = ao_of(path, device, conv)
    for g in SCREEN_SPACE:
        diff = np.abs(got[g].astype(np.float64) - want[g])
        ok = float((diff <= within).mean())
        assert ok >= share, f"{case} {g}: {ok:.4f} of pixels within {within:g}"
        assert diff.max() <= largest, f"{case} {g}: max AO difference {diff.max():.2e}"


def test_clao_exr_reads_back_exactly_with_no_conventions(tmp_path, device):
    """render --exr's file (position included) gives bit-identical AO on every graph."""
    gb, view, want = original(device)
    write_outputs_exr(tmp_path, {}, {}, gb, view.fov_y)
    img = read_exr(tmp_path / "outputs.exr")
    assert {"depth", "normal.X", "albedo.R", "mask", "position.Z"} <= set(img.channels)
    assert "clao_conventions" in img.header
    got = ao_of(tmp_path / "outputs.exr", device)
    for g in SCREEN_SPACE:
        assert np.abs(got[g] - want[g]).max() <= 1e-5, g


def test_blender_layout_world_normals_motion_and_ao_truth(tmp_path, device):
    """Blender's multilayer passes (view layer prefix, Depth.Z view depth with 1e10 at
    background, world-space Normal, 4-channel Vector, AO as ao_truth) through the preset
    and a cameras file."""
    from clao.scene import load_scene
    gb, view, want = original(device)
    vm = load_scene("demo").camera.view_matrix
    m = gb["mask"] > 0.5
    nw = gb["normal"].astype(np.float64) @ vm[:3, :3]
    rng = np.random.default_rng(get_seed())
    vec = rng.normal(size=SIZE[::-1] + (4,)).astype(np.float32)
    lay = "ViewLayer."
    ch = {lay + "Depth.Z": np.where(m, gb["depth"], 1e10).astype(np.float32),
          **{lay + f"Normal.{a}": nw[..., k].astype(np.float32) for k, a in enumerate("XYZ")},
          **{lay + f"DiffCol.{a}": gb["albedo"][..., k] for k, a in enumerate("RGB")},
          **{lay + f"Vector.{a}": vec[..., k] for k, a in enumerate("XYZW")},
          **{lay + f"AO.{a}": np.full(SIZE[::-1], 0.75, np.float32) for a in "RGB"}}
    write_exr(tmp_path / "b0001.exr", ch)
    (tmp_path / "cams.yaml").write_text(
        f"- {{frame: 1, view_matrix: {vm.tolist()}, projection: {{fov_y: {view.fov_y!r}}}}}\n")
    conv = write_conventions(tmp_path, "b", "preset: blender\ncameras: cams.yaml\n")
    got = ao_of(tmp_path / "b%04d.exr", device, conv, graphs=("gtao",))
    assert np.abs(got["gtao"] - want["gtao"]).max() <= 1e-5
    spec = loaded_graph("gtao", tmp_path / "b%04d.exr", conv)
    r = clao.render("demo", graph=spec, device=device,
                    outputs=["gbuffer.motion", "gbuffer.ao_truth", "gbuffer.mask"])
    mo = r.outputs["gbuffer.motion"]
    assert mo.shape == SIZE[::-1] + (2,)
    assert np.allclose(mo[m], np.stack([vec[..., 0], -vec[..., 1]], -1)[m])  # y up → down
    assert (mo[~m] == 0).all()
    assert np.allclose(r.outputs["gbuffer.ao_truth"][m], 0.75)


def test_render_exr_of_an_imported_frame_carries_its_motion(tmp_path, capsys):
    """render --gbuffer (Blender's passes) --exr: outputs.exr has motion.X/Y, and reads
    back (no conventions file) to the same motion and AO."""
    first = BLENDER / "frame.0002.exr"
    if not first.is_file():
        pytest.skip(f"Blender pass files are not present ({first} is absent)")
    code, out, err = run_cli(["render", "--gbuffer", BLENDER / "frame.%04d.exr",
                              "--conventions", BLENDER / "conventions.yaml", "--graph", "gtao",
                              "--exr", "--out", tmp_path / "o", "--device", "cpu",
                              "--output", "ao", "--output", "gbuffer.motion"], capsys)
    assert code == 0, err
    f1 = tmp_path / "o" / "frames" / "0001"
    img = read_exr(f1 / "outputs.exr")
    assert {"motion.X", "motion.Y", "ao", "depth"} <= set(img.channels)
    code, out, err = run_cli(["render", "--gbuffer", f1 / "outputs.exr", "--graph", "gtao",
                              "--out", tmp_path / "back", "--device", "cpu", "--output", "ao",
                              "--output", "gbuffer.motion"], capsys)
    assert code == 0, err
    for name in ("ao", "gbuffer.motion"):
        assert np.abs(np.load(tmp_path / "back" / f"{name}.npy") -
                      np.load(f1 / f"{name}.npy")).max() <= 1e-5, name


# ---- the command line: sequences, export, validate, sweep, bad input ---------------------
def run_cli(args, capsys):
    from clao.cli import main
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_render_exr_then_gbuffer_sequence(tmp_path, capsys, device):
    """render --exr writes outputs.exr; two copies as a %04d sequence render into
    frames/0000 and frames/0001 with report.json's frames and per-frame totals."""
    spec = f"{device.platform_index}:{device.device_index}" if hasattr(
        device, "platform_index") else device.info()["name"]
    code, out, err = run_cli(["render", "--size", "64x48", "--exr", "--out", tmp_path / "a",
                              "--graph", "gtao", "--device", spec], capsys)
    assert code == 0, err
    exr = tmp_path / "a" / "outputs.exr"
    assert exr.is_file() and not (tmp_path / "a" / "gbuffer.depth.npy").exists()
    seq = tmp_path / "seq"
    seq.mkdir()
    for k in (7, 8):
        (seq / f"shot.{k:04d}.exr").write_bytes(exr.read_bytes())
    code, out, err = run_cli(["render", "--gbuffer", seq / "shot.%04d.exr", "--graph", "gtao",
                              "--out", tmp_path / "b", "--device", spec, "--exr"], capsys)
    assert code == 0, err
    rep = json.loads((tmp_path / "b" / "report.json").read_text())
    assert rep["frames"] == 2 and len(rep["per_frame"]) == 2
    a0 = np.load(tmp_path / "a" / "ao.npy")
    for k in (0, 1):
        d = tmp_path / "b" / "frames" / f"{k:04d}"
        assert np.abs(np.load(d / "ao.npy") - a0).max() <= 1e-5
        assert (d / "outputs.exr").is_file()
        files = json.loads((d / "report.json").read_text())["files"]["ao"]
        assert all(Path(f).is_file() for f in files)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".clao-frames-")]


def test_validate_with_conventions(tmp_path, capsys, device):
    gb, view, _ = original(device)
    write_exr(tmp_path / "f.exr", {"Z": gb["depth"], "N.X": gb["normal"][..., 0],
                                   "N.Y": gb["normal"][..., 1], "N.Z": gb["normal"][..., 2]})
    conv = write_conventions(tmp_path, "c", f"preset: plain\nprojection: {{fov_y: {view.fov_y}}}\n")
    code, out, err = run_cli(["validate", tmp_path / "f.exr", "--conventions", conv], capsys)
    assert code == 0 and "valid G-buffer" in out and "64x48" in out, err
    bad = write_conventions(tmp_path, "d", "preset: plain\ndepth: ndc_d3d\nnear: 0.05\n"
                            f"far: 100\nprojection: {{fov_y: {view.fov_y}}}\n")
    code, out, err = run_cli(["validate", tmp_path / "f.exr", "--conventions", bad], capsys)
    assert code == 2 and "outside [0, 1]" in err and "f.exr" in err
    assert len(err.strip().splitlines()) == 1


def _bad_cases(tmp: Path, gb: dict, fov: float):
    """(name, files to make, conventions text, --gbuffer path, words the error must say)."""
    n = gb["normal"]
    plain = {"Z": gb["depth"], "N.X": n[..., 0], "N.Y": n[..., 1], "N.Z": n[..., 2]}
    proj = f"projection: {{fov_y: {fov}}}\n"
    yield ("missing channel", {"f.exr": {"Z": gb["depth"]}}, "preset: plain\n" + proj +
           "channels: {normal: [N.X, N.Y, N.Z]}\n", "f.exr", ["N.X", "normal"])
    yield ("wrong channel type", {"f.npz": {"depth": gb["depth"].astype(np.uint32)}},
           "channels: {depth: depth}\n" + proj, "f.npz", ["integers", "depth"])
    yield ("non-unit normals", {"f.exr": {**plain, "N.X": n[..., 0] * 0.5 + 0.5,
                                          "N.Y": n[..., 1] * 0.5 + 0.5,
                                          "N.Z": n[..., 2] * 0.5 + 0.5}},
           "preset: plain\n" + proj, "f.exr", ["not unit", "packed01"])
    yield ("device depth out of range", {"f.exr": plain},
           "preset: plain\ndepth: ndc_d3d\nnear: 0.05\nfar: 100\n" + proj, "f.exr",
           ["outside [0, 1]", "Z"])
    yield ("a matrix that is not a projection", {"f.exr": plain},
           "preset: plain\nprojection: {matrix: [[1,0,0,0],[0,1,0,0],[0,0,-1,-1],"
           "[0,0,-0.1,0]]}\n", "f.exr", ["projection", "last row"])
    t = float(np.tan(np.radians(fov) / 2.0))         # m00 = m11: square only at W = H
    yield ("non-square pixels", {"f.exr": plain},
           f"preset: plain\nprojection: {{matrix: [[{1 / t},0,0,0],[0,{1 / t},0,0],"
           "[0,0,-1,-0.1],[0,0,-1,0]]}\n", "f.exr", ["non-square", "projection", "64x48"])
    yield ("mismatched sizes across frames",
           {"s0001.exr": plain, "s0002.exr": {k: v[:-2] for k, v in plain.items()}},
           "preset: plain\n" + proj, "s%04d.exr", ["frame 2", "64x46", "same resolution"])
    yield ("world normals without a camera", {"f.exr": plain},
           "preset: plain\nnormals: world\n" + proj, "f.exr", ["view matrix", "normals"])
    yield ("truncated EXR", {"f.exr": plain, "_truncate": "f.exr"}, "preset: plain\n" + proj,
           "f.exr", ["truncated"])


@pytest.mark.parametrize("name", ["missing channel", "wrong channel type", "non-unit normals",
                                  "device depth out of range",
                                  "a matrix that is not a projection", "non-square pixels",
                                  "mismatched sizes across frames",
                                  "world normals without a camera", "truncated EXR"])
def test_bad_input_is_one_line_exit_2_nothing_written(name, tmp_path, capsys, device):
    gb, view, _ = original(device)
    case = next(c for c in _bad_cases(tmp_path, gb, view.fov_y) if c[0] == name)
    _, files, conv_text, target, words = case
    for fname, chans in files.items():
        if fname == "_truncate":
            data = (tmp_path / chans).read_bytes()
            (tmp_path / chans).write_bytes(data[: len(data) // 2])
        elif fname.endswith(".npz"):
            np.savez(tmp_path / fname, **chans)
        else:
            write_exr(tmp_path / fname, chans)
    conv = write_conventions(tmp_path, "conv", conv_text)
    out = tmp_path / "out"
    code, _, err = run_cli(["render", "--gbuffer", tmp_path / target, "--conventions", conv,
                            "--graph", "gtao", "--out", out, "--device", "cpu"], capsys)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out.exists() or not any(out.iterdir())


def test_sweep_over_imported_frames_against_ao_truth(tmp_path, capsys, device):
    gb, view, want = original(device)
    seq = tmp_path / "seq"
    seq.mkdir()
    for k in range(2):
        write_outputs_exr(seq, {}, {}, gb, view.fov_y, reference=want["gtao"])
        (seq / "outputs.exr").rename(seq / f"f{k:04d}.exr")
    dev = device.info()["name"]
    code, out, err = run_cli(["sweep", "--gbuffer", seq / "f%04d.exr", "--graph", "gtao",
                              "--grid", "gtao.quality=high", "--device", dev, "--runs", "5",
                              "--out", tmp_path / "sw", "--no-progress"], capsys)
    assert code == 0, err
    rows = json.loads((tmp_path / "sw" / "sweep.json").read_text())["rows"]
    assert len(rows) == 2 and {r["frame"] for r in rows} == {0, 1}
    assert all(r["reference_stage"] == "ao_truth" for r in rows)
    assert all(r["mae"] <= 1e-5 for r in rows)     # the truth is gtao's own AO here
    assert "screen-space reference" not in (tmp_path / "sw" / "sweep.md").read_text()
    # where the error comes from: the technique against the screen-space reference, and
    # that reference against the truth (here the technique itself: the two are equal)
    assert all(r["screen_ref_mae"] is not None for r in rows)
    assert all(abs(r["mae_vs_screen_ref"] - r["screen_ref_mae"]) <= 1e-5 for r in rows)


def test_sweep_without_ao_truth_is_against_the_screen_space_reference(tmp_path, capsys,
                                                                      monkeypatch, device):
    """Frames without ao_truth are compared against ao.ssrt converged on their own G-buffer
    (256 rays, linear march, thickness = radius, one layer, seed 0), per frame: in a
    sequence whose last frame has ao_truth, that frame's rows are against it. The cached
    reference equals an independent `ao.ssrt` run on the frame with those parameters on the
    same device (within 1e-6: the same kernel and seed), and the rows' MAE is the technique's
    against it; sweep.md, sweep.csv and every row say the truth is the screen-space one."""
    from clao.evidence.imported import frame_content_hash, screen_reference_key
    from clao.evidence.metrics import compare
    from clao.evidence.reference import ReferenceCache
    from clao.graph.imported import imported_scene
    from clao.stages.gbuffer_load import load_gbuffer
    from clao.stages.ssrt import ssrt
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    gb, view, want = original(device)
    seq = tmp_path / "seq"
    seq.mkdir()
    for k in range(3):
        write_outputs_exr(seq, {}, {}, gb, view.fov_y,
                          reference=want["gtao"] if k == 2 else None)
        (seq / "outputs.exr").rename(seq / f"f{k:04d}.exr")
    dev = device.info()["name"]
    args = ["sweep", "--gbuffer", seq / "f%04d.exr", "--graph", "gtao", "--grid",
            "gtao.quality=high", "--device", dev, "--runs", "5", "--no-progress"]
    code, out, err = run_cli(args + ["--out", tmp_path / "sw"], capsys)
    assert code == 0, err
    doc = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    rows = sorted(doc["rows"], key=lambda r: r["frame"])
    assert [r["frame"] for r in rows] == [0, 1, 2]
    assert [r["reference_stage"] for r in rows] == ["ao.ssrt", "ao.ssrt", "ao_truth"]
    assert all("not ray-traced truth" in r["reference_definition"] for r in rows[:2])
    assert rows[2]["mae"] <= 1e-5
    md = (tmp_path / "sw" / "sweep.md").read_text()
    assert "not ray-traced truth" in md and "frame(s) 0, 1" in md
    assert "ao.ssrt" in (tmp_path / "sw" / "sweep.csv").read_text()
    # the independent run: the frame's G-buffer, ao.ssrt with the reference's parameters
    path = str(seq / "f0000.exr")
    arrays, v, _, _ = load_gbuffer(path)
    radius = rows[0]["radius"]
    mine = ssrt(arrays["position"], arrays["normal"], arrays["depth"], v, device=device,
                rays=256, radius=radius, thickness=radius, march="linear", seed=0)
    cached = ReferenceCache().get(rows[0]["reference_key"])
    assert cached is not None and rows[0]["reference_key"] == screen_reference_key(
        frame_content_hash(path, None, 0), radius)
    assert np.abs(cached.ao - mine).max() <= 1e-6
    assert rows[1]["reference_key"] == rows[0]["reference_key"]   # identical frames: one
    ao = clao.render(imported_scene(path, SIZE), graph=loaded_graph("gtao", path),
                     overrides={"gtao.quality": "high"}, device=device, seed=0,
                     outputs=["ao"]).outputs["ao"]
    m = compare(ao, mine, arrays["mask"])
    assert abs(rows[0]["mae"] - m["mae"]) <= 1e-6 and m["mae"] > 1e-4
    assert rows[0]["mae_vs_screen_ref"] == rows[0]["mae"]
    assert rows[0]["screen_ref_mae"] is None            # no truth to rate the reference by
    # the ao_truth frame: its screen-space reference (the same G-buffer's) against its truth
    own = compare(mine, want["gtao"], arrays["mask"])
    assert abs(rows[2]["screen_ref_mae"] - own["mae"]) <= 1e-6
    # a second sweep finds the reference in the cache
    code, out, err = run_cli(args + ["--out", tmp_path / "sw2"], capsys)
    assert code == 0, err
    refs = json.loads((tmp_path / "sw2" / "sweep.json").read_text())["references"]
    # one a frame (the ao_truth frame's rates its truth's error sources), all cached now
    assert [r.get("cached") for r in refs if r["stage"] == "ao.ssrt"] == [True] * 3


BLENDER = Path(__file__).resolve().parent / "data" / "blender"


def test_blender_passes_match_embree(device):
    """Blender's passes of tests/data/blender/scene.yaml (Cycles, 1 sample a pixel, the
    narrowest pixel filter; made by tools/blender_passes.py) against clao's Embree
    G-buffer of the same scene: on ≥ 99 % of the pixels away from edges, depth within 1e-4
    relative (so Blender's Depth is view z, not ray length) and normals within 1e-3 (so
    Normal is world space), and the AO of every screen-space graph on those pixels within
    1e-3; frame 2's Vector pass is clao's motion (so its y is up)."""
    first = BLENDER / "frame.0001.exr"
    if not first.is_file():
        pytest.skip(f"Blender pass files are not present ({first} is absent; make them with "
                    "`python tools/blender_passes.py tests/data/blender` where bpy installs)")
    from scipy.ndimage import binary_erosion
    scene = BLENDER / "scene.yaml"
    conv = BLENDER / "conventions.yaml"
    r = clao.render(str(scene), graph="gtao", device=device,
                    outputs=["ao", "gbuffer.depth", "gbuffer.normal", "gbuffer.mask"])
    spec = loaded_graph("gtao", BLENDER / "frame.%04d.exr", conv)
    b = clao.render(str(scene), graph=spec, device=device,
                    outputs=["ao", "gbuffer.depth", "gbuffer.normal", "gbuffer.mask"])
    m = (r.outputs["gbuffer.mask"] > 0) & (b.outputs["gbuffer.mask"] > 0)
    d0, d1 = r.outputs["gbuffer.depth"], b.outputs["gbuffer.depth"]
    n0, n1 = r.outputs["gbuffer.normal"], b.outputs["gbuffer.normal"]
    # away from edges: the pixel and its 8 neighbours on geometry, on one face
    same_face = np.ones_like(m)
    for axis in (0, 1):
        for shift in (1, -1):
            same_face &= (np.abs(n0 - np.roll(n0, shift, axis)).max(-1) < 1e-3)
    inner = binary_erosion(m, np.ones((3, 3), bool)) & same_face
    assert inner.mean() > 0.3
    rel = np.abs(d1[inner] - d0[inner]) / d0[inner]
    assert (rel <= 1e-4).mean() >= 0.99
    assert (np.abs(n1 - n0).max(-1)[inner] <= 1e-3).mean() >= 0.99
    for g in SCREEN_SPACE:                 # the AO of every screen-space graph on them
        ra = r.outputs["ao"] if g == "gtao" else clao.render(
            str(scene), graph=g, device=device, outputs=["ao"]).outputs["ao"]
        ba = b.outputs["ao"] if g == "gtao" else clao.render(
            str(scene), graph=loaded_graph(g, BLENDER / "frame.%04d.exr", conv),
            device=device, outputs=["ao"]).outputs["ao"]
        assert (np.abs(ba - ra)[inner] <= 1e-3).mean() >= 0.99, g

    # frame 2's Vector pass, through the preset's motion_scale, is SPEC's motion: where the
    # surface point of each pixel was in frame 1 minus where it is, x right, y down
    from clao.io.sequence import load_cameras
    cams = load_cameras(BLENDER / "cameras.yaml")
    f2 = clao.render(str(scene), graph=loaded_graph("gtao", BLENDER / "frame.%04d.exr", conv,
                                                    frame=1), device=device,
                     outputs=["gbuffer.position", "gbuffer.motion", "gbuffer.mask"])
    m2 = f2.outputs["gbuffer.mask"] > 0
    p2 = f2.outputs["gbuffer.position"].astype(np.float64)
    to_1 = cams[1].view_matrix @ np.linalg.inv(cams[2].view_matrix)
    p1 = p2 @ to_1[:3, :3].T + to_1[:3, 3]
    h, w = m2.shape
    t = math.tan(math.radians(cams[1].fov_y) / 2)
    col = (p1[..., 0] / -p1[..., 2] / (w / h * t) + 1) / 2 * w
    row = (1 - p1[..., 1] / -p1[..., 2] / t) / 2 * h
    j, i = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    want_motion = np.stack([col - j, row - i], -1)
    err = np.abs(f2.outputs["gbuffer.motion"] - want_motion).max(-1)[m2]
    assert np.abs(want_motion[m2]).max() > 0.1          # the camera did move
    assert (err <= 1e-3).mean() >= 0.99


def test_subsampled_half_channels_are_repeated_to_full_size(tmp_path, device):
    """An EXR whose albedo is stored 2x2-subsampled in half floats (and depth and normals
    in full float32) loads at full size: albedo repeated from its samples, AO as the
    original's."""
    from exr_raw import write_raw_exr
    gb, view, want = original(device)
    w, h = SIZE
    chans = {"Z": (gb["depth"], 1, 1), "M": (gb["mask"], 1, 1)}
    chans.update({f"N.{a}": (gb["normal"][..., k], 1, 1) for k, a in enumerate("XYZ")})
    sub = gb["albedo"][::2, ::2].astype(np.float16)
    chans.update({f"A.{a}": (sub[..., k], 2, 2) for k, a in enumerate("RGB")})
    write_raw_exr(tmp_path / "sub.exr", chans, w, h)
    img = read_exr(tmp_path / "sub.exr")
    assert img.channels["A.R"].shape == (h, w) and img.channels["A.R"].dtype == np.float16
    assert (img.channels["A.G"][1::2, 1::2] == sub[..., 1]).all()
    conv = write_conventions(tmp_path, "c", f"preset: plain\nprojection: {{fov_y: {view.fov_y!r}}}\n")
    spec = loaded_graph("gtao", tmp_path / "sub.exr", conv)
    r = clao.render("demo", graph=spec, device=device, outputs=["ao", "gbuffer.albedo"])
    assert np.abs(r.outputs["ao"] - want["gtao"]).max() <= 1e-5
    m = gb["mask"] > 0
    up = np.repeat(np.repeat(sub.astype(np.float32), 2, 0), 2, 1)
    assert np.array_equal(r.outputs["gbuffer.albedo"][m], up[m])


def test_compiled_assembly_matches_its_numpy_oracle():
    """The numba pass of imported frames (`_assemble_compiled`) against `_assemble_f32` on
    random positions and normals with NaN, inf, zero and back-facing normals, masks and
    near/far clipping: the same arrays and the same count of dropped pixels."""
    from clao.stages.gbuffer_load import _assemble_compiled, _assemble_f32
    seed = get_seed()
    rng = np.random.default_rng(seed)
    h, w = 37, 53
    pos = rng.normal(size=(h, w, 3)).astype(np.float32)
    pos[..., 2] = -np.abs(pos[..., 2]) * 5
    nrm = rng.normal(size=(h, w, 3)).astype(np.float32)
    pos[rng.random((h, w)) < 0.05] = np.inf
    nrm[rng.random((h, w)) < 0.05] = np.nan
    nrm[rng.random((h, w)) < 0.05] = 0.0
    alb = rng.uniform(-0.5, 1.5, (h, w, 3)).astype(np.float32)
    alb[rng.random((h, w)) < 0.05] = np.nan
    mask = (rng.random((h, w)) > 0.1).astype(np.float32)
    nan_pixels = rng.random((h, w)) < 0.02
    for albedo, m, near, far in ((alb, mask, 0.5, 8.0), (None, None, 0.0, np.inf)):
        a, da = _assemble_f32(pos.copy(), nan_pixels, nrm, albedo, m, near, far, "x")
        b, db = _assemble_compiled(pos.copy(), nan_pixels, nrm, albedo, m, near, far, "x")
        assert da == db, seed_note(seed)
        for k in a:
            assert np.allclose(a[k], b[k], rtol=1e-6, atol=1e-7), (k, seed_note(seed))


def test_multi_part_exr(tmp_path, device):
    """A two-part EXR (G-buffer in one part, AO truth in another): channels are found by
    their own names where unique and as PART.CHANNEL, and load as one frame."""
    import OpenEXR
    gb, view, want = original(device)
    n = gb["normal"]
    p1 = OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION},
                      {"Z": gb["depth"], "N.X": np.ascontiguousarray(n[..., 0]),
                       "N.Y": np.ascontiguousarray(n[..., 1]),
                       "N.Z": np.ascontiguousarray(n[..., 2])}, name="gbuffer")
    p2 = OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION},
                      {"Z": np.zeros_like(gb["depth"]),
                       "AO": np.full_like(gb["depth"], 0.5)}, name="extra")
    OpenEXR.File([p1, p2]).write(str(tmp_path / "mp.exr"))
    img = read_exr(tmp_path / "mp.exr")
    assert {"gbuffer.Z", "extra.Z", "N.X", "AO", "extra.AO"} <= set(img.channels)
    assert "Z" not in img.channels                  # two parts have a Z: no plain name
    conv = write_conventions(tmp_path, "c", "preset: plain\nchannels: {depth: gbuffer.Z}\n"
                             f"projection: {{fov_y: {view.fov_y!r}}}\n")
    r = clao.render("demo", graph=loaded_graph("gtao", tmp_path / "mp.exr", conv),
                    device=device, outputs=["ao", "gbuffer.ao_truth"])
    assert np.abs(r.outputs["ao"] - want["gtao"]).max() <= 1e-5
    assert np.allclose(r.outputs["gbuffer.ao_truth"][gb["mask"] > 0], 0.5)


def test_tiled_half_exr_reads_as_stored():
    import OpenEXR
    seed = get_seed()
    z = np.random.default_rng(seed).uniform(1, 5, (40, 50)).astype(np.float16)
    td = OpenEXR.TileDescription()
    td.xSize, td.ySize, td.mode = 16, 16, OpenEXR.ONE_LEVEL
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "tiled.exr"
        OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.tiledimage,
                      "tiles": td}, {"Z": z}).write(str(p))
        img = read_exr(p)
    assert img.channels["Z"].dtype == np.float16
    assert np.array_equal(img.channels["Z"], z), seed_note(seed)


# ---- temporal state across imported frames ----------------------------------------------
def _static_sequence(folder: Path, gb: dict, fov: float, n: int, motion: bool) -> None:
    """n identical frames of `gb` as f0000.exr ...: a still camera over a static scene,
    with all-zero motion vectors where `motion`, else no motion channel."""
    folder.mkdir()
    chans = {**gb, "motion": np.zeros(gb["depth"].shape + (2,), np.float32)} if motion else gb
    for k in range(n):
        write_outputs_exr(folder, {}, {}, chans, fov)
        (folder / "outputs.exr").rename(folder / f"f{k:04d}.exr")


def test_imported_sequence_accumulates_through_filter_temporal(tmp_path, capsys, device):
    """`render --gbuffer PATTERN` carries filter.temporal's history from frame to frame, as
    `--frames` does: over N identical frames (zero motion) the history length is k + 1 at
    every mask pixel of frame k, and the accumulated AO equals the float64 twin fed each
    frame's GTAO (within 1e-5 but for 2 pixels, as tests/test_temporal.py), so it differs
    from the frames' independent results (each its own GTAO, history 1)."""
    from clao.reference.temporal import temporal_output, temporal_reference
    gb, view, _ = original(device)
    n = 4
    _static_sequence(tmp_path / "seq", gb, view.fov_y, n, motion=True)
    dev = device.info()["name"]
    code, out, err = run_cli(["render", "--gbuffer", tmp_path / "seq" / "f%04d.exr", "--graph",
                              "gtao_temporal", "--output", "ao_raw", "--output", "temporal.out",
                              "--output", "history_length", "--device", dev, "--out",
                              tmp_path / "out", "--no-progress"], capsys)
    assert code == 0, err
    fg = gb["mask"] > 0
    params = load_graph_params("gtao_temporal", "temporal")
    hist, raws = None, []
    for k in range(n):
        d = tmp_path / "out" / "frames" / f"{k:04d}"
        raw, acc = np.load(d / "ao_raw.npy"), np.load(d / "temporal.out.npy")
        length = np.load(d / "history_length.npy")
        assert np.all(length[fg] == k + 1), (k, np.unique(length[fg]))
        motion = np.zeros(gb["depth"].shape + (2,))
        blend, rl = temporal_reference(raw, gb["position"], gb["normal"], gb["depth"], motion,
                                       hist, None, **params)
        want = temporal_output(blend, gb["depth"])
        assert (np.abs(acc - want) > 1e-5).sum() <= 2, (k, np.abs(acc - want).max())
        hist = {"ao": blend, "length": rl, "depth": gb["depth"], "normal": gb["normal"]}
        if k:
            # the frame's own GTAO (its independent result's) is not what it shows
            assert np.abs(acc - raw)[fg].mean() > 1e-3, k
            assert np.abs(raw - raws[0])[fg].mean() > 1e-3, k    # noise varies per frame
        raws.append(raw)
    # a frame rendered on its own: no history, its own GTAO
    code, out, err = run_cli(["render", "--gbuffer", tmp_path / "seq" / "f0003.exr", "--graph",
                              "gtao_temporal", "--output", "temporal.out", "--output",
                              "history_length", "--device", dev, "--out", tmp_path / "one",
                              "--no-progress"], capsys)
    assert code == 0, err
    assert np.all(np.load(tmp_path / "one" / "history_length.npy")[fg] == 1)
    acc3 = np.load(tmp_path / "out" / "frames" / "0003" / "temporal.out.npy")
    assert np.abs(np.load(tmp_path / "one" / "temporal.out.npy") - acc3)[fg].mean() > 1e-3


def load_graph_params(graph: str, node: str) -> dict:
    from clao.graph.spec import load_graph
    p = load_graph(graph).validated_params()[node]
    return {k: getattr(p, k) for k in ("max_frames", "depth_tolerance", "normal_threshold",
                                       "clamp_radius")}


def test_imported_sequence_without_motion(tmp_path, capsys, device):
    """Frames without a motion channel: a temporal graph is refused (one line, exit 2,
    naming the frame's file, the channel and the fix, nothing written) unless the
    conventions give the frames' cameras, from which the camera's own motion is derived
    (a still camera here: the history grows as with zero motion)."""
    gb, view, _ = original(device)
    _static_sequence(tmp_path / "seq", gb, view.fov_y, 3, motion=False)
    dev = device.info()["name"]
    base = ["render", "--gbuffer", tmp_path / "seq" / "f%04d.exr", "--graph", "gtao_temporal",
            "--output", "history_length", "--device", dev, "--no-progress"]
    code, out, err = run_cli(base + ["--out", tmp_path / "bad"], capsys)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err
    for word in ("f0000.exr", "motion", "filter.temporal", "cameras"):
        assert word in lines[0], (word, lines[0])
    assert not (tmp_path / "bad").exists() or not any((tmp_path / "bad").iterdir())
    # a sweep renders each frame on its own: a graph reading motion is refused when named,
    # left out when the graphs are chosen by default
    code, out, err = run_cli(["sweep", "--gbuffer", tmp_path / "seq" / "f%04d.exr", "--graph",
                              "gtao_temporal", "--device", dev, "--out", tmp_path / "sw"],
                             capsys)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "motion" in lines[0], err
    assert not (tmp_path / "sw").exists()
    from clao.evidence.imported import _graphs_with_motion, screen_space_graphs
    from clao.graph.imported import check_sequence
    frames = check_sequence(str(tmp_path / "seq" / "f%04d.exr"), None)
    keep, dropped = _graphs_with_motion(screen_space_graphs(None), False, frames, None)
    assert set(dropped) == {"gtao_temporal", "ssao_temporal"} and "gtao" in keep
    cams = tmp_path / "cams.yaml"
    cams.write_text("- {frame: 0, position: [0, 1, 4], look_at: [0, 0, 0]}\n")
    conv = write_conventions(tmp_path, "c", f"preset: clao\nprojection: {{fov_y: {view.fov_y}}}"
                             f"\ncameras: {cams}\n")
    code, out, err = run_cli(base + ["--out", tmp_path / "ok", "--conventions", conv], capsys)
    assert code == 0, err
    fg = gb["mask"] > 0
    for k in range(3):
        length = np.load(tmp_path / "ok" / "frames" / f"{k:04d}" / "history_length.npy")
        assert np.all(length[fg] == k + 1), (k, np.unique(length[fg]))


def test_exr_decodes_on_every_core(tmp_path):
    """read_exr gives OpenEXR's global thread pool one thread per core this process may use
    (the bindings' `num_threads` starts none; without the pool a file decodes on the calling
    thread alone), and what it reads is the same whatever the pool's size."""
    import os

    import OpenEXR

    from clao.io.exr import decode_threads
    if not hasattr(OpenEXR, "set_global_thread_count"):
        pytest.skip(f"openexr {OpenEXR.__version__}'s bindings have no global thread pool "
                    "(3.5 and later do)")
    rng = np.random.default_rng(get_seed())
    chans = {n: rng.uniform(0, 1, (70, 33)).astype(np.float32) for n in ("Z", "N.X", "M")}
    write_exr(tmp_path / "f.exr", chans)
    saved = OpenEXR.global_thread_count()
    try:
        decode_threads(0)
        assert OpenEXR.global_thread_count() == 0
        pooled = read_exr(tmp_path / "f.exr").channels
        assert OpenEXR.global_thread_count() == len(os.sched_getaffinity(0))
    finally:
        OpenEXR.set_global_thread_count(saved)
    for n, a in chans.items():
        assert np.array_equal(pooled[n], a), seed_note(get_seed())
