"""Artefacts people see, each on a simple scene where the estimator's answer is known, through
the packaged graph (its default parameters) on every OpenCL device.

The scenes: an open floor (a 200 x 200 plane, camera 1 above it looking 7.6 degrees down,
fov 60, 320 x 180: the near floor to the horizon), and a wall turned 60 degrees from the
view (depth changes along the columns). Nothing occludes either, so AO must be 1.

- GTAO and VBAO at every preset (the 1-2 slices of `low` and `medium` included): raw AO
  >= 0.999 at every floor pixel. The plain mean over slices of |n_p| a_hat, clamped at 1,
  read this floor as 0.82 on average, minimum 0.014, at `low` (medium 0.973, high 0.991):
  one slice's unoccluded weight |n_p| A spreads from n.V to ~pi/2 (gtao.cl).
- SSAO: every row's mean raw AO on the floor >= 0.99. The seed's nearest-pixel depth test
  darkened it towards the horizon, row means down to 0.78 (ssao.cl, DEPTH_TEST_GRADIENT).
- GTAO and VBAO after their denoiser (filter.xegtao_denoise), on the floor of a floor-wall
  corner, where the true AO is smooth: the grain, the std of the high-pass (the difference
  from a 7x7 box mean) of the denoised output minus the same graph at 32 slices x 8 steps
  (converged), over floor pixels 3 or more from its edge, <= 0.005 at low, medium and high
  (after: 0.0021-0.0040; before: low 0.038 / 0.040, medium 0.0061 / 0.0062, high 0.0027 /
  0.0031 for GTAO / VBAO): the same slice-weight spread as on the open floor.
- SAO: max 1 - raw AO <= 0.002 on floor and wall with the graph's bias 0.01 (0.019 and
  0.029 before), and with bias 0 (where nothing hides it) the banding, the std of the
  row means (floor) or column means (wall) of 1 - AO about their 9-row moving average,
  <= 3e-4 (6.8e-4 and 1.3e-3 before) and the mean 1 - AO <= 1e-3 (0.0041, 0.0115): Q was
  rebuilt at the tap pixel's centre, not at the pixel whose depth the MIP texel holds
  (sao.cl).
"""
from __future__ import annotations

import numpy as np
import pytest

from helpers import ARTEFACT_SIZE, FLOOR, WALL

import clao
from clao.reference.depth_mip import depth_mip_reference, pick_offsets, pick_source
from clao.scene import scene_from_dict

SIZE = ARTEFACT_SIZE


CORNER = {"camera": {"position": [2.0, 1.2, 2.0], "look_at": [0, 0.2, 0], "fov_y": 60,
                     "near": 0.05, "far": 100},
          "image": SIZE,
          "objects": [{"primitive": "plane", "size": [40, 40]},
                      {"primitive": "plane", "size": [40, 6],
                       "transform": {"rotate": [90, 0, 0], "translate": [0, 3, -1]}}]}


def render(scene, graph, device, output="ao_raw", **overrides):
    out = clao.render(scene_from_dict(scene), graph, device=device, overrides=overrides,
                      outputs=[output, "gbuffer.depth"]).outputs
    fg = np.isfinite(out["gbuffer.depth"]) & (out["gbuffer.depth"] > 0)
    assert fg.mean() > 0.3
    return out[output].astype(np.float64), fg


def profile(a, fg, axis):
    """Mean of `a` over the geometry pixels of each row (axis 1) or column (axis 0)."""
    a, fg = (a, fg) if axis == 1 else (a.T, fg.T)
    return np.array([a[i][fg[i]].mean() for i in range(a.shape[0]) if fg[i].any()])


def banding(occ, fg, axis):
    """The std of the row (axis 1) or column (axis 0) means of `occ` about their 9-sample
    moving average: structure at a few pixels' period."""
    prof = profile(occ, fg, axis)
    k = 9
    smooth = np.convolve(np.pad(prof, k // 2, mode="edge"), np.ones(k) / k, mode="valid")
    return float(np.std(prof - smooth))


@pytest.mark.parametrize("quality", ["low", "medium", "high", "ultra"])
@pytest.mark.parametrize("graph", ["gtao", "vbao"])
def test_slice_methods_read_an_open_floor_as_open(device, graph, quality):
    ao, fg = render(FLOOR, graph, device, **{f"{graph}.quality": quality})
    assert ao[fg].min() >= 0.999, (graph, quality, ao[fg].min(), ao[fg].mean())


@pytest.mark.parametrize("quality", ["low", "medium", "high"])
@pytest.mark.parametrize("graph", ["gtao", "vbao"])
def test_slice_methods_leave_no_grain_after_their_denoiser(device, graph, quality):
    from scipy.ndimage import minimum_filter, uniform_filter
    scene = scene_from_dict(CORNER)
    out = clao.render(scene, graph, device=device, outputs=["ao", "gbuffer.normal"],
                      overrides={f"{graph}.slices": 32, f"{graph}.steps": 8}).outputs
    inv = np.linalg.inv(scene.camera.view_matrix)
    up = (out["gbuffer.normal"].astype(np.float64) @ inv[:3, :3].T)[..., 1] > 0.99
    floor = minimum_filter(up.astype(np.uint8), 7) > 0
    assert floor.mean() > 0.2
    ao, _ = render(CORNER, graph, device, output="ao", **{f"{graph}.quality": quality})
    e = ao - out["ao"]
    grain = float(np.std((e - uniform_filter(e, 7))[floor]))
    assert grain <= 0.005, (graph, quality, grain)


def test_ssao_has_no_band_towards_the_horizon(device):
    ao, fg = render(FLOOR, "ssao", device)
    rows = profile(ao, fg, 1)
    assert rows.min() >= 0.99, (rows.min(), int(np.argmin(rows)))


@pytest.mark.parametrize("name,scene,axis", [("floor", FLOOR, 1), ("wall", WALL, 0)])
def test_sao_has_no_bands_on_a_floor_or_a_wall(device, name, scene, axis):
    ao, fg = render(scene, "sao", device)
    assert (1.0 - ao[fg]).max() <= 0.002, (name, (1.0 - ao[fg]).max())
    ao, fg = render(scene, "sao", device, **{"sao.bias": 0.0})
    occ = 1.0 - ao
    assert occ[fg].mean() <= 1e-3, (name, occ[fg].mean())
    assert banding(occ, fg, axis) <= 3e-4, (name, banding(occ, fg, axis))


@pytest.mark.parametrize("shape", [(180, 320), (37, 23), (7, 9), (1, 5)])
def test_sao_pick_source_is_the_picked_pixel(shape):
    """sao.cl rebuilds Q at the level-0 pixel that a MIP texel holds, by depth_mip.cl's rotated
    grid unrolled (pick_offsets): on every level of chains of odd and even sizes, the texel
    of a chain built from the pixel indices is the index of that pixel."""
    h, w = shape
    idx = np.arange(h * w, dtype=np.float64).reshape(h, w)
    chain = depth_mip_reference(idx, 9)
    for m, level in enumerate(chain):
        i, j = np.meshgrid(np.arange(level.shape[0]), np.arange(level.shape[1]),
                           indexing="ij")
        si, sj = pick_source(i, j, m, h, w)
        np.testing.assert_array_equal(si * w + sj, level, err_msg=f"{shape} level {m}")
    assert pick_offsets(6) == ([0, 1, 2, 5, 10, 21], [0, 0, 1, 2, 5, 10])
