"""The general pinhole (clao/core/view.py): an asymmetric frustum and a sub-pixel jitter shift
the principal point, and every stage and twin reconstructs pixel rays through the shifted
model.

1. Kernel against twin, for every screen-space technique (GTAO, HBAO, VBAO, SSAO, SAO with
   and without normals, SSRT) and the depth-normals header, under an off-centre, jittered
   projection, on random G-buffers and on a real one (the demo scene traced through that
   projection). Tolerances are each technique's own twin tolerances (tests/test_gtao.py,
   test_hbao.py, test_vbao.py, test_ssao.py, test_sao.py, test_ssrt.py say why).
2. Physical: a crop of a symmetric render is exactly an asymmetric frustum. The demo scene's
   G-buffer at 192x128 is cropped to columns 64..191, rows 64..127 (offsets that are
   multiples of the 64-pixel noise tiles, so every per-pixel noise table lines up), written
   as an imported .npz with depth only (no position: gbuffer.load must rebuild positions
   through the crop's matrix), and loaded back: positions match the full render's to 2e-6
   relative (float32 rounding), and the symmetric camera misses them by far (a negative
   control). Each packaged screen-space graph whose noise is tiled (gtao, hbao, vbao, ssao)
   run on the crop agrees with the full render's AO cropped, on the pixels whose search
   extent plus the filter's radius stays inside the crop: at most 1 % of them differ by more
   than 1e-3, and the mean |difference| is at most 1e-4 (float32 rounding of positions
   rebuilt through two different rays, the occasional tap at a pixel edge). SAO hashes its
   spins by pixel index, so it is compared at kernel level: the crop's kernel against the
   full image's twin fed the crop's spins (the twin's tolerance).
3. Jitter: an integer jitter of (1, 0) px (or (0, 1)) equals the G-buffer shifted by one
   pixel (positions to float32 rounding), which pins jitter's sign and axes; the sub-pixel
   jitter of 1. is checked against the twins.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from seeds import get_seed, seed_note
from helpers import kernel_normals

import clao
from clao.core.view import View, shift_of, view_rays
from clao.errors import UserError
from clao.graph.imported import imported_graph, imported_scene
from clao.graph.spec import load_graph
from clao.io.conventions import check_projection_matrix, load_conventions
from clao.io.decode import camera_of
from clao.reference.depth_mip import depth_mip_min_reference
from clao.reference.depth_normals import normals_from_depth
from clao.reference.gtao import gtao_reference
from clao.reference.hbao import hbao_reference
from clao.reference.projection import search_extent_px
from clao.reference.sao import sao_reference
from clao.reference.ssao import ssao_reference
from clao.reference.ssrt import ssrt_reference
from clao.reference.vbao import vbao_reference
from clao.stages.gbuffer_embree import embree_gbuffer
from clao.stages.gbuffer_load import load_gbuffer
from clao.stages.gtao import GTAO, GTAOParams, gtao
from clao.stages.hbao import HBAO, HBAOParams, hbao
from clao.stages.sao import SAOParams, sao, sao_constants, sao_tables, spin_indices
from clao.stages.ssao import sample_arrays, ssao
from clao.stages.ssrt import ssrt
from clao.stages.vbao import DEFAULT_THICKNESS, VBAO, VBAOParams, vbao

FULL = (192, 128)                  # the symmetric render
CROP = (64, 64, 128, 64)           # column, row offsets (multiples of 64), width, height


def jittered_view(width=41, height=29, fov_y=60.0, m02=0.37, m12=-0.21, jitter=(0.3, -0.4)):
    """An off-centre projection matrix and a sub-pixel jitter, through the import path's
    own `camera_of` (matrix -> fov_y and shift)."""
    m = View(width, height, fov_y).matrix()
    m[0, 2], m[1, 2] = m02, m12
    check_projection_matrix(m)
    fov, (shx, shy) = camera_of(m, jitter, width, height, "test", None)
    return View(width, height, fov, 0.05, 1000.0, shx, shy)


def random_gbuffer(view, seed, background=0.1):
    """Blocky random depths on the view's own rays, random camera-facing normals."""
    rng = np.random.default_rng(seed)
    w, h = view.width, view.height
    ray = view_rays(view, *np.mgrid[0:h, 0:w])
    blocks = rng.uniform(1.0, 4.0, (h // 3 + 1, w // 3 + 1))
    depth = np.kron(blocks, np.ones((3, 3)))[:h, :w] + rng.uniform(0, 0.05, (h, w))
    mask = rng.random((h, w)) >= background
    n = rng.normal(size=(h, w, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where((n * ray).sum(-1, keepdims=True) > 0, -n, n)
    gb = {"position": np.where(mask[..., None], ray * depth[..., None], 0.0),
          "normal": np.where(mask[..., None], n, 0.0),
          "depth": np.where(mask, depth, np.inf), "mask": mask.astype(float)}
    return {k: v.astype(np.float32) for k, v in gb.items()}


def demo_gbuffer(view):
    """The demo scene traced through `view` (Embree primary rays through its shifted
    pixel centres)."""
    scene = clao.scene.load_scene("demo")
    return embree_gbuffer(scene, view)


def assert_slices(ao, ref, slices, share=0.01, note=""):
    diff = np.abs(ao.astype(np.float64) - ref)
    assert (diff > 1e-4).mean() <= share, f"{(diff > 1e-4).sum()} pixels differ > 1e-4 {note}"
    assert diff.max() <= 2.0 / slices + 1e-6, f"max diff {diff.max()} {note}"


def _inputs(kind, seed):
    if kind == "random":
        view = jittered_view()
        return random_gbuffer(view, seed), view
    view = jittered_view(96, 64, 55.0, m02=-0.3, m12=0.45, jitter=(0.25, 0.7))
    return demo_gbuffer(view), view


KINDS = ["random", "demo"]


class TestModel:
    def test_symmetric_case_is_spec_formula(self):
        v = View(37, 23, 50.0)
        t = math.tan(math.radians(25.0))
        i, j = np.mgrid[0:23, 0:37]
        want = np.stack([(2 * (j + 0.5) / 37 - 1) * (37 / 23) * t, (1 - 2 * (i + 0.5) / 23) * t,
                         -np.ones(i.shape)], -1)
        assert np.array_equal(view_rays(v, i, j), want)
        assert v.kernel_args()[4:] == (0.0, 0.0) and v.principal_point == (18.5, 11.5)

    def test_projection_round_trip(self):
        """A view point projects, through the matrix, to the pixel whose shifted ray it
        lies on: (ndc + 1) W/2 of m @ p is the pixel coordinate of view_rays."""
        v = jittered_view()
        m = v.matrix()
        i, j = np.mgrid[0:v.height, 0:v.width]
        r = view_rays(v, i, j) * 2.5
        clip = np.concatenate([r, np.ones(r.shape[:2] + (1,))], -1) @ m.T
        ndc = clip[..., :2] / clip[..., 3:4]
        np.testing.assert_allclose((ndc[..., 0] + 1) * v.width / 2, j + 0.5, atol=1e-9)
        np.testing.assert_allclose((1 - ndc[..., 1]) * v.height / 2, i + 0.5, atol=1e-9)
        ox, oy = v.principal_point
        p = r[3, 5]
        np.testing.assert_allclose([ox + v.focal_px * p[0] / -p[2],
                                    oy - v.focal_px * p[1] / -p[2]], [5.5, 3.5], atol=1e-9)

    def test_jitter_moves_the_sample_point(self):
        """Jitter (jx, jy) px, x right, y down: pixel (i, j) samples (j + .5 + jx, i + .5 + jy)
        of the unjittered camera."""
        base = View(40, 30, 60.0)
        jit = View(40, 30, 60.0, shx=shift_of(0, 0, (0.25, -0.5), 40, 30)[0],
                   shy=shift_of(0, 0, (0.25, -0.5), 40, 30)[1])
        got = view_rays(jit, np.array([7]), np.array([9]))
        want = view_rays(base, np.array([7 - 0.5]), np.array([9 + 0.25]))
        np.testing.assert_allclose(got, want, atol=1e-12)

    def test_non_square_pixels_refused(self):
        m = View(64, 48, 60.0).matrix()
        m[0, 0] = m[1, 1]
        with pytest.raises(UserError, match="non-square"):
            camera_of(m, (0, 0), 64, 48, "conventions projection", "c.yaml")


class TestKernelsAgainstTwins:
    """Every screen-space kernel against its twin under an off-centre, jittered camera."""

    @pytest.mark.parametrize("kind", KINDS)
    def test_depth_normals(self, device, kind):
        seed = get_seed()
        gb, view = _inputs(kind, seed)
        got = kernel_normals(gb["depth"], view, device)
        want = normals_from_depth(gb["depth"], view)
        fg = np.isfinite(gb["depth"])
        bad = (np.abs(got - want) > 1e-4).any(-1)
        assert bad.mean() <= 0.005, f"{kind}: {bad.sum()} pixels differ {seed_note(seed)}"
        # the shift matters: the symmetric camera's normals are other normals
        sym = normals_from_depth(gb["depth"], View(view.width, view.height, view.fov_y))
        assert np.abs(sym - want)[fg].max() > 0.05

    @pytest.mark.parametrize("kind", KINDS)
    def test_gtao(self, device, kind):
        seed = get_seed()
        gb, view = _inputs(kind, seed)
        s, k = GTAOParams(quality="high").slice_steps()
        dirs, jitter = GTAO.noise_tables(s, 11)
        ao = gtao(gb["position"], gb["normal"], gb["depth"], view, device=device, seed=11,
                  quality="high", radius=0.5)
        ref = gtao_reference(gb["position"], gb["normal"], gb["depth"], view, dirs, jitter,
                             0.5, steps=k, falloff=True)
        assert_slices(ao, ref, s, note=f"{kind} {seed_note(seed)}")

    @pytest.mark.parametrize("kind", KINDS)
    def test_hbao(self, device, kind):
        seed = get_seed()
        gb, view = _inputs(kind, seed)
        ndir, steps = HBAOParams(quality="medium").slice_steps()
        dirs, jitter = HBAO.noise_tables(ndir, 3)
        ao = hbao(gb["position"], gb["normal"], gb["depth"], view, device=device, seed=3,
                  quality="medium", radius=0.5)
        ref = hbao_reference(gb["position"], gb["normal"], gb["depth"], view, dirs, jitter,
                             0.5, steps=steps, angle_bias=0.1, falloff=True)
        assert_slices(ao, ref, ndir, note=f"{kind} {seed_note(seed)}")

    @pytest.mark.parametrize("kind", KINDS)
    def test_vbao(self, device, kind):
        seed = get_seed()
        gb, view = _inputs(kind, seed)
        s, k = VBAOParams().slice_steps()
        dirs, jitter = VBAO.noise_tables(s, 5)
        ao = vbao(gb["position"], gb["normal"], gb["depth"], view, device=device, seed=5,
                  radius=0.5)
        ref = vbao_reference(gb["position"], gb["normal"], gb["depth"], view, dirs, jitter,
                             0.5, steps=k, thickness=DEFAULT_THICKNESS)
        assert_slices(ao, ref, s, share=0.02, note=f"{kind} {seed_note(seed)}")

    @pytest.mark.parametrize("kind", KINDS)
    @pytest.mark.parametrize("depth_test", ["nearest", "plane"])
    def test_ssao(self, device, kind, depth_test):
        seed = get_seed()
        gb, view = _inputs(kind, seed)
        ao = ssao(gb["position"], gb["normal"], gb["depth"], view, device=device, samples=32,
                  seed=9, depth_test=depth_test)
        kernel, noise = sample_arrays(32, 4, 9)
        ref = ssao_reference(gb["position"], gb["normal"], gb["depth"], view, kernel, noise,
                             0.5, 0.025, depth_test)
        assert_slices(ao, ref, 32, note=f"{kind} {seed_note(seed)}")

    @pytest.mark.parametrize("kind", KINDS)
    @pytest.mark.parametrize("normals", [False, True])
    def test_sao(self, device, kind, normals):
        seed = get_seed()
        gb, view = _inputs(kind, seed)
        normal = gb["normal"] if normals else None
        p = SAOParams(seed=5, radius=0.8)
        ao = sao(gb["depth"], view, normal=normal, device=device, seed=5, radius=0.8)
        ref = _sao_twin(gb["depth"], view, p, spin_indices(view.height, view.width, 5),
                        normal)
        diff = np.abs(ao.astype(np.float64) - ref)
        assert (diff > 1e-4).mean() <= 0.005 and diff.mean() < 1e-5, \
            f"{kind}: {(diff > 1e-4).sum()} px > 1e-4, mean {diff.mean()} {seed_note(seed)}"

    @pytest.mark.parametrize("kind", KINDS)
    def test_ssrt(self, device, kind):
        seed = get_seed()
        gb, view = _inputs(kind, seed)
        args = (gb["position"], gb["normal"], gb["depth"], view)
        got = ssrt(*args, radius=1.0, rays=16, seed=seed, march="hiz", device=device)
        want = ssrt_reference(*args, radius=1.0, rays=16, seed=seed,
                              mip=depth_mip_min_reference(gb["depth"], 6), max_level=5)
        diff = np.abs(got.astype(np.float64) - want)
        assert np.mean(diff > 1e-6) <= 0.01 and diff.mean() <= 1e-3, \
            f"{kind}: {np.mean(diff > 1e-6):.2%} differ, mean {diff.mean()} {seed_note(seed)}"


def _sao_twin(depth, view, p: SAOParams, spins_at, normal=None):
    taps, spins = sao_tables(p)
    k = sao_constants(p, view)
    return sao_reference(depth, view, taps, spins, spins_at, radius=p.radius,
                         disk_scale=float(k["disk_scale"]), ao_scale=float(k["ao_scale"]),
                         bias=p.bias, epsilon=float(k["epsilon"]), normal=normal,
                         levels=p.max_mip_level + 1, log_max_offset=p.log_max_offset,
                         falloff=p.falloff, contrast=p.contrast)


# ---- 2. a crop is an asymmetric frustum ----------------------------------------------------
def crop_matrix(full: View, c0: int, r0: int, w: int, h: int) -> np.ndarray:
    """The projection of the window [r0, r0 + h) x [c0, c0 + w) of `full`'s image: the same
    focal length f, the principal point moved to (W/2 - c0, H/2 - r0) of the window, i.e.
    m00 = 2f/w, m11 = 2f/h, m02 = 1 - 2 ox/w, m12 = 2 oy/h - 1."""
    f = full.focal_px
    ox, oy = full.width / 2 - c0, full.height / 2 - r0
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = 2 * f / w, 2 * f / h
    m[0, 2], m[1, 2] = 1 - 2 * ox / w, 2 * oy / h - 1
    m[2, 2], m[2, 3], m[3, 2] = -(100 + 0.05) / (100 - 0.05), -2 * 100 * 0.05 / (100 - 0.05), -1
    return m


def _write_crop(tmp_path, gb, matrix, name="crop", jitter=None):
    c0, r0, w, h = CROP
    sl = (slice(r0, r0 + h), slice(c0, c0 + w))
    np.savez(tmp_path / f"{name}.npz", depth=gb["depth"][sl], normal=gb["normal"][sl],
             albedo=gb["albedo"][sl], mask=gb["mask"][sl])
    rows = ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in matrix)
    text = f"projection: {{matrix: [{rows}]}}\n"
    if jitter is not None:
        text += f"jitter: [{jitter[0]}, {jitter[1]}]\n"
    conv = tmp_path / f"{name}.yaml"
    conv.write_text(text)
    return tmp_path / f"{name}.npz", conv


@pytest.fixture(scope="module")
def full_render():
    """The demo scene's symmetric G-buffer and packaged graphs' AO at FULL, on the first
    CPU device (the graphs are rendered again per device in the test)."""
    scene = clao.scene.load_scene("demo")
    view = View(*FULL, scene.camera.fov_y, scene.camera.near, scene.camera.far)
    return embree_gbuffer(scene, view), view


def _interior(depth, view, radius, margin):
    """Crop pixels whose search extent (projection.h's SEARCH_EXTENT_PX) plus `margin`
    stays inside the crop; the crop's right and bottom edges are the full image's."""
    c0, r0, w, h = CROP
    d = depth[r0:r0 + h, c0:c0 + w].astype(np.float64)
    fg = np.isfinite(d)
    ext = search_extent_px(radius, np.where(fg, d, 1.0), view.focal_px,
                           view.width + view.height)
    i, j = np.mgrid[0:h, 0:w]
    return fg & (ext + margin < np.minimum(i, j))


class TestCrop:
    def test_loaded_positions_are_the_full_renders(self, tmp_path, full_render):
        gb, full = full_render
        c0, r0, w, h = CROP
        m = crop_matrix(full, c0, r0, w, h)
        path, conv = _write_crop(tmp_path, gb, m)
        got, view, _, _ = load_gbuffer(path, load_conventions(conv))
        ox, oy = view.principal_point
        assert (ox, oy) == pytest.approx((full.width / 2 - c0, full.height / 2 - r0))
        assert view.fov_y != pytest.approx(full.fov_y)        # the window's own field of view
        want = gb["position"][r0:r0 + h, c0:c0 + w]
        fg = got["mask"] > 0
        assert fg.mean() > 0.5
        rel = np.abs(got["position"] - want)[fg].max() / np.abs(want[fg]).max()
        assert rel < 2e-6, f"positions off by {rel:.3g} of their size"
        # negative control: the window's symmetric camera puts them elsewhere
        sym = View(w, h, view.fov_y)
        d = got["depth"].astype(np.float64)
        off = view_rays(sym, *np.mgrid[0:h, 0:w]) * d[..., None]
        assert np.abs(off - want)[fg].max() > 0.1

    @pytest.mark.parametrize("graph,radius,margin", [
        ("gtao", 0.5, 4), ("hbao", 0.5, 6), ("vbao", 0.5, 4), ("ssao", 0.5, 6)])
    def test_packaged_graph_on_the_crop(self, tmp_path, full_render, device, graph, radius,
                                        margin):
        gb, full = full_render
        c0, r0, w, h = CROP
        scene = clao.scene.load_scene("demo")
        whole = clao.render(scene, graph, device=device, size=FULL, outputs=["ao", "ao_raw"],
                            seed=3)
        path, conv = _write_crop(tmp_path, gb, crop_matrix(full, c0, r0, w, h))
        g = imported_graph(load_graph(graph), str(path), str(conv))
        part = clao.render(imported_scene(str(path), (w, h)), g, device=device,
                           outputs=["ao", "ao_raw"], seed=3)
        assert not part.view.symmetric
        inside = _interior(gb["depth"], full, radius, margin)
        assert inside.sum() > 500, inside.sum()
        for name in ("ao_raw", "ao"):
            want = whole.outputs[name][r0:r0 + h, c0:c0 + w].astype(np.float64)
            diff = np.abs(part.outputs[name] - want)[inside]
            assert (diff > 1e-3).mean() <= 0.01 and diff.mean() <= 1e-4, (
                f"{graph}.{name}: {(diff > 1e-3).mean():.2%} of {inside.sum()} pixels off by "
                f"> 1e-3, mean {diff.mean():.3g}")
            # the AO is not trivially 1 there: the comparison sees occlusion
            assert want[inside].min() < 0.8

    def test_sao_kernel_on_the_crop_is_the_full_twin(self, tmp_path, full_render, device):
        gb, full = full_render
        c0, r0, w, h = CROP
        path, conv = _write_crop(tmp_path, gb, crop_matrix(full, c0, r0, w, h))
        got, view, _, _ = load_gbuffer(path, load_conventions(conv))
        p = SAOParams(seed=5, radius=0.5)
        ao = sao(got["depth"], view, device=device, seed=5, radius=0.5)
        spins = spin_indices(*FULL[::-1], 5)
        spins[r0:r0 + h, c0:c0 + w] = spin_indices(h, w, 5)      # the crop's own spins
        ref = _sao_twin(gb["depth"], full, p, spins)[r0:r0 + h, c0:c0 + w]
        disk = float(sao_constants(p, full)["disk_scale"])
        d = got["depth"].astype(np.float64)
        i, j = np.mgrid[0:h, 0:w]
        inside = np.isfinite(d) & (disk / np.where(np.isfinite(d), d, 1.0) + 2
                                   < np.minimum(i, j))
        assert inside.sum() > 500
        diff = np.abs(ao.astype(np.float64) - ref)[inside]
        assert (diff > 1e-4).mean() <= 0.005 and diff.mean() < 1e-5, \
            f"{(diff > 1e-4).sum()} px > 1e-4, mean {diff.mean()}"
        assert ref[inside].min() < 0.8


# ---- 3. jitter ------------------------------------------------------------------------------
class TestJitter:
    @pytest.mark.parametrize("jitter", [(1, 0), (0, 1), (-1, 0)])
    def test_integer_jitter_is_a_shifted_gbuffer(self, tmp_path, full_render, jitter):
        """With jitter (1, 0), pixel (i, j) samples where pixel (i, j + 1) of the unjittered
        camera does: the unjittered G-buffer shifted left by one pixel, loaded with that
        jitter, has the unjittered positions."""
        gb, full = full_render
        c0, r0, w, h = CROP
        jx, jy = jitter
        m = crop_matrix(full, c0, r0, w, h)
        shifted = {k: np.roll(v, (-jy, -jx), axis=(0, 1)) for k, v in gb.items()}
        path, conv = _write_crop(tmp_path, shifted, m, "jit", jitter)
        got, view, _, _ = load_gbuffer(path, load_conventions(conv))
        want = shifted["position"][r0:r0 + h, c0:c0 + w]
        fg = got["mask"] > 0
        fg[-1:, :] = False                 # where np.roll brought the far edge round
        fg[:, -1:] = False
        rel = np.abs(got["position"] - want)[fg].max() / np.abs(want[fg]).max()
        assert rel < 2e-6, f"jitter {jitter}: positions off by {rel:.3g}"
        # the wrong sign would sample two pixels away
        wrong = View(w, h, view.fov_y, shx=2 * m[0, 2] - view.shx, shy=2 * m[1, 2] - view.shy)
        d = got["depth"].astype(np.float64)
        off = view_rays(wrong, *np.mgrid[0:h, 0:w]) * d[..., None]
        assert np.abs(off - want)[fg].max() > 1e-2

    def test_cameras_file_jitter_and_matrix(self, tmp_path, full_render):
        """A cameras file's per-frame matrix and jitter take over the conventions' own."""
        from clao.io.sequence import camera_for, load_cameras
        gb, full = full_render
        c0, r0, w, h = CROP
        m = crop_matrix(full, c0, r0, w, h)
        shifted = {k: np.roll(v, -1, axis=1) for k, v in gb.items()}
        path, conv = _write_crop(tmp_path, shifted, View(w, h, 40.0).matrix(), "seq")
        rows = ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in m)
        (tmp_path / "cams.yaml").write_text(
            f"- {{frame: 0, projection: {{matrix: [{rows}]}}, jitter: [1, 0]}}\n")
        conv.write_text(conv.read_text() + "cameras: cams.yaml\n")
        conventions = load_conventions(conv)
        cam = camera_for(load_cameras(tmp_path / "cams.yaml"), 0)
        got, view, _, _ = load_gbuffer(path, conventions, cam)
        want = shifted["position"][r0:r0 + h, c0:c0 + w]
        fg = got["mask"] > 0
        fg[:, -1:] = False
        rel = np.abs(got["position"] - want)[fg].max() / np.abs(want[fg]).max()
        assert rel < 2e-6
        assert view.shx == pytest.approx(m[0, 2] + 2.0 / w)


def test_exported_header_keeps_the_shift():
    """`clao render --exr` of an off-centre camera writes a matrix that reads back as the
    same camera (jitter folded into m02, m12)."""
    from clao.io.conventions import conventions_from_text
    from clao.io.export import header_text
    view = jittered_view()
    conv = conventions_from_text(header_text(view.fov_y, {"depth"}, view), "h").conv
    fov, shift = camera_of(np.asarray(conv.projection.matrix), conv.jitter, view.width,
                           view.height, "header", None)
    assert fov == pytest.approx(view.fov_y, abs=1e-9)
    assert shift == pytest.approx((view.shx, view.shy), abs=1e-12)
    sym = conventions_from_text(header_text(50.0, {"depth"}, View(8, 6, 50.0)), "h").conv
    assert sym.projection.fov_y == 50.0 and sym.projection.matrix is None


def test_raycast_gbuffer_under_a_shifted_camera(device):
    """gbuffer.raycast's camera rays (common.h's pixel_ray) and gbuffer.embree's (view.py's
    rays) go through the same shifted pixel centres: depth within 1e-5 relative on 99.9 % of
    the pixels both hit (raycast's own test's tolerance), and the shift moves the image."""
    from clao.core.runner import run_stage_class
    from clao.stages.gbuffer_raycast import RaycastGBuffer
    scene = clao.scene.load_scene("demo")
    view = jittered_view(96, 64, 55.0, m02=-0.3, m12=0.45, jitter=(0.25, 0.7))
    view = View(96, 64, view.fov_y, scene.camera.near, scene.camera.far, view.shx, view.shy)
    ray = run_stage_class(RaycastGBuffer, {}, view, device, scene=scene, node="gbuffer")
    emb = embree_gbuffer(scene, view)
    both = (ray["mask"] > 0) & (emb["mask"] > 0)
    assert both.mean() > 0.3 and np.mean((ray["mask"] > 0) != (emb["mask"] > 0)) <= 0.002
    rel = np.abs(ray["depth"] - emb["depth"])[both] / emb["depth"][both]
    assert np.mean(rel <= 1e-5) >= 0.999, f"{np.mean(rel > 1e-5):.4f} of depths differ"
    sym = embree_gbuffer(scene, View(96, 64, view.fov_y, view.near, view.far))
    assert np.mean(np.abs(sym["depth"] - emb["depth"])[both] > 1e-3) > 0.5


def test_validate_names_the_principal_point(tmp_path, capsys, full_render):
    from clao.cli import main
    gb, full = full_render
    c0, r0, w, h = CROP
    path, conv = _write_crop(tmp_path, gb, crop_matrix(full, c0, r0, w, h))
    assert main(["validate", str(path), "--conventions", str(conv)]) == 0
    out = capsys.readouterr().out
    assert "valid G-buffer" in out and f"principal point ({full.width / 2 - c0:.4g}, " \
        f"{full.height / 2 - r0:.4g}) px" in out, out
